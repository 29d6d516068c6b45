"""Every paper table's smoke variant runs end to end (`g2g sweep sweeps/tableN.toml --smoke`, then `g2g report`):
synthesis on two objects, every stage of the table's rows at a few steps, the physics test and the metrics.
The tables share one stage store, as a user's sweeps do, so later tables reuse the data and VAEs of earlier ones."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TABLES = list(range(1, 10))


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("tables")


@pytest.mark.parametrize("table", TABLES)
def test_table_smoke_runs_and_reports(workdir: Path, table: int) -> None:
    sweep = ROOT / "sweeps" / f"table{table}.toml"
    out = workdir / "runs"
    r = subprocess.run([sys.executable, "-m", "g2g", "sweep", str(sweep), "--smoke", "--out", str(out)],
                       capture_output=True, text=True, timeout=900, cwd=workdir)
    assert r.returncode == 0, (r.stdout[-2000:], r.stderr[-3000:])
    finished, total = r.stdout.strip().splitlines()[-1].split(" runs finished")[0].split("/")
    assert finished == total and int(total) >= 2, r.stdout[-500:]
    runs = [p for p in (out / f"table{table}-smoke").iterdir() if (p / "metrics.json").exists()]
    assert len(runs) == int(total)
    for run in runs:
        metrics = json.loads((run / "metrics.json").read_text())["metrics"]
        assert metrics, run
        for m in metrics.values():
            v = m["value"] if isinstance(m, dict) else m
            assert v is None or isinstance(v, (int, float)), (run, m)
    rep = subprocess.run([sys.executable, "-m", "g2g", "report", str(sweep), "--smoke", "--root", str(out)],
                         capture_output=True, text=True, timeout=300, cwd=workdir)
    assert rep.returncode == 0, rep.stderr[-2000:]
    assert "|" in rep.stdout
