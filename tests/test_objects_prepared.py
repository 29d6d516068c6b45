"""Prepared meshes of mesh_dir are cached by file content and settings (g2g/objects/prepared.py) and each
object's mesh is read only when it is used: a second build prepares nothing and gives the same objects."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import trimesh

from g2g.objects import load_object_set
from g2g.objects import mesh_dir as mesh_dir_module
from g2g.objects import prepared


def _folder(tmp_path):
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.icosphere(4, radius=0.03).export(folder / "ball.obj")  # 5120 faces: simplified
    trimesh.creation.box(extents=(0.1, 0.05, 0.02)).export(folder / "crate.obj")
    open_box = trimesh.creation.box(extents=(0.05, 0.05, 0.05)).subdivide().subdivide()
    open_box.update_faces(np.nonzero(open_box.face_normals[:, 2] < 0.5)[0])
    open_box.export(folder / "tray.obj")  # repaired
    (folder / "bad.stl").write_bytes(b"\x00 not a mesh" * 4)  # skipped
    return folder


def _no_preparation(*args, **kwargs):
    raise AssertionError("a cached file was prepared again")


def test_second_build_reads_the_cache_and_loads_only_what_is_used(tmp_path, monkeypatch):
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    folder = _folder(tmp_path)
    first = load_object_set("mesh_dir", path=str(folder))
    fresh = {i: first.get(i) for i in first.ids()}
    monkeypatch.setattr(mesh_dir_module.MeshDirObjectSet, "_load", _no_preparation)
    reads = []
    real_read = prepared.read_mesh
    monkeypatch.setattr(mesh_dir_module, "read_mesh", lambda key, root=None: reads.append(key) or real_read(key, root))
    second = load_object_set("mesh_dir", path=str(folder))
    assert second.ids() == first.ids() == ["ball", "crate", "tray"]
    assert second.report == first.report
    assert second.train_ids() == first.train_ids()
    assert reads == []  # no mesh read while building the set
    ball = second.get("ball")
    assert len(reads) == 1
    for oid, obj in fresh.items():
        again = second.get(oid)
        assert np.array_equal(again.mesh.vertices, obj.mesh.vertices) and np.array_equal(again.mesh.faces, obj.mesh.faces)
        assert (again.is_convex, again.repaired, again.preparation, again.volume_change, again.split) == \
            (obj.is_convex, obj.repaired, obj.preparation, obj.volume_change, obj.split)
        assert again.describe() == obj.describe()
    assert len(ball.mesh.faces) <= 5000 and second.get("tray").repaired


def test_cache_key_follows_content_and_settings(tmp_path, monkeypatch):
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    folder = _folder(tmp_path)
    load_object_set("mesh_dir", path=str(folder))
    calls = []
    real_load = mesh_dir_module.MeshDirObjectSet._load
    monkeypatch.setattr(mesh_dir_module.MeshDirObjectSet, "_load",
                        lambda self, oid, path: calls.append(oid) or real_load(self, oid, path))
    moved = tmp_path / "elsewhere"
    shutil.copytree(folder, moved)  # same bytes elsewhere: the same entries, the report names the new paths
    objs = load_object_set("mesh_dir", path=str(moved))
    assert calls == []
    bad = next(r for r in objs.report if r["id"] == "bad")
    assert bad["status"] == "skipped" and bad["detail"].startswith(str(moved / "bad.stl"))
    load_object_set("mesh_dir", path=str(folder), max_faces=2000)  # a setting that changes the meshes
    assert sorted(calls) == ["bad", "ball", "crate", "tray"]  # every file, the bad one too (its entry is per settings)
    calls.clear()
    trimesh.creation.box(extents=(0.1, 0.06, 0.02)).export(folder / "crate.obj")  # new content
    objs = load_object_set("mesh_dir", path=str(folder))
    assert calls == ["crate"] and objs.get("crate").extents[1] == pytest.approx(0.06, rel=1e-9)
    # an unreadable entry is prepared again, not trusted
    for meta in (tmp_path / "cache" / "objects" / "prepared").glob("*/meta.json"):
        meta.write_text("{not json")
    calls.clear()
    load_object_set("mesh_dir", path=str(folder))
    assert sorted(calls) == ["bad", "ball", "crate", "tray"]
