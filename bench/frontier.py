"""The success / diversity frontier of issue 30's hypothesis 6: every design of one or more report CSVs as a point
(mean over its training seeds ± standard error in both axes), the Pareto-efficient ones marked.

    g2g report sweeps/diversity.toml --root runs/device --out /tmp/rep
    python bench/frontier.py /tmp/rep/diversity.csv docs/results_precision_pairs_h100.csv@HA \\
        --only pose sinkhorn_0.02 sinkhorn_0.1 sinkhorn_0.5 sigma_0.3 diffusion oracle rfp --png docs/results/frontier.png

Designs are read as bench/seed_means.py reads them (``<design>_s<K>`` rows are seeds of ``<design>``); a row
without a seed suffix (``oracle``, ``rfp``) is one point. A design that appears in two CSVs keeps the first CSV's
values. ``FILE.csv@COLUMN`` reads that sweep column of that file (a sweep with columns beside one without);
``--column`` is the rest's. Prints a markdown table, best y first; ``frontier`` marks points no other point beats in
both axes.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from seed_means import _SEEDED, mean_se  # noqa: E402  (a sibling script, not a package)

Point = tuple[float, float, float, float, int]  # x, x stderr, y, y stderr, seeds


def split_column(arg: str, default: str) -> tuple[Path, str]:
    """``FILE.csv@COLUMN`` -> (FILE.csv, COLUMN); a plain path takes ``default``."""
    path, sep, column = arg.rpartition("@")
    return (Path(path), column) if sep and path.endswith(".csv") else (Path(arg), default)


def read_points(sources: list[tuple[Path, str]], x: str, y: str) -> dict[str, Point]:
    """design -> (x mean, x se, y mean, y se, n seeds), each (CSV, sweep column) in turn."""
    points: dict[str, Point] = {}
    for path, column in sources:
        values: dict[str, dict[str, dict[int, float]]] = {}
        with open(path, newline="") as fh:
            for rec in csv.DictReader(fh):
                if (rec.get("column") or "") != column or rec.get("ours") in (None, "") or rec["metric"] not in (x, y):
                    continue
                m = _SEEDED.match(rec["row"])
                design, seed = (m["design"] + (m["twin"] or ""), int(m["seed"])) if m else (rec["row"], 0)
                values.setdefault(design, {}).setdefault(rec["metric"], {})[seed] = float(rec["ours"])
        for design, by_metric in values.items():
            if design in points or x not in by_metric or y not in by_metric:
                continue
            (mx, sx), (my, sy) = mean_se(list(by_metric[x].values())), mean_se(list(by_metric[y].values()))
            points[design] = (mx, sx, my, sy, len(by_metric[y]))
    return points


def pareto(points: dict[str, Point]) -> set[str]:
    """Designs that no other design matches or beats in both means while beating it in one (higher is better)."""
    def dominated(a: Point) -> bool:
        return any(b[0] >= a[0] and b[2] >= a[2] and (b[0] > a[0] or b[2] > a[2]) for b in points.values())
    return {d for d, p in points.items() if not dominated(p)}


def write_png(points: dict[str, Point], front: set[str], x: str, y: str, title: str, path: Path) -> None:
    """One scatter with error bars, the frontier joined by a line; written atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for design, (mx, sx, my, sy, _) in sorted(points.items()):
        ax.errorbar(mx, my, xerr=0 if math.isnan(sx) else sx, yerr=0 if math.isnan(sy) else sy, fmt="o" if design in front else "s",
                    capsize=3, color="C3" if design in front else "C0")
        ax.annotate(design, (mx, my), textcoords="offset points", xytext=(5, 4), fontsize=8)
    fx = sorted((points[d][0], points[d][2]) for d in front)
    ax.plot([p[0] for p in fx], [p[1] for p in fx], "--", color="C3", lw=1, label="frontier")
    ax.set_xlabel(x), ax.set_ylabel(y), ax.set_title(title, fontsize=10), ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("csv", nargs="+", help="report CSVs (g2g report ... --out DIR writes DIR/<sweep>.csv), each "
                    "optionally FILE.csv@COLUMN")
    ap.add_argument("--column", default="", help="the sweep column (HA, HS, SA); empty for a sweep without columns")
    ap.add_argument("--x", default="diversity", help="metric on the x axis (default diversity)")
    ap.add_argument("--y", default="success_rate", help="metric on the y axis (default success_rate)")
    ap.add_argument("--only", nargs="+", metavar="DESIGN", help="only these designs, in this order")
    ap.add_argument("--png", type=Path, help="also draw the frontier to this PNG")
    args = ap.parse_args(argv)
    sources = [split_column(a, args.column) for a in args.csv]
    for path, _ in sources:
        if not path.is_file():
            print(f"frontier.py: {path}: no such file (run g2g report first)", file=sys.stderr)
            return 2
    if args.png is not None and not args.png.parent.is_dir():
        print(f"frontier.py: --png {args.png}: folder {args.png.parent} does not exist", file=sys.stderr)
        return 2
    points = read_points(sources, args.x, args.y)
    if args.only:
        missing = [d for d in args.only if d not in points]
        if missing:
            print(f"frontier.py: --only: no design {missing[0]!r} with {args.x} and {args.y} in column {args.column!r} "
                  f"(designs: {', '.join(sorted(points)) or 'none'})", file=sys.stderr)
            return 2
        points = {d: points[d] for d in args.only}
    if not points:
        print(f"frontier.py: no rows with {args.x} and {args.y} in column {args.column!r}", file=sys.stderr)
        return 2
    front = pareto(points)
    print(f"| design | seeds | {args.y} | {args.x} | frontier |")
    print("| --- | --- | --- | --- | --- |")
    for design, (mx, sx, my, sy, n) in sorted(points.items(), key=lambda kv: -kv[1][2]):
        print(f"| {design} | {n} | {my:.3g} ± {sy:.2g} | {mx:.3g} ± {sx:.2g} | {'yes' if design in front else ''} |")
    if args.png is not None:
        write_png(points, front, args.x, args.y, f"{args.y} against {args.x}" + (f" ({args.column})" if args.column else ""), args.png)
        print(f"-> {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
