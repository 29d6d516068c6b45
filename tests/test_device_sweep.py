"""bench/device_sweep.sh --pack: the data roots a device sweep reads travel without their descriptor caches,
and a folder that is not a data root is refused with one line."""

from __future__ import annotations

import os
import subprocess
import tarfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _pack(tmp_path: Path, *roots: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PACK_DIR": str(tmp_path / "pack")}
    return subprocess.run(["bash", str(REPO / "bench/device_sweep.sh"), "--pack", *roots], cwd=tmp_path, env=env,
                          capture_output=True, text=True)


def test_pack_keeps_grasps_and_manifest_and_drops_caches(tmp_path: Path) -> None:
    root = tmp_path / "data" / "root-a"
    (root / "grasps" / "allegro").mkdir(parents=True)
    (root / "cache" / "allegro").mkdir(parents=True)
    (root / "manifest.json").write_text("{}")
    (root / "grasps" / "allegro" / "box_000.npz").write_bytes(b"grasps")
    (root / "cache" / "allegro" / "box_000-gwh.pt").write_bytes(b"descriptors")
    run = _pack(tmp_path, "data/root-a")
    assert run.returncode == 0, run.stderr
    with tarfile.open(tmp_path / "pack" / "roots.tar.xz") as tar:
        names = set(tar.getnames())
    assert "data/root-a/manifest.json" in names and "data/root-a/grasps/allegro/box_000.npz" in names
    assert not any("cache" in n for n in names)


def test_pack_refuses_a_folder_without_manifest(tmp_path: Path) -> None:
    (tmp_path / "not-a-root").mkdir()
    run = _pack(tmp_path, "not-a-root")
    assert run.returncode == 2
    assert run.stderr.strip() == "device_sweep.sh --pack: not-a-root: no manifest.json (not a data root)"
    assert not (tmp_path / "pack" / "roots.tar.xz").exists()
