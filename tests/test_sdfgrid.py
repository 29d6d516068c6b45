"""The cached SDF lattice that guided sampling and best of K ask (g2g.objects.sdfgrid.cached_grid_object)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from g2g.objects import load_object_set
from g2g.objects import sdfgrid
from g2g.objects.sdfgrid import cached_grid_object, grid_key


@pytest.fixture()
def fresh(tmp_path, monkeypatch):
    """An empty cache folder and an empty in-process memo."""
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(sdfgrid, "_MEMO", {})
    return tmp_path / "cache" / "objects" / "sdfgrid"


def _mug():
    return load_object_set("procedural").get("mug_000")


def test_lattice_nodes_hold_the_exact_sdf_and_the_surface_is_close(fresh):
    obj = _mug()
    fast = cached_grid_object(obj, 24)
    g = fast.grid
    axes = [torch.linspace(float(g.lo[i]), float(g.hi[i]), g.n) for i in range(3)]
    nodes = torch.stack(torch.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)[::97]
    assert torch.allclose(fast.sdf(nodes), obj.sdf(nodes).float(), atol=1e-6)
    near = torch.as_tensor(obj.surface_samples(300, seed=1)[0]).float() + 0.003 * torch.randn(300, 3)
    err = (fast.sdf(near) - obj.sdf(near).float()).abs()
    assert float(err.mean()) < 1e-3  # within a millimetre on average at 24^3 (docs: 0.2 mm at 64^3)


def test_second_use_reads_the_disk_without_asking_the_exact_sdf(fresh, monkeypatch):
    obj = _mug()
    first = cached_grid_object(obj, 16).grid.values.clone()
    files = list(fresh.glob("*.npz"))
    assert len(files) == 1 and files[0].stem == grid_key(obj, 16, 0.03)
    monkeypatch.setattr(sdfgrid, "_MEMO", {})  # a new process: only the disk remains

    def no_exact(points):
        raise AssertionError("the exact SDF was asked although the lattice is cached")

    monkeypatch.setattr(obj, "sdf", no_exact)
    again = cached_grid_object(obj, 16).grid.values
    assert torch.equal(first, again)


def test_a_damaged_cache_file_is_rebuilt_not_an_error(fresh):
    obj = _mug()
    values = cached_grid_object(obj, 16).grid.values.clone()
    path = fresh / f"{grid_key(obj, 16, 0.03)}.npz"
    path.write_bytes(b"not an npz")
    sdfgrid._MEMO.clear()
    assert torch.equal(cached_grid_object(obj, 16).grid.values, values)
    with np.load(path) as data:  # and rewritten whole
        assert data["values"].shape == (16, 16, 16)


def test_keys_follow_resolution_and_mesh():
    objects = load_object_set("procedural")
    mug, bowl = objects.get("mug_000"), objects.get("bowl_000")
    assert grid_key(mug, 16, 0.03) != grid_key(mug, 32, 0.03)
    assert grid_key(mug, 16, 0.03) != grid_key(bowl, 16, 0.03)
    assert grid_key(mug, 16, 0.03) == grid_key(_mug(), 16, 0.03)  # the same mesh built again


def test_exact_where_asked_or_analytic(fresh):
    obj = _mug()
    assert cached_grid_object(obj, 0) is obj
    sphere = load_object_set("procedural").get("sphere_000")
    assert sphere.sdf_kind == "analytic" and cached_grid_object(sphere, 64) is sphere
    assert not list(fresh.glob("*.npz"))


def test_selection_energy_on_the_lattice_matches_the_exact_one(fresh):
    from g2g.data.config import SynthConfig
    from g2g.data.synth import initial_grasps
    from g2g.experiment import GuidanceConfig
    from g2g.hands import load_hand
    from g2g.method.select import candidate_energy

    hand, obj = load_hand("allegro"), _mug()
    cfg = SynthConfig(object_points=64, hand_points=128)
    g = initial_grasps(hand, obj, 12, cfg, torch.Generator().manual_seed(0))
    exact = candidate_energy(hand, obj, g, GuidanceConfig(), cfg)
    grid = candidate_energy(hand, obj, g, GuidanceConfig(sdf_grid=48), cfg)
    assert list(fresh.glob("*.npz"))  # the lattice was used, and kept
    assert torch.allclose(grid, exact, rtol=0.1, atol=0.02 * float(exact.abs().max()))


def test_sdf_grid_of_one_point_is_a_config_error():
    from g2g.experiment import GuidanceConfig

    with pytest.raises(ValueError, match="sdf_grid"):
        GuidanceConfig(sdf_grid=1)


def test_objects_show_builds_the_lattices_ahead_and_a_second_call_reads_them(fresh, monkeypatch, capsys):
    """`g2g objects show --sdf-grid N` fills the cache that guidance, selection and the object-aware head read."""
    from g2g.cli import main

    objects = load_object_set("procedural")
    meshes = [o for o in objects if getattr(o, "sdf_kind", "mesh") != "analytic"]
    assert 0 < len(meshes) < len(list(objects))  # analytic SDFs are exact already: no lattice
    args = ["objects", "show", "procedural", "--sdf-grid", "8"]
    assert main(args) == 0
    assert sorted(f.stem for f in fresh.glob("*.npz")) == sorted(grid_key(o, 8, 0.03) for o in meshes)
    calls = []
    cls = type(meshes[0])
    real = cls.sdf
    monkeypatch.setattr(cls, "sdf", lambda self, p: calls.append(1) or real(self, p))
    monkeypatch.setattr(sdfgrid, "_MEMO", {})
    assert main(args) == 0
    assert not calls  # the second call reads the disk; no exact SDF is asked
    assert main(["objects", "show", "procedural", "--sdf-grid", "1"]) == 2
    assert "--sdf-grid must be >= 2" in capsys.readouterr().err


def test_the_object_aware_head_reads_the_cached_lattice_on_its_own_copy(fresh):
    """The head's training objects come from the same cache as guidance's; its copy moves, the shared one does not."""
    from types import SimpleNamespace

    from g2g.data.config import SynthConfig
    from g2g.method.vae_stage import VAEModule

    obj = _mug()
    shared = cached_grid_object(obj, 16)
    module = VAEModule.__new__(VAEModule)
    module.synth_cfg = SynthConfig(sdf_grid=16)
    module.train_pool = SimpleNamespace(objects=SimpleNamespace(get=lambda oid: obj))
    module._head_objects = {}
    head_obj = module._head_object("mug_000", torch.device("meta"))
    assert head_obj.grid is not shared.grid
    assert head_obj.grid.values.device.type == "meta" and shared.grid.values.device.type == "cpu"
    assert len(list(fresh.glob("*.npz"))) == 1  # built once, on the disk
    assert module._head_object("mug_000", torch.device("meta")) is head_obj
