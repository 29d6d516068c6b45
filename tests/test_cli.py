"""The g2g console script: listing, errors, --print-config."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from g2g import __version__
from g2g.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "g2g.cli", *args], capture_output=True, text=True, timeout=300)


def test_version() -> None:
    proc = run_cli("--version")
    assert proc.returncode == 0 and __version__ in proc.stdout


def test_list_json_has_every_kind_and_descriptions(capsys: pytest.CaptureFixture) -> None:
    assert main(["list", "--json"]) == 0
    kinds = json.loads(capsys.readouterr().out)
    from g2g.registry import KINDS

    assert list(kinds) == list(KINDS)  # every kind, also those with nothing registered
    rows = [{"kind": k, **r} for k, group in kinds.items() for r in group]
    assert all(set(r) == {"kind", "name", "description"} for r in rows)
    names = {(r["kind"], r["name"]) for r in rows}
    for hand in ("human", "allegro", "shadow"):
        assert ("hand", hand) in names
    for cost in ("pose", "contact", "gwh", "jacobian", "euclidean"):
        assert ("cost", cost) in names
    assert ("object_set", "procedural") in names and ("object_set", "mesh_dir") in names
    assert all(r["description"] for r in rows if not r["name"].startswith("test_"))


def test_list_one_kind_plain(capsys: pytest.CaptureFixture) -> None:
    assert main(["list", "hand"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("hand:") and "allegro" in out and "cost:" not in out


def test_print_config_is_valid_and_loadable(tmp_path, capsys: pytest.CaptureFixture) -> None:
    from g2g.config import load_config
    from g2g.experiment import ExperimentConfig

    assert main(["config", "--set", "bridge.sigma=0.01", "--set", "bridge.cost.name=gwh"]) == 0
    text = capsys.readouterr().out
    path = tmp_path / "resolved.toml"
    path.write_text(text)
    cfg = load_config(ExperimentConfig, path)
    assert cfg.bridge.sigma == 0.01 and cfg.bridge.cost.name == "gwh"
    assert cfg == load_config(ExperimentConfig, None, ["bridge.sigma=0.01", "bridge.cost.name=gwh"])


def test_bad_registry_name_is_one_line_error(capsys: pytest.CaptureFixture) -> None:
    assert main(["config", "--set", "bridge.cost.name=gwhh"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "unknown cost 'gwhh'" in err and "did you mean 'gwh'?" in err and "known:" in err


def test_bad_preset_key_names_the_file(tmp_path, capsys: pytest.CaptureFixture) -> None:
    preset = tmp_path / "x.toml"
    preset.write_text("[bridge]\nsigmaa = 0.1\n")
    assert main(["config", "--config", str(preset)]) == 2
    err = capsys.readouterr().err
    assert str(preset) in err and "'sigmaa'" in err and "did you mean 'sigma'" in err


def test_hands_show_json(capsys: pytest.CaptureFixture) -> None:
    assert main(["hands", "show", "allegro", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["name"] == "allegro" and info["dof"] == 16 and info["param_dim"] == 25
    assert len(info["joint_names"]) == 16 and len(info["joint_limits"]) == 16
    assert "links" in info and "palm_frame" in info


def test_hands_show_unknown(capsys: pytest.CaptureFixture) -> None:
    assert main(["hands", "show", "alegro"]) == 2
    assert "did you mean 'allegro'" in capsys.readouterr().err


def test_objects_show_json(capsys: pytest.CaptureFixture) -> None:
    assert main(["objects", "show", "procedural", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    splits = {r["split"] for r in rows}
    assert len(rows) >= 48 and splits == {"train", "test"}
