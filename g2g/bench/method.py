"""P1 (inference) and P4 (bridge training step) at the paper's size: ``g2g bench inference`` / ``g2g bench train_step``.

P1: two U-ViTs (12 x 512, 8 heads), a 768-d latent, 520 tokens (time, hand, global object, 512 local object
tokens, 5 anchors), Euler-Maruyama; amortised ms per grasp for each batch size, fp32 and bf16 autocast, and the
bf16-vs-fp32 difference of the sampled latents. The object tokens come from the encoder once per object (they do
not change with the step), so they are inputs here.
P4: one optimiser step at batch ``--batch`` (one object's OT minibatch under the pose cost, exact OT),
forward + backward of both nets; shares of OT, data (bridge sampling) and network.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import torch

from g2g.bench import benchmark
from g2g.bridge.graphs import GraphedSampler


def _sync() -> None:
    if torch.cuda.is_available():
        torch.cuda.synchronize()


@dataclass(frozen=True)
class NetSizes:
    """What the benchmarked nets are built at: the paper's by default, a config's with :func:`preset_sizes`."""

    latent: int = 768
    global_dim: int = 128
    tokens: int = 512
    local_dim: int = 4
    backbone: Any = None
    """A backbone config whose fields override the named backbone's defaults where the field exists."""


def preset_sizes(path: str | None) -> NetSizes:
    """The bridge sizes of a config file (e.g. conf/tiny.toml); the paper's without one."""
    if path is None:
        return NetSizes()
    from g2g.config import load_config
    from g2g.experiment import ExperimentConfig

    cfg = load_config(ExperimentConfig, path)
    return NetSizes(latent=cfg.vae.latent_dim, global_dim=cfg.object_encoder.global_dim,
                    tokens=cfg.object_encoder.num_tokens, local_dim=cfg.object_encoder.local_dim,
                    backbone=cfg.bridge.backbone)


def add_size_args(ap: argparse.ArgumentParser) -> None:
    """--preset, and --tokens / --depth / --dim / --latent over it (e.g. the paper's 512 tokens at a CPU width)."""
    ap.add_argument("--preset", default=None, help="take the bridge sizes of this config (e.g. conf/tiny.toml)")
    ap.add_argument("--tokens", type=int, default=None, help="local object tokens M (paper: 512)")
    ap.add_argument("--depth", type=int, default=None, help="U-ViT depth (paper: 12)")
    ap.add_argument("--dim", type=int, default=None, help="U-ViT width (paper: 512; heads = dim / 64, at least 1)")
    ap.add_argument("--latent", type=int, default=None, help="latent width (paper: 768)")


