"""Agreement of the two judges (SAPIEN / PhysX, MuJoCo) on stored dataset grasps, per hand.

    python bench/bench_engines.py --root data/g2g-default --n 100 --hands allegro human

Same grasp sample as bench_flips.py (``--n`` per hand, uniformly over the hand's files, seed
``--seed``), same PhysicsTestConfig for both engines. Prints, per hand, the agreement of the paper's
verdict and of the strict one, the 2x2 counts, and for every disagreement the reasons and the
measurements that explain it (max push displacement, settle drift, contacts) in both engines.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_flips import sample  # noqa: E402

from g2g.physics import PhysicsTestConfig, run_physics_tests, start_pool  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=Path("data/g2g-default"))
    ap.add_argument("--hands", nargs="+", default=["allegro", "human"])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()

    from g2g.hands import load_hand
    from g2g.objects import load_object_set
    from g2g.physics.mujoco_engine import run_mujoco_test

    cfg = PhysicsTestConfig(workers=args.workers)
    objs = load_object_set(json.loads((args.root / "manifest.json").read_text()).get("object_set", "procedural"))
    start_pool(args.workers)
    result = {}
    rows = []
    for h in args.hands:
        hand = load_hand(h)
        jobs = [(objs.get(o), g) for o, g in sample(args.root, h, args.n, args.seed)]
        sap = [r for rs in run_physics_tests(hand, jobs, cfg) for r in rs]
        t = time.process_time()
        muj = [r for obj, g in jobs for r in run_mujoco_test(hand, obj, g, cfg)]
        mj_cpu = (time.process_time() - t) / max(1, len(muj))
        a = np.array([r.success for r in sap])
        b = np.array([r.success for r in muj])
        sa = np.array([r.strict_success for r in sap])
        sb = np.array([r.strict_success for r in muj])
        rows.append(f"| {h} | {len(a)} | {100 * a.mean():.0f} / {100 * b.mean():.0f} | {100 * (a == b).mean():.0f} % | "
                    f"{int((a & b).sum())} / {int((~a & ~b).sum())} / {int((a & ~b).sum())} / {int((~a & b).sum())} | "
                    f"{100 * sa.mean():.0f} / {100 * sb.mean():.0f} | {100 * (sa == sb).mean():.0f} % | {1000 * mj_cpu:.0f} ms |")
        print(f"\n{h}: disagreements (paper verdict)")
        for r, q in zip(sap, muj):
            if r.success != q.success:
                print(f"  {r.object_id:12s} #{r.index:3d}  SAPIEN {r.reason:10s} max {1000 * r.max_displacement:5.1f} mm drift "
                      f"{1000 * r.settle_displacement:5.1f} contacts {r.num_contacts:3d} | MuJoCo {q.reason:10s} max "
                      f"{1000 * q.max_displacement:5.1f} mm drift {1000 * q.settle_displacement:5.1f} contacts {q.num_contacts:3d} "
                      f"| pen {1000 * r.penetration:4.1f} mm")
        result[h] = {"sapien": [r.to_dict() for r in sap], "mujoco": [r.to_dict() for r in muj]}
    print("\n| hand | grasps | success SAPIEN / MuJoCo % | agreement | both pass / both fail / SAPIEN only / MuJoCo only "
          "| strict SAPIEN / MuJoCo % | strict agreement | MuJoCo CPU per grasp |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))
    if args.out:
        args.out.write_text(json.dumps(result))


if __name__ == "__main__":
    main()
