"""Object sets: SDFs, meshes, splits, mesh_dir loading and the convex decomposition cache."""

from __future__ import annotations

import dataclasses
import json
import math
import time

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from g2g import config as gconfig
from g2g import registry
from g2g.objects import GraspObject, ObjectSetError, load_object_set
from g2g.objects.mesh_dir import MeshDirConfig
from g2g.objects.procedural import SHAPES, ProceduralConfig
from g2g.objects.sdf import BoxSDF, CapsuleSDF, CylinderSDF, SphereSDF, TorusSDF

# Tessellation error between an exact primitive SDF and the SDF of its triangle mesh (m).
TESSELLATION_TOL = 5e-4


@pytest.fixture(scope="module")
def default_set():
    return load_object_set("procedural")


def t(x):
    return torch.tensor(x, dtype=torch.float64)


# ----------------------------------------------------------------------------- registry and config


def test_registered_with_documented_configs():
    assert {"procedural", "mesh_dir"} <= set(registry.names("object_set"))
    for cls in (ProceduralConfig, MeshDirConfig):
        docs = gconfig.field_docs(cls)
        for f in dataclasses.fields(cls):
            assert docs.get(f.name), f"{cls.__name__}.{f.name} has no docstring"
            assert f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        cfg = gconfig.make_component_config("object_set", registry.names("object_set")[0])
        assert gconfig.from_dict(type(cfg), gconfig.to_dict(cfg)) == cfg


def test_load_object_set_forms():
    small = load_object_set("procedural", count=12)
    assert len(small) == 12
    assert load_object_set(ProceduralConfig(name="procedural", count=3)).ids() == ["box_000", "cylinder_000", "sphere_000"]
    with pytest.raises(ObjectSetError, match="did you mean 'count'"):
        load_object_set("procedural", cont=3)
    with pytest.raises(registry.RegistryError, match="procedural"):
        load_object_set("procedurl")
    with pytest.raises(ObjectSetError, match="unknown shape 'cube'"):
        load_object_set("procedural", shapes=["cube"])
    with pytest.raises(KeyError, match="box_000"):
        small.get("box_00")


# ----------------------------------------------------------------------------- procedural set


def test_default_set_valid(default_set):
    objs = default_set.objects()
    assert len(objs) == 48
    assert len(set(default_set.ids())) == 48
    for obj in objs:
        m = obj.mesh
        assert m.is_watertight and m.is_winding_consistent, obj.id
        assert m.volume > 0, obj.id
        assert np.abs(m.center_mass).max() < 1e-9, obj.id
        assert 0.05 - 1e-9 <= obj.size <= 0.15 + 1e-9, (obj.id, obj.size)
        assert len(m.faces) <= 5000, obj.id
    assert {o.shape for o in objs} == set(SHAPES)
    assert {"box", "cylinder", "sphere", "capsule", "ellipsoid", "cone", "torus", "mug", "bowl"} <= set(SHAPES)
    rows = default_set.describe()
    assert {"id", "shape", "split", "size", "extent", "volume"} <= set(rows[0])
    assert all(len(r["extent"]) == 3 for r in rows)
    json.dumps(rows)  # what `g2g objects show --json` prints


def test_concave_shapes_are_concave(default_set):
    for oid in ("mug_000", "bowl_000", "torus_000"):
        m = default_set.get(oid).mesh
        assert m.convex_hull.volume > 1.3 * m.volume, oid
    # Open cavities: a point on the axis just below the rim is outside the solid, the wall is inside.
    for oid in ("mug_000", "bowl_000"):
        obj = default_set.get(oid)
        top = obj.mesh.bounds[1, 2]
        assert obj.sdf(torch.tensor([[0.0, 0.0, top - 0.005]], dtype=torch.float64)).item() > 0.01, oid
        assert obj.sdf(torch.tensor([[0.0, 0.0, obj.mesh.bounds[0, 2] + 1e-3]], dtype=torch.float64)).item() < 0, oid


