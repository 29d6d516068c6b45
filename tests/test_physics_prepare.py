"""runner.prepare (root poses, squeeze targets, penetration) against a per-grasp reference, and on a second device.

The reference takes one grasp at a time and walks the hand's collision primitives and each refined seed one by one
(the algorithm of g2g/physics/penetration.py's docstring, without any batching), so it checks the batched code: many
grasps a chunk, the chains of every primitive refined together, seeds outside the refinement band dropped. The
second device is tests/device_sim.py's simulated one: every tensor prepare makes must follow the grasps there.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from device_sim import SimulatedDevice  # tests/ is on sys.path under pytest
from g2g.geometry import matrix_to_quat_wxyz
from g2g.physics import PhysicsTestConfig
from g2g.physics.penetration import _coarse_sdf, _sdf_and_normal, penetration_probe
from g2g.physics.runner import prepare

CFG = PhysicsTestConfig(workers=1)


@pytest.fixture(scope="module")
def scene():
    """Shadow (box, capsule and sphere primitives), a box (analytic SDF) and a mug (mesh SDF + voxel grid), grasps
    with the palm facing the surface, moved 10 % toward the object's centre: most penetrate, some only touch."""
    from g2g.data.config import SynthConfig
    from g2g.data.synth import initial_grasps
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    hand = load_hand("shadow")
    objs = load_object_set("procedural", count=12)
    cfg = SynthConfig(init_distance=(0.0, 0.01), init_close=(0.3, 0.8))
    out = {}
    for oid, n in (("box_000", 6), ("mug_000", 3)):
        obj = objs.get(oid)
        g = initial_grasps(hand, obj, n, cfg, torch.Generator().manual_seed(1))
        g[:, :3] *= 0.9
        out[oid] = (obj, g.numpy())
    return hand, out


def _project(kind: str, size: tuple, x: torch.Tensor) -> torch.Tensor:
    """Closest point of a solid primitive to one point x (3,), primitive frame."""
    if kind == "box":
        h = torch.tensor(size, dtype=x.dtype) / 2
        return torch.maximum(torch.minimum(x, h), -h)
    if kind == "sphere":
        r = size[0]
        return x * (r / x.norm()) if x.norm() > r else x
    r, L = size
    a = torch.zeros(3, dtype=x.dtype)
    a[2] = x[2].clamp(-L / 2, L / 2)
    if kind == "cylinder":
        xy = x[:2] * (r / x[:2].norm()) if x[:2].norm() > r else x[:2]
        return torch.cat([xy, a[2:]])
    d = x - a  # capsule
    return a + d * (r / d.norm()) if d.norm() > r else x


def _reference_penetration(hand, obj, g1: torch.Tensor, k: int = 2, steps: int = 10, vs: float = 0.003):
    """(depth, volume) of one grasp (1, 9 + dof): primitive by primitive, seed by seed."""
    probe = penetration_probe(hand)
    grid = _coarse_sdf(obj, 40)
    coarse = obj.sdf if grid is None else grid
    band = 2 * vs + (0.0 if grid is None else 2 * float(grid.step.max()))
    T_link = hand.link_pose_tensor(g1.to(hand.dtype)).double()[0]
    depth, volume = 0.0, 0.0
    for prim in probe.prims:
        T = T_link[prim.link] @ prim.T.double()
        R, t = T[:3, :3], T[:3, 3]
        if not float(obj.sdf((R @ prim.centre.double() + t)[None].float())) < prim.radius + 1e-4:
            continue  # its bounding sphere is clear of the object
        s = coarse((prim.local.double() @ R.T + t).float()).double()
        volume += float((prim.weight.double() * (s < 0)).sum())
        if grid is None:
            depth = max(depth, float((-s).max()))
        for j in torch.topk(-s, min(k, len(s))).indices:
            if prim.kind == "mesh" or not s[j] < band:
                continue
            for support in (False, True):  # a gradient chain and a support-point chain from each seed
                x, step = prim.local[j].double(), vs
                for _ in range(steps):
                    sv, n = _sdf_and_normal(obj, (R @ x + t)[None].float())
                    depth = max(depth, -float(sv))
                    x = _project(prim.kind, prim.size, x - (1.0 if support else step) * (R.T @ n[0].double()))
                    step *= 0.7
                depth = max(depth, -float(obj.sdf((R @ x + t)[None].float())))
    return depth, volume


def _reference(hand, obj, g: np.ndarray, cfg: PhysicsTestConfig) -> dict[str, np.ndarray]:
    """prepare's fields, one grasp at a time, with the object's SDF on every surface point (no bounding-box cut)."""
    out: dict[str, list] = {k: [] for k in ("root7", "q_init", "q_target", "penetration", "penetration_volume")}
    lim = hand.joint_limits.float()
    for row in g:
        g1 = torch.tensor(row[None], requires_grad=True)
        sdf = obj.sdf(hand.surface_points(g1))
        energy = (sdf * (sdf < cfg.squeeze_distance)).sum()
        (grad,) = torch.autograd.grad(energy, g1)
        gq, q = grad[0, 9:], g1[0, 9:].detach()
        qt = torch.minimum(torch.maximum(q - cfg.squeeze * torch.sign(gq) * (gq.abs() > 1e-9), lim[:, 0]), lim[:, 1])
        T = hand.root_pose(g1.detach())[0].double()
        depth, volume = _reference_penetration(hand, obj, g1.detach())
        out["root7"].append(np.r_[T[:3, 3].numpy(), matrix_to_quat_wxyz(T[:3, :3]).numpy()])
        out["q_init"].append(q.double().numpy())
        out["q_target"].append(qt.double().numpy())
        out["penetration"].append(max(float(torch.clamp(-sdf.detach(), min=0).max()), depth))
        out["penetration_volume"].append(volume)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("oid", ["box_000", "mug_000"])
