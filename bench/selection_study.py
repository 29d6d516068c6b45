"""Score best-of-K selection rules offline on rows whose every draw was judged (issue 30).

A row of sweeps/selection_study.toml judges all K samples of each source grasp; its K samples are exactly the K
candidates a `guidance.candidates = K` row draws (same generator, same order). For each rule this picks one
candidate per source from its features alone (never the verdicts) and reports the picked candidates' success and
strict success, beside the first draw (K = 1), the best possible pick (any candidate passes) and the rule in use
(w_pen E_pen + w_dis E_dis), which must reproduce the guidance_best8 rows.

    python bench/selection_study.py sweeps/selection_study.toml --root runs/device [--json OUT] [--sdf-grid N]

``--sdf-grid N`` scores every rule on an N^3 lattice of each object's SDF (guidance.sdf_grid) instead of the exact
mesh SDF: the same verdicts, so the difference is the lattice's alone.

Rules are weightings of the contact-energy terms (g2g.method.object_energy: penetration, contact distance over
the n contact candidates nearest the surface, force closure); the rule in use takes the row's [data] w_pen and
w_dis and guidance.num_contacts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch


def _eval_stage(planned) -> Path:
    return next(n for n in planned.nodes if n.kind == "eval")


def row_table(planned, store: Path):
    """{(object_id, source): [(sample, g, success, strict)]} from the row's eval records."""
    node = _eval_stage(planned)
    path = store / node.id / "metrics.records.jsonl"
    if not path.is_file():
        raise SystemExit(f"selection_study: {path}: no records (run `g2g sweep` on the study first)")
    table: dict[tuple[str, int], list] = defaultdict(list)
    for line in path.read_text().splitlines():
        r = json.loads(line)
        table[(r["object_id"], int(r["source"]))].append(
            (int(r["sample"]), np.asarray(r["g"], dtype=np.float32), bool(r["success"]), bool(r["strict_success"])))
    for v in table.values():
        v.sort(key=lambda t: t[0])
    return table


CONTACT_COUNTS = (4, 6, 8, 12)
"""Contact counts of the contact-distance term scored (guidance.select_contacts; the guided steps use 4)."""


def per_source(cfg, table, sdf_grid: int, columns) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    """Per source: ``columns(obj, g)`` ({name: (N,) tensor or array} over all of an object's candidates g, N = the
    object's sources x K), computed one object at a time and split back to each source's K candidates (float64).
    ``sdf_grid`` > 0: ``obj`` answers its SDF from that lattice (g2g.objects.sdfgrid)."""
    from g2g.objects import load_object_set
    from g2g.objects.sdfgrid import cached_grid_object

    objects = load_object_set(cfg.objects)
    out = {}
    by_obj: dict[str, list] = defaultdict(list)
    for key in table:
        by_obj[key[0]].append(key)
    for oid, keys in sorted(by_obj.items()):
        obj = cached_grid_object(objects.get(oid), sdf_grid)
        g = torch.as_tensor(np.stack([c[1] for k in keys for c in table[k]]))
        with torch.no_grad():
            cols = {name: np.asarray(v, dtype=np.float64) for name, v in columns(obj, g).items()}
        i = 0
        for k in keys:
            n = len(table[k])
            out[k] = {name: v[i:i + n] for name, v in cols.items()}
            i += n
    return out


def features(cfg, table, sdf_grid: int = 0) -> dict[tuple[str, int], dict[str, np.ndarray]]:
    """Per source: the K candidates' pen, fc and dis<n> terms (the guidance energy's with n contacts), on the CPU;
    ``sdf_grid`` > 0: on that lattice of the object's SDF (g2g.objects.sdfgrid)."""
    from g2g.method.object_energy import ContactEnergy
    from g2g.method.runs import build_hand

    hand = build_hand(cfg.target_hand)
    energies = {n: ContactEnergy(hand, cfg.data, cfg.data.w_pen, cfg.data.w_dis, n, 1.0) for n in CONTACT_COUNTS}

    def columns(obj, g):
        cols = {}
        for n, energy in energies.items():
            t = energy.terms(obj, g)
            cols[f"dis{n}"] = t["dis"].numpy()
            if n == cfg.guidance.num_contacts:
                cols["pen"], cols["fc"] = t["pen"].numpy(), t["fc"].numpy()
        return cols

    return per_source(cfg, table, sdf_grid, columns)


