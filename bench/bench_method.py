"""``python bench/bench_method.py`` = ``g2g bench inference`` then ``g2g bench train_step`` (code: :mod:`g2g.bench.method`)."""

import json
import sys

from g2g.bench import run_benchmark

if __name__ == "__main__":
    out = {"inference": run_benchmark("inference", sys.argv[1:]), "train_step": run_benchmark("train_step", [])}
    print(json.dumps(out, default=str))
