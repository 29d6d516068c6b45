"""``python bench/bench_costs.py [ARGS]`` = ``g2g bench costs [ARGS]`` (the code lives in :mod:`g2g.bench.costs`)."""

import sys

from g2g.bench.costs import main

if __name__ == "__main__":
    sys.exit(main())
