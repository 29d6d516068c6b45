"""Every paper table has a sweep file with the paper's rows and columns, and a smoke variant."""

from __future__ import annotations

from pathlib import Path

import pytest

from g2g.experiments.sweep import parse_sweep, validate_sweep

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"
SMOKE_PRESETS = {SWEEPS.parent / "conf" / p for p in ("smoke.toml", "smoke/vae.toml", "smoke/bridge.toml")}
TASKS = ["HA", "HS", "SA"]
EXTRA = ["AH", "SH", "AS"]
MAIN_ROWS = ["rfp", "dex_retargeting", "crossdex", "diffusion", "ours-pose", "ours-contact", "ours-gwh", "ours-jacobian"]
EXPECTED = {  # table: (rows, columns, metrics)
    1: (MAIN_ROWS, TASKS, ["success_rate", "diversity", "gwh_iou_6d"]),
    2: (["sigma-0.01", "sigma-0.1", "sigma-1.0"], [], ["success_rate", "diversity", "gwh_iou_6d"]),
    3: (["steps-10", "steps-100", "steps-200"], ["ours", "diffusion"], ["success_rate", "diversity", "gwh_iou_6d"]),
    4: (["crossdex", "dex_retargeting", "diffusion", "ours", "rfp"], TASKS, ["seconds_per_grasp"]),
    5: (["rfp", "dex_retargeting", "crossdex", "ours-contact", "ours-gwh"], TASKS, ["contact_alignment"]),
    6: (["pointnet", "no_mesh_loss", "no_param_loss", "full"], ["allegro", "shadow", "human"], ["vae_param_l2"]),
    7: (["rfp", "diffusion", "ours-contact", "ours-gwh"], ["AS"], ["success_rate"]),
    8: (["rfp", "diffusion", "ours-contact", "ours-gwh"], EXTRA, ["diversity"]),
    9: (["rfp", "diffusion", "ours-contact", "ours-gwh"], EXTRA, ["gwh_iou_6d"]),
}


REFINED = {1, 2, 3, 5, 7, 8, 9}
"""Tables of translation quality: each paper row also runs "+ refinement" (30 steps, baselines alike)."""
GUIDED = {1: [r for r in MAIN_ROWS if r.startswith("ours")], 2: EXPECTED[2][0], 5: ["ours-contact", "ours-gwh"],
          7: ["ours-contact", "ours-gwh"], 8: ["ours-contact", "ours-gwh"], 9: ["ours-contact", "ours-gwh"]}
"""...and each bridge row "+ guidance" (the last 20 of 100 sampler steps guided; Table 3's columns mix methods)."""


@pytest.mark.parametrize("table", sorted(EXPECTED))
def test_table_rows_columns_and_smoke(table: int) -> None:
    paper_rows, columns, metrics = EXPECTED[table]
    rows = paper_rows + [f"{r}-refined" for r in paper_rows] if table in REFINED else paper_rows
    rows = rows + [f"{r}-guided" for r in GUIDED.get(table, [])]
    s = parse_sweep(SWEEPS / f"table{table}.toml")
    assert [r for r, _ in s.rows] == rows and [c for c, _ in s.columns] == columns and s.metrics == metrics
    assert len(s.runs) == len(rows) * max(1, len(columns)) and s.paper == f"table{table}"
    smoke = parse_sweep(SWEEPS / f"table{table}.toml", smoke=True)
    assert 0 < len(smoke.runs) <= 4 and {r.name for r in smoke.runs} <= {r.name for r in s.runs}
    assert smoke.preset is not None and smoke.preset.resolve() in SMOKE_PRESETS


def test_table_settings_follow_the_paper() -> None:
    t1 = {r.name: r for r in parse_sweep(SWEEPS / "table1.toml").runs}
    assert 'bridge.cost.name="jacobian"' in t1["ours-jacobian.SA"].overrides
    assert 'source_hand.name="shadow"' in t1["ours-jacobian.SA"].overrides
    t2 = parse_sweep(SWEEPS / "table2.toml").runs
    assert [r.overrides[-1] for r in t2[:3]] == ["bridge.sigma=0.01", "bridge.sigma=0.1", "bridge.sigma=1.0"]
    assert [r.overrides[-2:] for r in t2[3:4]] == [["bridge.sigma=0.01", "refine.steps=30"]]
    t3 = {r.name: r for r in parse_sweep(SWEEPS / "table3.toml").runs}
    assert {"bridge.sampler.steps=200", "diffusion.steps=200", 'method="diffusion"'} <= set(t3["steps-200.diffusion"].overrides)
    t6 = parse_sweep(SWEEPS / "table6.toml")
    assert t6.target == "vae_eval" and "vae.mesh_loss=false" in t6.runs[1].overrides


