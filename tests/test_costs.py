"""Built-in OT costs against brute-force double loops; descriptors, padding and validity."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch

from g2g import registry
from g2g.config import make_component_config
from g2g.costs import GraspBatch, concat_descriptors, index_descriptor
from g2g.geometry import matrix_to_rot6d, random_rotations


def build(name: str, **fields):
    cfg = make_component_config("cost", name)
    for k, v in fields.items():
        setattr(cfg, k, v)
    return registry.build("cost", cfg)


def random_g(n: int, dof: int = 4, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(n, generator=gen)
    t = 0.1 * torch.randn(n, 3, generator=gen)
    q = torch.rand(n, dof, generator=gen)
    return torch.cat([t, matrix_to_rot6d(R), q], -1)


def test_all_builtins_registered() -> None:
    assert {"pose", "contact", "gwh", "jacobian", "euclidean"} <= set(registry.names("cost"))


# ----------------------------------------------------------------------------- pose


def test_pose_cost_matches_loop() -> None:
    gs, gt = random_g(5, seed=1), random_g(7, seed=2)
    cost = build("pose", translation_weight=2.0, rotation_weight=0.5)
    M = cost.matrix(cost.descriptor(GraspBatch(g=gs)), cost.descriptor(GraspBatch(g=gt)))
    from g2g.geometry import rot6d_to_matrix

    ref = np.zeros((5, 7))
    for i in range(5):
        for j in range(7):
            hs, ht = gs[i, :3].numpy(), gt[j, :3].numpy()
            Rs, Rt = rot6d_to_matrix(gs[i, 3:9]).numpy(), rot6d_to_matrix(gt[j, 3:9]).numpy()
            ref[i, j] = 2.0 * np.sum((hs - ht) ** 2) + 0.5 * np.sum((Rs - Rt) ** 2)
    assert M.shape == (5, 7)
    np.testing.assert_allclose(M.numpy(), ref, rtol=1e-5, atol=1e-6)


def test_pose_rotation_term_is_chordal() -> None:
    # ||R1 - R2||_F^2 = 4 (1 - cos angle) for rotations; check one 90 degree turn about z
    g1 = torch.tensor([[0, 0, 0, 1, 0, 0, 0, 1, 0.0]])
    g2 = torch.tensor([[0, 0, 0, 0, 1, 0, -1, 0, 0.0]])
    cost = build("pose")
    M = cost.matrix(cost.descriptor(GraspBatch(g=g1)), cost.descriptor(GraspBatch(g=g2)))
    assert M.item() == pytest.approx(4.0, abs=1e-5)


# ----------------------------------------------------------------------------- euclidean


@pytest.mark.parametrize("features", ["latent", "g", "pose9", "auto"])
def test_euclidean_cost_matches_loop(features: str) -> None:
    gen = torch.Generator().manual_seed(3)
    zs, zt = torch.randn(4, 16, generator=gen) * 5 + 30, torch.randn(6, 16, generator=gen) * 5 + 30
    gs, gt = random_g(4, seed=4), random_g(6, seed=5)
    cost = build("euclidean", features=features)
    ds = cost.descriptor(GraspBatch(g=gs, latent=zs))
    dt = cost.descriptor(GraspBatch(g=gt, latent=zt))
    M = cost.matrix(ds, dt)
    xs = {"latent": zs, "auto": zs, "g": gs, "pose9": gs[:, :9]}[features].double().numpy()
    xt = {"latent": zt, "auto": zt, "g": gt, "pose9": gt[:, :9]}[features].double().numpy()
    ref = np.array([[np.sum((xs[i] - xt[j]) ** 2) for j in range(6)] for i in range(4)])
    np.testing.assert_allclose(M.double().numpy(), ref, rtol=1e-4, atol=1e-4)


def test_euclidean_auto_uses_g_without_latent() -> None:
    g = random_g(3)
    d = build("euclidean").descriptor(GraspBatch(g=g))
    assert torch.equal(d["x"], g)


# ----------------------------------------------------------------------------- jacobian


@pytest.mark.parametrize("scale", ["none", "batch_max", "fixed"])
@pytest.mark.parametrize("normalise", ["none", "max", "mean"])
def test_jacobian_cost_matches_loop(scale: str, normalise: str) -> None:
    gen = torch.Generator().manual_seed(6)
    ms, mt = torch.rand(5, 6, generator=gen) * torch.tensor([1, 1, 1, 10, 10, 10.0]), torch.rand(4, 6, generator=gen)
    comps = [0, 1, 2] if scale == "fixed" else [0, 1, 2, 3, 4, 5]
    fixed = [0.5, 2.0, 4.0]
    cost = build("jacobian", components=comps, descriptor_scale=scale, fixed_scale=fixed, normalise=normalise)
    M = cost.matrix(cost.descriptor(GraspBatch(manipulability=ms)), cost.descriptor(GraspBatch(manipulability=mt)))
    a, b = ms.double().numpy()[:, comps], mt.double().numpy()[:, comps]
    if scale == "batch_max":
        s = np.abs(np.concatenate([a, b])).max(0)
        a, b = a / s, b / s
    elif scale == "fixed":
        a, b = a / np.array(fixed), b / np.array(fixed)
    ref = np.zeros((5, 4))
    for i in range(5):
        for j in range(4):
            ref[i, j] = sum((a[i, k] - b[j, k]) ** 2 for k in range(len(comps)))
    if normalise == "max":
        ref /= ref.max()
    elif normalise == "mean":
        ref /= ref.mean()
    np.testing.assert_allclose(M.double().numpy(), ref, rtol=1e-4, atol=1e-6)


def test_jacobian_fit_scale() -> None:
    cost = build("jacobian")
    d1 = {"m": torch.tensor([[1.0, 2, 3, 4, 5, 6]])}
    d2 = {"m": torch.tensor([[-7.0, 0, 0, 0, 0, 0.5]])}
    assert cost.fit_scale([d1, d2]) == [7.0, 2.0, 3.0, 4.0, 5.0, 6.0]


# ----------------------------------------------------------------------------- contact


def chamfer_loop(A: np.ndarray, B: np.ndarray) -> float:
    s = 0.0
    for x in A:
        s += min(float(np.sum((x - y) ** 2)) for y in B)
    for y in B:
        s += min(float(np.sum((y - x) ** 2)) for x in A)
    return s


def sets(n: int, seed: int, sizes: list[int]) -> list[torch.Tensor]:
    rng = np.random.default_rng(seed)
    out = []
    for k in sizes[:n]:
        p = rng.normal(size=(k, 3))
        p = 0.05 * p / np.linalg.norm(p, axis=1, keepdims=True)  # on a 5 cm sphere
        out.append(torch.tensor(p, dtype=torch.float32))
    return out


@pytest.mark.parametrize("reduction", ["sum", "mean"])
def test_contact_cost_matches_loop(reduction: str) -> None:
    K = 8
    src = sets(4, 0, [20, 8, 3, 11])  # more, equal, fewer than K
    tgt = sets(3, 1, [9, 30, 5])
    cost = build("contact", num_points=K, reduction=reduction, chunk_mib=1)
    ds = cost.descriptor(GraspBatch(contact_points=src))
    dt = cost.descriptor(GraspBatch(contact_points=tgt))
    assert ds["points"].shape == (4, K, 3) and bool(ds["valid"].all())
    assert ds["count"].tolist() == [20, 8, 3, 11]
    M = cost.matrix(ds, dt)
    P, Q = ds["points"].double().numpy(), dt["points"].double().numpy()
    f = 1.0 / K if reduction == "mean" else 1.0
    ref = np.array([[f * chamfer_loop(P[i], Q[j]) for j in range(3)] for i in range(4)])
    np.testing.assert_allclose(M.double().numpy(), ref, rtol=1e-4, atol=1e-8)
    # resampled sets keep every contact when there are fewer than K, and only real contacts otherwise
    small = {tuple(np.round(r, 6)) for r in P[2]}
    assert small == {tuple(np.round(r, 6)) for r in src[2].double().numpy()}
    for i in range(4):
        orig = {tuple(np.round(r, 6)) for r in src[i].double().numpy()}
        assert {tuple(np.round(r, 6)) for r in P[i]} <= orig


def test_contact_chamfer_of_identical_sets_is_zero() -> None:
    s = sets(2, 2, [200, 200])
    cost = build("contact")
    d = cost.descriptor(GraspBatch(contact_points=s))
    M = cost.matrix(d, d)
    assert torch.allclose(M.diagonal(), torch.zeros(2), atol=1e-7)
    assert (M[0, 1] > 1e-4).item()


def test_contact_empty_grasp_gets_flagged_large_cost() -> None:
    src = sets(2, 3, [10, 10]) + [torch.zeros(0, 3)]
    cost = build("contact", num_points=16, empty_cost_factor=2.0)
    d = cost.descriptor(GraspBatch(contact_points=src))
    assert d["valid"].tolist() == [True, True, False]
    M = cost.matrix(d, d)
    good = M[:2, :2]
    assert torch.allclose(M[2], torch.full((3,), 2.0 * good.max().item()))
    assert torch.allclose(M[:, 2], torch.full((3,), 2.0 * good.max().item()))


def test_contact_padded_input_with_mask() -> None:
    s = sets(2, 4, [6, 6])
    padded = torch.stack([torch.cat([s[0], torch.zeros(4, 3)]), torch.cat([s[1][:3], torch.zeros(7, 3)])])
    mask = torch.tensor([[1] * 6 + [0] * 4, [1] * 3 + [0] * 7], dtype=torch.bool)
    d = build("contact", num_points=6).descriptor(GraspBatch(contact_points=padded, contact_mask=mask))
    assert d["count"].tolist() == [6, 3]
    assert not (d["points"].abs().sum(-1) == 0).any()  # padding rows never enter


class _SphereObject:
    """A 5 cm sphere: surface_samples like g2g.objects.GraspObject."""

    size = 0.1

    def surface_samples(self, n: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        p = rng.normal(size=(n, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
        return (0.05 * p).astype(np.float32), p.astype(np.float32)


class _PointHand:
    """A 'hand' whose surface is a few points around g[:, :3] (enough for contact detection)."""

    def surface_points(self, g: torch.Tensor) -> torch.Tensor:
        offs = torch.tensor([[0, 0, 0], [0.004, 0, 0], [0, 0.004, 0]], dtype=g.dtype)
        return g[:, None, :3] + offs[None]


def test_contacts_found_from_hand_and_object() -> None:
    # grasp 0 touches the sphere at +x, grasp 1 floats 15 cm away from it
    g = torch.zeros(2, 13)
    g[0, :3] = torch.tensor([0.052, 0, 0])
    g[1, :3] = torch.tensor([0.2, 0, 0])
    batch = GraspBatch(hand=_PointHand(), obj=_SphereObject(), g=g)
    cost = build("contact", num_points=16, num_object_points=20000)
    d = cost.descriptor(batch)
    assert d["valid"].tolist() == [True, False]
    assert d["count"][0] > 0 and "df" in d
    pts = d["points"][0]
    # every contact is an object point within 5 mm of a hand point
    hand = _PointHand().surface_points(g[:1])[0]
    assert (torch.cdist(pts, hand).amin(1) <= 0.005 + 1e-6).all()
    assert torch.allclose(pts.norm(dim=-1), torch.full((16,), 0.05), atol=1e-5)


def sphere_contacts(n: int, seed: int, P: int = 3000):
    """A GraspContacts of n grasps whose contact maps are random patches of P sphere samples."""
    from g2g.grasp.contacts import GraspContacts

    op, on = _SphereObject().surface_samples(P, seed=123)
    op, on = torch.tensor(op), torch.tensor(on)
    rng = np.random.default_rng(seed)
    cmap = torch.zeros(n, P, dtype=torch.bool)
    for b in range(n):
        for _ in range(rng.integers(1, 4)):
            c = op[rng.integers(P)]
            cmap[b] |= (op - c).norm(dim=-1) < rng.uniform(0.005, 0.02)
    z = torch.zeros(n, 1)
    return GraspContacts(hand_points=z[..., None].expand(n, 1, 3), mask=z.bool(), normals=z[..., None].expand(n, 1, 3),
                         point_index=z.long(), link_index=z.long(), object_points=op, object_normals=on,
                         contact_map=cmap, anchors=z[..., None].expand(n, 1, 3), anchor_valid=z.bool())


@pytest.mark.parametrize("reduction", ["sum", "mean"])
def test_contact_sample_path_equals_dense_and_loop(reduction: str) -> None:
    cs, ct = sphere_contacts(6, 0), sphere_contacts(5, 1)
    cs.contact_map[2] = False  # one grasp without contacts
    cost = build("contact", num_points=12, reduction=reduction)
    ds, dt = cost.descriptor(GraspBatch(contacts=cs)), cost.descriptor(GraspBatch(contacts=ct))
    assert "df" in ds and ds["valid"].tolist() == [True, True, False, True, True, True]
    fast = cost.matrix(ds, dt)
    strip = lambda d: {k: d[k] for k in ("points", "valid", "count")}  # noqa: E731
    dense = cost.matrix(strip(ds), strip(dt))
    torch.testing.assert_close(fast, dense, rtol=1e-4, atol=1e-9)
    P, Q = ds["points"].double().numpy(), dt["points"].double().numpy()
    f = 1.0 / 12 if reduction == "mean" else 1.0
    for i in (0, 1, 3, 4, 5):
        for j in range(5):
            assert fast[i, j].item() == pytest.approx(f * chamfer_loop(P[i], Q[j]), rel=1e-4, abs=1e-9)
    # index_descriptor / GraspBatch.subset give the same rows
    sub = cost.descriptor(GraspBatch(contacts=cs).subset([4, 1]))
    torch.testing.assert_close(cost.matrix(sub, dt), fast[[4, 1]], rtol=1e-4, atol=1e-9)
    torch.testing.assert_close(cost.matrix(cost.describe_all(GraspBatch(contacts=cs), chunk_size=4), dt), fast)


# ----------------------------------------------------------------------------- gwh


def box_hull(lo, hi):
    from g2g.grasp.hull import build_hull

    corners = np.array(list(itertools.product(*zip(lo, hi))), dtype=np.float64)
    return build_hull(corners)


def box_iou(a, b) -> float:
    (alo, ahi), (blo, bhi) = a, b
    inter = np.prod(np.clip(np.minimum(ahi, bhi) - np.maximum(alo, blo), 0, None))
    va, vb = np.prod(np.subtract(ahi, alo)), np.prod(np.subtract(bhi, blo))
    return float(inter / (va + vb - inter))


@pytest.mark.parametrize("box", ["fixed", "batch"])
def test_gwh_cost_matches_exact_box_ious(box: str) -> None:
    pytest.importorskip("g2g.grasp.iou")
    from g2g.grasp.hull import empty_hull

    rng = np.random.default_rng(0)  # boxes inside the fixed box [-1.345, 1.345]^3 of mu = 0.9
    boxes_s = [(lo, lo + rng.uniform(0.6, 1.2, 3)) for lo in rng.uniform(-1.0, 0, (5, 3))]
    boxes_t = [(lo, lo + rng.uniform(0.6, 1.2, 3)) for lo in rng.uniform(-1.0, 0, (4, 3))]
    hs = [box_hull(*b) for b in boxes_s] + [empty_hull(3, "no contacts")]
    ht = [box_hull(*b) for b in boxes_t]
    cost = build("gwh", num_samples=20000, box=box)
    ds, dt = cost.descriptor(GraspBatch(hulls=hs)), cost.descriptor(GraspBatch(hulls=ht))
    assert ds["valid"].tolist() == [True] * 5 + [False]
    assert ("members" in ds) == (box == "fixed")
    M = cost.matrix(ds, dt)
    ref = np.ones((6, 4))
    for i in range(5):
        for j in range(4):
            ref[i, j] = 1.0 - box_iou(boxes_s[i], boxes_t[j])
    # Sobol points in a box of ~2.7^3 (hulls of ~0.1-1.7): error well under 0.03 at 20k samples
    np.testing.assert_allclose(M.double().numpy(), ref, atol=0.03)
    assert torch.all(M[5] == 1.0)


def test_gwh_descriptor_from_contacts() -> None:
    pytest.importorskip("g2g.grasp.wrench")
    rng = np.random.default_rng(1)

    def contacts(k):
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        return torch.tensor(0.05 * n, dtype=torch.float32), torch.tensor(n, dtype=torch.float32)

    c = [contacts(5), contacts(100), (torch.zeros(0, 3), torch.zeros(0, 3))]
    batch = GraspBatch(contact_points=[p for p, _ in c], contact_normals=[n for _, n in c])
    for dims in (3, 6):
        # 6-D hulls of many contacts have ~1e4-1e5 facets; keep the test small
        cost = build("gwh", dims=dims, max_contacts=64 if dims == 3 else 6, num_samples=4000)
        d = cost.descriptor(batch)
        assert d["halfspaces"].shape[0] == 3 and d["halfspaces"].shape[2] == dims + 1
        assert d["valid"].tolist() == [True, True, False]
        M = cost.matrix(d, d)
        assert M.shape == (3, 3)
        assert M[0, 0] < 0.05 and M[1, 1] < 0.05 and torch.all(M[2] == 1) and torch.all(M[:, 2] == 1)
        assert torch.all((M >= 0) & (M <= 1))


def test_gwh_filtered_membership_equals_plain_and_bits_roundtrip() -> None:
    pytest.importorskip("g2g.grasp.iou")
    from g2g.costs.gwh import membership_filtered, pack_bits, unpack_bits
    from g2g.grasp.hull import build_hull, empty_hull
    from g2g.grasp.iou import halfspaces_to_padded, membership, sobol_points

    rng = np.random.default_rng(5)
    hulls = [build_hull(rng.normal(size=(rng.integers(5, 80), 3)) * 0.5 + rng.uniform(-0.3, 0.3, 3)) for _ in range(12)]
    hulls.append(empty_hull(3, "test"))
    hs = halfspaces_to_padded(hulls, 3, dtype=torch.float64)
    lo = torch.tensor(np.stack([h.lo if not h.degenerate else np.zeros(3) for h in hulls]))
    hi = torch.tensor(np.stack([h.hi if not h.degenerate else np.zeros(3) for h in hulls]))
    valid = torch.tensor([not h.degenerate for h in hulls])
    x = sobol_points(3001, torch.full((3,), -2.0), torch.full((3,), 2.0), seed=0, dtype=torch.float64)
    fast = membership_filtered(x, hs, lo, hi, valid, facet_chunk=7)
    plain = membership(x, hs)
    assert torch.equal(fast, plain) and fast.any()
    assert torch.equal(unpack_bits(pack_bits(fast), 3001), fast)


# ----------------------------------------------------------------------------- descriptor helpers


def test_index_and_concat_descriptors() -> None:
    pytest.importorskip("g2g.grasp.iou")
    hs = [box_hull([-0.5, 0, 0], [0.5, 1, 1]), box_hull([0, 0, 0], [1, 1, 1])]
    from g2g.grasp.hull import build_hull

    tetra = build_hull(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
    cost = build("gwh", num_samples=8000)
    d1 = cost.descriptor(GraspBatch(hulls=hs))
    d2 = cost.descriptor(GraspBatch(hulls=[tetra]))
    assert d1["halfspaces"].shape[1] != d2["halfspaces"].shape[1]
    d = concat_descriptors([d1, d2])
    assert d["halfspaces"].shape[0] == 3
    full = cost.matrix(d, d)
    sub = cost.matrix(index_descriptor(d, [2, 0]), index_descriptor(d, torch.tensor([1])))
    ref = cost.matrix(cost.descriptor(GraspBatch(hulls=[tetra, hs[0]])), cost.descriptor(GraspBatch(hulls=[hs[1]])))
    assert torch.allclose(sub, ref, atol=1e-6)
    assert full[0, 1].item() == pytest.approx(1 - 1 / 3, abs=0.02)


def test_describe_all_chunks_equal_one_shot() -> None:
    g = random_g(10)
    cost = build("pose")
    a = cost.descriptor(GraspBatch(g=g))
    b = cost.describe_all(GraspBatch(g=g), chunk_size=3)
    assert all(torch.allclose(a[k], b[k]) for k in a)
    assert cost.descriptor_key() == build("pose").descriptor_key() != build("pose", rotation_weight=2.0).descriptor_key()


@pytest.mark.parametrize("name", ["pose", "euclidean", "jacobian", "contact"])
def test_matrix_on_inputs_device_and_dtype(name: str) -> None:
    g = random_g(4)
    batch = GraspBatch(g=g, latent=torch.randn(4, 8), manipulability=torch.rand(4, 6),
                       contact_points=sets(4, 7, [10, 10, 10, 10]))
    cost = build(name)
    d = cost.descriptor(batch)
    M = cost.matrix(d, d)
    assert M.shape == (4, 4) and M.device.type == "cpu" and M.dtype == torch.float32
    assert torch.isfinite(M).all() and (M >= 0).all()
    assert M.diagonal().abs().max() < 1e-5 * max(1.0, float(M.max()))


class _RingHand:
    """Points on a ring of radius 2 cm around g[:, :3], in the plane normal to x (touches the sphere's +x cap)."""

    def surface_points(self, g: torch.Tensor) -> torch.Tensor:
        th = torch.linspace(0, 2 * math.pi, 64)[:-1]
        ring = torch.stack([torch.zeros_like(th), 0.02 * torch.cos(th), 0.02 * torch.sin(th)], -1)
        return g[:, None, :3] + ring[None]


def test_gwh_from_hand_and_object() -> None:
    pytest.importorskip("g2g.grasp.contacts")
    g = torch.zeros(3, 13)
    g[0, :3] = torch.tensor([0.046, 0, 0])  # the ring sits on the +x cap: contacts all around it
    g[1, :3] = torch.tensor([0.046, 0, 0.0005])
    g[2, :3] = torch.tensor([0.3, 0, 0])  # far away: no contacts
    cost = build("gwh", num_samples=4000, num_object_points=4000)
    d = cost.descriptor(GraspBatch(hand=_RingHand(), obj=_SphereObject(), g=g))
    assert d["valid"].tolist() == [True, True, False] and "members" in d
    M = cost.matrix(d, d)
    assert M[0, 1] < 0.05 and torch.all(M[2] == 1)


def test_all_costs_on_real_hand_models() -> None:
    """Descriptors from real HandModels on a real object, then the training path, for every built-in cost."""
    hands = pytest.importorskip("g2g.hands")
    objects = pytest.importorskip("g2g.objects")
    from g2g.geometry import g_from_pose, make_transform
    from g2g.ot import OTConfig, OTPlanner

    hand = hands.load_hand("allegro")
    obj = objects.load_object_set("procedural").get("sphere_000")
    n = 6
    gen = torch.Generator().manual_seed(0)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
    z = -d
    a = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
    y = torch.nn.functional.normalize(a - (a * z).sum(-1, keepdim=True) * z, dim=-1)
    R = torch.stack([torch.cross(y, z, dim=-1), y, z], -1)
    lim = hand.joint_limits
    q = lim[:, 0] + 0.5 * (lim[:, 1] - lim[:, 0])
    g = g_from_pose(make_transform(R, d * obj.size / 2), q.expand(n, -1))
    batch = GraspBatch(hand=hand, obj=obj, g=g, latent=torch.randn(n, 8, generator=gen),
                       manipulability=torch.rand(n, 6, generator=gen))
    for name in ("pose", "euclidean", "jacobian", "contact", "gwh"):
        planner = OTPlanner.from_config(make_component_config("cost", name), OTConfig())
        desc = planner.descriptor(batch)
        assert all(v.shape[0] == n for v in desc.values())
        i, j, info = planner.pairs(desc, desc)
        M = info["cost_matrix"]
        assert M.shape == (n, n) and torch.isfinite(M).all()
        if name in ("contact", "gwh"):
            assert bool(desc["valid"].any())
