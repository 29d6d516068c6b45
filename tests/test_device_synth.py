"""bench/device_synth.sh --pack: what the GPU machine gets instead of pybullet (a stand-in pybullet_data
holding the random_urdfs meshes, and the CoACD cache) builds the same objects as the real package."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
pytest.importorskip("pybullet_data", reason="the random_urdfs meshes come from the objects extra")


def test_pack_gives_a_standin_pybullet_data_with_the_same_meshes(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    (cache / "objects" / "convex").mkdir(parents=True)
    (cache / "objects" / "convex" / "marker").write_text("parts")
    env = {**os.environ, "PACK_DIR": str(tmp_path / "pack"), "G2G_CACHE": str(cache)}
    (tmp_path / "pack").mkdir()
    run = subprocess.run(["bash", "bench/device_synth.sh", "--pack"], cwd=REPO, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    site = tmp_path / "site"
    with tarfile.open(tmp_path / "pack" / "inputs.tar.xz") as tar:
        tar.extractall(site, filter="data")
    assert (site / "cache" / "objects" / "convex" / "marker").read_text() == "parts"
    assert not (tmp_path / "pack" / "stage").exists()

    probe = (
        "import json, sys, pybullet_data\n"
        "from g2g.objects import load_object_set\n"
        "o = load_object_set('random_urdfs', count=3).get('blob_002')\n"
        "json.dump({'module': pybullet_data.__file__, 'vertices': o.mesh.vertices.tolist()}, sys.stdout)\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{REPO}", "G2G_CACHE": str(cache)})
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert Path(got["module"]).resolve().is_relative_to(site.resolve())  # the stand-in, not pybullet's

    from g2g.objects import load_object_set

    want = load_object_set("random_urdfs", count=3).get("blob_002").mesh.vertices
    np.testing.assert_array_equal(np.asarray(got["vertices"]), want)
