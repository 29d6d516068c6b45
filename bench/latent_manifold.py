"""Do the bridge's failures lie off the target hand's latent manifold? (issue 14's "why", a measured check.)

For a swept bridge row (its fit stage and its eval stage), re-run the translate stage's sampling exactly (same
source grasps, observations and seeds; the decoded grasps are checked against the stored translations) and keep
each sample's end latent z1 (standardised, as the bridge sees it). The "manifold" of a test object is the
target hand's own valid dataset grasps on it, observed and encoded by the same frozen VAE. For every translated
grasp: the distance from z1 to its nearest dataset latent, beside the same distance of each dataset latent to
its nearest other one (how dense the manifold itself is). Then the physics success of the row's grasps by
quartile of that distance, from the eval stage's per-grasp records.

    python bench/latent_manifold.py runs/cpu-default/stages/fit_bridge-062fa1f7bb838074 \
        runs/cpu-default/stages/translate-6a54d8b66e7ed8b3 runs/cpu-default/stages/eval-16089e7a97402552 \
        --out bench/results/cpu-2026-12-21/latent_manifold.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch


def nearest(a: torch.Tensor, b: torch.Tensor, exclude_self: bool = False) -> torch.Tensor:
    """Per row of ``a``: Euclidean distance to the nearest row of ``b`` (not itself when ``a`` is ``b``)."""
    d = torch.cdist(a.double(), b.double())
    if exclude_self:
        d.fill_diagonal_(float("inf"))
    return d.min(1).values


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fit_dir", type=Path, help="the row's fit_bridge stage folder")
    ap.add_argument("translate_dir", type=Path, help="the row's translate stage folder (translations/)")
    ap.add_argument("eval_dir", type=Path, help="the row's eval stage folder (metrics.records.jsonl)")
    ap.add_argument("--out", type=Path, default=None, help="JSON summary (default: print only)")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from g2g.data.observe import observe
    from g2g.data.storage import grasp_path, load_grasps
    from g2g.eval.evaluate import evaluation_objects, select_source_grasps
    from g2g.method.coupling import encode_mean
    from g2g.method.translators import load_translator
    from g2g.objects import load_object_set
    from g2g.translator import TranslationQuery

    records_path = args.eval_dir / "metrics.records.jsonl"
    for p in (args.fit_dir / "stage.json", args.translate_dir / "translations", records_path):
        if not p.exists():
            print(f"latent_manifold: {p}: not found (expected the row's fit_bridge, translate and eval stage folders)",
                  file=sys.stderr)
            return 2
    success = {}
    for line in records_path.read_text().splitlines():
        r = json.loads(line)
        success[(r["object_id"], r["source"], r["sample"])] = bool(r["success"])

    tr = load_translator(args.fit_dir, "cpu", steps=None)
    cfg, parts = tr.cfg, tr.parts
    ecfg, ocfg = cfg.eval, cfg.loader.observation
    objects = load_object_set(cfg.objects)
    root = Path(cfg.data.root)
    z1_store: list[torch.Tensor] = []
    real_decode = tr._decode

    def decode_and_keep(z: torch.Tensor) -> torch.Tensor:
        z1_store.append(z.detach().clone())
        return real_decode(z)

    tr._decode = decode_and_keep
    rows, manifold_nn, max_diff = [], [], 0.0
    for oid in evaluation_objects(objects, ecfg):
        g_src, _ = select_source_grasps(ecfg, root, tr.source_hand.name, oid)
        if len(g_src) == 0:
            continue
        g = torch.as_tensor(g_src)
        obs = observe(tr.source_hand, objects.get(oid), g, ocfg, seed=ecfg.seed)
        z1_store.clear()
        res = tr.translate(TranslationQuery(oid, objects.get(oid), obs, g), num_samples=ecfg.samples_per_grasp,
                           generator=torch.Generator().manual_seed(ecfg.seed), trajectory=True)
        z1 = z1_store[0]  # the first decode is the end point; the trajectory's decodes follow
        stored = np.load(args.translate_dir / "translations" / f"{oid}.npz")["target_g"]
        max_diff = max(max_diff, float(np.abs(res.g.numpy() - stored).max()))
        rs = load_grasps(grasp_path(root, tr.target_hand.name, oid))
        g_tgt = torch.as_tensor(rs.g[rs.success])
        tobs = observe(tr.target_hand, objects.get(oid), g_tgt, ocfg, seed=ecfg.seed + 1)
        with torch.no_grad():
            z_data = parts.tgt_std(encode_mean(parts.tgt_vae, tobs.hand_points.float()))
        manifold_nn += nearest(z_data, z_data, exclude_self=True).tolist()
        d = nearest(z1, z_data).numpy()
        k = ecfg.samples_per_grasp
        for i, dist in enumerate(d):
            key = (oid, i // k, i % k)
            if key in success:
                rows.append((float(dist), success[key]))
    dist = np.array([r[0] for r in rows])
    ok = np.array([r[1] for r in rows])
    qs = np.quantile(dist, [0.25, 0.5, 0.75])
    bins = np.digitize(dist, qs)
    by_quartile = [{"distance_range": [float(dist[bins == b].min()), float(dist[bins == b].max())],
                    "grasps": int((bins == b).sum()), "success": float(ok[bins == b].mean())} for b in range(4)]
    from scipy.stats import spearmanr

    rho = spearmanr(dist, ok.astype(float))
    out = {
        "fit_dir": str(args.fit_dir), "eval_dir": str(args.eval_dir), "grasps": int(len(rows)),
        "reproduced_max_abs_diff": max_diff, "latent_dim": int(z1.shape[1]),
        "translation_nn_distance": {"median": float(np.median(dist)), "mean": float(dist.mean())},
        "dataset_nn_distance": {"median": float(np.median(manifold_nn)), "mean": float(np.mean(manifold_nn)),
                                "count": len(manifold_nn)},
        "success_passed": {"median_distance": float(np.median(dist[ok])) if ok.any() else None,
                           "count": int(ok.sum())},
        "success_failed": {"median_distance": float(np.median(dist[~ok])) if (~ok).any() else None,
                           "count": int((~ok).sum())},
        "by_quartile": by_quartile, "spearman_distance_vs_success": [float(rho.statistic), float(rho.pvalue)],
    }
    print(json.dumps(out, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