def test_prepare_equals_the_per_grasp_reference(scene, oid):
    hand, objs = scene
    obj, g = objs[oid]
    got = prepare(hand, obj, g, CFG, chunk=3)  # chunks of 3: a partial last chunk too
    want = _reference(hand, obj, g, CFG)
    assert got.valid.all()
    assert (want["penetration"] > 0.002).sum() >= 2 and (want["penetration_volume"] > 0).sum() >= 2  # not all clear
    for k, v in want.items():
        np.testing.assert_allclose(getattr(got, k), v, rtol=1e-6, atol=1e-7, err_msg=k)


def test_prepare_keeps_bad_rows_and_does_not_depend_on_the_chunk(scene):
    hand, objs = scene
    obj, g = objs["box_000"]
    g = g.copy()
    g[1, 4] = math.nan
    g[2, 3:9] = 0.0
    a, b = prepare(hand, obj, g, CFG, chunk=2), prepare(hand, obj, g, CFG)
    assert a.valid.tolist() == [True, False, False, True, True, True]
    assert a.detail[1] == "non-finite grasp parameters" and a.detail[2].startswith("degenerate rotation")
    for k in ("root7", "q_init", "q_target", "penetration", "penetration_volume"):
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k


def _exact_candidates_off_the_cpu(obj) -> None:
    """Off the CPU a mesh SDF searches a subsample for candidate faces (g2g/objects/sdf.py: fast, and at rare points
    not the CPU's answer); searching all samples with the CPU's k makes it the CPU's search, so what remains to
    compare is prepare's own handling of the device."""
    m = obj.mesh_sdf
    m.gpu_num, m.gpu_k = len(m._samples), m.k


@pytest.mark.parametrize("oid", ["box_000", "mug_000"])
def test_prepare_on_a_second_device_equals_the_cpu(scene, oid):
    hand, objs = scene
    obj, g = objs[oid]
    if obj.sdf_kind == "mesh":
        _exact_candidates_off_the_cpu(obj)
    want = prepare(hand, obj, g, CFG)
    with SimulatedDevice():
        got = prepare(hand, obj, g, CFG, device="meta")
    assert hand.device.type == "cpu"  # the caller's hand was not moved
    for k in ("root7", "q_init", "q_target", "penetration", "penetration_volume"):
        v = getattr(got, k)
        assert isinstance(v, np.ndarray)
        if obj.sdf_kind == "analytic":
            assert np.array_equal(v, getattr(want, k)), k
        else:
            np.testing.assert_allclose(v, getattr(want, k), rtol=1e-6, atol=1e-7, err_msg=k)


def test_the_warp_engine_prepares_on_warps_gpu(monkeypatch):
    from g2g.physics.mujoco_warp_engine import MujocoWarpConfig, prepare_device

    gpu, cpu = SimpleNamespace(is_cuda=True, ordinal=1), SimpleNamespace(is_cuda=False, ordinal=-1)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert prepare_device(MujocoWarpConfig(), gpu) == "cuda:1"
    assert prepare_device(MujocoWarpConfig(), cpu) == "cpu"
    assert prepare_device(MujocoWarpConfig(prepare_device="cpu"), gpu) == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert prepare_device(MujocoWarpConfig(), gpu) == "cpu"  # a torch without CUDA prepares on the CPU
    with pytest.raises(ValueError, match="'prepare_device' must be \"auto\" or a torch device"):
        MujocoWarpConfig(prepare_device="gpu0")


def test_judge_batched_prepares_on_the_given_device(monkeypatch, tmp_path):
    """The seam the warp engine uses: judge_batched(prepare_device=...) hands the device to runner.prepare."""
    pytest.importorskip("mujoco")
    from g2g.physics import runner
    from g2g.physics.mujoco_batch import CpuWorlds, judge_batched
    from test_physics import Cylinder, TinyHand
    from test_physics_hand_frame import GRASPS

    seen, real = [], runner.prepare

    def spy(*args, device=None, **kwargs):
        seen.append(device)
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, "prepare", spy)
    cfg = dataclasses.replace(CFG, settle_steps=40, push_steps=20)
    recs = judge_batched(TinyHand(tmp_path), Cylinder(tmp_path), GRASPS[:1], cfg, lambda sc, n: CpuWorlds(sc, n, cfg), 2,
                         prepare_device="cuda:3")
    assert seen == ["cuda:3"] and len(recs) == 1