def score(table, feats, weights) -> tuple[float, float]:
    """(success %, strict %) of the candidates picked by the lowest w_pen pen + w_dis dis<n> + w_fc fc."""
    wp, wd, n, wf = weights
    ok = strict = 0
    for k, cands in table.items():
        f = feats[k]
        e = wp * f["pen"] + wd * f[f"dis{n}"] + wf * f["fc"]
        e = np.where(np.isfinite(e), e, np.inf)
        j = int(np.argmin(e))
        ok += cands[j][2]
        strict += cands[j][3]
    n_src = max(1, len(table))
    return 100.0 * ok / n_src, 100.0 * strict / n_src


def ms(v: list[float]) -> str:
    """Mean ± standard error over seeds."""
    se = float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else float("nan")
    return f"{float(np.mean(v)):.1f} ± {se:.1f}"


def print_rules(results: dict[str, dict[str, list[float]]], success: str = "success %") -> None:
    """The rules' table, mean ± standard error over seeds and each seed's figures (a row without ``strict``:
    its cell left empty)."""
    print(f"| rule | {success} | strict % | (per seed: success / strict) |\n| --- | --- | --- | --- |")
    for name, r in results.items():
        per = ", ".join(f"{s:.1f} / {t:.1f}" for s, t in zip(r["success"], r.get("strict", [])))
        strict = ms(r["strict"]) if r.get("strict") else ""
        print(f"| {name} | {ms(r['success'])} | {strict} | {per} |")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep")
    p.add_argument("--root", default="runs/device")
    p.add_argument("--json", default="")
    p.add_argument("--smoke", action="store_true", help="the sweep's [smoke] variant")
    p.add_argument("--sdf-grid", type=int, default=0, metavar="N", help="score on an N^3 SDF lattice (0: exact)")
    a = p.parse_args(argv)
    from g2g.experiments.runner import plan_sweep
    from g2g.experiments.sweep import parse_sweep

    sweep = parse_sweep(a.sweep, smoke=a.smoke)
    root = Path(a.root)
    planned = plan_sweep(sweep, sweep.only(None), root)
    results: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for pr in planned:
        if not (root / "stages" / _eval_stage(pr).id / "metrics.records.jsonl").is_file():
            print(f"{pr.run.name}: not judged yet, left out", file=sys.stderr)
            continue
        table = row_table(pr, root / "stages")
        feats = features(pr.cfg, table, a.sdf_grid)
        d = pr.cfg.data
        nc = pr.cfg.guidance.num_contacts
        rules = {
            "first draw (K = 1)": None,
            "any candidate passes (upper bound)": "oracle",
            f"in use: {d.w_pen:g} pen + {d.w_dis:g} dis ({nc} contacts)": (d.w_pen, d.w_dis, nc, 0.0),
            "pen only": (1.0, 0.0, nc, 0.0),
            f"dis only ({nc} contacts)": (0.0, 1.0, nc, 0.0),
        }
        for n in CONTACT_COUNTS:
            if n != nc:
                rules[f"pen + dis, {n} contacts (guidance.select_contacts = {n})"] = (d.w_pen, d.w_dis, n, 0.0)
        for wf in (0.1, 1.0, 10.0):
            rules[f"in use + {wf:g} fc"] = (d.w_pen, d.w_dis, nc, wf)
        n = len(table)
        for name, w in rules.items():
            if w is None:
                s = (100.0 * sum(c[0][2] for c in table.values()) / n, 100.0 * sum(c[0][3] for c in table.values()) / n)
            elif w == "oracle":
                s = (100.0 * sum(any(x[2] for x in c) for c in table.values()) / n,
                     100.0 * sum(any(x[3] for x in c) for c in table.values()) / n)
            else:
                s = score(table, feats, w)
            results[name]["success"].append(s[0])
            results[name]["strict"].append(s[1])
        print(f"{pr.run.name}: {n} sources x {len(next(iter(table.values())))} candidates", file=sys.stderr)
    print_rules(results)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
