"""Verdict flips under solver settings that should not matter (issue 10's experiment).

    python bench/bench_flips.py --root data/g2g-default --n 100            # the default protocol
    python bench/bench_flips.py --set relax_steps=0                          # the old protocol (before)
    python bench/bench_flips.py --set substeps=4 --set sapien.position_iterations=16
    python bench/bench_flips.py --ensemble 5                                 # majority verdicts of 1, 3, 5 runs

Takes ``--n`` stored grasps per hand (uniformly at random over the dataset's grasp files, seed
``--seed``; passing and failing ones alike), judges them with the base config (the defaults plus
``--set`` overrides; ``--set engine=mujoco`` judges with CPU MuJoCo) and with each variant, and counts the grasps whose verdict differs from the
base: the paper's success and the strict success. Variants: twice the substeps; half the control
step at the same physical time (all step counts doubled); twice the solver position iterations;
object density x0.5 and x2 (the push is mass x accel, so it scales along). Prints a markdown table
and, with ``--out``, writes the verdicts as JSON. ``--ensemble K`` judges every grasp with K runs
(PhysicsTestConfig.ensemble) and reports the flips of the majority verdict of the first k runs for
every odd k <= K (the runs of a smaller ensemble are the first runs of a larger one).
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import json
import time
from pathlib import Path

import numpy as np

from g2g.physics import PhysicsTestConfig, start_pool
from g2g.physics.judging import judge_many
from g2g.physics.record import majority_verdict


def variants(b: PhysicsTestConfig) -> dict[str, PhysicsTestConfig]:
    rep = dataclasses.replace
    out = {
        "base": b,
        "substeps x2": rep(b, substeps=2 * b.substeps),
        "dt / 2 (same time)": rep(b, timestep=b.timestep / 2, settle_steps=2 * b.settle_steps,
                                  settle_min_steps=2 * b.settle_min_steps, push_steps=2 * b.push_steps,
                                  relax_steps=2 * b.relax_steps),
        "iterations x2": rep(b, sapien=rep(b.sapien, position_iterations=2 * b.sapien.position_iterations)),
        "density x0.5": rep(b, density=0.5 * b.density),
        "density x2": rep(b, density=2.0 * b.density),
    }
    if b.engine != "sapien":  # PhysX's solver iterations: nothing to vary in another engine
        del out["iterations x2"]
    return out


def sample(root: Path, hand: str, n: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """[(object_id, grasps)] with n grasps in all, drawn uniformly from the hand's files."""
    files = sorted(glob.glob(str(root / "grasps" / hand / "*.npz")))
    rows = []
    for f in files:
        d = np.load(f)
        rows += [(str(d["object_id"]), i) for i in range(len(d["g"]))]
    rng = np.random.default_rng(seed)
    pick = sorted(rng.choice(len(rows), size=min(n, len(rows)), replace=False).tolist())
    by_obj: dict[str, list[int]] = {}
    for k in pick:
        by_obj.setdefault(rows[k][0], []).append(rows[k][1])
    out = []
    for oid, idx in by_obj.items():
        d = np.load(root / "grasps" / hand / f"{oid}.npz")
        out.append((oid, d["g"][np.asarray(idx)]))
    return out


def _parse_set(base: PhysicsTestConfig, items: list[str]) -> PhysicsTestConfig:
    """``base`` with ``KEY=VALUE`` overrides of PhysicsTestConfig (dotted for an engine's table)."""
    from g2g.config import ConfigError, apply_overrides, from_dict, to_dict

    try:
        return from_dict(PhysicsTestConfig, apply_overrides(to_dict(base), list(items)), "--set")
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None


