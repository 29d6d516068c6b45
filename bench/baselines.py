"""Seconds per grasp and physics success of the baselines on a dataset's test objects (docs/BASELINES.md).

    PYTHONPATH=$PWD python bench/baselines.py --data data/g2g-default --source human --target allegro \
        --per-object 8 --out bench/results/baselines-human-allegro.json

For each test object: the first ``--per-object`` successful source grasps (in file order), observed
with the default ObservationConfig, translated by every baseline (one sample each), then the target
grasps go through g2g.physics.run_physics_test. crossdex is fitted first on the train split (its
network is kept under ``--run-dir``). Timings: wall-clock seconds of ``translate`` (TranslationResult
.seconds) and process CPU seconds, per grasp; torch uses ``--threads`` threads.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time
from typing import Any

import torch

from g2g import registry
from g2g.atomic import atomic_write_text
from g2g.config import make_component_config
from g2g.data.config import LoaderConfig, ObservationConfig
from g2g.data.loader import GraspDataset
from g2g.data.observe import observe
from g2g.translator import TranslationQuery

PAPER_SECONDS = {"crossdex": 1.1e-5, "dex_retargeting": 0.12, "rfp": 5.37, "naive": None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/g2g-default", help="g2g data root (read only)")
    ap.add_argument("--source", default="human")
    ap.add_argument("--target", default="allegro")
    ap.add_argument("--baselines", nargs="+", default=["naive", "dex_retargeting", "rfp", "crossdex"])
    ap.add_argument("--per-object", type=int, default=8, help="source grasps per test object")
    ap.add_argument("--max-objects", type=int, default=0, help="first N test objects only (0 = all)")
    ap.add_argument("--run-dir", default="bench/results/baselines-run", help="where crossdex keeps its network")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--physics-workers", type=int, default=0, help="physics worker processes (0 = in process)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="", help="JSON results file")
    ap.add_argument("--timing-only", type=int, default=0, metavar="N",
                    help="no dataset, no physics: time N random source grasps per pair (for hands without data)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME.FIELD=VALUE",
                    help="override a baseline's config field (Python literal value), e.g. dex_retargeting.scale=1.3")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.timing_only:
        return timing_only(args)

    from g2g.physics import PhysicsTestConfig, run_physics_test, success_rate

    loader = LoaderConfig(descriptors=False)
    test = GraspDataset(args.data, args.source, args.target, split="test", cfg=loader)
    src, tgt = test.hands[args.source], test.hands[args.target]
    ids = test.object_ids[: args.max_objects] if args.max_objects else test.object_ids
    queries = []
    for k, oid in enumerate(ids):
        rows = test.usable[(args.source, oid)][: args.per_object]
        g = torch.as_tensor(test.records[(args.source, oid)].g[rows]).to(src.dtype)
        obj = test.objects_set.get(oid)
        queries.append(TranslationQuery(oid, obj, observe(src, obj, g, ObservationConfig(), seed=args.seed + k), source_g=g))
    n_grasps = sum(len(q) for q in queries)
    print(f"{len(ids)} test objects, {n_grasps} {args.source} grasps -> {args.target}", file=sys.stderr)

    results = {"source": args.source, "target": args.target, "per_object": args.per_object, "objects": ids,
               "threads": args.threads, "baselines": {}}
    for name in args.baselines:
        cfg = configured(name, args.set)
        tr = registry.build("baseline", cfg, source_hand=src, target_hand=tgt)
        fit_s = 0.0
        if tr.learns:
            train = GraspDataset(args.data, args.source, args.target, split="train", cfg=loader, hands=test.hands)
            t0 = time.perf_counter()
            tr.fit(train, args.run_dir)
            fit_s = time.perf_counter() - t0
        wall = cpu = 0.0
        per_object = {}
        records_all = []
        gen = torch.Generator().manual_seed(args.seed)
        for q in queries:
            c0 = time.process_time()
            res = tr.translate(q, num_samples=1, generator=gen)
            cpu += time.process_time() - c0
            wall += res.seconds
            g = res.g[:, 0].detach().cpu().double().numpy()
            assert bool(tgt.joints_within_limits(torch.as_tensor(g)).all()), f"{name}: joints outside limits"
            recs = run_physics_test(tgt, q.obj, g, PhysicsTestConfig(), workers=args.physics_workers)
            records_all += recs
            per_object[q.object_id] = success_rate(recs)
        reasons: dict[str, int] = {}
        for r in records_all:
            reasons[r.reason] = reasons.get(r.reason, 0) + 1
        row = {"success": success_rate(records_all), "per_object": per_object, "reasons": reasons,
               "seconds_per_grasp_wall": wall / n_grasps, "seconds_per_grasp_cpu": cpu / n_grasps,
               "paper_seconds_per_grasp": PAPER_SECONDS.get(name), "fit_seconds": fit_s,
               "teacher": getattr(tr, "teacher_used", None), "heldout": getattr(tr, "heldout", None)}
        results["baselines"][name] = row
        print(f"{name:16s} success {row['success']:.3f}  wall {row['seconds_per_grasp_wall']:.2e} s/grasp  "
              f"cpu {row['seconds_per_grasp_cpu']:.2e} s/grasp  reasons {reasons}", file=sys.stderr)
        if args.out:
            atomic_write_text(args.out, json.dumps(results, indent=1))
    return 0


def configured(name: str, overrides: list[str]) -> Any:
    """The baseline's default Config with the ``--set`` overrides meant for it applied."""
    cfg = make_component_config("baseline", name)
    for item in overrides:
        key, sep, value = item.partition("=")
        owner, _, fld = key.partition(".")
        if not sep or not fld:
            raise SystemExit(f"--set {item!r}: expected NAME.FIELD=VALUE")
        if owner != name:
            continue
        if not hasattr(cfg, fld):
            raise SystemExit(f"--set {item!r}: {name} has no field {fld!r}")
        setattr(cfg, fld, ast.literal_eval(value))
    return cfg


def timing_only(args: argparse.Namespace) -> int:
    """Seconds per grasp on N random source grasps (joints in the middle 60 % of their ranges); crossdex fits
    on random source joints first (labels from its teacher)."""
    from g2g.hands import load_hand

    src, tgt = load_hand(args.source), load_hand(args.target)
    gen = torch.Generator().manual_seed(args.seed)
    lo, hi = src.joint_limits[:, 0], src.joint_limits[:, 1]
    g = src.canonical_g(lo + (hi - lo) * (0.2 + 0.6 * torch.rand(args.timing_only, src.dof, generator=gen).to(lo)))
    query = TranslationQuery("none", None, None, source_g=g)
    results = {"source": args.source, "target": args.target, "grasps": args.timing_only, "threads": args.threads, "baselines": {}}
    for name in args.baselines:
        tr = registry.build("baseline", configured(name, args.set), source_hand=src, target_hand=tgt)
        if tr.learns:
            tr.fit(None, args.run_dir)
        c0 = time.process_time()
        res = tr.translate(query, num_samples=1, generator=gen)
        cpu = (time.process_time() - c0) / len(g)
        results["baselines"][name] = {"seconds_per_grasp_wall": res.seconds_per_grasp, "seconds_per_grasp_cpu": cpu,
                                      "paper_seconds_per_grasp": PAPER_SECONDS.get(name)}
        print(f"{args.source}->{args.target} {name:16s} wall {res.seconds_per_grasp:.2e} s/grasp  cpu {cpu:.2e} s/grasp", file=sys.stderr)
    if args.out:
        atomic_write_text(args.out, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
