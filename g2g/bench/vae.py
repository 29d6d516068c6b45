"""VAE training step: ``g2g bench vae_step``: seconds per optimiser step of one hand's VAE at a preset's sizes.

A VAE step is the draw on the CPU (the batch's grasps, the random rotation of ``train.vae_rotate``, which
surface points to observe), the observation on the training device (FK of the grasps: the VAE stage runs it
there, ``SurfaceDraw``) and the network step there (encoder, decoder, the FK mesh loss, backward, Adam), under
the trainer's precision (bf16 autocast on CUDA). ``--cpu-observe`` times the FK on the CPU instead, as the
stage did before: on a GPU machine whose cores are busy (a physics pool) that FK is what slows the step.
Grasps are probes (palm poses about an object, joints mid-range: g2g.method.pretrained.probe_observations):
the cost does not depend on whether they are good ones, so no dataset is needed. Written after a GPU stretch in which the VAE stages of
conf/gpu.toml ran at 0.8 steps/s on an H200 (docs/PERFORMANCE.md): this times the parts apart.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from g2g.bench import benchmark
from g2g.config import load_config
from g2g.runtime import resolve_device


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def bench_vae_step(cfg, hand_name: str, batch: int, points: int, device: torch.device, repeats: int,
                   precision: str, rotate: bool, cpu_observe: bool = False) -> dict:
    """Median seconds of the draw, the observation and the network step over ``repeats`` steps (after a warm-up)."""
    from g2g.hands import load_hand  # light: g2g bench imports every benchmark module to list them
    from g2g.method.grasp_pool import observe_surface, random_rotations, rotate_grasps, surface_subset
    from g2g.method.pretrained import probe_observations
    from g2g.models.vae import HandVAE

    hand = load_hand(hand_name)
    vae = HandVAE(cfg.vae, hand).to(device).train()
    opt = torch.optim.Adam(vae.parameters(), lr=1e-4)
    bf16 = precision == "bf16" or (precision == "auto" and device.type == "cuda")
    rng = np.random.default_rng(0)
    pool = probe_observations(hand, 4 * batch, seed=0)  # palm poses about an object, joints mid-range
    draw_s, observe_s, step_s, fk_s = [], [], [], []
    for i in range(repeats + 1):
        t0 = time.perf_counter()
        g = pool[rng.choice(len(pool), batch)]
        if rotate:
            g = rotate_grasps(g, random_rotations(batch, rng))
        idx = surface_subset(batch, hand.num_surface_points, points, rng)
        if cpu_observe:
            pts = observe_surface(hand, g, idx)
        t1 = time.perf_counter()
        g = g.to(device)
        pts = pts.to(device) if cpu_observe else observe_surface(vae.hand, g, idx)
        _sync(device)
        t2 = time.perf_counter()
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=bf16):
            loss, _ = vae.loss(pts, g)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(vae.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        _sync(device)
        t3 = time.perf_counter()
        with torch.no_grad():
            vae.hand.mesh_vertices(g)
        _sync(device)
        t4 = time.perf_counter()
        if i:  # the first step warms up kernels and allocators
            draw_s.append(t1 - t0)
            observe_s.append(t2 - t1)
            step_s.append(t3 - t2)
            fk_s.append(t4 - t3)
    params = sum(p.numel() for p in vae.parameters())
    row = {"hand": hand_name, "batch": batch, "points": points, "encoder": cfg.vae.encoder.name,
           "latent": cfg.vae.latent_dim, "params_M": round(params / 1e6, 3), "precision": "bf16" if bf16 else "fp32",
           "rotate": rotate, "observe_on": "cpu" if cpu_observe else str(device),
           "draw_s": float(np.median(draw_s)), "observe_s": float(np.median(observe_s)),
           "network_step_s": float(np.median(step_s)), "mesh_fk_s": float(np.median(fk_s))}
    row["steps_per_s"] = 1.0 / (row["draw_s"] + row["observe_s"] + row["network_step_s"])
    if device.type == "cuda":
        row["peak_gib"] = torch.cuda.max_memory_allocated(device) / 2**30
    return row


@benchmark("vae_step", "VAE training step of one hand at a preset's sizes: CPU observation draw vs network step")
def vae_step(argv: list[str] | None = None) -> dict:
    """Seconds per VAE training step, the CPU draw and the device's network step apart."""
    from g2g.experiment import ExperimentConfig  # light: g2g bench imports every benchmark module to list them

    ap = argparse.ArgumentParser(prog="g2g bench vae_step", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="conf/gpu.toml", help="config whose [vae] sizes and batch are timed")
    ap.add_argument("--hands", nargs="+", default=["allegro", "human"])
    ap.add_argument("--batch", type=int, default=0, help="grasps per step (0 = the preset's train.vae_batch_size)")
    ap.add_argument("--points", type=int, default=0, help="hand points (0 = the preset's loader.observation.hand_points)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda")
    ap.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"])
    ap.add_argument("--no-rotate", action="store_true", help="leave out train.vae_rotate's random rotations")
    ap.add_argument("--cpu-observe", action="store_true", help="run the observation FK on the CPU (the old stage)")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = leave)")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.batch < 0 or args.points < 0:
        ap.error("--repeats must be >= 1 and --batch / --points >= 0")
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        cfg = load_config(ExperimentConfig, args.preset)
    except (OSError, ValueError) as err:
        ap.error(f"--preset {args.preset}: {str(err).splitlines()[0]}")

    device = resolve_device(args.device)
    batch = args.batch or cfg.train.vae_batch_size
    points = args.points or cfg.loader.observation.hand_points
    rows = []
    for hand in args.hands:
        rows.append(bench_vae_step(cfg, hand, batch, points, device, args.repeats, args.precision,
                                   not args.no_rotate, args.cpu_observe))
        print(rows[-1], flush=True)
    return {"device": str(device), "preset": args.preset, "threads": torch.get_num_threads(), "rows": rows}
