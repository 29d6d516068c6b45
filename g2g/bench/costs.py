"""Benchmark: OT cost-matrix times for B x B minibatches, and the gwh cost against the per-pair MC loop.

    g2g bench costs [--json]                     # = python bench/bench_costs.py
    python bench/bench_costs.py                  # B = 256, synthetic grasps (random contact sets on a sphere)
    python bench/bench_costs.py --loop-rows 64   # time the per-pair loop on 64 x B pairs and extrapolate
    python bench/bench_costs.py --json out.json

The gwh comparison uses the same hulls and the same sample count for both estimators:
``g2g.grasp.iou.pairwise_iou_mc`` (one Sobol set in the common box, membership matrices, one matrix
product; what the gwh cost calls) against ``g2g.grasp.iou.pairwise_iou_loop`` (the authors' way: every
pair its own box and its own uniform samples). Agreement is checked pair by pair against the two
estimators' binomial Monte-Carlo standard errors.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import numpy as np
import torch

from g2g import registry
from g2g.bench import benchmark
from g2g.config import make_component_config
from g2g.costs import GraspBatch
from g2g.geometry import g_from_pose, make_transform, matrix_to_rot6d, random_rotations
from g2g.grasp.contacts import GraspContacts, farthest_point_sampling
from g2g.grasp.iou import hull_bounds, pairwise_iou_loop


def synthetic_grasps(n: int, seed: int, radius: float = 0.05, num_object_points: int = 2048, dof: int = 16,
                     latent_dim: int = 768, max_contacts: int = 64) -> GraspBatch:
    """n grasps on a 5 cm sphere: contact maps = 2-5 random patches of the sphere's surface samples.

    The hand-side contacts (for gwh) are up to ``max_contacts`` farthest-point picks of the map, with the
    sphere's outward normals; g, latent (768-d) and manipulability m are random.
    """
    rng = np.random.default_rng(seed)
    u = np.random.default_rng(1234).normal(size=(num_object_points, 3))  # the object's samples (same for all)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    op, on = torch.tensor(radius * u, dtype=torch.float32), torch.tensor(u, dtype=torch.float32)
    cmap = torch.zeros(n, num_object_points, dtype=torch.bool)
    for b in range(n):
        for _ in range(rng.integers(2, 6)):
            c = op[rng.integers(num_object_points)]
            cmap[b] |= (op - c).norm(dim=-1) < rng.uniform(0.006, 0.015)
    pts = op[None].expand(n, -1, -1)
    idx = farthest_point_sampling(pts, max_contacts, cmap)
    K = idx.shape[1]
    hp = torch.gather(pts, 1, idx[..., None].expand(n, K, 3))
    mask = torch.arange(K)[None, :] < cmap.sum(1)[:, None]
    nrm = torch.gather(on[None].expand(n, -1, -1), 1, idx[..., None].expand(n, K, 3))
    contacts = GraspContacts(hand_points=hp, mask=mask, normals=nrm, point_index=idx, link_index=torch.full_like(idx, -1),
                             object_points=op, object_normals=on, contact_map=cmap,
                             anchors=hp[:, :5], anchor_valid=mask[:, :5])
    gen = torch.Generator().manual_seed(seed)
    g = torch.cat([0.1 * torch.randn(n, 3, generator=gen), matrix_to_rot6d(random_rotations(n, generator=gen)),
                   torch.rand(n, dof, generator=gen)], -1)
    return GraspBatch(g=g, latent=torch.randn(n, latent_dim, generator=gen), contacts=contacts,
                      manipulability=torch.rand(n, 6, generator=gen))


def near_object_grasps(hand, obj, n: int, seed: int, offset: float = 0.005) -> torch.Tensor:
    """n heuristic grasps of a real hand on a real object: palm +z toward the object's centre from a random
    direction, palm centre ``offset`` outside the object's bounding sphere radius (size / 2), random twist
    about z, joints at 20-70 % of their range. Not physically validated: they only give real contact
    geometry (some grasps touch nothing, which exercises the 'valid' flags)."""
    gen = torch.Generator().manual_seed(seed)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
    z = -d
    a = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
    y = torch.nn.functional.normalize(a - (a * z).sum(-1, keepdim=True) * z, dim=-1)
    R = torch.stack([torch.cross(y, z, dim=-1), y, z], -1)
    lim = hand.joint_limits
    q = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * (0.2 + 0.5 * torch.rand(n, hand.dof, generator=gen))
    return g_from_pose(make_transform(R, d * (obj.size / 2 + offset)), q)


def real_grasps(hand_name: str, object_id: str, n: int, seed: int, latent_dim: int = 768) -> tuple[GraspBatch, str]:
    from g2g.hands import load_hand  # light: g2g bench imports every benchmark module to list them
    from g2g.objects import load_object_set

    hand = load_hand(hand_name)
    objs = load_object_set("procedural")
    obj = objs.get(object_id)
    g = near_object_grasps(hand, obj, n, seed)
    gen = torch.Generator().manual_seed(seed + 99)
    note = ""
    try:
        from g2g.grasp.jacobian import manipulability  # guarded: its except is the fallback

        t = time.perf_counter()
        m = manipulability(hand, obj, g).float()
        note = f"manipulability by g2g.grasp.jacobian ({time.perf_counter() - t:.1f} s)"
    except Exception as err:  # warp missing or failing: the jacobian cost still gets a descriptor
        m = torch.rand(n, 6, generator=gen)
        note = f"manipulability random (g2g.grasp.jacobian failed: {type(err).__name__})"
    return GraspBatch(hand=hand, obj=obj, g=g, latent=torch.randn(n, latent_dim, generator=gen), manipulability=m), note


def timeit(fn, reps: int) -> tuple[float, object]:
    out = fn()  # warm-up (and the result)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def build(name: str, **fields):
    cfg = make_component_config("cost", name)
    for k, v in fields.items():
        setattr(cfg, k, v)
    return registry.build("cost", cfg)


@benchmark("costs", "OT cost matrices B x B (pose, euclidean, jacobian, contact, gwh), gwh vs the per-pair loop, OT solve")
def run(argv: list[str] | None = None) -> dict:
    """The figures as a dict (see the module docstring); also printed as a table."""
    ap = argparse.ArgumentParser(prog="g2g bench costs", description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256, help="B: source and target minibatch size")
    ap.add_argument("--samples", type=int, default=10000, help="Monte-Carlo samples for gwh (both estimators)")
    ap.add_argument("--reps", type=int, default=3, help="timed repetitions (median) per matrix")
    ap.add_argument("--loop-rows", type=int, default=0,
                    help="source rows for the per-pair loop (0 = all B; fewer = time those and extrapolate)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = leave)")
    ap.add_argument("--json", type=str, default="", help="write the figures here")
    ap.add_argument("--data", choices=["synthetic", "real"], default="synthetic",
                    help="synthetic contact patches on a sphere, or real hand models near a procedural object")
    ap.add_argument("--hands", type=str, default="human,allegro", help="real data: source,target hand names")
    ap.add_argument("--object", type=str, default="box_000", help="real data: procedural object id")
    ap.add_argument("--device", type=str, default="cpu", help="torch device of the matrices (descriptors are built on the CPU)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    B = args.batch
    if args.data == "real":
        hs_name, ht_name = args.hands.split(",")
        src, note_s = real_grasps(hs_name, args.object, B, seed=0)
        tgt, note_t = real_grasps(ht_name, args.object, B, seed=1)
        data = (f"real hand models ({hs_name} -> {ht_name}) in heuristic poses near procedural {args.object}; "
                f"{note_s}; {note_t}")
    else:
        src, tgt = synthetic_grasps(B, seed=0), synthetic_grasps(B, seed=1)
        data = "synthetic (2-5 random contact patches per grasp on a 5 cm sphere, 2048 samples)"
    res: dict = {"B": B, "data": data, "torch": torch.__version__,
                 "threads": torch.get_num_threads(), "cpu": platform.processor() or platform.machine(),
                 "device": "cpu", "costs": {}}
    print(f"B = {B}, torch {torch.__version__}, {torch.get_num_threads()} threads, data: {data}")
    print(f"{'cost':<10} {'descriptor (s, B grasps)':>26} {'matrix BxB (s)':>16}")
    costs = {
        "pose": build("pose"),
        "euclidean": build("euclidean"),  # on the 768-d latent
        "jacobian": build("jacobian"),
        "contact": build("contact"),
        "gwh": build("gwh", num_samples=args.samples),
    }
    descs = {}
    for name, cost in costs.items():
        t = time.perf_counter()
        ds, dt = cost.descriptor(src), cost.descriptor(tgt)
        t_desc = (time.perf_counter() - t) / 2
        descs[name] = (ds, dt)
        t_mat, M = timeit(lambda: cost.matrix(ds, dt), args.reps)
        assert M.shape == (B, B) and torch.isfinite(M).all()
        if "valid" in ds:
            res.setdefault("invalid_grasps", {})[name] = int((~ds["valid"]).sum() + (~dt["valid"]).sum())
        res["costs"][name] = {"descriptor_s": t_desc, "matrix_s": t_mat}
        print(f"{name:<10} {t_desc:>26.4f} {t_mat:>16.4f}")
        if name == "contact":  # the same matrix by the dense path (all K x K point distances)
            strip = lambda d: {k: d[k] for k in ("points", "valid", "count")}  # noqa: E731
            t_dense, Md = timeit(lambda: cost.matrix(strip(ds), strip(dt)), 1)
            err = float((Md - M).abs().max() / M.abs().max())
            res["costs"]["contact_dense"] = {"matrix_s": t_dense, "max_rel_diff_vs_sample_path": err}
            print(f"{'  (dense)':<10} {'':>26} {t_dense:>16.4f}   same matrix to {err:.1e} (relative)")

    # ------------------------------------------------------------------ gwh: batched vs per-pair loop
    from g2g.costs.gwh import unpack_bits  # light: g2g bench imports every benchmark module to list them

    gwh = costs["gwh"]
    hs, ht = gwh.hulls(src), gwh.hulls(tgt)
    ds, dt = descs["gwh"]
    nfac = [h.num_facets for h in hs + ht if not h.degenerate]
    ndeg = sum(h.degenerate for h in hs + ht)
    t_mc, iou_mc = timeit(lambda: 1.0 - gwh.matrix(ds, dt), args.reps)
    # the same hulls, sampled per minibatch in their common box (pairwise_iou_mc; no membership cache)
    from g2g.costs.gwh import descriptor_from_hulls

    gwh_b = build("gwh", num_samples=args.samples, box="batch")
    db_s, db_t = descriptor_from_hulls(hs, 3), descriptor_from_hulls(ht, 3)
    t_mc_b, iou_mc_b = timeit(lambda: 1.0 - gwh_b.matrix(db_s, db_t), 1)
    rows = B if args.loop_rows <= 0 else min(args.loop_rows, B)
    t = time.perf_counter()
    iou_loop = pairwise_iou_loop(hs[:rows], ht, num_samples=args.samples, seed=0)
    t_loop_rows = time.perf_counter() - t
    t_loop = t_loop_rows * B / rows
    ratio = t_loop / t_mc

    # agreement within Monte-Carlo error (binomial standard errors of both estimators)
    lo, hi = hull_bounds(hs + ht)
    box_common = float(torch.prod(hi - lo))
    S = args.samples
    a = iou_mc[:rows].double()
    b = iou_loop.double()
    va = torch.tensor([h.volume for h in hs[:rows]], dtype=torch.float64)[:, None]
    vb = torch.tensor([h.volume for h in ht], dtype=torch.float64)[None, :]
    inter = (b * (va + vb) / (1 + b)).clamp_min(0)  # from IoU = I / (va + vb - I)
    union = (va + vb - inter).clamp_min(1e-30)
    box_pair = torch.tensor([[float(np.prod(np.maximum(x.hi, y.hi) - np.minimum(x.lo, y.lo))) for y in ht]
                             for x in hs[:rows]], dtype=torch.float64)
    dI = (va + vb) / union**2  # dIoU / dI
    def se(box):
        p = (inter / box).clamp(0, 1)
        return dI * box * torch.sqrt(p * (1 - p) / S)
    sigma = torch.sqrt(se(box_pair) ** 2 + se(torch.tensor(box_common)) ** 2).clamp_min(1.0 / S)
    box_fixed = (2 * gwh.fixed_radius()) ** 3
    sigma_fixed = torch.sqrt(se(box_pair) ** 2 + se(torch.tensor(box_fixed)) ** 2).clamp_min(1.0 / S)
    ok = ~(torch.tensor([h.degenerate for h in hs[:rows]])[:, None] | torch.tensor([h.degenerate for h in ht])[None, :])

    def agree(est: torch.Tensor, sig: torch.Tensor) -> dict:
        diff = (est[:rows].double() - b)[ok]
        z = diff / sig[ok]
        return {"mean_abs_iou_diff": float(diff.abs().mean()), "max_abs_iou_diff": float(diff.abs().max()),
                "mean_iou_diff": float(diff.mean()), "frac_within_3sigma": float((z.abs() <= 3).double().mean()),
                "mean_sigma": float(sig[ok].mean())}

    a_fixed, a_batch = agree(iou_mc, sigma_fixed), agree(iou_mc_b, sigma)
    frac_in = float(unpack_bits(ds["members"], S).double().mean()) if "members" in ds else float("nan")
    res["gwh_vs_loop"] = {
        "samples": S, "pairs_timed_in_loop": rows * B, "loop_s": t_loop, "loop_s_measured": t_loop_rows,
        "loop_extrapolated": rows < B, "matrix_fixed_box_s": t_mc, "descriptor_fixed_box_s": res["costs"]["gwh"]["descriptor_s"],
        "matrix_batch_box_s": t_mc_b, "speedup_matrix": ratio, "speedup_batch_box": t_loop / t_mc_b,
        "speedup_incl_descriptor": t_loop / (t_mc + 2 * res["costs"]["gwh"]["descriptor_s"]),
        "fixed_box_vs_loop": a_fixed, "batch_box_vs_loop": a_batch,
        "mean_iou": float(b[ok].mean()), "facets_mean": float(np.mean(nfac)), "facets_max": int(np.max(nfac)),
        "degenerate_hulls": int(ndeg), "fixed_box_fill": frac_in,
    }
    g = res["gwh_vs_loop"]
    print(f"\ngwh IoU, {S} samples, hulls with {np.mean(nfac):.0f} facets on average (max {np.max(nfac)}), "
          f"{ndeg} degenerate, mean IoU {g['mean_iou']:.3f}")
    print(f"  per-pair loop (pairwise_iou_loop):        {t_loop:10.2f} s for {B}x{B}"
          + (f"  (measured {t_loop_rows:.2f} s on {rows}x{B}, extrapolated)" if rows < B else ""))
    print(f"  gwh cost, fixed box: matrix              {t_mc:10.4f} s   -> {ratio:.0f}x "
          f"(descriptor {res['costs']['gwh']['descriptor_s']:.2f} s per {B} grasps, once; "
          f"{g['speedup_incl_descriptor']:.0f}x including it)")
    print(f"  gwh cost, batch box (pairwise_iou_mc):   {t_mc_b:10.4f} s   -> {t_loop / t_mc_b:.0f}x")
    for label, a in (("fixed box", a_fixed), ("batch box", a_batch)):
        print(f"  IoU vs loop, {label}: mean |diff| {a['mean_abs_iou_diff']:.4f}, max {a['max_abs_iou_diff']:.4f}, "
              f"mean diff {a['mean_iou_diff']:+.5f}; {100 * a['frac_within_3sigma']:.1f}% of pairs within 3 sigma "
              f"(mean sigma {a['mean_sigma']:.4f})")

    # ------------------------------------------------------------------ the OT solve on top
    from g2g.ot import OTConfig, ot_plan

    M = costs["contact"].matrix(*descs["contact"])
    for label, cfg in [("exact (emd)", OTConfig(method="exact")), ("sinkhorn reg=0.05", OTConfig(method="sinkhorn", reg=0.05)),
                       ("sinkhorn reg=1e-3 (log)", OTConfig(method="sinkhorn", reg=1e-3))]:
        t_ot, (plan, info) = timeit(lambda: ot_plan(M, cfg), args.reps)
        res.setdefault("ot", {})[label] = {"s": t_ot, "solver": info["solver"]}
        print(f"  OT {label:<24} {t_ot:.4f} s  ({info['solver']})")
    if args.device != "cpu":
        res["device_matrices"] = device_matrices(costs, descs, args.device, args.reps)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return res


def device_matrices(costs: dict, descs: dict, device: str, reps: int = 10) -> dict:
    """Matrix times with the descriptors moved to ``device`` (CUDA: synchronised; gwh checked sync-free)."""
    out = {}
    dev = torch.device(device)
    for name, cost in costs.items():
        ds, dt = (({k: v.to(dev) for k, v in d.items()}) for d in descs[name])
        sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
        cost.matrix(ds, dt)
        sync()
        times = []
        for _ in range(reps):
            t = time.perf_counter()
            cost.matrix(ds, dt)
            sync()
            times.append(time.perf_counter() - t)
        row = {"matrix_s": statistics.median(times)}
        if name == "gwh" and dev.type == "cuda":
            torch.cuda.set_sync_debug_mode("error")  # any host sync in the matrix path raises
            try:
                cost.matrix(ds, dt)
                row["host_syncs"] = 0
            except RuntimeError as err:
                row["host_syncs"] = f"sync: {err}"
            finally:
                torch.cuda.set_sync_debug_mode("default")
        out[name] = row
        print(f"{name:<10} on {device}: {row}")
    return out


def main(argv: list[str] | None = None) -> int:
    run(argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
