"""Tune MuJoCo's contact settings ([physics.mujoco]) against SAPIEN's verdicts, then report held-out agreement.

    python bench/tune_mujoco.py --root data/g2g-default --n 100 --hands allegro human shadow --out bench/results/x.json

Two disjoint samples of stored grasps per hand (``--n`` each, uniformly over the hand's files): a fitting set and a
held-out set. SAPIEN (the tables' judge) judges both once. A coordinate search over the MuJoCo settings (each
setting in turn over its candidate values, the best kept, two passes) maximises the agreement of the paper verdict
on the fitting set (the strict verdict's agreement breaks ties); the held-out set then gives the agreement of the
default and of the tuned settings, which is what is reported. MuJoCo runs in a process pool over ``--workers``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_flips import sample  # noqa: E402

from g2g.physics import PhysicsTestConfig, judge_many  # noqa: E402
from g2g.physics.config import MujocoEngineConfig  # noqa: E402

CANDIDATES: dict[str, list] = {
    "impratio": [1.0, 3.0, 10.0, 30.0],
    "solref_steps": [2.0, 3.0, 5.0],
    "solimp": [(0.9, 0.95, 0.001), (0.95, 0.99, 0.001), (0.99, 0.999, 0.001), (0.9, 0.95, 0.005)],
    "margin": [0.0, 0.0005, 0.001, 0.002],
    "cone": ["elliptic", "pyramidal"],
}


_WORKER: dict = {}


def _mujoco_job(args: tuple) -> list[tuple[bool, bool]]:
    hand_name, root, oid, g, cfg = args
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    if "objs" not in _WORKER:  # once per worker process
        _WORKER["objs"] = load_object_set(json.loads((Path(root) / "manifest.json").read_text()).get("object_set", "procedural"))
    if hand_name not in _WORKER:
        _WORKER[hand_name] = load_hand(hand_name)
    hand = _WORKER[hand_name]
    recs = judge_many(hand, [(_WORKER["objs"].get(oid), g)], cfg)[0]
    return [(r.success, r.strict_success) for r in recs]


def mujoco_verdicts(pool: ProcessPoolExecutor, sets: dict, root: Path, cfg: PhysicsTestConfig) -> dict[str, np.ndarray]:
    out = {}
    for h, jobs in sets.items():
        res = pool.map(_mujoco_job, [(h, str(root), oid, g, cfg) for oid, g in jobs])
        out[h] = np.array([v for part in res for v in part], bool).reshape(-1, 2)
    return out


def agreement(ref: dict[str, np.ndarray], got: dict[str, np.ndarray]) -> tuple[float, float, dict]:
    per = {h: (float((ref[h][:, 0] == got[h][:, 0]).mean()), float((ref[h][:, 1] == got[h][:, 1]).mean())) for h in ref}
    return float(np.mean([p for p, _ in per.values()])), float(np.mean([s for _, s in per.values()])), per


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=Path("data/g2g-default"))
    ap.add_argument("--hands", nargs="+", default=["allegro", "human", "shadow"])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()

    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    objs = load_object_set(json.loads((args.root / "manifest.json").read_text()).get("object_set", "procedural"))
    fit, held = {}, {}
    for h in args.hands:
        both = sample(args.root, h, 2 * args.n, 0)
        rows = [(oid, i) for oid, g in both for i in range(len(g))]
        perm = np.random.default_rng(1).permutation(len(rows))
        for name, idx in (("fit", perm[:args.n]), ("held", perm[args.n:2 * args.n])):
            by: dict[str, list] = {}
            for k in sorted(idx):
                oid, i = rows[k]
                by.setdefault(oid, []).append(dict(both)[oid][i])
            (fit if name == "fit" else held)[h] = [(oid, np.stack(v)) for oid, v in by.items()]
    sap_cfg = PhysicsTestConfig(workers=args.workers)
    t0 = time.time()
    ref = {}
    for part in (fit, held):
        for h, jobs in part.items():
            recs = [r for rs in judge_many(load_hand(h), [(objs.get(o), g) for o, g in jobs], sap_cfg) for r in rs]
            ref[(id(part), h)] = np.array([(r.success, r.strict_success) for r in recs], bool)
    ref_fit = {h: ref[(id(fit), h)] for h in fit}
    ref_held = {h: ref[(id(held), h)] for h in held}
    print(f"SAPIEN on {sum(len(v) for v in ref.values())} grasps: {time.time() - t0:.0f} s", flush=True)

    base = PhysicsTestConfig(engine="mujoco", workers=1)
    history = []
    with ProcessPoolExecutor(args.workers) as pool:
        def score(mj: MujocoEngineConfig) -> tuple[float, float, dict]:
            t = time.time()
            got = mujoco_verdicts(pool, fit, args.root, dataclasses.replace(base, mujoco=mj))
            a = agreement(ref_fit, got)
            history.append({"mujoco": dataclasses.asdict(mj), "fit_paper": a[0], "fit_strict": a[1], "s": time.time() - t})
            print(f"  {a[0] * 100:5.1f} / {a[1] * 100:5.1f} %  {dataclasses.asdict(mj)}  ({time.time() - t:.0f} s)", flush=True)
            return a

        best = MujocoEngineConfig()
        best_score = score(best)
        for _ in range(args.passes):
            for key, values in CANDIDATES.items():
                for v in values:
                    if getattr(best, key) == v:
                        continue
                    cand = dataclasses.replace(best, **{key: v})
                    s = score(cand)
                    if (s[0], s[1]) > (best_score[0], best_score[1]):
                        best, best_score = cand, s
        default_held = agreement(ref_held, mujoco_verdicts(pool, held, args.root, base))
        tuned_held = agreement(ref_held, mujoco_verdicts(pool, held, args.root, dataclasses.replace(base, mujoco=best)))
    report = {"n_per_hand": args.n, "hands": args.hands, "best": dataclasses.asdict(best),
              "fit": {"default": history[0]["fit_paper"], "tuned": best_score[0]},
              "held_out": {"default": {"paper": default_held[0], "strict": default_held[1], "per_hand": default_held[2]},
                           "tuned": {"paper": tuned_held[0], "strict": tuned_held[1], "per_hand": tuned_held[2]}},
              "sapien_success": {h: float(ref_held[h][:, 0].mean()) for h in ref_held},
              "history": history}
    print(json.dumps({k: v for k, v in report.items() if k != "history"}, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
