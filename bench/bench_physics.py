"""``python bench/bench_physics.py [ARGS]`` = ``g2g bench physics [ARGS]`` (the code lives in :mod:`g2g.bench.physics`)."""

import sys

from g2g.bench.physics import main

if __name__ == "__main__":
    sys.exit(main())
