"""Best of K verified by a second physics engine, scored offline (issue 30): how much of the gap between the
contact-energy pick and the best possible pick would a quick simulation close?

On the rows of sweeps/selection_study.toml (every one of the K candidates of each source judged by the tables'
judge, SAPIEN), this judges every candidate again with another engine (``--engine``, default CPU MuJoCo: the
verifier a user could run at translation time) and picks, per source, the lowest-energy candidate among those
the verifier passes (strictly, then at all), else the lowest-energy one. It reports the SAPIEN verdicts of the
picks beside the energy rule alone, the first draw and the best possible pick. The verifier never sees SAPIEN's
verdicts; the pick is scored by them.

    python bench/verify_study.py sweeps/selection_study.toml --root runs/device [--engine mujoco] [--json OUT]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from selection_study import _eval_stage, features, print_rules, row_table  # noqa: E402


def verdicts(cfg, table, engine: str, workers: int) -> dict[tuple[str, int], np.ndarray]:
    """Per source: (K, 2) bool, the verifier's (success, strict) of each candidate."""
    from g2g.method.runs import build_hand
    from g2g.objects import load_object_set
    from g2g.physics.judging import judge_many

    hand = build_hand(cfg.target_hand)
    objects = load_object_set(cfg.objects)
    physics = dataclasses.replace(cfg.physics, engine=engine)
    keys_of: dict[str, list] = defaultdict(list)
    for key in sorted(table):
        keys_of[key[0]].append(key)
    jobs = [(objects.get(oid), torch.as_tensor(np.stack([c[1] for k in keys for c in table[k]])))
            for oid, keys in keys_of.items()]
    out: dict[tuple[str, int], np.ndarray] = {}
    for (oid, keys), recs in zip(keys_of.items(), judge_many(hand, jobs, physics, workers)):
        v = np.array([(r.success, r.strict_success) for r in recs], bool)
        k_per = len(table[keys[0]])
        for i, key in enumerate(keys):
            out[key] = v[i * k_per:(i + 1) * k_per]
    return out


def pick(energy: np.ndarray, ok: np.ndarray | None) -> int:
    """The lowest-energy candidate among ``ok`` (all when none is ok)."""
    e = np.where(np.isfinite(energy), energy, np.inf)
    if ok is not None and ok.any():
        e = np.where(ok, e, np.inf)
    return int(np.argmin(e))


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep")
    p.add_argument("--root", default="runs/device")
    p.add_argument("--engine", default="mujoco", help="the verifier's physics engine (registry kind physics_engine)")
    p.add_argument("--contacts", type=int, default=8, choices=(4, 6, 8, 12),
                   help="contacts of the energy's distance term (guidance.select_contacts; the design's is 8)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", default="")
    a = p.parse_args(argv)
    from g2g.experiments.runner import plan_sweep
    from g2g.experiments.sweep import parse_sweep

    sweep = parse_sweep(a.sweep)
    root = Path(a.root)
    results: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for pr in plan_sweep(sweep, sweep.only(None), root):
        if not (root / "stages" / _eval_stage(pr).id / "metrics.records.jsonl").is_file():
            print(f"{pr.run.name}: not judged yet, left out", file=sys.stderr)
            continue
        table = row_table(pr, root / "stages")
        feats = features(pr.cfg, table)
        t0 = time.perf_counter()
        ver = verdicts(pr.cfg, table, a.engine, a.workers)
        seconds = time.perf_counter() - t0
        d, nc = pr.cfg.data, a.contacts
        n_cand = sum(len(c) for c in table.values())
        agree = np.mean([x[2] == v for k, c in table.items() for x, v in zip(c, ver[k][:, 0])])
        rules = {"first draw (K = 1)": lambda k, e: 0,
                 f"energy ({d.w_pen:g} pen + {d.w_dis:g} dis, {nc} contacts): the design": lambda k, e: pick(e, None),
                 f"verified by {a.engine}, then energy": lambda k, e: pick(e, ver[k][:, 0]),
                 f"verified strictly by {a.engine}, then verified, then energy":
                     lambda k, e: pick(e, ver[k][:, 1]) if ver[k][:, 1].any() else pick(e, ver[k][:, 0]),
                 "any candidate passes (upper bound)": None}
        for name, rule in rules.items():
            ok = strict = 0
            for k, cands in table.items():
                if rule is None:
                    ok += any(c[2] for c in cands)
                    strict += any(c[3] for c in cands)
                    continue
                f = feats[k]
                j = rule(k, d.w_pen * f["pen"] + d.w_dis * f[f"dis{nc}"])
                ok += cands[j][2]
                strict += cands[j][3]
            results[name]["success"].append(100.0 * ok / len(table))
            results[name]["strict"].append(100.0 * strict / len(table))
        results["verifier agrees with SAPIEN (paper verdict, every candidate)"]["success"].append(100.0 * agree)
        results[f"{a.engine} seconds a candidate"]["success"].append(seconds / n_cand)
        print(f"{pr.run.name}: {len(table)} sources, {n_cand} candidates judged by {a.engine} in {seconds:.0f} s",
              file=sys.stderr)
    print_rules(results, "SAPIEN success %")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