def unanimous_flips(runs: dict[str, list[str]]) -> dict[str, dict[str, int]]:
    """The data-side question: if a dataset kept only grasps whose ``base`` runs agree (all passed or all
    failed; for strict, all S or none S), how often does a single run (run 0) in another setting disagree?

    ``runs``: variant -> per-grasp run letters (same grasps in the same order). Per variant: ``kept`` =
    grasps unanimous in base, ``flips`` = kept grasps whose run-0 verdict differs from the base's,
    ``valid`` = kept grasps that passed (what a filtered dataset marks valid), ``valid_fail`` = those that
    fail run 0 of the variant; the same with ``strict_`` for the strict verdict."""
    base = runs["base"]
    out: dict[str, dict[str, int]] = {}
    for name, rs in runs.items():
        if name == "base":
            continue
        row = {f"{p}{k}": 0 for p in ("", "strict_") for k in ("kept", "flips", "valid", "valid_fail")}
        for b, v in zip(base, rs):
            if not b or not v:
                continue
            for prefix, letters in (("", "SP"), ("strict_", "S")):  # a run passes / passes strictly
                verdicts = [c in letters for c in b]
                if all(verdicts) or not any(verdicts):
                    row[prefix + "kept"] += 1
                    row[prefix + "flips"] += (v[0] in letters) != verdicts[0]
                    if verdicts[0]:
                        row[prefix + "valid"] += 1
                        row[prefix + "valid_fail"] += v[0] not in letters
        out[name] = row
    return out


def print_unanimous(hand: str, hand_result: dict, k: int) -> None:
    runs = {key.removesuffix(" runs"): v for key, v in hand_result.items() if key.endswith(" runs")}
    table = unanimous_flips(runs)
    hand_result["unanimous"] = table
    print(f"\n{hand}: grasps whose {k} base runs agree, judged by one run (run 0) in each variant")
    print("| hand | variant | kept | flips (paper) | valid failing | strict kept | flips (strict) | strict valid failing |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, r in table.items():
        print(f"| {hand} | {name} | {r['kept']} | {r['flips']} | {r['valid_fail']} / {r['valid']} | {r['strict_kept']} | "
              f"{r['strict_flips']} | {r['strict_valid_fail']} / {r['strict_valid']} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=Path("data/g2g-default"))
    ap.add_argument("--hands", nargs="+", default=["allegro", "human"])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="base-config override key=value")
    ap.add_argument("--ensemble", type=int, default=1, help="runs per grasp (odd); flips reported for every odd k <= this")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()

    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    base = dataclasses.replace(_parse_set(PhysicsTestConfig(workers=args.workers), args.set), ensemble=args.ensemble)
    objs = load_object_set(json.loads((args.root / "manifest.json").read_text()).get("object_set", "procedural"))
    start_pool(args.workers)
    result = {"base": dataclasses.asdict(base), "hands": {}}
    print(f"base: {' '.join(args.set) or 'defaults'}; {args.n} grasps per hand from {args.root}")
    print("| hand | variant | success % | strict % | flips (paper) | flips (strict) | time |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for h in args.hands:
        hand = load_hand(h)
        jobs = [(objs.get(o), g) for o, g in sample(args.root, h, args.n, args.seed)]
        verdicts = {}
        for name, cfg in variants(base).items():
            w = time.perf_counter()
            recs = [r for rs in judge_many(hand, jobs, cfg) for r in rs]  # the engine [physics] engine names
            for k in range(1, args.ensemble + 1, 2):
                def label(n: str, k: int = k) -> str:
                    return n if args.ensemble == 1 else f"{n} (k={k})"

                key = label(name)
                v = np.array([majority_verdict(r.runs[:k]) if r.runs else (False, False) for r in recs])
                verdicts[key] = (v[:, 0], v[:, 1])
                s0, t0 = verdicts[label("base")]
                s, st = verdicts[key]
                print(f"| {h} | {key} | {100 * s.mean():.0f} | {100 * st.mean():.0f} | {int((s != s0).sum())} | "
                      f"{int((st != t0).sum())} | wall {time.perf_counter() - w:.0f} s |", flush=True)
                result["hands"].setdefault(h, {})[key] = {"success": s.tolist(), "strict": st.tolist()}
            result["hands"][h][f"{name} runs"] = [r.runs for r in recs]
        if args.ensemble > 1:
            print_unanimous(h, result["hands"][h], args.ensemble)
    if args.out:
        args.out.write_text(json.dumps(result))


if __name__ == "__main__":
    main()
