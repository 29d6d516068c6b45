"""Physics success of a trained bridge against the two references on held-out objects (issue 8's acceptance check).

``compare_on_test(bridge_dir)`` observes ``per_object`` successful source grasps of every test object, translates
them with the bridge, the random-latent decoder and the palm-copy reference, and runs the six-push test on all.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.data.observe import observe
from g2g.method.grasp_pool import HandGraspPool, surface_observation
from g2g.method.references import PalmCopyTranslator, RandomLatentTranslator
from g2g.method.runs import load_vae, read_run_config
from g2g.method.vae_stage import grasp_errors
from g2g.objects import load_object_set
from g2g.translator import TranslationQuery


def compare_on_test(bridge_dir: str | Path, per_object: int = 8, samples: int = 1, seed: int = 0,
                    device: str = "cpu", steps: int | None = None) -> dict[str, Any]:
    """{method: {success, strict_success (if recorded), grasps, seconds_per_grasp}} on the test split."""
    from g2g.method.translators import load_translator  # late: tests patch g2g.method.translators.load_translator
    from g2g.physics.judging import judge  # late: tests patch g2g.physics.judging.judge

    bridge = load_translator(bridge_dir, device, steps=steps)
    parts = bridge.parts
    cfg = parts.cfg
    objects = load_object_set(cfg.objects)
    src_pool = HandGraspPool(cfg.data.root, parts.src_hand, objects, "test")
    tgt_train = HandGraspPool(cfg.data.root, parts.tgt_hand, objects, "train")
    mean_q = torch.as_tensor(tgt_train.all_g()[:, 9:].mean(0))
    methods = {"bridge": bridge, "random_latent": RandomLatentTranslator(parts),
               "palm_copy_mean_joints": PalmCopyTranslator(parts.src_hand, parts.tgt_hand, mean_q)}
    rng = np.random.default_rng(seed)
    grasps: dict[str, list[tuple[str, torch.Tensor]]] = {m: [] for m in methods}
    seconds = {m: 0.0 for m in methods}
    for oid in src_pool.object_ids:
        g_all = src_pool.g[oid]
        rows = rng.choice(len(g_all), size=min(per_object, len(g_all)), replace=False)
        g_src = torch.as_tensor(g_all[rows])
        obs = observe(parts.src_hand, objects.get(oid), g_src, cfg.loader.observation, seed=int(rng.integers(2**31)))
        query = TranslationQuery(oid, objects.get(oid), obs, g_src)
        for name, tr in methods.items():
            gen = torch.Generator(device=device).manual_seed(seed)
            res = tr.translate(query, num_samples=samples, generator=gen)
            grasps[name].append((oid, res.g.reshape(-1, res.g.shape[-1])))
            seconds[name] += res.seconds
    out: dict[str, Any] = {}
    for name, items in grasps.items():
        t0 = time.time()
        recs = []
        for oid, g in items:
            recs.extend(judge(parts.tgt_hand, objects.get(oid), parts.tgt_hand.clamp(g.double()).float(),
                                         cfg.physics))
        n = len(recs)
        row = {"grasps": n, "success": float(np.mean([bool(r.success) for r in recs])),
               "seconds_per_grasp": seconds[name] / max(1, n), "physics_seconds": time.time() - t0}
        if recs and hasattr(recs[0], "strict_success"):
            row["strict_success"] = float(np.mean([bool(getattr(r, "strict_success")) for r in recs]))
        out[name] = row
    out["_setup"] = {"test_objects": len(src_pool.object_ids), "per_object": per_object, "samples": samples,
                     "source": parts.src_hand.name, "target": parts.tgt_hand.name,
                     "steps": bridge.sampler.cfg.steps}
    return out


def vae_reconstruction_check(vae_dir: str | Path, per_object: int = 8, seed: int = 0) -> dict[str, Any]:
    """Held-out objects: the VAE's reconstruction errors (param L2 as in the paper's VAE table, translation,
    rotation, joints) and the physics success of decoded reconstructions beside that of the very grasps they
    reconstruct (re-judged by the same test, so the two rates are comparable)."""
    from g2g.physics.judging import judge  # late: tests patch g2g.physics.judging.judge

    cfg = read_run_config(vae_dir)
    vae, hand = load_vae(vae_dir)
    objects = load_object_set(cfg.objects)
    pool = HandGraspPool(cfg.data.root, hand, objects, "test")
    rng = np.random.default_rng(seed)
    originals, recons, reconstructed, truth = [], [], [], []
    for oid in pool.object_ids:
        g_all = pool.g[oid]
        g = torch.as_tensor(g_all[rng.choice(len(g_all), size=min(per_object, len(g_all)), replace=False)])
        pts = surface_observation(hand, g, cfg.loader.observation.hand_points, rng)
        with torch.no_grad():
            g_hat = vae.reconstruct(pts)
        reconstructed.append(g_hat)
        truth.append(g)
        originals.extend(judge(hand, objects.get(oid), g, cfg.physics))
        recons.extend(judge(hand, objects.get(oid), g_hat, cfg.physics))
    errors = grasp_errors(torch.cat(reconstructed), torch.cat(truth))  # means over every held-out grasp
    n = int(errors.pop("n"))
    rate = lambda recs: float(np.mean([bool(r.success) for r in recs]))  # noqa: E731
    out = {"hand": hand.name, "test_objects": len(pool.object_ids), "grasps": n, **errors,
           "success_reconstructed": rate(recons), "success_original": rate(originals)}
    if recons and hasattr(recons[0], "strict_success"):
        out["strict_success_reconstructed"] = float(np.mean([bool(r.strict_success) for r in recons]))
        out["strict_success_original"] = float(np.mean([bool(r.strict_success) for r in originals]))
    return out