def test_split_deterministic_both_nonempty(default_set):
    train, test = default_set.train_ids(), default_set.test_ids()
    assert len(train) >= 36 and len(test) >= 12
    assert set(train).isdisjoint(test) and set(train) | set(test) == set(default_set.ids())
    again = load_object_set("procedural")
    assert again.train_ids() == train and again.test_ids() == test
    assert all(default_set.split(i) == "test" for i in test)
    by_shape = {}
    for r in default_set.describe():
        by_shape.setdefault(r["shape"], set()).add(r["split"])
    assert all(s == {"train", "test"} for s in by_shape.values()), by_shape
    # The split is a function of the id alone: a smaller set agrees.
    small = load_object_set("procedural", count=24)
    assert all(small.split(i) == default_set.split(i) for i in small.ids())


def test_determinism(default_set):
    other = load_object_set("procedural")
    for oid in default_set.ids():
        a, b = default_set.get(oid).mesh, other.get(oid).mesh
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces), oid
    # Ids name the same object whatever the count; another seed gives other objects.
    small = load_object_set("procedural", count=12)
    assert np.array_equal(small.get("mug_000").mesh.vertices, default_set.get("mug_000").mesh.vertices)
    reseeded = load_object_set("procedural", count=12, seed=1)
    assert reseeded.get("box_000").size != small.get("box_000").size


# ----------------------------------------------------------------------------- analytic SDFs


def test_sphere_sdf_known_values():
    s = SphereSDF(0.05)
    p = t([[0, 0, 0], [0.1, 0, 0], [0, 0.05, 0], [0, 0, -0.02], [0.03, 0.04, 0]])
    d, n = s.sdf_and_normal(p)
    assert torch.allclose(d, t([-0.05, 0.05, 0.0, -0.03, 0.0]), atol=1e-12)
    assert torch.allclose(n[1:], t([[1, 0, 0], [0, 1, 0], [0, 0, -1], [0.6, 0.8, 0]]), atol=1e-9)


def test_box_sdf_known_values():
    b = BoxSDF([0.05, 0.03, 0.02])
    p = t([[0, 0, 0], [0.08, 0, 0], [0.08, 0.07, 0], [0.05, 0, 0], [0.04, 0, 0], [0, 0, -0.03]])
    d, n = b.sdf_and_normal(p)
    assert torch.allclose(d, t([-0.02, 0.03, 0.05, 0.0, -0.01, 0.01]), atol=1e-12)
    assert torch.allclose(n[1:], t([[1, 0, 0], [0.6, 0.8, 0], [1, 0, 0], [1, 0, 0], [0, 0, -1]]), atol=1e-9)


def test_cylinder_capsule_torus_known_values():
    c = CylinderSDF(0.03, 0.05)
    p = t([[0, 0, 0], [0.05, 0, 0], [0, 0, 0.07], [0.06, 0, 0.09], [0, 0, 0.045], [0, 0.03, 0.0]])
    d, n = c.sdf_and_normal(p)
    assert torch.allclose(d, t([-0.03, 0.02, 0.02, 0.05, -0.005, 0.0]), atol=1e-12)
    assert torch.allclose(n[1:5], t([[1, 0, 0], [0, 0, 1], [0.6, 0, 0.8], [0, 0, 1]]), atol=1e-9)
    cap = CapsuleSDF(0.02, 0.04)
    assert torch.allclose(cap(t([[0, 0, 0], [0, 0, 0.1], [0.05, 0, 0.01]])), t([-0.02, 0.04, 0.03]), atol=1e-12)
    tor = TorusSDF(0.04, 0.01)
    assert torch.allclose(tor(t([[0.04, 0, 0], [0, 0, 0], [0.0, 0.04, 0.02]])), t([-0.01, math.hypot(0.04, 0) - 0.01, 0.01]), atol=1e-12)