def sizes_from_args(args: argparse.Namespace, backbones: list[str]) -> NetSizes:
    """The NetSizes of --preset with the size flags applied (U-ViT fields only where a flag is given)."""
    sizes = preset_sizes(args.preset)
    if args.tokens is not None:
        sizes = dataclasses.replace(sizes, tokens=args.tokens)
    if args.latent is not None:
        sizes = dataclasses.replace(sizes, latent=args.latent)
    fields = {k: v for k, v in (("depth", args.depth), ("dim", args.dim)) if v is not None}
    if args.dim is not None:
        fields["heads"] = max(1, args.dim // 64)
    if fields:
        from g2g.config import make_component_config

        base = sizes.backbone if sizes.backbone is not None and hasattr(sizes.backbone, "depth") else \
            make_component_config("bridge_net", backbones[0])
        sizes = dataclasses.replace(sizes, backbone=dataclasses.replace(base, **fields))
    return sizes


def paper_nets(device: torch.device, sizes: NetSizes = NetSizes(), backbone: str = "uvit"):
    from g2g.config import make_component_config
    from g2g.method.bridge_stage import BridgeNets

    cfg = make_component_config("bridge_net", backbone)  # defaults are the paper's sizes
    if sizes.backbone is not None:  # the preset's sizes, carried over to the named backbone where the field exists
        names = {f.name for f in dataclasses.fields(cfg)} - {"name"}
        cfg = dataclasses.replace(cfg, **{f.name: getattr(sizes.backbone, f.name)
                                          for f in dataclasses.fields(sizes.backbone) if f.name in names})
    nets = BridgeNets(cfg, latent_dim=sizes.latent, object_global_dim=sizes.global_dim,
                      object_local_dim=3 + sizes.local_dim, num_anchors=5)
    return nets.to(device), cfg


def condition(n: int, device: torch.device, sizes: NetSizes = NetSizes(), objects: int = 1):
    """n samples' conditions over ``objects`` objects (n / objects grasps each, one after another, each object's
    tokens expanded over its grasps as the loader builds them), anchors per sample."""
    from g2g.models.condition import BridgeCondition

    if objects < 1 or n % objects:
        raise ValueError(f"--objects must divide the batch {n}, got {objects}")
    g = torch.Generator(device="cpu").manual_seed(0)
    glob = torch.randn(objects, sizes.global_dim, generator=g).to(device)
    loc = torch.randn(objects, sizes.tokens, 3 + sizes.local_dim, generator=g).to(device)
    anc = torch.randn(n, 5, 3, generator=g).to(device) * 0.05
    if objects == 1:
        glob, loc = glob.expand(n, -1), loc.expand(n, -1, -1)
    else:
        glob, loc = glob.repeat_interleave(n // objects, 0), loc.repeat_interleave(n // objects, 0)
    return BridgeCondition(object_global=glob, object_local=loc, anchors=anc)


def _compile_nets(nets: torch.nn.Module) -> None:
    """torch.compile each net; the cached U-ViTs' per-step part (``run_query``), which the drift functions call."""
    for name in ("v", "s"):
        m = getattr(nets, name)
        if hasattr(m, "run_query"):
            m.run_query = torch.compile(m.run_query, dynamic=False)
        else:
            setattr(nets, name, torch.compile(m, dynamic=False))


@torch.no_grad()
def bench_inference(batches: list[int], steps: int, device: torch.device, repeats: int = 3,
                    backbone: str = "uvit", compile: bool = False, sizes: NetSizes = NetSizes(),
                    graphs: bool = False, fine_steps: int = 0) -> dict:
    from g2g import registry
    from g2g.config import make_component_config

    nets, _ = paper_nets(device, sizes, backbone)
    nets.eval()
    if compile:
        _compile_nets(nets)
    scfg = make_component_config("sampler", "euler_maruyama")
    scfg.steps = steps
    scfg.fine_steps = fine_steps  # the two-rate grid: `steps` to 1 - fine_span, then this many (0: uniform)
    sampler = registry.build("sampler", scfg)
    out = {"backbone": backbone, "compiled": compile, "cuda_graphs": graphs, "params_per_net": sum(p.numel() for p in nets.parameters()) // 2,
           "steps": steps, "fine_steps": fine_steps, "rows": []}
    for B in batches:
        cond = condition(B, device, sizes)
        z0 = torch.randn(B, sizes.latent, device=device)
        res = {}
        for mode in ("fp32", "bf16"):
            ctx = torch.autocast(device.type, dtype=torch.bfloat16) if mode == "bf16" else torch.autocast(device.type, enabled=False)

            graphed = GraphedSampler(nets, sampler, 0.1) if graphs else None

            def run():
                gen = torch.Generator(device=device).manual_seed(0)
                with ctx:
                    if graphed is not None:  # the first call captures, the timed ones replay
                        return graphed.sample(cond, z0, gen).float()
                    v, s = nets.drift_fns(cond)
                    return sampler.sample(v, s, z0, 0.1, generator=gen)[0].float()

            z1 = run()
            _sync()
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                run()
                _sync()
                times.append(time.perf_counter() - t0)
            res[mode] = {"s_per_batch": min(times), "ms_per_grasp": 1e3 * min(times) / B, "z1": z1}
        diff = (res["bf16"]["z1"] - res["fp32"]["z1"]).abs()
        out["rows"].append({"batch": B, **{f"{m}_ms_per_grasp": res[m]["ms_per_grasp"] for m in ("fp32", "bf16")},
                            "bf16_vs_fp32_max_abs": float(diff.max()), "bf16_vs_fp32_mean_abs": float(diff.mean()),
                            "z1_std": float(res["fp32"]["z1"].std())})
        print({"backbone": backbone, "compiled": compile, "cuda_graphs": graphs, "steps": steps, **out["rows"][-1]},
              flush=True)
    return out


def bench_train_step(batch: int, device: torch.device, repeats: int = 5, backbone: str = "uvit",
                     sizes: NetSizes = NetSizes(), objects: int = 1, checkpoint: bool = False,
                     compile: bool = False) -> dict:
    from g2g.bridge.sf2m import sf2m_loss, sf2m_targets
    from g2g.config import make_component_config
    from g2g.costs.pose import PoseCost
    from g2g.ot import OTPlanner

    if checkpoint:
        sizes = dataclasses.replace(sizes, backbone=dataclasses.replace(
            sizes.backbone or make_component_config("bridge_net", backbone), checkpoint=True))
    nets, _ = paper_nets(device, sizes, backbone)
    nets.train()
    opt = torch.optim.Adam(nets.parameters(), lr=2e-4)
    if compile:
        _compile_nets(nets)
    planner = OTPlanner(PoseCost())
    cond = condition(batch, device, sizes, objects)
    per = batch // objects
    descs = []
    for o in range(objects):  # OT per object, as training couples each object's minibatch on its own
        gsrc, gtgt = torch.randn(per, 29), torch.randn(per, 25)  # human and allegro g; the pose cost reads g[:, :9]
        descs.append((planner.cost.descriptor(_Grasps(gsrc.to(device))), planner.cost.descriptor(_Grasps(gtgt.to(device)))))
    z0, z1 = torch.randn(batch, sizes.latent, device=device), torch.randn(batch, sizes.latent, device=device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    rows = []
    for k in range(repeats + 2):
        _sync(); t0 = time.perf_counter()
        pairs = [planner.pairs(ds, dt)[:2] for ds, dt in descs]
        i = torch.cat([a.cpu() + o * per for o, (a, _) in enumerate(pairs)])
        j = torch.cat([b.cpu() + o * per for o, (_, b) in enumerate(pairs)])
        _sync(); t1 = time.perf_counter()
        t, zt, u, noise, lam = sf2m_targets(z0[i.to(device)], z1[j.to(device)], 0.1, None)
        _sync(); t2 = time.perf_counter()
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=device.type == "cuda"):
            v, s = nets(t, zt, cond)
            loss, _ = sf2m_loss(v.float(), s.float(), u, noise, lam)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(nets.parameters(), 1.0)
        opt.step()
        _sync(); t3 = time.perf_counter()
        if k >= 2:
            rows.append((t1 - t0, t2 - t1, t3 - t2))
    ot, data, net = (min(r[c] for r in rows) for c in range(3))
    total = ot + data + net
    peak = torch.cuda.max_memory_allocated() / 2**30 if device.type == "cuda" else None
    return {"backbone": backbone, "batch": batch, "objects": objects, "checkpoint": checkpoint, "compiled": compile,
            "s_per_step": total, "ot_s": ot, "data_s": data, "network_s": net, "peak_gib": peak,
            "shares": {"ot": ot / total, "data": data / total, "network": net / total}}


class _Grasps:
    """The least a pose-cost descriptor needs: g."""

    def __init__(self, g: torch.Tensor) -> None:
        self.g = g
        self.latent = None

    def __len__(self) -> int:
        return int(self.g.shape[0])


def _device() -> torch.device:
    torch.backends.cuda.matmul.allow_tf32 = True
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@benchmark("inference", "P1: paper-size bridge sampling, ms per grasp at several batch sizes, fp32 and bf16")
def inference(argv: list[str] | None = None) -> dict:
    """Amortised ms per grasp of the paper-size two-U-ViT Euler-Maruyama sampler."""
    ap = argparse.ArgumentParser(prog="g2g bench inference", description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 512])
    ap.add_argument("--steps", type=int, nargs="+", default=[100, 10])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--backbones", nargs="+", default=["uvit"], help="uvit (the paper's design), uvit_cached, uvit_shared")
    ap.add_argument("--compile", action="store_true", help="also time torch.compile'd nets")
    ap.add_argument("--graphs", action="store_true",
                    help="also time the whole sampler loop as one CUDA graph (g2g.bridge.graphs; CUDA only)")
    ap.add_argument("--fine-steps", type=int, default=0,
                    help="bridge.sampler.fine_steps: the two-rate grid, --steps to t = 1 - fine_span, then this many (0: uniform)")
    add_size_args(ap)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = leave)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    sizes = sizes_from_args(args, args.backbones)
    device = _device()
    if args.graphs and device.type != "cuda":
        raise SystemExit("g2g bench inference: --graphs needs a CUDA GPU (this machine has none)")
    runs = [bench_inference(args.batches, s, device, args.repeats, b, c, sizes, gr, args.fine_steps)
            for b in args.backbones for c in ((False, True) if args.compile else (False,))
            for gr in ((False, True) if args.graphs else (False,)) for s in args.steps]
    return {"device": str(device), "preset": args.preset, "runs": runs}


@benchmark("train_step", "P4: paper-size bridge training step (OT coupling included), seconds and shares")
def train_step(argv: list[str] | None = None) -> dict:
    """Seconds per optimiser step at the paper's batch, split into OT, data and network."""
    ap = argparse.ArgumentParser(prog="g2g bench train_step", description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--backbones", nargs="+", default=["uvit"], help="uvit (the paper's design), uvit_cached, uvit_shared")
    ap.add_argument("--objects", type=int, default=2, help="distinct objects in the batch (the paper's config: 2 x 256)")
    ap.add_argument("--checkpoint", nargs="+", type=int, default=[0], choices=[0, 1],
                    help="activation checkpointing off (0) and/or on (1); each backbone is run with each")
    ap.add_argument("--compile", action="store_true", help="torch.compile the nets (default: eager)")
    add_size_args(ap)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = leave)")
    args = ap.parse_args(argv)
    if args.batch < 1 or args.objects < 1 or args.batch % args.objects:
        ap.error(f"--objects must be a positive divisor of --batch {args.batch}, got {args.objects}")
    if args.threads:
        torch.set_num_threads(args.threads)
    sizes = sizes_from_args(args, args.backbones)
    device = _device()
    rows = []
    for b in args.backbones:
        for ck in args.checkpoint:
            try:
                rows.append(bench_train_step(args.batch, device, args.repeats, b, sizes, args.objects, bool(ck),
                                             args.compile))
            except torch.cuda.OutOfMemoryError:  # a figure in itself: this batch does not fit this card
                rows.append({"backbone": b, "batch": args.batch, "checkpoint": bool(ck), "error": "out of memory"})
            if device.type == "cuda":
                torch.cuda.empty_cache()
            print(rows[-1], flush=True)
    return {"device": str(device), "rows": rows}
