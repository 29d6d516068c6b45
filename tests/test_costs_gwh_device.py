"""The gwh training cost's matrix path reads nothing back to the host (so it runs sync-free on CUDA).

'meta' tensors have no data: any host read (bool(t), t.item(), nonzero, boolean indexing) raises on
them, so running the matrix on meta descriptors proves the path is queued kernels only.
"""

import itertools

import numpy as np
import pytest
import torch

from g2g import registry
from g2g.config import from_dict
from g2g.costs import GraspBatch
from g2g.costs.base import normalise_matrix
from g2g.grasp.hull import build_hull, empty_hull


def build(name, **fields):
    entry = registry.get("cost", name)
    cfg = from_dict(entry.config_cls, fields)
    cfg.name = name
    return registry.build("cost", cfg)


def box_hull(lo, hi):
    return build_hull(np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64))


@pytest.mark.parametrize("normalise", ["none", "max", "mean"])
def test_gwh_matrix_has_no_host_reads(normalise: str) -> None:
    cost = build("gwh", num_samples=4000, normalise=normalise)
    hulls = [box_hull([-0.5, 0, 0], [0.5, 1, 1]), box_hull([0, 0, 0], [1, 1, 1]), empty_hull(3, "none")]
    d = cost.descriptor(GraspBatch(hulls=hulls))
    ref = cost.matrix(d, d)
    meta = {k: v.to("meta") for k, v in d.items()}
    out = cost.matrix(meta, meta)  # raises if anything is read on the host
    assert out.device.type == "meta" and out.shape == ref.shape == (3, 3)
    raw = cost.pairwise(d, d)
    assert raw[2].eq(1).all() and raw[:, 2].eq(1).all()  # the degenerate hull: cost 1
    assert raw[0, 1].item() == pytest.approx(1 - 1 / 3, abs=0.02)  # boxes overlapping by half: IoU 1/3
    assert torch.allclose(ref, normalise_matrix(raw, normalise))


def test_normalise_matrix_without_branches_matches_masked_reductions() -> None:
    M = torch.tensor([[1.0, 4.0], [float("inf"), 2.0]])
    assert torch.equal(normalise_matrix(M, "max"), M / 4.0)
    assert torch.allclose(normalise_matrix(M, "mean"), M / (7.0 / 3))
    Z = torch.zeros(2, 2)
    assert torch.equal(normalise_matrix(Z, "max"), Z)  # all-zero: unchanged
    N = torch.full((2, 2), float("nan"))
    assert normalise_matrix(N, "mean").isnan().all()  # nothing finite: unchanged
    assert torch.equal(normalise_matrix(M, "none"), M)