def test_object_sdf_sign_on_primitives(default_set):
    # Points pushed 3 mm out / 1 mm in along the face normal: sdf ~ +3 mm / < 0, normal ~ the face normal
    # (fractions, not all: near edges and in concave corners the offset point has another closest feature).
    for oid in ("sphere_000", "box_000", "cylinder_000", "mug_000", "bowl_000", "cone_000"):
        obj = default_set.get(oid)
        pts, nrm = obj.surface_samples(2000, seed=3)
        pts, nrm = torch.from_numpy(pts).double(), torch.from_numpy(nrm).double()
        d_out, n_out = obj.sdf_and_normal(pts + 0.003 * nrm)
        d_in = obj.sdf(pts - 0.001 * nrm)
        assert (d_out > 0).float().mean() > 0.97, oid
        assert (d_in < 0).float().mean() > 0.97, oid
        assert (d_out - 0.003).abs().median() < 1e-4 + (TESSELLATION_TOL if obj.sdf_kind == "analytic" else 0), oid
        assert ((n_out * nrm).sum(-1) > 0.9).float().mean() > 0.9, oid
        assert obj.sdf(torch.zeros(1, 3, dtype=torch.float64)).item() < 0 or obj.shape in ("torus", "mug", "bowl")


# ----------------------------------------------------------------------------- mesh SDF


