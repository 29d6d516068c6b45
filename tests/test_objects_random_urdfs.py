"""The random_urdfs object set (pybullet's irregular blobs): meshes, sizes, the fixed split, synthesis from a config file."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pybullet_data = pytest.importorskip("pybullet_data", reason="pybullet is not installed (pip install 'g2g[objects]')")

from g2g import config as gconfig  # noqa: E402
from g2g import registry  # noqa: E402
from g2g.objects import ObjectSetError, load_object_set  # noqa: E402
from g2g.objects import random_urdfs as ru  # noqa: E402

DATA = Path(pybullet_data.getDataPath()) / "random_urdfs"


def raw_vertices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The OBJ's vertices and the URDF's scale, read here independently of the module (regexes)."""
    urdf = (DATA / f"{n:03d}" / f"{n:03d}.urdf").read_text()
    scale = np.array([float(s) for s in re.search(r'<mesh filename="[^"]+" scale="([^"]+)"', urdf).group(1).split()])
    v = np.array([[float(x) for x in line.split()[1:4]]
                  for line in (DATA / f"{n:03d}" / f"{n:03d}.obj").read_text().splitlines() if line.startswith("v ")])
    return v, scale


def test_registered_with_a_documented_config():
    assert "random_urdfs" in registry.names("object_set")
    cls = ru.RandomURDFsConfig
    docs = gconfig.field_docs(cls)
    for f in dataclasses.fields(cls):
        assert docs.get(f.name), f"{cls.__name__}.{f.name} has no docstring"
    cfg = gconfig.make_component_config("object_set", "random_urdfs")
    assert gconfig.from_dict(cls, gconfig.to_dict(cfg)) == cfg


def test_objects_are_watertight_solids_at_the_urdf_scale():
    objects = load_object_set("random_urdfs", count=6)
    assert objects.ids() == [f"blob_{n:03d}" for n in range(6)]
    for n, obj in enumerate(objects):
        m = obj.mesh
        assert m.is_watertight and m.is_winding_consistent and m.body_count == 1, obj.id
        assert m.volume > 0 and np.abs(m.center_mass).max() < 1e-9, obj.id
        assert len(m.faces) <= 5000, obj.id
        assert 0.05 - 1e-9 <= obj.size <= 0.15 + 1e-9, (obj.id, obj.size)
        v, scale = raw_vertices(n)
        assert np.allclose(scale, 0.015) and np.allclose(obj.params["urdf_scale"], scale)
        raw = float(np.max((v.max(0) - v.min(0)) * scale))
        if 0.05 <= raw <= 0.15:  # kept at the URDF's size: the OBJ extent x scale, pieces grown by 0.5 % at most
            assert raw * 0.999 <= obj.size <= raw * (1 + ru.PIECE_GROW) + 1e-6, (obj.id, raw, obj.size)
        # the fused solid's volume is the pieces' (they touch along faces; each grew by 0.5 %)
        pieces = _raw_piece_volumes(n) * np.prod(scale) * obj.params["scale"] ** 3
        assert 0.98 < obj.volume / pieces.sum() < (1 + ru.PIECE_GROW) ** 3 + 0.005, (obj.id, obj.volume, pieces.sum())
    assert {o.is_convex for o in objects} == {False}  # blobs are concave
    rows = objects.describe()
    json.dumps(rows)
    assert all(r["shape"] == "blob" and r["split"] in ("train", "test") for r in rows)


def _raw_piece_volumes(n: int) -> np.ndarray:
    """The convex-hull volume of each ``o`` group of the raw OBJ (scipy, independent of the module)."""
    from scipy.spatial import ConvexHull

    lines = (DATA / f"{n:03d}" / f"{n:03d}.obj").read_text().splitlines()
    v = np.array([[float(x) for x in ln.split()[1:4]] for ln in lines if ln.startswith("v ")])
    groups: list[set[int]] = []
    for ln in lines:
        if ln.startswith("o "):
            groups.append(set())
        elif ln.startswith("f "):
            groups[-1].update(int(t.split("/")[0]) - 1 for t in ln.split()[1:])
    return np.array([ConvexHull(v[sorted(g)]).volume for g in groups])


def test_target_size_and_clamping():
    fixed = load_object_set("random_urdfs", count=3, target_size=0.08)
    assert all(abs(o.size - 0.08) < 1e-9 for o in fixed)
    narrow = load_object_set("random_urdfs", count=3, min_size=0.06, max_size=0.1)
    assert all(0.06 - 1e-9 <= o.size <= 0.1 + 1e-9 for o in narrow)
    assert any(abs(o.size - 0.1) < 1e-9 for o in narrow)  # the 12 cm blobs were scaled down to max_size


def test_split_is_fixed_by_the_number_disjoint_and_deterministic():
    big = load_object_set("random_urdfs", count=200)
    train, test = big.train_ids(), big.test_ids()
    assert set(train).isdisjoint(test) and set(train) | set(test) == set(big.ids())
    assert test == [i for i in big.ids() if int(i[5:]) % 5 == 1]  # the documented rule, computed here
    assert 0.15 < len(test) / len(big) < 0.25
    again = load_object_set("random_urdfs", count=200)
    assert again.train_ids() == train and again.test_ids() == test
    small = load_object_set("random_urdfs", count=20)  # a smaller count is a prefix with the same splits
    assert small.ids() == big.ids()[:20] and all(small.split(i) == big.split(i) for i in small.ids())
    assert "blob_072" not in big.ids() and "blob_073" in big.ids()  # unusable numbers are never ids
    other = load_object_set("random_urdfs", count=200, test_every=4)
    assert other.test_ids() == [i for i in other.ids() if int(i[5:]) % 4 == 1]


