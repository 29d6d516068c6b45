"""`g2g report FILE`: a paper table from a sweep's runs (or a folder of metrics JSON): markdown, CSV, PNG.

Layout as in the paper: one row per sweep row (plus an "Oracle" row when the runs scored it), one block
of columns per metric, one column per sweep column (plus "Mean" where the file asks for it). In every
column the best of our rows is **bold** and the second <u>underlined</u> (lower is better for contact
alignment, seconds per grasp and the VAE error). Each cell shows our value and, in parentheses, the
paper's published number (g2g/experiments/paper_numbers.toml) where it gives one.

Files written to ``--out`` (default ``<runs root>/<sweep>/report``): ``<table>.md``, ``<table>.csv``
(long form: table, row, row_label, metric, column, ours, stderr, paper, rank) and ``<table>.png``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from g2g.atomic import atomic_path, atomic_write_text
from g2g.experiments.sweep import parse_sweep

__all__ = ["paper_numbers", "TableData", "load_table", "render_markdown", "render_csv", "render_png", "report_command"]

LOWER_IS_BETTER = {"contact_alignment", "seconds_per_grasp", "vae_param_l2"}
METRIC_LABELS = {
    "success_rate": "Success (%)", "strict_success_rate": "Strict success (%)", "diversity": "Diversity (rad)",
    "gwh_iou_6d": "6D GWH IoU (%)", "contact_alignment": "Contact alignment (cm²)",
    "seconds_per_grasp": "Time (s/grasp)", "vae_param_l2": "Hand params L2",
}
ORACLE = "oracle"


def paper_numbers() -> dict[str, Any]:
    """table -> metric -> row -> column -> the paper's value."""
    with (Path(__file__).with_name("paper_numbers.toml")).open("rb") as fh:
        return tomllib.load(fh)


@dataclass
class TableData:
    """Everything one table needs."""

    table: str
    title: str
    metrics: list[str]
    rows: list[tuple[str, str]]
    columns: list[tuple[str, str]]
    mean_column: bool
    ours: dict[tuple[str, str, str], tuple[float, float]] = field(default_factory=dict)
    """(row, column, metric) -> (value, stderr); column '' when the table has none."""
    paper: dict[str, Any] = field(default_factory=dict)
    found: int = 0
    expected: int = 0
    engines: dict[str, int] = field(default_factory=dict)
    """physics engine -> how many runs it judged ('' = a run evaluated before metrics named their engine)."""

    @property
    def column_keys(self) -> list[tuple[str, str]]:
        cols = list(self.columns) or [("", "")]
        if self.mean_column and len(self.columns) > 1:
            cols.append(("mean", "Mean"))
        return cols

    def value(self, row: str, col: str, metric: str) -> float:
        if col == "mean":
            vals = [self.ours.get((row, c, metric), (math.nan, math.nan))[0] for c, _ in self.columns]
            return float(sum(vals) / len(vals)) if vals and all(math.isfinite(v) for v in vals) else math.nan
        return self.ours.get((row, col, metric), (math.nan, math.nan))[0]

    def stderr(self, row: str, col: str, metric: str) -> float:
        return self.ours.get((row, col, metric), (math.nan, math.nan))[1] if col != "mean" else math.nan

    def paper_value(self, row: str, col: str, metric: str) -> float:
        v = self.paper.get(metric, {}).get(row, {}).get(col or "value")
        return float(v) if v is not None else math.nan

    def all_rows(self) -> list[tuple[str, str]]:
        has_oracle = any(k[0] == ORACLE for k in self.ours)
        return list(self.rows) + ([(ORACLE, "Oracle (target dataset)")] if has_oracle else [])

    def ranks(self, col: str, metric: str) -> dict[str, int]:
        """row -> 1 (best) / 2 (second) among our rows with a value (the oracle is not ranked)."""
        vals = [(self.value(r, col, metric), r) for r, _ in self.rows]
        vals = [(v, r) for v, r in vals if math.isfinite(v)]
        vals.sort(reverse=metric not in LOWER_IS_BETTER)
        return {r: i + 1 for i, (_, r) in enumerate(vals[:2])}


