"""``python bench/bench_synth.py [ARGS]`` = ``g2g bench synth [ARGS]`` (the code lives in :mod:`g2g.bench.synth`)."""

import sys

from g2g.bench.synth import main

if __name__ == "__main__":
    sys.exit(main())