def test_errors_name_the_setting():
    with pytest.raises(ObjectSetError, match=r"'count' must be in \[1, 977\]"):
        load_object_set("random_urdfs", count=978)
    with pytest.raises(ObjectSetError, match="test_every"):
        load_object_set("random_urdfs", test_every=1)
    with pytest.raises(ObjectSetError, match="min_size <= max_size"):
        load_object_set("random_urdfs", min_size=0.2, max_size=0.1)
    with pytest.raises(KeyError, match="blob_072"):
        load_object_set("random_urdfs", count=100).get("blob_072")


def test_missing_pybullet_is_one_line_exit_2(monkeypatch, capsys):
    from g2g.cli import main

    monkeypatch.setitem(sys.modules, "pybullet_data", None)  # import pybullet_data -> ImportError
    with pytest.raises(ObjectSetError) as err:
        load_object_set("random_urdfs")
    assert str(err.value) == "object set 'random_urdfs' needs pybullet: pip install 'g2g[objects]'"
    assert main(["objects", "show", "random_urdfs"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["g2g: error: object set 'random_urdfs' needs pybullet: pip install 'g2g[objects]'"]


def test_data_synth_from_a_config_file_alone(tmp_path):
    """`g2g data synth --config FILE` on one blob with a tiny config (real optimiser and physics test, ~10 s)."""
    from g2g.data.storage import grasp_path, load_grasps, read_manifest

    conf = tmp_path / "blobs.toml"
    conf.write_text(
        '[objects]\nname = "random_urdfs"\ncount = 4\n\n'
        '[data]\nobjects = ["blob_001"]\ncandidates = 4\niterations = 4\nrounds = 1\nnum_valid = 1\n'
        'object_points = 32\nhand_points = 64\nsdf_grid = 16\njobs = 1\n\n'
        '[physics]\nworkers = 1\nsettle_steps = 30\nsettle_min_steps = 10\npush_steps = 10\n')
    root = tmp_path / "root"
    r = subprocess.run([sys.executable, "-m", "g2g", "data", "synth", "--config", str(conf), "--out", str(root),
                        "--hands", "allegro"], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1), r.stderr  # 1: fewer valid grasps than asked (4 candidates), still written
    m = read_manifest(root)
    assert m["objects"]["name"] == "random_urdfs" and m["objects"]["count"] == 4
    assert list(m["hands"]["allegro"]) == ["blob_001"]
    rs = load_grasps(grasp_path(root, "allegro", "blob_001"))
    assert rs.g.shape == (4, 9 + 16) and rs.split == "test" and rs.object_set == "random_urdfs"
    assert np.isfinite(rs.g).all()


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("G2G_SLOW") != "1", reason="scans all 1000 blobs (~40 s on 2 cores); set G2G_SLOW=1")
def test_unusable_list_is_exact():
    """Every number outside UNUSABLE builds into one watertight solid, and every number in it fails (but those
    kept out only so that ids stay, which build since their union is repaired)."""
    ok = load_object_set("random_urdfs", count=len(ru.usable_numbers()))
    for obj in ok:
        assert obj.mesh.is_watertight and obj.mesh.body_count == 1, obj.id
    probe = ru.RandomURDFsObjectSet.__new__(ru.RandomURDFsObjectSet)
    probe.config, probe.root, probe._objects = ok.config, ok.root, {}
    probe._numbers = {f"blob_{n:03d}": n for n, why in ru.UNUSABLE.items() if "left out since" not in why}
    for oid in probe._numbers:
        with pytest.raises(ObjectSetError):
            probe._build(oid)


def test_a_union_left_with_open_edges_is_repaired_with_its_volume():
    """blob_028 and blob_037 (tables' dataset objects) fuse into unions with 3 open or non-manifold edges under
    trimesh 5.2.5; they build, capped, one watertight solid of the union's own volume (not an error that drops
    six pairs of the tables' dataset)."""
    from g2g.objects.random_urdfs import data_root, fuse_pieces, read_pieces, read_urdf_mesh
    from g2g.objects.remesh import enclosed_volume

    objects = load_object_set("random_urdfs", count=40)
    for n in (28, 37):
        obj = objects.get(f"blob_{n:03d}")
        assert obj.mesh.is_watertight and obj.mesh.body_count == 1
        path, scale = read_urdf_mesh(data_root() / f"{n:03d}" / f"{n:03d}.urdf")
        fused = fuse_pieces([p * scale for p in read_pieces(path)], "test")
        k = float(np.max(obj.mesh.extents) / np.max(fused.extents))  # the set rescales to its size range
        assert obj.mesh.volume == pytest.approx(abs(enclosed_volume(fused)) * k ** 3, rel=0.02)
