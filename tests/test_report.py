"""Reports from fixture metrics: layout, best/second marks, paper numbers, CSV and PNG."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from g2g.experiments.report import load_table, render_csv, render_markdown, report_command
from g2g.experiments.runner import sweep_dir
from g2g.experiments.sweep import parse_sweep

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"


def table2(root: Path) -> Path:
    """sweeps/table2.toml without its "+ refinement" and "+ guidance" twins (keys `refined`, `guided`): the paper's
    three rows."""
    folder = root / "sweepfile"
    if not folder.exists():
        folder.mkdir(parents=True)
        (root / "conf").symlink_to(SWEEPS.parent / "conf")  # its base preset, relative to the file's parent
        text = (SWEEPS / "table2.toml").read_text()
        (folder / "table2.toml").write_text("".join(ln for ln in text.splitlines(True) if not ln.startswith(("refined", "guided"))))
    return folder / "table2.toml"


def metrics(success: float, div: float, iou: float) -> dict:
    return {"success_rate": {"value": success, "stderr": 1.0, "unit": "%"},
            "diversity": {"value": div, "stderr": None, "unit": "rad"},
            "gwh_iou_6d": {"value": iou, "stderr": 0.1, "unit": "%"}}


def fixture_runs(root: Path) -> Path:
    """metrics.json for every run of table 2, as the runner writes them (with the oracle)."""
    sweep = parse_sweep(table2(root))
    values = {"sigma-0.01": (80.0, 0.25, 17.0), "sigma-0.1": (70.0, 0.30, 15.0), "sigma-1.0": (60.0, 0.40, 14.0)}
    base = sweep_dir(sweep, root)
    for run in sweep.runs:
        doc = {"format": "g2g.metrics/1", "metrics": metrics(*values[run.row]), "oracle": metrics(95.0, 0.5, 30.0),
               "table": "table2", "run": run.name, "row": run.row, "row_label": run.row_label,
               "column": run.column, "column_label": run.column_label, "physics_engine": "sapien"}
        (base / run.name).mkdir(parents=True)
        (base / run.name / "metrics.json").write_text(json.dumps(doc))
    return base


def test_markdown_marks_best_and_second_with_paper_numbers(tmp_path: Path) -> None:
    fixture_runs(tmp_path)
    td = load_table(table2(tmp_path), root=tmp_path)
    assert td.found == 3
    md = render_markdown(td)
    lines = {ln.split("|")[1].strip(): ln for ln in md.splitlines() if ln.startswith("| σ") or ln.startswith("| Oracle")}
    assert set(lines) == {"σ = 0.01", "σ = 0.1", "σ = 1.0", "Oracle (target dataset)"}
    cells = lambda row: [c.strip() for c in lines[row].split("|")[2:-1]]  # noqa: E731
    assert cells("σ = 0.01")[0] == "**80.00** (77.16)"  # success: highest is best
    assert cells("σ = 0.1")[0] == "<u>70.00</u> (74.78)"
    assert cells("σ = 1.0")[1] == "**0.400** (0.378)"  # diversity
    assert cells("σ = 1.0")[0] == "60.00 (64.39)"
    assert cells("Oracle (target dataset)")[0] == "95.00"  # not ranked, no paper number
    assert "Success (%)↑" in md and "6D GWH IoU (%)↑" in md


def test_caption_says_what_the_table_holds(tmp_path: Path) -> None:
    """The line under the title says what a cell is (ours, the paper's in brackets), what the marks mean and how
    many runs have metrics; it was "Ours (paper). 3/3 runs have metrics", which read like a stray label."""
    fixture_runs(tmp_path)
    md = render_markdown(load_table(table2(tmp_path), root=tmp_path)).splitlines()
    assert md[0] == "### Table 2: effect of the diffusion rate σ (H→A)" and md[1] == ""
    assert md[2] == ("Each cell: g2g's measured value, the paper's in brackets where it reports one; **best** and "
                     "<u>second</u> among the methods (the oracle, the target hand's own dataset grasps, is not "
                     "ranked). Runs with metrics: 3 of 3. Physics judge: sapien.")
    # a folder of metrics of a table the paper does not have, without an oracle: neither is mentioned
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "a.json").write_text(json.dumps({"table": "mine", "row": "a", "metrics": {"success_rate": 50.0}}))
    assert render_markdown(load_table(tmp_path / "mine")).splitlines()[2] == (
        "Each cell: g2g's measured value; **best** and <u>second</u> among the methods. Runs with metrics: 1 of 1. "
        "Physics judge: not recorded.")  # metrics written before they named their engine


def test_caption_names_each_physics_judge_with_its_runs(tmp_path: Path) -> None:
    """Every table says which engine judged it (issue 31); a table of mixed judges counts each."""
    for row, engine in [("a", "sapien"), ("b", "sapien"), ("c", "mujoco_warp")]:
        (tmp_path / f"{row}.json").write_text(json.dumps({"table": "mine", "row": row, "physics_engine": engine,
                                                          "metrics": {"success_rate": 50.0}}))
    assert render_markdown(load_table(tmp_path)).splitlines()[2].endswith(
        "Runs with metrics: 3 of 3. Physics judges: mujoco_warp (1 run), sapien (2 runs).")


def test_lower_is_better_and_mean_column(tmp_path: Path) -> None:
    for i, (row, vals) in enumerate({"rfp": (19.0, 16.0, 11.0), "ours-contact": (5.0, 3.0, 7.0),
                                     "ours-gwh": (10.0, 7.0, 10.0)}.items()):
        for col, v in zip(["HA", "HS", "SA"], vals):
            (tmp_path / f"{row}.{col}.json").write_text(json.dumps({
                "table": "table5", "row": row, "column": col, "column_label": col,
                "metrics": {"contact_alignment": {"value": v, "stderr": 0.5}}}))
    td = load_table(tmp_path)
    assert [c for c, _ in td.column_keys] == ["HA", "HS", "SA", "mean"]
    assert abs(td.value("ours-gwh", "mean", "contact_alignment") - 9.0) < 1e-9
    assert td.ranks("SA", "contact_alignment") == {"ours-contact": 1, "ours-gwh": 2}
    rows = list(csv.DictReader(io.StringIO(render_csv(td))))
    r = next(x for x in rows if x["row"] == "ours-contact" and x["column"] == "mean")
    assert r["ours"] == "5" and r["paper"] == "4.99" and r["rank"] == "1"


def test_report_command_writes_md_csv_png(tmp_path: Path, capsys) -> None:
    fixture_runs(tmp_path)
    assert report_command(table2(tmp_path), out=tmp_path / "rep", root=tmp_path) == 0
    assert "**80.00**" in capsys.readouterr().out
    png = tmp_path / "rep" / "table2.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert (tmp_path / "rep" / "table2.csv").read_text().startswith("table,row,row_label")
    # a sweep with no finished runs still gives the layout with the paper's numbers
    assert report_command(SWEEPS / "table1.toml", out=tmp_path / "rep1", root=tmp_path / "none") == 0
    md = (tmp_path / "rep1" / "table1.md").read_text()
    assert "– (67.45)" in md and "Runs with metrics: 0 of 60; – where a run has no metrics yet." in md  # 24 + 24 refined + 12 guided
    assert "| RFP + refinement | – |" in md  # a "+ refinement" twin: no paper number to show
    assert "| Ours (pose) + guidance | – |" in md  # a "+ guidance" twin of a bridge row
