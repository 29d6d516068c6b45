"""Other features for best-of-K selection, scored offline on the selection study's judged candidates (issue 30).

bench/selection_study.py scores weightings of the contact energy; this scores what else a selector could see without
physics: the candidates' consensus (mean distance to the other K - 1 in parameter space: the medoid), how many links
or fingertips lie within 2, 5 or 10 mm of the surface, the deepest penetration, fingertip distances, each alone, as
the first key before the energy, or added to the energy (both over their per-source median); and a logistic model
over all of them, fitted on one seed's verdicts and scored on the other two (the same test objects: optimistic).

    python bench/selection_features.py sweeps/selection_study.toml --root runs/device [--sdf-grid 64]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import selection_study as study  # noqa: E402  (bench/ is not a package)

THRESHOLDS_MM = (2, 5, 10)


def extra_features(cfg, table, sdf_grid: int) -> dict:
    """Per source: the energy terms of selection_study.features plus the features named in the module doc."""
    from g2g.method.runs import build_hand

    hand = build_hand(cfg.target_hand)
    link = hand.contact_candidate_link

    def columns(obj, g):
        d_cc, d_sp, d_ft = (obj.sdf(f(g)) for f in (hand.contact_candidates, hand.surface_points, hand.fingertips))
        cols = {}
        for mm in THRESHOLDS_MM:
            near = (d_cc.abs() < mm / 1000).float()
            cols[f"links{mm}"] = (torch.zeros(len(g), int(link.max()) + 1).index_add_(1, link, near) > 0).sum(1)
            cols[f"tips{mm}"] = (d_ft.abs() < mm / 1000).sum(1)
        cols["deepest"] = (-d_sp).clamp(min=0).max(1).values
        cols["tips_sum"], cols["tips_max"] = d_ft.abs().sum(1), d_ft.abs().max(1).values
        return cols

    feats = study.features(cfg, table, sdf_grid)
    for k, extra in study.per_source(cfg, table, sdf_grid, columns).items():
        gg = np.stack([c[1] for c in table[k]]).astype(np.float64)
        feats[k].update(extra, consensus=np.sqrt(((gg[:, None] - gg[None]) ** 2).sum(-1)).mean(1))
    return feats


def pick_rate(table, feats, energy) -> tuple[float, float]:
    """(success %, strict %) of the candidate of lowest energy(features) per source."""
    ok = strict = 0
    for k, cands in table.items():
        e = np.asarray(energy(feats[k]), dtype=np.float64)
        j = int(np.argmin(np.where(np.isfinite(e), e, np.inf)))
        ok, strict = ok + cands[j][2], strict + cands[j][3]
    return 100.0 * ok / len(table), 100.0 * strict / len(table)


def logistic_scores(train: list, test: list, target: int) -> list[tuple[float, float]]:
    """Fit p(pass) on ``train``'s candidates (target 2: success, 3: strict), pick the likeliest per source of each
    ``test`` row."""
    names = None

    def matrix(table, feats):
        nonlocal names
        names = names or sorted(n for n in next(iter(feats.values())) if not n.startswith("_"))
        X = [np.log1p(100 * np.abs(np.stack([feats[k][n] for n in names], 1))) for k in table]
        return [np.concatenate([x, x - x.mean(0, keepdims=True)], 1) for x in X]

    X = torch.tensor(np.concatenate(matrix(*train)))
    y = torch.tensor(np.concatenate([[c[target] for c in train[0][k]] for k in train[0]]), dtype=torch.float64)
    mu, sd = X.mean(0), X.std(0) + 1e-9
    w = torch.zeros(X.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([w, b], max_iter=500)

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits((X - mu) / sd @ w + b, y) + 0.5 * (w**2).sum() / len(y)
        loss.backward()
        return loss

    opt.step(closure)
    out = []
    for table, feats in test:
        logits = {k: ((torch.tensor(x) - mu) / sd @ w).detach().numpy() for k, x in zip(table, matrix(table, feats))}
        out.append(pick_rate(table, {k: {"p": -v} for k, v in logits.items()}, lambda f: f["p"]))
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("sweep")
    p.add_argument("--root", default="runs/device")
    p.add_argument("--sdf-grid", type=int, default=64, metavar="N", help="SDF lattice (0: the exact SDF)")
    a = p.parse_args(argv)
    from g2g.experiments.runner import plan_sweep
    from g2g.experiments.sweep import parse_sweep

    sweep = parse_sweep(a.sweep)
    root = Path(a.root)
    rows = []
    for pr in plan_sweep(sweep, sweep.only(None), root):
        table = study.row_table(pr, root / "stages")
        rows.append((table, extra_features(pr.cfg, table, a.sdf_grid), pr.cfg))
    d, nc = rows[0][2].data, 8

    def in_use(f):
        return d.w_pen * f["pen"] + d.w_dis * f[f"dis{nc}"]

    def rel(v):
        return v / (np.median(v) + 1e-9)

    rules = {"in use (pen + dis, 8 contacts)": in_use, "consensus (medoid)": lambda f: f["consensus"],
             "deepest penetration": lambda f: f["deepest"], "fingertip distance, sum": lambda f: f["tips_sum"],
             "fingertip distance, max": lambda f: f["tips_max"]}
    for mm in THRESHOLDS_MM:
        rules[f"most links within {mm} mm"] = lambda f, mm=mm: -f[f"links{mm}"]
        rules[f"most links within {mm} mm, then in use"] = lambda f, mm=mm: -1e6 * f[f"links{mm}"] + in_use(f)
        rules[f"most fingertips within {mm} mm, then in use"] = lambda f, mm=mm: -1e6 * f[f"tips{mm}"] + in_use(f)
    for wt in (0.1, 0.3, 1.0, 3.0):
        for name in ("consensus", "deepest", "tips_sum"):
            rules[f"in use + {wt:g} {name} (both over their median)"] = (
                lambda f, wt=wt, name=name: rel(in_use(f)) + wt * rel(f[name]))
    print("| rule | success % per seed | strict % per seed |\n| --- | --- | --- |")
    for name, rule in rules.items():
        r = [pick_rate(t, f, rule) for t, f, _ in rows]
        print(f"| {name} | {', '.join(f'{s:.1f}' for s, _ in r)} | {', '.join(f'{t:.1f}' for _, t in r)} |")
    for target, what in ((2, "success"), (3, "strict")):
        for i in range(len(rows)):
            r = logistic_scores(rows[i][:2], [x[:2] for j, x in enumerate(rows) if j != i], target)
            print(f"| logistic on every feature, fitted to seed {i}'s {what}, scored on the others | "
                  f"{', '.join(f'{s:.1f}' for s, _ in r)} | {', '.join(f'{t:.1f}' for _, t in r)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
