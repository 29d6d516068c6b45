"""`g2g run conf/quickstart.toml --smoke`: the whole pipeline through the sweep runner (synthesis, VAEs, object
encoder, bridge, translation, physics, metrics, the oracle, the report and the .rrd), at smoke size."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quickstart_smoke_runs_end_to_end(tmp_path):
    out = tmp_path / "runs"
    r = subprocess.run([sys.executable, "-m", "g2g", "run", str(ROOT / "conf" / "quickstart.toml"), "--smoke",
                        "--out", str(out)], capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "| g2g (pose cost) |" in r.stdout and "| Naive copy |" in r.stdout and "Oracle" in r.stdout
    metrics = json.loads((out / "quickstart-smoke" / "g2g" / "metrics.json").read_text())
    assert 0.0 <= metrics["metrics"]["success_rate"]["value"] <= 100.0
    assert "success_rate" in metrics["oracle"]
    rrd = out / "quickstart-smoke" / "g2g" / "translations.rrd"
    from g2g.viz.rerun_log import read_rrd_summary

    entities = read_rrd_summary(rrd)
    assert any("object" in e for e in entities) and max(len(v["steps"]) for v in entities.values()) == 3
    # --out X keeps the dataset in X (issue 33), and the folder it prints opens its recording
    assert (out / "data" / "g2g-smoke" / "manifest.json").exists() and not (tmp_path / "data").exists()
    assert f"g2g view {rrd.parent}" in r.stdout
    v = subprocess.run([sys.executable, "-m", "g2g", "view", str(rrd.parent), "--log-only"], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path)
    assert v.returncode == 0 and f"recording: {rrd}" in v.stdout, v.stderr
    # resumable: a second run reuses every stage
    r2 = subprocess.run([sys.executable, "-m", "g2g", "run", str(ROOT / "conf" / "quickstart.toml"), "--smoke",
                         "--out", str(out)], capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert r2.returncode == 0 and "0 to run" in r2.stderr, r2.stderr[-2000:]
