"""Presets that compose (``extends``): the rewritten conf/paper/*.toml and the sweeps' shared smoke presets
resolve to exactly the configs of the flat files they replaced (issue 32), read from git at the commit before."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
from pathlib import Path

import pytest

from g2g.config import load_config
from g2g.experiment import ExperimentConfig
from g2g.experiments.sweep import parse_sweep, resolve_run

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "f001da7ffdb59b0cf35a42f34f3120d11c4f8aba"  # main before the presets used extends
PAPER = ["human_allegro", "human_shadow", "shadow_allegro"]
SWEEPS = sorted(p.name for p in (ROOT / "sweeps").glob("*.toml"))
SAMPLING_CHANGED = {"pretrained.toml"}
"""Sweeps whose rows have since set [guidance] on purpose (the shipped pairs sample with guidance and best of K,
issue 30); every other field of their runs must still equal the old file's."""


def _before(path: str) -> str:
    """The file's text at BEFORE; a skip (saying why) where git or that commit is missing."""
    if shutil.which("git") is None:
        pytest.skip("git not found: the old presets are read from the repository's history")
    proc = subprocess.run(["git", "-C", str(ROOT), "show", f"{BEFORE}:{path}"], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"commit {BEFORE[:7]} not in this clone's history: {proc.stderr.strip()}")
    return proc.stdout


@pytest.mark.parametrize("name", PAPER)
def test_paper_presets_resolve_to_the_old_flat_files(name: str, tmp_path: Path) -> None:
    old = tmp_path / f"{name}.toml"
    old.write_text(_before(f"conf/paper/{name}.toml"))
    assert "extends" not in old.read_text()
    assert load_config(ExperimentConfig, ROOT / "conf" / "paper" / f"{name}.toml") == load_config(ExperimentConfig, old)


def test_paper_pairs_differ_only_in_hands_and_output_dir() -> None:
    base = load_config(ExperimentConfig, ROOT / "conf" / "paper" / "base.toml")
    for name in PAPER:
        cfg = load_config(ExperimentConfig, ROOT / "conf" / "paper" / f"{name}.toml")
        src, tgt = name.split("_")
        assert (cfg.source_hand.name, cfg.target_hand.name, cfg.output_dir) == (src, tgt, f"runs/paper/{name}")
        assert dataclasses.replace(cfg, source_hand=base.source_hand, target_hand=base.target_hand,
                                   output_dir=base.output_dir) == base


@pytest.mark.parametrize("smoke", [True, False], ids=["smoke", "full"])
@pytest.mark.parametrize("sweep", SWEEPS)
def test_every_sweep_run_config_is_unchanged(sweep: str, smoke: bool, tmp_path: Path) -> None:
    """The old sweep file (its smoke sizes inline, applied last) against the new (the shared smoke preset first,
    only what the base, a column or a row sets again still last): every run's resolved config is equal."""
    old_dir = tmp_path / "sweeps"
    old_dir.mkdir()
    (tmp_path / "conf").symlink_to(ROOT / "conf")  # the old file names conf/tiny.toml relative to its root
    old_path = old_dir / sweep
    old_path.write_text(_before(f"sweeps/{sweep}"))
    new_path = ROOT / "sweeps" / sweep
    old, new = parse_sweep(old_path, smoke=smoke), parse_sweep(new_path, smoke=smoke)
    twins = [r for r in new.runs if r.row.endswith(("-refined", "-guided"))]  # added since (keys `refined`, `guided`)
    kept = [r for r in new.runs if not r.row.endswith(("-refined", "-guided"))]
    assert [r.name for r in kept] == [r.name for r in old.runs]
    assert all(r.overrides[-1].startswith(("refine.steps=", "guidance.steps=")) or smoke for r in twins)
    for a, b in zip(kept, old.runs):
        got, want = resolve_run(a, new_path), resolve_run(b, old_path)
        if sweep in SAMPLING_CHANGED:  # a deliberate change since, of the sampling table alone
            assert got.guidance != want.guidance, f"{sweep}: no longer changed, drop it from SAMPLING_CHANGED"
            got = dataclasses.replace(got, guidance=want.guidance)
        assert got == want, a.name
