"""Means over training seeds, with standard errors, and paired differences between designs (issue 30's rule: a
claimed difference is a mean over at least 3 training seeds, with its standard error).

    g2g report sweeps/precision_seeds.toml --root runs/device --out /tmp/rep
    python bench/seed_means.py /tmp/rep/precision_seeds.csv --vs guidance pose --vs pose-refined pose

Reads a report CSV (g2g report writes one per sweep). A row named ``<design>_s<K>`` or ``<design>_s<K>-<twin>``
is design ``<design>`` (or ``<design>-<twin>``, e.g. ``pose-refined``) at training seed K. Prints, per design and
metric, the mean over its seeds and the standard error of that mean (sd / sqrt(n)); each ``--vs A B`` prints the
mean of the per-seed differences A - B over the seeds both have, with its standard error. A sweep with columns
(H→A, H→S, S→A) gets one table per column: seeds are never pooled across columns.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from collections import defaultdict
from pathlib import Path

_SEEDED = re.compile(r"^(?P<design>.+?)_s(?P<seed>\d+)(?P<twin>-[A-Za-z0-9_]+)?$")


Values = dict[str, dict[str, dict[int, float]]]  # design -> metric -> seed -> value


def read_values(path: Path) -> dict[str, Values]:
    """column -> design -> metric -> seed -> value, from a report CSV's ``ours`` column ("" for a sweep without
    columns)."""
    out: dict[str, Values] = defaultdict(lambda: defaultdict(lambda: defaultdict(dict)))
    with open(path, newline="") as fh:
        for rec in csv.DictReader(fh):
            m = _SEEDED.match(rec["row"])
            if m is None or rec.get("ours") in (None, ""):
                continue
            design = m["design"] + (m["twin"] or "")
            out[rec.get("column") or ""][design][rec["metric"]][int(m["seed"])] = float(rec["ours"])
    return out


def mean_se(xs: list[float]) -> tuple[float, float]:
    """Mean and standard error of the mean (nan with fewer than 2 values)."""
    n = len(xs)
    mu = sum(xs) / n
    if n < 2:
        return mu, float("nan")
    return mu, math.sqrt(sum((x - mu) ** 2 for x in xs) / (n - 1) / n)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("csv", type=Path, help="a report CSV (g2g report ... --out DIR writes DIR/<sweep>.csv)")
    ap.add_argument("--vs", nargs=2, action="append", default=[], metavar=("A", "B"), help="paired difference A - B")
    args = ap.parse_args(argv)
    if not args.csv.is_file():
        print(f"seed_means.py: {args.csv}: no such file (run g2g report first)", file=sys.stderr)
        return 2
    columns = read_values(args.csv)
    if not columns:
        print(f"seed_means.py: {args.csv}: no rows named <design>_s<seed> with values", file=sys.stderr)
        return 2
    for a, b in args.vs:
        for name in (a, b):
            if not any(name in values for values in columns.values()):
                designs = sorted({d for values in columns.values() for d in values})
                print(f"seed_means.py: --vs: no design {name!r} (designs: {', '.join(designs)})", file=sys.stderr)
                return 2
    for i, (column, values) in enumerate(columns.items()):
        if column:
            print(("\n" if i else "") + f"column {column}")
        print_column(values, args.vs)
    return 0


def print_column(values: Values, pairs: list[tuple[str, str]]) -> None:
    """One markdown table: each design's seed mean ± standard error, then each paired difference A - B."""
    metrics = sorted({m for d in values.values() for m in d})
    print("| design | seeds | " + " | ".join(metrics) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in metrics) + " |")
    for design, by_metric in values.items():
        cells, seeds = [], set()
        for m in metrics:
            xs = list(by_metric.get(m, {}).values())
            seeds |= set(by_metric.get(m, {}))
            cells.append(f"{mean_se(xs)[0]:.3g} ± {mean_se(xs)[1]:.2g}" if xs else "–")
        print(f"| {design} | {len(seeds)} | " + " | ".join(cells) + " |")
    for a, b in pairs:
        if a not in values or b not in values:
            continue
        cells = []
        for m in metrics:
            common = sorted(set(values[a].get(m, {})) & set(values[b].get(m, {})))
            d = [values[a][m][s] - values[b][m][s] for s in common]
            cells.append(f"{mean_se(d)[0]:+.3g} ± {mean_se(d)[1]:.2g} (n {len(d)})" if d else "–")
        print(f"| {a} - {b} | paired | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    sys.exit(main())
