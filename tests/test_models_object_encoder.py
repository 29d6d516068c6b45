"""Object encoder: FPS and kNN against direct computations, token shapes, autoencoder pretraining learns."""

from __future__ import annotations

import math

import pytest
import torch

from g2g.models.layers import chamfer, farthest_point_sampling, knn
from g2g.models.object_encoder import ObjectAutoencoder, ObjectEncoder, ObjectEncoderConfig

TINY = ObjectEncoderConfig(num_tokens=16, neighbours=8, global_dim=16, local_dim=8, group_hidden=[16], global_hidden=[32],
                           decoder_hidden=[64], points_per_token=8, coarse_points=32)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def shapes(n: int = 128, seed: int = 0) -> torch.Tensor:
    """(4, n, 3) surface samples (metres) of a sphere, a box, a cylinder and an ellipsoid."""
    gen = torch.Generator().manual_seed(seed)
    u = torch.randn(n, 3, generator=gen)
    sphere = 0.04 * u / u.norm(dim=1, keepdim=True)
    ellipsoid = sphere * torch.tensor([1.8, 1.0, 0.6])
    face = torch.randint(0, 6, (n,), generator=gen)
    box = torch.rand(n, 3, generator=gen) * 2 - 1
    box[torch.arange(n), face % 3] = torch.where(face < 3, 1.0, -1.0)
    box = box * torch.tensor([0.05, 0.03, 0.02])
    a = torch.rand(n, generator=gen) * 2 * math.pi
    cyl = torch.stack([0.02 * a.cos(), 0.02 * a.sin(), (torch.rand(n, generator=gen) - 0.5) * 0.12], dim=1)
    return torch.stack([sphere, box, cyl, ellipsoid])


def _fps_reference(p: torch.Tensor, k: int) -> list[int]:
    start = int(((p - p.mean(0)) ** 2).sum(1).argmax())
    chosen = [start]
    for _ in range(k - 1):
        d = torch.stack([((p - p[c]) ** 2).sum(1) for c in chosen]).min(0).values
        chosen.append(int(d.argmax()))
    return chosen


def test_fps_and_knn_match_direct_computation() -> None:
    pts = shapes(64)
    idx = farthest_point_sampling(pts, 10)
    for b in range(pts.shape[0]):
        assert idx[b].tolist() == _fps_reference(pts[b], 10)
        assert len(set(idx[b].tolist())) == 10
    nb = knn(pts[:, :5], pts, 4)
    for b in range(pts.shape[0]):
        for m in range(5):
            d = ((pts[b] - pts[b, m]) ** 2).sum(1)
            assert torch.allclose(d[nb[b, m]], d.sort().values[:4], atol=1e-9)  # the 4 smallest distances, in order
            assert nb[b, m, 0] == m  # a point is its own nearest neighbour


def test_chamfer_matches_direct_computation() -> None:
    a, b = shapes(20)[:2], shapes(30, seed=1)[:2]
    ref = torch.stack([
        min_sq(a[i], b[i]).mean() + min_sq(b[i], a[i]).mean() for i in range(2)
    ])
    assert torch.allclose(chamfer(a, b), ref, rtol=1e-4, atol=1e-9)


def min_sq(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return torch.stack([((y - p) ** 2).sum(1).min() for p in x])


def test_tokens_shapes_and_centres() -> None:
    pts = shapes(64)
    enc = ObjectEncoder(TINY)
    tok = enc(pts)
    assert tok.global_.shape == (4, 16) and tok.centres.shape == (4, 16, 3) and tok.local.shape == (4, 16, 8)
    assert tok.local_tokens().shape == (4, 16, enc.local_token_dim) == (4, 16, 11)
    # centres are object points, in metres
    idx = farthest_point_sampling(pts, 16)
    assert torch.allclose(tok.centres, torch.gather(pts, 1, idx[..., None].expand(-1, -1, 3)), atol=1e-6)
    # more tokens than points: M falls back to N
    assert enc(pts[:, :10]).centres.shape == (4, 10, 3)


def test_autoencoder_pretraining_learns() -> None:
    torch.manual_seed(0)
    pts = shapes(128)
    ae = ObjectAutoencoder(TINY)
    with torch.no_grad():
        before = ae.loss(pts)[1]
    opt = torch.optim.Adam(ae.parameters(), lr=3e-3)
    for step in range(300):
        loss, m = ae.loss(shapes(128, seed=step % 4))  # fresh surface samples of the same four objects
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        after = ae.loss(pts)[1]
    assert after["loss"] < 0.25 * before["loss"], (before, after)
    assert after["fine"] < before["fine"], (before, after)  # local tokens' offsets fit the surface better than their centres
    assert after["coarse"] < 0.5 * before["coarse"], (before, after)  # the global token alone encodes the shape
    fine, coarse = ae.reconstruct(pts)
    assert fine.shape == (4, 16 * 8, 3) and coarse.shape == (4, 32, 3)
