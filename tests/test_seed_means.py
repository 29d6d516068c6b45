"""bench/seed_means.py: means over training seeds and paired differences, against numpy on a report-shaped CSV."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "seed_means.py"


def test_seed_means_and_paired_differences_match_numpy(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    pose, guided = rng.uniform(40, 60, 3), rng.uniform(50, 70, 3)
    path = tmp_path / "t.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["table", "row", "row_label", "metric", "column", "ours", "stderr", "paper", "rank"])
        for s in range(3):
            w.writerow(["t", f"pose_s{s}", "", "success_rate", "", pose[s], "", "", ""])
            w.writerow(["t", f"guidance_s{s}-refined", "", "success_rate", "", guided[s], "", "", ""])
        w.writerow(["t", "oracle", "", "success_rate", "", 100, "", "", ""])  # not seeded: left out
    out = subprocess.run([sys.executable, str(SCRIPT), str(path), "--vs", "guidance-refined", "pose"],
                         capture_output=True, text=True, check=True).stdout
    lines = {ln.split("|")[1].strip(): ln for ln in out.splitlines() if ln.startswith("| ") and "---" not in ln}
    assert set(lines) == {"design", "pose", "guidance-refined", "guidance-refined - pose"}
    se = pose.std(ddof=1) / np.sqrt(3)
    assert f"{pose.mean():.3g} ± {se:.2g}" in lines["pose"]
    d = guided - pose
    assert f"{d.mean():+.3g} ± {d.std(ddof=1) / np.sqrt(3):.2g} (n 3)" in lines["guidance-refined - pose"]
    bad = subprocess.run([sys.executable, str(SCRIPT), str(path), "--vs", "nope", "pose"], capture_output=True, text=True)
    assert bad.returncode == 2 and "no design 'nope'" in bad.stderr and "Traceback" not in bad.stderr


def test_columns_are_never_pooled(tmp_path: Path) -> None:
    """A sweep with columns: each column's seeds are averaged apart (the last column used to overwrite the rest)."""
    values = {"HA": [40.0, 50.0, 60.0], "SA": [10.0, 20.0, 30.0]}
    path = tmp_path / "t.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["table", "row", "row_label", "metric", "column", "ours", "stderr", "paper", "rank"])
        for column, xs in values.items():
            for s, x in enumerate(xs):
                w.writerow(["t", f"pose_s{s}", "", "success_rate", column, x, "", "", ""])
                w.writerow(["t", f"guidance_s{s}", "", "success_rate", column, x + 5 + s, "", "", ""])
    out = subprocess.run([sys.executable, str(SCRIPT), str(path), "--vs", "guidance", "pose"],
                         capture_output=True, text=True, check=True).stdout
    blocks = dict(b.split("\n", 1) for b in out.strip().split("\n\n"))
    assert set(blocks) == {"column HA", "column SA"}
    assert "| pose | 3 | 50 ± 5.8 |" in blocks["column HA"] and "| pose | 3 | 20 ± 5.8 |" in blocks["column SA"]
    assert "| guidance - pose | paired | +6 ± 0.58 (n 3) |" in blocks["column SA"]