def test_paper_numbers_cover_every_table_row() -> None:
    from g2g.experiments.report import paper_numbers

    numbers = paper_numbers()
    for table, (rows, columns, metrics) in EXPECTED.items():
        for metric in metrics:
            got = numbers[f"table{table}"][metric]
            assert set(got) == set(rows), (table, metric)
            for row in rows:
                assert set(columns or ["value"]) <= set(got[row]), (table, metric, row)
    assert numbers["table1"]["success_rate"]["ours-jacobian"]["mean"] == 67.45
    assert numbers["table5"]["contact_alignment"]["ours-contact"]["SA"] == 6.54


@pytest.mark.parametrize("table", sorted(EXPECTED))
@pytest.mark.parametrize("smoke", [False, True])
def test_every_run_config_validates(table: int, smoke: bool) -> None:
    """validate_sweep on every file: every run's config is a valid ExperimentConfig."""
    validate_sweep(SWEEPS / f"table{table}.toml", smoke=smoke)


@pytest.mark.parametrize("table", sorted(EXPECTED))
@pytest.mark.parametrize("smoke", [False, True])
def test_rows_of_a_column_are_different_experiments(table: int, smoke: bool, tmp_path: Path) -> None:
    """Two rows whose final stage hashes alike would print one number twice (table 6's smoke did: its tiny
    preset's PointNet encoder made 'Ours (Full)' the PointNet row)."""
    from g2g.experiments.runner import plan_sweep

    s = parse_sweep(SWEEPS / f"table{table}.toml", smoke=smoke)
    finals: dict[str, dict[str, str]] = {}
    for p in plan_sweep(s, s.runs, tmp_path):
        final = [n for n in p.nodes if n.kind == s.target][-1]
        seen = finals.setdefault(p.run.column, {})
        assert final.hash not in seen, f"{p.run.name} repeats {seen.get(final.hash)}"
        seen[final.hash] = p.run.name


@pytest.mark.parametrize("smoke", [False, True])
def test_precision_sweep_validates_rows_differ_and_todays_row_is_the_shipped_one(smoke: bool, tmp_path: Path) -> None:
    """sweeps/precision.toml (issue 30): every run validates, no two rows of a column are one experiment, and its
    'pose' row is today's: every trained stage of it is the pretrained sweep's (nothing retrained for the baseline
    row; the shipped row samples with its own guidance and best of K, so only its translate and eval differ)."""
    from g2g.experiments.runner import plan_sweep

    validate_sweep(SWEEPS / "precision.toml", smoke=smoke)
    s = parse_sweep(SWEEPS / "precision.toml", smoke=smoke)
    plans = plan_sweep(s, s.runs, tmp_path)
    finals: dict[str, set[str]] = {}
    for p in plans:
        final = [n for n in p.nodes if n.kind == s.target][-1]
        assert final.hash not in finals.setdefault(p.run.column, set()), p.run.name
        finals[p.run.column].add(final.hash)
    if not smoke:
        assert [r for r, _ in s.rows] == ["pose", "precise-pose", "precise-gwh", "object_head", "guidance", "all"]
        shipped = parse_sweep(SWEEPS / "pretrained.toml")
        sampled = ("translate", "eval")
        ours = {p.run.column: {n.hash for n in p.nodes if n.kind not in sampled}
                for p in plan_sweep(shipped, shipped.runs, tmp_path)}
        for p in plans:
            if p.run.name.startswith("pose."):
                assert {n.hash for n in p.nodes if n.kind not in sampled} == ours[p.run.column], p.run.name
                assert {n.kind for n in p.nodes} >= {"fit_bridge", "vae", "translate", "eval"}