def _near_and_far(obj: GraspObject, n: int, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    pts, _ = obj.surface_samples(n, seed=seed)
    near = pts + rng.normal(0, 0.004, pts.shape)
    far = rng.uniform(-1, 1, (n, 3)) * obj.size
    return torch.from_numpy(np.concatenate([near, far]))


def test_mesh_sdf_agrees_with_analytic(default_set):
    for oid in ("sphere_000", "box_000", "cylinder_000", "capsule_000", "torus_000"):
        obj = default_set.get(oid)
        assert obj.sdf_kind == "analytic"
        p = _near_and_far(obj, 2000, seed=1)
        err = (obj.sdf(p) - obj.mesh_sdf(p)).abs()
        assert err.max() < TESSELLATION_TOL, (oid, err.max().item())


def test_mesh_sdf_agrees_with_exact_closest_point(default_set):
    for oid in ("mug_000", "bowl_000", "lshape_000", "ellipsoid_000"):
        obj = default_set.get(oid)
        p = _near_and_far(obj, 500, seed=2)
        _, dist, _ = trimesh.proximity.closest_point(obj.mesh, p.numpy())
        keep = dist > 1e-5  # ray-based inside tests are unreliable right at the surface
        ref = np.where(obj.mesh.contains(p.numpy()), -dist, dist)[keep]
        got = obj.sdf(p).numpy()[keep]
        assert np.all(np.sign(got) == np.sign(ref)), oid
        err = np.abs(got - ref)
        assert np.median(err) < 1e-6 and err.max() < 2e-3, (oid, err.max())


def test_sdf_gradients_and_shapes(default_set):
    for oid in ("sphere_000", "mug_000"):
        obj = default_set.get(oid)
        p = _near_and_far(obj, 100, seed=4).float().reshape(2, 100, 3).requires_grad_(True)
        d = obj.sdf(p)
        assert d.shape == (2, 100) and d.dtype == torch.float32
        (g,) = torch.autograd.grad(d.sum(), p)
        _, n = obj.sdf_and_normal(p.detach())
        assert n.shape == (2, 100, 3)
        assert torch.allclose(g.norm(dim=-1), torch.ones(2, 100), atol=1e-3)
        assert ((g * n).sum(-1) > 0.999).all(), oid
    # Works under inference mode and for a mesh-only object.
    with torch.inference_mode():
        d, n = default_set.get("sphere_000").sdf_and_normal(torch.zeros(4, 3))
    assert torch.isfinite(n).all()


def test_mesh_sdf_speed(default_set):
    obj = default_set.get("mug_000")
    p = _near_and_far(obj, 10000, seed=5).float()
    obj.mesh_sdf(p[:10])
    t0 = time.perf_counter()
    obj.mesh_sdf(p)
    assert time.perf_counter() - t0 < 5.0  # 2e4 points; ~0.1 s on an idle core


# ----------------------------------------------------------------------------- samples and mass


def test_surface_samples(default_set):
    obj = default_set.get("bottle_000")
    a = obj.surface_samples(500, seed=7)
    b = obj.surface_samples(500, seed=7)
    c = obj.surface_samples(500, seed=8)
    assert a[0].dtype == np.float32 and a[0].shape == (500, 3) and a[1].shape == (500, 3)
    assert np.array_equal(a[0], b[0]) and not np.array_equal(a[0], c[0])
    assert np.allclose(np.linalg.norm(a[1], axis=1), 1, atol=1e-5)
    d, n = obj.mesh_sdf.sdf_and_normal(torch.from_numpy(a[0]).double())
    assert d.abs().max() < 1e-6
    assert ((n.numpy() * a[1]).sum(1) > 0.99).mean() > 0.95


def test_mass_properties(default_set):
    obj = default_set.get("box_000")
    x, y, z = obj.extents
    props = obj.mass_properties(density=10000.0)
    mass = 10000.0 * x * y * z
    assert props["mass"] == pytest.approx(mass, rel=1e-9)
    assert np.abs(props["com"]).max() < 1e-12
    assert np.allclose(np.diag(props["inertia"]), mass / 12 * np.array([y * y + z * z, x * x + z * z, x * x + y * y]))
    assert obj.volume == pytest.approx(x * y * z)


# ----------------------------------------------------------------------------- mesh_dir


def _write_meshes(folder):
    box = trimesh.creation.box(extents=[0.5, 0.2, 0.3])
    box.apply_translation([1.0, 2.0, 3.0])
    box.export(folder / "Big Box.stl")
    trimesh.creation.icosphere(2, radius=0.01).export(folder / "ball.obj")
    trimesh.creation.cylinder(radius=0.2, height=0.1, sections=24).export(folder / "puck.glb")
    holed = trimesh.creation.box(extents=[1, 1, 1])
    holed.update_faces(np.arange(1, len(holed.faces)))  # one triangle missing: repairable
    holed.export(folder / "holed.obj")
    (folder / "notes.txt").write_text("not a mesh")


def test_mesh_dir_rescales(tmp_path):
    _write_meshes(tmp_path)
    objs = load_object_set("mesh_dir", path=str(tmp_path), target_size=0.12)
    assert objs.ids() == ["ball", "big_box", "holed", "puck"]
    for obj in objs:
        assert obj.size == pytest.approx(0.12, rel=1e-9)
        assert obj.mesh.is_watertight
        assert np.abs(obj.mesh.center_mass).max() < 1e-9
    box = objs.get("big_box")
    assert np.allclose(sorted(box.extents), sorted([0.12, 0.12 * 0.2 / 0.5, 0.12 * 0.3 / 0.5]))
    assert box.is_convex and box.describe()["source"].endswith("Big Box.stl")
    assert objs.get("ball").sdf(torch.zeros(1, 3)).item() == pytest.approx(-0.06, abs=2e-3)
    again = load_object_set("mesh_dir", path=str(tmp_path), target_size=0.12)
    assert again.test_ids() == objs.test_ids() and objs.test_ids() and objs.train_ids()


def test_mesh_dir_errors(tmp_path):
    with pytest.raises(ObjectSetError, match="does not exist"):
        load_object_set("mesh_dir", path=str(tmp_path / "nowhere"))
    with pytest.raises(ObjectSetError, match="'path' is not set"):
        load_object_set("mesh_dir")
    with pytest.raises(ObjectSetError, match="no mesh files"):
        load_object_set("mesh_dir", path=str(tmp_path))
    trimesh.creation.box().export(tmp_path / "good.obj")
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 definitely not an stl" * 3)
    sheet = trimesh.creation.box().subdivide().subdivide()
    sheet.update_faces(np.nonzero(sheet.face_normals[:, 2] > 0.5)[0])  # an open square sheet: bounds no solid
    sheet.export(tmp_path / "sheet.obj")
    kept = load_object_set("mesh_dir", path=str(tmp_path))  # skip_bad: the usable files form the set
    assert kept.ids() == ["good"]
    assert sorted(Path(r["file"]).name for r in kept.report if r["status"] == "skipped") == ["garbage.stl", "sheet.obj"]
    with pytest.raises(ObjectSetError) as err:
        load_object_set("mesh_dir", path=str(tmp_path), skip_bad=False)
    msg = str(err.value)
    assert "2 of 3 mesh files are unusable" in msg
    assert "garbage.stl" in msg and "sheet.obj" in msg and "good.obj" not in msg
    assert "not watertight" in msg and "voxel remesh at 64 voxels found no solid" in msg


# ----------------------------------------------------------------------------- convex decomposition cache


def test_convex_decomposition_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("G2G_CACHE", str(tmp_path))
    objs = load_object_set("procedural", count=12)
    box = objs.get("box_000")
    assert len(box.convex_parts()) == 1 and box.convex_part_files()[0].is_file()
    obj = objs.get("lshape_000")  # non-convex: CoACD runs
    t0 = time.perf_counter()
    dec = obj.decomposition()
    first = time.perf_counter() - t0
    assert not dec.from_cache and len(dec.parts) >= 2
    files = obj.convex_part_files()
    assert all(f.is_file() and f.suffix == ".obj" and str(f).startswith(str(tmp_path)) for f in files)
    assert all(p.is_convex or p.is_watertight for p in dec.parts)

    import coacd

    def boom(*a, **k):
        raise AssertionError("CoACD ran although the decomposition is cached")

    monkeypatch.setattr(coacd, "run_coacd", boom)
    fresh = load_object_set("procedural", count=12).get("lshape_000")
    t0 = time.perf_counter()
    dec2 = fresh.decomposition()
    second = time.perf_counter() - t0
    assert dec2.from_cache and dec2.files == dec.files and second < 0.5 and second < first
    assert fresh.urdf_path(density=10000).is_file()

    # A changed mesh gets a new entry (and CoACD would run again).
    changed = GraspObject("x", obj.mesh.copy().apply_scale(1.01), convex=False)
    with pytest.raises(AssertionError, match="CoACD ran"):
        changed.decomposition()


def test_objects_show_reports_the_convex_decomposition(tmp_path, monkeypatch, capsys):
    """Issue 9: CoACD (1-22 s per object on first use) is announced as it runs, and `objects show` reports
    each object's parts and the seconds they took, or that they are not computed yet (--decompose does it)."""
    from g2g.cli import main

    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    folder = tmp_path / "meshes"
    folder.mkdir()
    ell = trimesh.boolean.union([trimesh.creation.box(bounds=[[0, 0, 0], [0.08, 0.02, 0.02]]),
                                 trimesh.creation.box(bounds=[[0, 0, 0], [0.02, 0.02, 0.06]])], engine="manifold")
    ell.export(folder / "ell.obj")
    trimesh.creation.box(extents=[0.05, 0.04, 0.03]).export(folder / "crate.obj")
    args = ["objects", "show", "mesh_dir", "--set", f"objects.path={folder}"]
    assert main(args + ["--json"]) == 0
    rows = {r["id"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["ell"]["convex_parts"] is None and rows["ell"]["decomposition_s"] is None
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "convex parts: not yet" in out and "--decompose does it now" in out
    assert main(args + ["--decompose"]) == 0
    out, err = capsys.readouterr()
    assert "convex decomposition of object 'ell' (CoACD, first use" in err and "parts in" in err
    assert "convex decomposition of object 'crate'" not in err  # convex: its own hull, no CoACD
    assert main(args + ["--json"]) == 0
    captured = capsys.readouterr()
    rows = {r["id"]: r for r in json.loads(captured.out)}
    assert rows["ell"]["convex_parts"] >= 2 and rows["ell"]["decomposition_s"] > 0 and rows["crate"]["convex_parts"] == 1
    assert "CoACD" not in captured.err  # cached: read, not recomputed
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"convex parts: {rows['ell']['convex_parts']} (" in out and "not yet" not in out
