"""The adaptive 6-D IoU (g2g.grasp.iou6) against exact volumes and against the fixed-sample estimator."""

import itertools
import math

import numpy as np
import torch

from g2g.bench.hull_iou import perturbed_pair
from g2g.grasp.hull import build_hull, empty_hull
from g2g.grasp.iou import iou_uniform
from g2g.grasp.iou6 import HullSampler, IoU6Config, _Tester, iou6, paired_iou6


def box(lo, hi):
    return build_hull(np.array(list(itertools.product(*zip(lo, hi))), dtype=float))


def simplex(dim, scale=1.0, shift=0.0):
    return build_hull(np.vstack([np.zeros(dim), np.eye(dim)]) * scale + shift)


def test_exact_6d_boxes_and_simplices():
    a = box([0] * 6, [1] * 6)
    b = box([0.5] + [0.1] * 5, [1.5] + [1.1] * 5)
    inter = 0.5 * 0.9**5
    exact = inter / (2 - inter)
    est = iou6(a, b, IoU6Config(target_stderr=0.002), seed=0)
    assert est.stderr <= 0.002 and abs(est.iou - exact) < 4 * est.stderr
    # a corner simplex inside the box: all its samples are in the box, IoU = 1/720 (to the weight of the box side)
    est = iou6(a, simplex(6), seed=0)
    assert math.isclose(est.iou, 1 / 720, rel_tol=1e-4) and est.frac_b_in_a == 1.0
    # the box contains the simplex: no facet of the box cuts it, so its samples need no test at all
    assert _Tester(HullSampler(simplex(6, 0.5, 0.1)), a, IoU6Config()).num_facets == 0
    est = iou6(simplex(6), simplex(6, 0.8), seed=0)
    assert abs(est.iou - 0.8**6) < 4 * est.stderr + 1e-9
    # disjoint and identical
    assert iou6(a, box([2] * 6, [3] * 6)).iou == 0.0
    assert math.isclose(iou6(a, a).iou, 1.0)


def test_stderr_is_calibrated():
    a = box([0] * 6, [1] * 6)
    b = box([0.5] + [0.1] * 5, [1.5] + [1.1] * 5)
    inter = 0.5 * 0.9**5
    exact = inter / (2 - inter)
    ests = paired_iou6([a] * 12, [b] * 12, IoU6Config(target_stderr=0.005), seed=0)
    vals = np.array([e.iou for e in ests])
    se = np.mean([e.stderr for e in ests])
    assert se <= 0.005
    z = (vals - exact) / se
    assert abs(z.mean()) < 3 / math.sqrt(len(z)) + 0.3  # unbiased (sequential stopping included)
    assert 0.5 < vals.std(ddof=1) / se < 1.6


def test_float32_verdicts_equal_float64_and_paths_agree():
    a, b = perturbed_pair(3, k=12, jitter=0.01)
    sa = HullSampler(a)
    gen = torch.Generator().manual_seed(0)
    x = sa.sample(8000, gen)
    # add points within 1e-9 of B's facets (where float32 alone would misjudge)
    A, bb = torch.as_tensor(b.A), torch.as_tensor(b.b)
    on = x[:2000] - ((x[:2000] @ A[0] - bb[0]) - torch.linspace(-1e-9, 1e-9, 2000, dtype=torch.float64))[:, None] * A[0]
    x = torch.cat([x, on])
    truth = int(((x @ A.T - bb).amax(1) <= 0).sum())
    for compact in ("yes", "no"):
        t = _Tester(sa, b, IoU6Config(compact=compact, facet_chunk=16, point_chunk=4096))
        assert t.count(x) == truth, compact
    assert 0 < truth < len(x)


def test_agrees_with_fixed_sample_estimator_on_gwh_pairs():
    """Fixed synthetic 6-D grasp-wrench hulls (12 contacts, 1-2k facets) at low, middle and high IoU."""
    for seed, jitter in [(11, None), (12, 0.02), (13, 0.004)]:
        a, b = perturbed_pair(seed, k=12, jitter=jitter)
        assert not (a.degenerate or b.degenerate)
        old = iou_uniform(a, b, num_samples=20000, seed=seed)
        new = iou6(a, b, IoU6Config(target_stderr=0.002), seed=seed + 100)
        assert new.stderr <= 0.002 + 1e-12
        assert abs(new.iou - old.iou) < 4 * math.hypot(new.stderr, old.stderr) + 1e-9, (jitter, new, old)


def test_degenerate_and_metric_default():
    from g2g.eval.metrics import GWHIoU6DConfig

    a = box([0] * 6, [1] * 6)
    e = iou6(a, empty_hull(6, "flat"))
    assert e.degenerate and e.iou == 0.0 and "flat" in e.reason
    assert GWHIoU6DConfig().method == "adaptive"
