"""``g2g bench``: run a named benchmark, list them, or compare two result files."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from g2g.atomic import atomic_write_text
from g2g.bench import compare
from g2g.outputs import OutputPathError, check_output

EXIT_USAGE = 2


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand to the g2g command tree."""
    p = sub.add_parser(
        "bench", help="run a named benchmark (g2g bench --list); --json for machine-readable output",
        description="g2g bench NAME [--json] [--out FILE] [BENCHMARK ARGS...]; g2g bench NAME -- --help "
                    "for a benchmark's own options; g2g bench --compare OLD.json NEW.json.")
    p.add_argument("name", nargs="?", help="benchmark name (see --list)")
    p.add_argument("--json", action="store_true", help="print the result (machine info included) as JSON on stdout")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON result to this file (atomically)")
    p.add_argument("--list", action="store_true", help="list the benchmarks")
    p.add_argument("--compare", nargs=2, type=Path, metavar=("OLD", "NEW"), help="two result files side by side")
    p.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of the benchmark itself")
    p.set_defaults(func=cmd_bench)


def _print_compare(old: Path, new: Path) -> int:
    try:
        a, b = json.loads(old.read_text()), json.loads(new.read_text())
    except (OSError, json.JSONDecodeError) as err:
        print(f"g2g bench: error: cannot read result files: {err}", file=sys.stderr)
        return EXIT_USAGE
    for tag, r in (("old", a), ("new", b)):
        m = r.get("machine", {})
        print(f"{tag}: {r.get('benchmark', '?')} {m.get('date', '?')} git {m.get('git', '?')} on {m.get('cpu', '?')}"
              f" x{m.get('cores', '?')}, gpu {m.get('gpu')}, torch {m.get('torch', '?')}")
    fmt = lambda v: "-" if v is None else f"{v:.6g}"  # noqa: E731
    for key, x, y, ratio in compare(a, b):
        print(f"  {key:60s} {fmt(x):>12s} {fmt(y):>12s} {'' if ratio is None else f'x{ratio:.3g}':>9s}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from g2g.bench import BENCHMARKS, load_builtin, run_benchmark  # late: tests patch g2g.bench.run_benchmark

    load_builtin()
    if args.compare:
        return _print_compare(*args.compare)
    if args.list or not args.name:
        for name in sorted(BENCHMARKS):
            print(f"{name:12s} {BENCHMARKS[name].help}")
        return 0 if args.list or args.name else EXIT_USAGE
    if args.name not in BENCHMARKS:
        print(f"g2g bench: error: unknown benchmark {args.name!r}; available: {', '.join(sorted(BENCHMARKS))}",
              file=sys.stderr)
        return EXIT_USAGE
    rest = list(args.rest)
    # flags of `g2g bench` itself may also come after the name
    json_out = args.json or "--json" in rest
    rest = [a for a in rest if a != "--json"]
    out = args.out
    if "--out" in rest:
        i = rest.index("--out")
        if i + 1 >= len(rest):
            print("g2g bench: error: --out needs a file name", file=sys.stderr)
            return EXIT_USAGE
        out = Path(rest[i + 1])
        del rest[i:i + 2]
    if rest[:1] == ["--"]:
        rest = rest[1:]
    if out is not None:  # before the benchmark runs (minutes): a result that cannot be written is lost
        try:
            check_output(out, "--out")
        except OutputPathError as err:
            print(f"g2g bench: error: {err}", file=sys.stderr)
            return EXIT_USAGE
    try:
        result = run_benchmark(args.name, rest, quiet=json_out)
    except SystemExit as err:  # the benchmark's own argparse: usage errors exit 2, --help exits 0
        return int(err.code or 0)
    text = json.dumps(result, indent=1)
    if out is not None:
        atomic_write_text(out, text + "\n")
    if json_out:
        print(text)
    else:
        print(f"(machine: {result['machine']['cpu']} x{result['machine']['cores']}, gpu {result['machine']['gpu']}, "
              f"{result['machine']['date']}; --json for the full record)")
    return 0
