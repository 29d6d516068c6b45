"""HandModel as an nn.Module: buffers move with a parent network, the chain moves along, cpu_copy is independent."""

from __future__ import annotations

import pickle

import pytest
import torch

import g2g.hands as H


@pytest.fixture(scope="module")
def allegro() -> H.HandModel:
    return H.load_hand("allegro", dtype=torch.float64)


def _grasps(hand: H.HandModel, n: int = 3) -> torch.Tensor:
    q = hand.random_joints(n, torch.Generator().manual_seed(0))
    g = hand.canonical_g(q).clone()
    g[:, :3] = torch.tensor([0.01, -0.02, 0.03], dtype=g.dtype)
    return g


def test_tensors_are_non_persistent_buffers(allegro: H.HandModel) -> None:
    names = dict(allegro.named_buffers())
    for n in ("joint_limits", "_sp_local", "_mv_local", "mesh_faces", "surface_point_link"):
        assert n in names
    assert allegro.state_dict() == {}  # rebuilt from the spec, never saved
    assert list(allegro.parameters()) == []


def test_parent_module_moves_hand_and_chain(allegro: H.HandModel) -> None:
    hand = allegro.cpu_copy(torch.float32)
    g = _grasps(allegro)
    ref = allegro.mesh_vertices(g)

    class Net(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.hand = hand
            self.lin = torch.nn.Linear(2, 2)

    net = Net()
    assert hand.mesh_vertices(g).dtype == torch.float32
    net.double()  # goes through _apply, not HandModel.to
    assert hand.dtype == torch.float64 and hand.joint_limits.dtype == torch.float64
    assert hand.chain.forward_kinematics_tensor(g[:, 9:]).dtype == torch.float64  # the chain moved too
    out = hand.mesh_vertices(g)
    assert out.dtype == torch.float64
    assert torch.allclose(out, ref, atol=1e-5)
    assert net.to(torch.float32) is net and hand.dtype == torch.float32
    assert hand.mesh_faces.dtype == torch.long  # index buffers keep their dtype


def test_to_returns_self_and_accepts_nn_module_forms(allegro: H.HandModel) -> None:
    hand = allegro.cpu_copy()
    assert hand.to("cpu", torch.float32) is hand and hand.dtype == torch.float32
    assert hand.to(torch.float64) is hand and hand.dtype == torch.float64
    assert hand.to(device="cpu") is hand and hand.device == torch.device("cpu")
    with pytest.raises(TypeError, match="floating point"):
        hand.to(dtype=torch.int64)


def test_cpu_copy_is_independent(allegro: H.HandModel) -> None:
    copy32 = allegro.cpu_copy(torch.float32)
    assert copy32 is not allegro and copy32.dtype == torch.float32
    assert allegro.dtype == torch.float64  # the original did not move
    g = _grasps(allegro)
    assert torch.allclose(copy32.surface_points(g).double(), allegro.surface_points(g), atol=1e-5)
    assert copy32._sp_local.data_ptr() != allegro._sp_local.data_ptr()


def test_pickles_for_worker_processes(allegro: H.HandModel) -> None:
    again = pickle.loads(pickle.dumps(allegro.cpu_copy()))
    g = _grasps(allegro)
    assert torch.equal(again.keypoints(g), allegro.keypoints(g))
