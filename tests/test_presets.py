"""Every preset in conf/ loads, validates, and round-trips through its saved resolved form."""

from __future__ import annotations

from pathlib import Path

import pytest

from g2g.config import load_config, save_config
from g2g.experiment import ExperimentConfig

CONF = Path(__file__).resolve().parents[1] / "conf"
# experiment presets (conf/*.toml, conf/paper/*.toml, conf/smoke/*.toml); sweep-format files such as
# conf/quickstart.toml (a [base] and [[rows]]) are checked by tests/test_quickstart.py and the sweep tests instead
PRESETS = sorted(p for p in [*CONF.glob("*.toml"), *CONF.glob("paper/*.toml"), *CONF.glob("smoke/*.toml")]
                 if "[[rows]]" not in p.read_text())


def test_presets_exist() -> None:
    assert {p.stem for p in PRESETS} >= {"default", "tiny"}


@pytest.mark.parametrize("preset", PRESETS, ids=lambda p: p.stem)
def test_preset_loads_and_round_trips(preset: Path, tmp_path: Path) -> None:
    cfg = load_config(ExperimentConfig, preset)
    saved = tmp_path / "config.toml"
    save_config(cfg, saved)
    assert load_config(ExperimentConfig, saved) == cfg


def test_default_preset_is_the_embedded_default() -> None:
    preset = next(p for p in PRESETS if p.stem == "default")
    assert load_config(ExperimentConfig, preset) == ExperimentConfig()