def _num(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and x is not None else math.nan


def _add_metrics(td: TableData, row: str, col: str, metrics: dict[str, Any]) -> None:
    for name, m in (metrics or {}).items():
        if isinstance(m, dict):
            td.ours[(row, col, name)] = (_num(m.get("value")), _num(m.get("stderr")))
        elif isinstance(m, (int, float)):
            td.ours[(row, col, name)] = (float(m), math.nan)


def _count_engine(td: TableData, metrics_json: dict[str, Any]) -> None:
    engine = str(metrics_json.get("physics_engine") or "")
    td.engines[engine] = td.engines.get(engine, 0) + 1


def judged_by(td: TableData) -> str:
    """Which physics engine judged the table's runs: one name, or each with its count where they differ ('' for a
    table without runs)."""
    if not td.engines:
        return ""
    named = {e or "not recorded": n for e, n in sorted(td.engines.items())}
    if len(named) == 1:
        return f"Physics judge: {next(iter(named))}."
    return "Physics judges: " + ", ".join(f"{e} ({n} run{'' if n == 1 else 's'})" for e, n in named.items()) + "."


def load_table(source: str | Path, smoke: bool = False, root: str | Path | None = None) -> TableData:
    """A sweep file's runs (their metrics.json under the runs root) or every metrics JSON under a folder."""
    source = Path(source)
    papers = paper_numbers()
    if source.is_file():
        from g2g.experiments.runner import default_root, sweep_dir  # heavy: torch

        sweep = parse_sweep(source, smoke=smoke)
        table = sweep.paper or source.stem
        td = TableData(table, sweep.title, sweep.metrics, sweep.rows, sweep.columns, sweep.mean_column,
                       paper=papers.get(table, {}), expected=len(sweep.runs))
        base = sweep_dir(sweep, Path(root) if root else default_root())
        for run in sweep.runs:
            path = base / run.name / "metrics.json"
            if path.exists():
                data = json.loads(path.read_text())
                _add_metrics(td, run.row, run.column, data.get("metrics", {}))
                _count_engine(td, data)
                if data.get("oracle") and (ORACLE, run.column, next(iter(data["oracle"]), "")) not in td.ours:
                    _add_metrics(td, ORACLE, run.column, data["oracle"])
                td.found += 1
        return td
    if not source.is_dir():
        raise FileNotFoundError(f"report source not found: {source} (expected a sweep file or a folder of metrics JSON)")
    files = sorted(p for p in source.rglob("*.json") if p.name not in ("stages.json", "done.json"))
    docs = []
    for p in files:
        try:
            d = json.loads(p.read_text())
        except json.JSONDecodeError:
            continue
        if isinstance(d, dict) and "metrics" in d and "row" in d:
            docs.append(d)
    if not docs:
        raise FileNotFoundError(f"{source}: no metrics JSON with 'row' and 'metrics' keys found")
    table = str(docs[0].get("table", source.name))
    rows = list(dict.fromkeys((d["row"], d.get("row_label", d["row"])) for d in docs))
    columns = list(dict.fromkeys((d.get("column", ""), d.get("column_label", d.get("column", ""))) for d in docs
                                 if d.get("column")))
    metrics = list(dict.fromkeys(k for d in docs for k in d["metrics"]))
    td = TableData(table, table, metrics, rows, columns, len(columns) > 1, paper=papers.get(table, {}),
                   found=len(docs), expected=len(docs))
    for d in docs:
        _add_metrics(td, d["row"], d.get("column", ""), d["metrics"])
        _count_engine(td, d)
        if d.get("oracle"):
            _add_metrics(td, ORACLE, d.get("column", ""), d["oracle"])
    return td


def _fmt(v: float, metric: str) -> str:
    if not math.isfinite(v):
        return "–"
    if metric == "seconds_per_grasp":
        return f"{v:.2g}" if abs(v) < 0.01 else f"{v:.2f}"
    if metric in ("diversity",):
        return f"{v:.3f}"
    if metric == "vae_param_l2":
        return f"{v:.4f}"
    return f"{v:.2f}"


def _header(td: TableData, metric: str, label: str) -> str:
    name = METRIC_LABELS.get(metric, metric)
    arrow = "↓" if metric in LOWER_IS_BETTER else "↑"
    return f"{name}{arrow} {label}".strip()


def caption(td: TableData) -> str:
    """The sentence under a table's title: what a cell holds, what the marks mean, how many runs it has."""
    paper = ", the paper's in brackets where it reports one" if td.paper else ""
    oracle = " (the oracle, the target hand's own dataset grasps, is not ranked)" if any(
        r == ORACLE for r, _ in td.all_rows()) else ""
    missing = "; – where a run has no metrics yet" if td.found < td.expected else ""
    judge = judged_by(td)
    return (f"Each cell: g2g's measured value{paper}; **best** and <u>second</u> among the methods{oracle}. "
            f"Runs with metrics: {td.found} of {td.expected}{missing}.{' ' + judge if judge else ''}")


def render_markdown(td: TableData) -> str:
    """The table as GitHub markdown: our value (paper value), best bold, second underlined."""
    cols = td.column_keys
    head = ["Method"] + [_header(td, m, lab) for m in td.metrics for _, lab in cols]
    lines = [f"### {td.title}", "", caption(td), "",
             "| " + " | ".join(head) + " |", "|" + "|".join(["---"] + [":---:"] * (len(head) - 1)) + "|"]
    for row, label in td.all_rows():
        cells = [label]
        for m in td.metrics:
            for c, _ in cols:
                v = td.value(row, c, m)
                text = _fmt(v, m)
                rank = td.ranks(c, m).get(row) if row != ORACLE else None
                if rank == 1:
                    text = f"**{text}**"
                elif rank == 2:
                    text = f"<u>{text}</u>"
                p = td.paper_value(row, c, m)
                if math.isfinite(p):
                    text += f" ({_fmt(p, m)})"
                cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_csv(td: TableData) -> str:
    """Long-form CSV: one line per (row, metric, column)."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["table", "row", "row_label", "metric", "column", "ours", "stderr", "paper", "rank"])
    for row, label in td.all_rows():
        for m in td.metrics:
            for c, _ in td.column_keys:
                rank = td.ranks(c, m).get(row, "") if row != ORACLE else ""
                vals = [td.value(row, c, m), td.stderr(row, c, m), td.paper_value(row, c, m)]
                w.writerow([td.table, row, label, m, c, *("" if not math.isfinite(v) else f"{v:.6g}" for v in vals), rank])
    return buf.getvalue()


def render_png(td: TableData, path: str | Path) -> Path:
    """One panel per metric: grouped bars (ours) per column, the paper's numbers as black ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = td.column_keys
    rows = td.all_rows()
    panel = min(7.0, max(4.0, 0.22 * len(cols) * len(rows) + 1.0))
    fig, axes = plt.subplots(1, len(td.metrics), figsize=(panel * len(td.metrics), 4.0), squeeze=False)
    width = 0.8 / max(1, len(rows))
    x = np.arange(len(cols))
    for ax, m in zip(axes[0], td.metrics):
        for j, (row, label) in enumerate(rows):
            ours = [td.value(row, c, m) for c, _ in cols]
            pos = x - 0.4 + width * (j + 0.5)
            ax.bar(pos, np.nan_to_num(ours, nan=0.0), width, label=label,
                   color="0.75" if row == ORACLE else None, hatch="//" if row == ORACLE else None)
            paper = [td.paper_value(row, c, m) for c, _ in cols]
            ax.scatter(pos, paper, marker="_", s=120, color="black", zorder=3,
                       label="paper" if j == 0 and any(math.isfinite(p) for p in paper) else None)
        ax.set_xticks(x, [lab for _, lab in cols])
        ax.set_title(METRIC_LABELS.get(m, m) + (" ↓" if m in LOWER_IS_BETTER else " ↑"), fontsize=10)
        if m == "seconds_per_grasp":
            ax.set_yscale("log")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(5, len(labels)), fontsize=8, frameon=False)
    fig.suptitle(td.title, fontsize=11)
    fig.tight_layout(rect=(0, 0.12 + 0.04 * (len(labels) // 5), 1, 0.95))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def report_command(source: str | Path, out: str | Path | None = None, smoke: bool = False,
                   root: str | Path | None = None) -> int:
    """Write <table>.md/.csv/.png and print the markdown."""
    td = load_table(source, smoke=smoke, root=root)
    source = Path(source)
    if out is None:
        if source.is_file():
            from g2g.experiments.runner import default_root, sweep_dir  # heavy: torch

            out = sweep_dir(parse_sweep(source, smoke=smoke), Path(root) if root else default_root()) / "report"
        else:
            out = source / "report"
    out = Path(out)
    md = render_markdown(td)
    atomic_write_text(out / f"{td.table}.md", md)
    atomic_write_text(out / f"{td.table}.csv", render_csv(td))
    render_png(td, out / f"{td.table}.png")
    sys.stdout.write(md)
    print(f"-> {out}/{td.table}.md, .csv, .png", file=sys.stderr)
    if td.found == 0:
        print(f"warning: none of the {td.expected} runs has metrics yet (run `g2g sweep {source}` first)", file=sys.stderr)
    return 0
