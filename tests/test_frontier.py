"""bench/frontier.py: seed means per design and the Pareto frontier, against numpy and a brute-force dominance check."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "frontier.py"


def _write(path: Path, rows: list[tuple[str, str, str, float]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["table", "row", "row_label", "metric", "column", "ours", "stderr", "paper", "rank"])
        for row, metric, column, value in rows:
            w.writerow(["t", row, "", metric, column, value, "", "", ""])


def test_frontier_points_and_pareto_set(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    designs = {f"d{i}": (rng.uniform(0.05, 0.3, 3), rng.uniform(30, 70, 3)) for i in range(6)}
    rows = []
    for name, (div, succ) in designs.items():
        for s in range(3):
            rows += [(f"{name}_s{s}", "diversity", "HA", div[s]), (f"{name}_s{s}", "success_rate", "HA", succ[s]),
                     (f"{name}_s{s}", "success_rate", "HS", 0.0)]  # another column: ignored
    rows += [("oracle", "diversity", "HA", 0.26), ("oracle", "success_rate", "HA", 100.0)]
    path, png = tmp_path / "t.csv", tmp_path / "f.png"
    _write(path, rows)
    out = subprocess.run([sys.executable, str(SCRIPT), str(path), "--column", "HA", "--png", str(png)],
                         capture_output=True, text=True, check=True).stdout
    table = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]] for ln in out.splitlines()
             if ln.startswith("| ") and "---" not in ln and "design" not in ln}
    means = {n: (d.mean(), s.mean()) for n, (d, s) in designs.items()} | {"oracle": (0.26, 100.0)}
    # brute force: a point is on the frontier when no other is >= in both and > in one
    front = {a for a in means if not any(means[b][0] >= means[a][0] and means[b][1] >= means[a][1] and means[b] != means[a]
                                         for b in means)}
    assert {n for n, cells in table.items() if cells[-1] == "yes"} == front
    assert "oracle" in front  # it beats every learned design in success here
    d0 = designs["d0"][1]
    assert table["d0"][1] == f"{d0.mean():.3g} ± {d0.std(ddof=1) / np.sqrt(3):.2g}" and table["d0"][0] == "3"
    order = [float(cells[1].split(" ")[0]) for cells in table.values()]
    assert order == sorted(order, reverse=True)
    assert png.stat().st_size > 1000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_frontier_bad_input_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    _write(path, [("a_s0", "diversity", "", 0.1), ("a_s0", "success_rate", "", 50.0)])
    for args, needle in ([str(tmp_path / "nope.csv")], "no such file"), ([str(path), "--only", "b"], "no design 'b'"), \
            ([str(path), "--column", "HA"], "no rows with"), ([str(path), "--png", str(tmp_path / "x/y.png")], "does not exist"):
        bad = subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True)
        assert bad.returncode == 2 and needle in bad.stderr and "Traceback" not in bad.stderr, (args, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1


def test_a_file_column_beside_another_files(tmp_path: Path) -> None:
    """FILE.csv@COLUMN: a sweep with columns (its H→A) beside a sweep without (column '')."""
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _write(a, [("pose_s0", "diversity", "", 0.1), ("pose_s0", "success_rate", "", 50.0)])
    _write(b, [("diffusion_s0", "diversity", "HA", 0.2), ("diffusion_s0", "success_rate", "HA", 40.0),
               ("diffusion_s0", "diversity", "HS", 0.9), ("diffusion_s0", "success_rate", "HS", 90.0)])
    out = subprocess.run([sys.executable, str(SCRIPT), str(a), f"{b}@HA"], capture_output=True, text=True, check=True).stdout
    rows = {ln.split("|")[1].strip(): ln for ln in out.splitlines() if ln.startswith("| ") and "---" not in ln}
    assert "| 40 ± nan | 0.2 ± nan | yes |" in rows["diffusion"] and "| 50 ± nan | 0.1 ± nan | yes |" in rows["pose"]
