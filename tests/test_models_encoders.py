"""Hand point-cloud encoders (pvcnn, pointnet): voxel ops against direct computations, sizes, invariances."""

from __future__ import annotations

import pytest
import torch

from g2g import registry
from g2g.models.pointnet import PointNetConfig, PointNetEncoder
from g2g.models.pvcnn import PVCNNConfig, PVCNNEncoder, devoxelize, normalised_voxel_coords, voxelize

TINY = PVCNNConfig(channels=[8, 8, 16], layers=[1, 2, 1], resolutions=[8, 4, 4], point_mlp=32, head=[16, 8])


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_paper_size_feature_is_1472() -> None:
    enc = PVCNNEncoder(PVCNNConfig())
    assert enc.out_dim == 64 + 1024 + 256 + 128 == 1472
    assert [len(b) for b in enc.blocks] == [1, 2, 1]
    assert [b[0].resolution for b in enc.blocks] == [32, 16, 16]


def test_voxelize_is_a_scatter_mean() -> None:
    gen = torch.Generator().manual_seed(0)
    B, C, N, r = 2, 3, 50, 4
    feats = torch.randn(B, C, N, generator=gen)
    gc = torch.rand(B, 3, N, generator=gen) * (r - 1)
    grid = voxelize(feats, gc, r)
    v = gc.round().long()
    ref = torch.zeros(B, C, r, r, r)
    cnt = torch.zeros(B, r, r, r)
    for b in range(B):
        for n in range(N):
            x, y, z = v[b, :, n].tolist()
            ref[b, :, x, y, z] += feats[b, :, n]
            cnt[b, x, y, z] += 1
    ref = ref / cnt.clamp_min(1)[:, None]
    assert torch.allclose(grid, ref, atol=1e-6)


def test_devoxelize_is_trilinear() -> None:
    """Trilinear interpolation reproduces a linear field exactly, and grid values at voxel centres."""
    r = 5
    i = torch.arange(r, dtype=torch.float32)
    field = (1.0 * i[:, None, None] + 10.0 * i[None, :, None] + 100.0 * i[None, None, :])[None, None].repeat(2, 1, 1, 1, 1)
    gc = torch.rand(2, 3, 40, generator=torch.Generator().manual_seed(1)) * (r - 1)
    out = devoxelize(field, gc)[:, 0]
    assert torch.allclose(out, gc[:, 0] + 10 * gc[:, 1] + 100 * gc[:, 2], atol=1e-3)
    rand = torch.randn(1, 2, r, r, r, generator=torch.Generator().manual_seed(2))
    centres = torch.tensor([[[0.0, 4.0, 2.0], [3.0, 1.0, 4.0], [2.0, 2.0, 0.0]]])  # (1, 3, 3): columns are points
    got = devoxelize(rand, centres)
    for n in range(3):
        x, y, z = centres[0, :, n].long().tolist()
        assert torch.allclose(got[0, :, n], rand[0, :, x, y, z], atol=1e-5)


def test_normalised_coords_fill_the_grid() -> None:
    pts = torch.randn(3, 3, 100) * 0.05 + 0.2
    gc = normalised_voxel_coords(pts, 16)
    assert gc.min() >= 0 and gc.max() <= 15
    assert (gc.amax(dim=(1, 2)) > 10).all()  # the cloud is spread over the grid, not squeezed in a corner


def test_encoders_shapes_permutation_invariance_and_gradients() -> None:
    gen = torch.Generator().manual_seed(0)
    pts = torch.randn(3, 64, 3, generator=gen) * 0.1
    perm = torch.randperm(64, generator=gen)
    for enc in (PVCNNEncoder(TINY), PointNetEncoder(PointNetConfig(channels=[16, 32]))):
        out = enc(pts)
        assert out.shape == (3, enc.out_dim)
        out.square().sum().backward()
        no_grad = [n for n, p in enc.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
        assert not no_grad, no_grad
        enc.eval()
        with torch.no_grad():
            assert torch.allclose(enc(pts), enc(pts[:, perm]), atol=1e-5)
            # the encoding depends on where the hand is (absolute coordinates are features)
            assert not torch.allclose(enc(pts), enc(pts + 0.05), atol=1e-4)
    assert PVCNNEncoder(TINY).out_dim == 8 + 32 + 16 + 8


def test_registered_as_point_encoders() -> None:
    assert {"pvcnn", "pointnet"} <= set(registry.names("point_encoder"))
    enc = registry.build("point_encoder", PointNetConfig(name="pointnet", channels=[8, 12]))
    assert enc.out_dim == 12
