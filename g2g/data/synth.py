"""Grasp synthesis: DexGraspNet's annealed MALA on the grasp energy, then the physics test.

Per (hand, object), each *round* optimises ``candidates`` grasps from palm-facing initialisations,
runs every one through the physics test and keeps all of them with their records; rounds repeat
(fresh seeds) until ``num_valid`` grasps have passed or ``rounds`` are spent. ``synthesize`` walks
every (hand, object) pair, writes one file per pair atomically and skips pairs already on disk.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import multiprocessing as mp
import os
import time
import tomllib
import traceback
import zlib
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from g2g.atomic import atomic_write_text
from g2g.config import ConfigError, dumps_toml, from_dict, make_component_config, read_toml, to_dict
from g2g.data.config import SynthConfig
from g2g.data.energy import TERMS, EnergyContext, grasp_energy, make_context
from g2g.data.grasp_step import hand_on_device, rms_normalised_step  # noqa: F401  (re-exported)
from g2g.data.lock import root_lock, shard_of, synth_lock
from g2g.data.storage import (
    DatasetError,
    GraspRecordSet,
    grasp_path,
    is_complete,
    load_grasps,
    records_to_columns,
    save_grasps,
    write_manifest,
)
from g2g.geometry import matrix_to_rot6d
from g2g.hands import load_hand
from g2g.objects import load_object_set, object_set_from_table, object_set_table
from g2g.physics.judging import judges_in_one_batch
from g2g.objects.sdfgrid import FastSDFObject
from g2g.physics.config import PhysicsTestConfig
from g2g.physics.record import valid_verdicts
from g2g.relevance import content_tree
from g2g.runtime import cpu_count as _cpu_count, die_with_parent, resolve_device  # noqa: E402  (one place for both)


PHYSICS_CHUNK = 64
"""Grasps per physics-test call when progress is shown (the bar updates after each); a batched engine
(g2g.physics.judging.judges_in_one_batch) judges a round in one call instead."""
PROGRESS_POLL_S = 0.25
"""How often the parent reads the workers' progress messages (seconds)."""


def pair_seed(seed: int, hand: str, object_id: str, round_: int = 0) -> int:
    """A stable per-(hand, object, round) seed (crc32, not Python's salted hash)."""
    return (zlib.crc32(f"{seed}/{hand}/{object_id}/{round_}".encode()) & 0x7FFFFFFF)


# ----------------------------------------------------------------------------- initialisation


def _orthonormal_frame(z: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B,3,3) whose third column is z (B,3), rolled about it by ``roll`` (B,)."""
    helper = torch.where(z[:, 2:3].abs() < 0.9, torch.tensor([0.0, 0, 1]), torch.tensor([1.0, 0, 0]))
    x = torch.nn.functional.normalize(torch.cross(helper, z, dim=-1), dim=-1)
    y = torch.cross(z, x, dim=-1)
    c, s = torch.cos(roll)[:, None], torch.sin(roll)[:, None]
    x, y = c * x + s * y, -s * x + c * y
    return torch.stack([x, y, z], -1)


def initial_grasps(hand: Any, obj: Any, n: int, cfg: SynthConfig, gen: torch.Generator) -> torch.Tensor:
    """n grasps with the palm (+z) facing the object surface at random jitter: g (n, 9+dof).

    A random surface point p with outward normal m; palm centre at p + d m (d in init_distance);
    palm normal = -m tilted by up to init_jitter_angle, random roll; joints blended from open toward
    the middle of their range (init_close) plus noise (init_joint_noise of the range), clamped.
    """
    seed = int(torch.randint(0, 2**31 - 1, (1,), generator=gen))
    pts, nrm = obj.surface_samples(max(4 * n, 256), seed=seed)
    pick = torch.randperm(len(pts), generator=gen)[:n]
    p = torch.as_tensor(pts, dtype=torch.float32)[pick]
    m = torch.nn.functional.normalize(torch.as_tensor(nrm, dtype=torch.float32)[pick], dim=-1)
    lo, hi = cfg.init_distance
    d = lo + (hi - lo) * torch.rand(n, generator=gen)
    t = p + d[:, None] * m
    # tilt -m by a random angle (uniform in cos over the cap) about a random axis
    cos_max = math.cos(math.radians(cfg.init_jitter_angle))
    cos_t = 1 - (1 - cos_max) * torch.rand(n, generator=gen)
    sin_t = torch.sqrt((1 - cos_t**2).clamp_min(0))
    phi = 2 * math.pi * torch.rand(n, generator=gen)
    base = _orthonormal_frame(-m, torch.zeros(n))
    z = base @ torch.stack([sin_t * torch.cos(phi), sin_t * torch.sin(phi), cos_t], -1)[..., None]
    R = _orthonormal_frame(z[..., 0], 2 * math.pi * torch.rand(n, generator=gen))
    limits = hand.joint_limits.detach().cpu().float()
    lower, upper = limits[:, 0], limits[:, 1]
    q_open = torch.as_tensor(hand.open_joints(), dtype=torch.float32).cpu()
    mid = 0.5 * (lower + upper)
    a0, a1 = cfg.init_close
    alpha = a0 + (a1 - a0) * torch.rand(n, 1, generator=gen)
    q = q_open + alpha * (mid - q_open) + cfg.init_joint_noise * (upper - lower) * torch.randn(n, len(lower), generator=gen)
    q = torch.minimum(torch.maximum(q, lower), upper)
    return torch.cat([t, matrix_to_rot6d(R), q], -1)


# ----------------------------------------------------------------------------- annealed MALA


@dataclasses.dataclass
class OptimResult:
    g: torch.Tensor
    """(B, 9+dof) optimised grasps (CPU)."""
    contact_idx: torch.Tensor
    """(B, k) chosen contact candidates."""
    energy: dict[str, torch.Tensor]
    """(B,) energy terms and 'total' at the returned grasps."""
    accept_rate: float


def optimise(hand: Any, obj: Any, g0: torch.Tensor, cfg: SynthConfig, gen: torch.Generator,
             ctx: EnergyContext | None = None, device: torch.device | None = None,
             on_step: Callable[[int], None] | None = None) -> OptimResult:
    """DexGraspNet's annealed MALA (grasp_generation/utils/optimizer.py), batched.

    Each step: a gradient step normalised by a running RMS of the batch's gradients, step size
    ``step_size * mu ** (it // step_size_period)``; contact candidates re-drawn per contact with
    probability ``switch_possibility``; Metropolis acceptance at temperature
    ``starting_temperature * temperature_decay ** (it // annealing_period)``.
    """
    device = device or g0.device
    ctx = ctx or make_context(hand, obj, cfg, device)
    B = g0.shape[0]
    with torch.no_grad():
        n_cand = hand.contact_candidates(g0[:1].to(device)).shape[1]
    k = cfg.num_contacts
    idx = torch.randint(0, n_cand, (B, k), generator=gen).to(device)
    g = g0.to(device).clone().requires_grad_(True)
    terms = grasp_energy(hand, obj, g, idx, ctx, cfg)
    grad = torch.autograd.grad(terms["total"].sum(), g)[0]
    energy = {k_: v.detach() for k_, v in terms.items()}
    ema = torch.zeros(g.shape[1], device=device)
    scale = torch.ones(g.shape[1], device=device)
    scale[9:] = cfg.joint_step_scale
    g = g.detach()
    accepted = 0
    for it in range(cfg.iterations):
        s = cfg.step_size * cfg.mu ** (it // cfg.step_size_period)
        g_new, ema = rms_normalised_step(g, grad, ema, s, scale, cfg.mu)
        switch = (torch.rand(B, k, generator=gen) < cfg.switch_possibility).to(device)
        idx_new = torch.where(switch, torch.randint(0, n_cand, (B, k), generator=gen).to(device), idx)
        g_new.requires_grad_(True)
        terms = grasp_energy(hand, obj, g_new, idx_new, ctx, cfg)
        grad_new = torch.autograd.grad(terms["total"].sum(), g_new)[0]
        temperature = cfg.starting_temperature * cfg.temperature_decay ** (it // cfg.annealing_period)
        with torch.no_grad():
            new_total = terms["total"].detach()
            alpha = torch.rand(B, generator=gen).to(device)
            accept = (alpha < torch.exp((energy["total"] - new_total) / temperature)) & torch.isfinite(new_total)
            accepted += int(accept.sum())
            a = accept[:, None]
            g = torch.where(a, g_new.detach(), g)
            grad = torch.where(a, grad_new, grad)
            idx = torch.where(a, idx_new, idx)
            for key, v in terms.items():
                energy[key] = torch.where(accept, v.detach(), energy[key])
        if on_step is not None:
            on_step(it)
    q = torch.minimum(torch.maximum(g[:, 9:], ctx.lower.to(g)), ctx.upper.to(g))  # tiny limit overshoots
    g = torch.cat([g[:, :9], q], -1)
    return OptimResult(
        g=g.detach().cpu(),
        contact_idx=idx.cpu(),
        energy={k_: v.cpu() for k_, v in energy.items()},
        accept_rate=accepted / max(1, B * cfg.iterations),
    )


# ----------------------------------------------------------------------------- physics


def default_objects() -> Any:
    """The object-set Config synthesis uses when none is given (the procedural set's defaults)."""
    return make_component_config("object_set", "procedural")


def dataset_tables(cfg: SynthConfig, objects: Any, pcfg: PhysicsTestConfig) -> dict[str, Any]:
    """Everything that decides a dataset, as TOML tables: [data], [objects] (whole set config), [physics]."""
    return {"data": to_dict(cfg), "objects": object_set_table(objects), "physics": to_dict(pcfg)}


def digested_tables(cfg: SynthConfig, objects: Any, pcfg: PhysicsTestConfig) -> dict[str, Any]:
    """The dataset tables without the fields that do not decide a root's content (g2g.relevance)."""
    tables = dataset_tables(cfg, objects, pcfg)
    return {"data": content_tree(SynthConfig, tables["data"]), "objects": tables["objects"],
            "physics": content_tree(PhysicsTestConfig, tables["physics"])}


def dataset_digest(cfg: SynthConfig, objects: Any, pcfg: PhysicsTestConfig) -> str:
    """Short hash of what a data root holds: the synth fields that matter, the object set, the physics test."""
    tables = digested_tables(cfg, objects, pcfg)
    return hashlib.sha1(json.dumps(tables, sort_keys=True, default=str).encode()).hexdigest()[:12]


def physics_test(hand: Any, obj: Any, g: torch.Tensor, pcfg: PhysicsTestConfig) -> list[Any]:
    """Judge grasps g (N, 9+dof) with the dataset's physics config (g2g.physics.judging)."""
    from g2g.physics.judging import judge  # late: tests patch g2g.physics.judging.judge

    return list(judge(hand, obj, g.detach().cpu(), pcfg))


# ----------------------------------------------------------------------------- one (hand, object)

def synthesize_pair(hand: Any, obj: Any, cfg: SynthConfig, split: str = "", object_set: str = "",
                    physics: Callable[..., list[Any]] | None = None,
                    progress: Callable[[str], None] | None = None, fast_obj: Any = None,
                    physics_config: Any = None, config_text: str = "") -> GraspRecordSet:
    """All rounds for one (hand, object): optimised candidates, each with its physics record.

    ``fast_obj``: the object with its grid SDF (``FastSDFObject``), to share between hands.
    ``physics_config``: the PhysicsTestConfig of the test (default: its defaults); ``physics``: a
    replacement test ``f(hand, obj, g) -> records`` (tests). ``config_text``: the TOML stored in the
    file (default: the synth config alone).
    """
    device = resolve_device(cfg.device)
    t0 = time.perf_counter()
    c0 = time.process_time()
    fast = fast_obj if fast_obj is not None else FastSDFObject(obj, cfg.sdf_grid)
    hand_d = hand_on_device(hand, device)
    if device.type != "cpu":
        if getattr(fast, "grid", None) is not None:
            fast.grid.to(device)
    if physics is None and physics_config is None:
        raise TypeError("synthesize_pair needs physics_config (the [physics] table) or a physics callable: no silent default")
    pcfg = physics_config if physics is None else None
    run_physics = physics or (lambda h, o, g: physics_test(h, o, g, pcfg))
    # one physics call a round without a progress bar, and always for a batched (GPU) engine
    whole_rounds = progress is None or (pcfg is not None and judges_in_one_batch(pcfg))
    gs, succ, rounds, recs, energies = [], [], [], [], {k: [] for k in (*TERMS, "total")}
    timings = {"optimise_s": 0.0, "physics_s": 0.0}
    accept = []
    n_ok = 0
    for r in range(cfg.rounds):
        seed = pair_seed(cfg.seed, hand.name, obj.id, r)
        gen = torch.Generator().manual_seed(seed)
        ta = time.perf_counter()
        n_cand = cfg.candidates
        if r > 0 and cfg.adaptive_rounds:  # just enough for what is still missing, at the yield seen so far
            n_seen = sum(len(x) for x in succ)
            rate = max(sum(int(x.sum()) for x in succ) / max(1, n_seen), 0.05)
            n_cand = int(min(cfg.candidates, max(24, math.ceil(1.5 * (cfg.num_valid - n_ok) / rate))))
        g0 = initial_grasps(hand, obj, n_cand, cfg, gen)
        ctx = make_context(hand_d, fast, cfg, device, seed=seed)
        step_every = max(1, cfg.iterations // 10)
        on_step = None if progress is None else (
            lambda it, r=r: progress(f"round {r}: optimising {it + 1}/{cfg.iterations}") if (it + 1) % step_every == 0 else None)
        res = optimise(hand_d, fast, g0.to(device), cfg, gen, ctx=ctx, device=device, on_step=on_step)
        tb = time.perf_counter()
        chunk = len(res.g) if whole_rounds else PHYSICS_CHUNK
        records = []
        for start in range(0, len(res.g), max(1, chunk)):  # per chunk, so the bar moves during the test
            part = list(run_physics(hand, obj, res.g[start:start + chunk]))
            for k, rec in enumerate(part):  # row index within the round, not within the chunk
                if hasattr(rec, "index"):
                    rec.index = start + k
            records.extend(part)
            if progress is not None:
                progress(f"round {r}: physics {min(len(res.g), start + chunk)}/{len(res.g)}")
        tc = time.perf_counter()
        timings["optimise_s"] += tb - ta
        timings["physics_s"] += tc - tb
        accept.append(res.accept_rate)
        cols = records_to_columns(records, len(res.g))
        gs.append(res.g.numpy())
        succ.append(valid_verdicts(cols, cfg.require_strict, cfg.require_unanimous))
        recs.append(cols)
        rounds.append(np.full(len(res.g), r, np.int32))
        for key in energies:
            energies[key].append(res.energy[key].numpy().astype(np.float32))
        n_ok = int(sum(s.sum() for s in succ))
        if progress is not None:
            progress(f"round {r}: {int(succ[-1].sum())}/{len(res.g)} pass, {n_ok} total")
        if n_ok >= cfg.num_valid:
            break
    keys = list(recs[0])
    records = {k: np.concatenate([c[k] for c in recs]) for k in keys if all(k in c for c in recs)}
    records.pop("success", None)
    success = np.concatenate(succ)
    meta = {
        "time_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        **timings,
        "rounds_run": len(gs),
        "num_success": int(success.sum()),
        "accept_rate": float(np.mean(accept)),
        "device": str(device),
        "torch": torch.__version__,
        "synth_digest": cfg.digest(),
        "physics_config": dataclasses.asdict(pcfg) if pcfg is not None else None,
    }
    return GraspRecordSet(
        hand=hand.name, object_id=obj.id, g=np.concatenate(gs), success=success, records=records,
        energy={k: np.concatenate(v) for k, v in energies.items()}, round=np.concatenate(rounds),
        object_set=object_set, split=split, config=config_text or cfg.toml(), meta=meta,
    )


# ----------------------------------------------------------------------------- the whole dataset


def _read_root_tables(path: Path) -> tuple[SynthConfig, Any, Any]:
    """The (synth, object-set, physics) configs a data root was made with, from its synth.toml.

    Roots made before the [data]/[objects]/[physics] layout hold the SynthConfig fields at the top level
    with ``object_set`` (a set name at its defaults) and ``physics`` (overrides); they are read as such.
    """
    raw = read_toml(path)
    if "data" not in raw:  # the old layout
        raw = dict(raw)
        name = raw.pop("object_set", "procedural")
        phys = raw.pop("physics", {})
        return (from_dict(SynthConfig, raw, str(path)), make_component_config("object_set", name),
                from_dict(PhysicsTestConfig, phys, str(path), "physics"))
    return (from_dict(SynthConfig, raw.get("data", {}), str(path), "data"),
            object_set_from_table(raw.get("objects", {}), f"{path} [objects]"),
            from_dict(PhysicsTestConfig, raw.get("physics", {}), str(path), "physics"))


def _check_root_config(out_dir: Path, cfg: SynthConfig, objects: Any, pcfg: PhysicsTestConfig, resume: bool) -> None:
    """Refuse to mix datasets in one root: its synth.toml must decide the same data (then rewrite it)."""
    path = out_dir / "synth.toml"
    if resume and path.exists():
        try:
            old = _read_root_tables(path)
        except ConfigError as err:
            raise DatasetError(f"{path}: cannot read the config this data root was made with ({err})") from None
        if dataset_digest(*old) != dataset_digest(cfg, objects, pcfg):
            a, b = digested_tables(*old), digested_tables(cfg, objects, pcfg)
            diff = sorted(f"{t}.{k}" for t in a for k in set(a[t]) | set(b[t]) if a[t].get(k) != b[t].get(k))
            raise DatasetError(
                f"{out_dir} was made with a different synth config (differs in: {', '.join(diff)}); "
                "use another data root, or resume=False (--no-resume) to redo every pair"
            )

    atomic_write_text(path, dumps_toml(dataset_tables(cfg, objects, pcfg)))


_WORKER: dict[str, Any] = {}


def _worker_setup(tables_toml: str) -> None:
    """Read the dataset tables (TOML of :func:`dataset_tables`) into this process's worker state."""
    raw = tomllib.loads(tables_toml)
    _WORKER.clear()
    _WORKER["cfg"] = from_dict(SynthConfig, raw["data"], "synth worker", "data")
    _WORKER["objects_cfg"] = object_set_from_table(raw["objects"], "synth worker [objects]")
    _WORKER["pcfg"] = from_dict(PhysicsTestConfig, raw["physics"], "synth worker", "physics")
    _WORKER["config_text"] = tables_toml
    _WORKER["hands"], _WORKER["fast"] = {}, {}


def _worker_init(tables_toml: str, messages: Any = None, parent: int | None = None) -> None:
    """Worker start: exit with the parent, 1 torch thread, the dataset tables, and the progress queue
    (a multiprocessing SimpleQueue the parent reads; its put writes straight into the pipe, so no
    message is left in a buffer when the pair's result arrives)."""
    die_with_parent(parent)
    torch.set_num_threads(1)
    _worker_setup(tables_toml)
    _WORKER["messages"] = messages


def _report(h: str, o: str) -> Callable[[str], None] | None:
    """A progress callback that sends (hand, object, message) to the parent, or None without a queue."""
    messages = _WORKER.get("messages")
    if messages is None:
        return None

    def send(msg: str) -> None:
        try:
            messages.put((h, o, msg))
        except (OSError, ValueError):  # the parent is gone (this worker is about to be killed with it)
            pass

    return send


def _make_pair(out_dir: str, h: str, o: str, physics: Callable[..., list[Any]] | None = None,
               progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Synthesise and save one pair (in a worker process or in-process); returns its summary.

    ``h`` is a registered hand name or a spec path; files are named by the hand's own name.
    """
    cfg = _WORKER["cfg"]
    hands = _WORKER.setdefault("hands", {})
    fast = _WORKER.setdefault("fast", {})
    if "objset" not in _WORKER:
        _WORKER["objset"] = load_object_set(_WORKER["objects_cfg"])
    objset = _WORKER["objset"]
    hand = hands.get(h) or hands.setdefault(h, load_hand(h))
    obj = objset.get(o)
    if o not in fast:
        fast.clear()
        fast[o] = FastSDFObject(obj, cfg.sdf_grid)
    set_name = object_set_table(_WORKER["objects_cfg"])["name"]
    rs = synthesize_pair(hand, obj, cfg, split=objset.split(o), object_set=set_name, physics=physics,
                         progress=progress, fast_obj=fast[o], physics_config=_WORKER["pcfg"],
                         config_text=_WORKER["config_text"])
    path = grasp_path(Path(out_dir), hand.name, o)
    save_grasps(path, rs)
    return {"hand": hand.name, "object": o, "num": len(rs), "success": int(rs.success.sum()), "time_s": rs.meta["time_s"],
            "cpu_s": rs.meta["cpu_s"], "path": str(path)}


def _make_pair_safe(out_dir: str, h: str, o: str) -> dict[str, Any]:
    """_make_pair in a worker: an exception becomes an 'error' entry (the pair stays undone)."""
    try:
        return _make_pair(out_dir, h, o, progress=_report(h, o))
    except Exception as err:  # noqa: BLE001 - reported by the parent, the run goes on
        return {"hand": h, "object": o, "error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}


def synthesize(cfg: SynthConfig, out_dir: str | Path | None = None, hands: list[str] | None = None,
               resume: bool = True, show_progress: bool = True, physics: Callable[..., list[Any]] | None = None,
               *, objects: Any = None, physics_config: Any = None,
               on_progress: Callable[[str, str, str], None] | None = None,
               shard: tuple[int, int] | None = None) -> dict[str, Any]:
    """Make (or finish) a dataset: every (hand, object) pair not yet on disk. Returns a summary.

    ``shard = (I, N)``: only the I-th of N near-equal blocks of the pair list (``g2g data synth --shard
    I/N``: shards on many machines fill one shared root). A run holds a lock on its share of the root
    for its duration (:mod:`g2g.data.lock`): a second run over overlapping pairs refuses to start.

    ``objects``: the object-set Config (the experiment's [objects]; default: the procedural set);
    ``physics_config``: the PhysicsTestConfig (the experiment's [physics]; required unless ``physics``, a
    replacement test, is given);
    ``out_dir``/``hands`` default to ``cfg.root``/``cfg.hands``; a hand is a name or a spec path.
    Pairs run in ``cfg.jobs`` worker processes (0 = one per core); each finished pair is written
    atomically and the manifest rewritten, so an interrupted run resumes where it stopped. Everything
    is checked (object set, ids, hands) before anything is written. Progress within a pair (each
    optimiser chunk, each physics batch, each round's result) shows in the bar's postfix, from worker
    processes too (through a queue), and goes to ``on_progress(hand, object, message)`` if given.
    """
    objects = objects if objects is not None else default_objects()
    if physics_config is None and physics is None:
        raise TypeError("synthesize needs physics_config (the experiment's [physics] table): no silent default")
    pcfg = physics_config if physics_config is not None else PhysicsTestConfig()  # with a replacement test only
    if cfg.require_unanimous and physics is None and pcfg.ensemble < 3:
        raise DatasetError(f"data.require_unanimous needs physics.ensemble >= 3 (got {pcfg.ensemble}): "
                           "a single run is always unanimous")
    out_dir = Path(out_dir if out_dir is not None else cfg.root)
    hand_args = list(hands if hands is not None else cfg.hands)
    if not hand_args:
        raise DatasetError("no hands to synthesise for; expected names or spec paths in data.hands or --hands")
    objset = load_object_set(objects)
    set_name = object_set_table(objects)["name"]
    ids = list(cfg.objects) or list(objset.ids())
    unknown = sorted(set(ids) - set(objset.ids()))
    if unknown:
        raise DatasetError(f"unknown object id(s) {unknown} in synth config 'objects' for object set {set_name!r}")
    names = {}
    for h in hand_args:  # unknown hands and bad spec files fail here, before any work
        names[h] = load_hand(h).name
    out_dir.mkdir(parents=True, exist_ok=True)

    with synth_lock(out_dir, shard, hands=sorted(set(names.values()))):
        return _synthesize_pairs(cfg, out_dir, hand_args, names, ids, objects, pcfg, resume, show_progress, physics,
                                 on_progress, shard)


def _synthesize_pairs(cfg: SynthConfig, out_dir: Path, hand_args: list[str], names: dict[str, str], ids: list[str],
                      objects: Any, pcfg: PhysicsTestConfig, resume: bool, show_progress: bool,
                      physics: Callable[..., list[Any]] | None, on_progress: Callable[[str, str, str], None] | None,
                      shard: tuple[int, int] | None) -> dict[str, Any]:
    """The body of :func:`synthesize` once its inputs are checked, under the lock of its share of ``out_dir``."""
    from tqdm import tqdm

    set_name = object_set_table(objects)["name"]
    _check_root_config(out_dir, cfg, objects, pcfg, resume)
    pairs = [(h, o) for o in ids for h in hand_args]  # objects outer: one SDF grid per object
    if shard is not None:  # a contiguous block: every machine runs the same config, so the same list
        pairs = shard_of(pairs, *shard)
    todo = [(h, o) for h, o in pairs if not (resume and is_complete(out_dir, names[h], o))]
    specs = {names[h]: str(Path(h).resolve()) for h in hand_args if names[h] != h}
    with root_lock(out_dir, "manifest.lock"):  # shards of one root write it in turn
        write_manifest(out_dir, {"object_set": set_name, "objects": object_set_table(objects),
                                 "synth_digest": dataset_digest(cfg, objects, pcfg),
                                 **({"hand_specs": specs} if specs else {})})
    done_now: list[dict[str, Any]] = []
    bar = tqdm(total=len(pairs), initial=len(pairs) - len(todo), desc="synth", unit="pair", disable=not show_progress)
    t0 = time.perf_counter()
    jobs = cfg.jobs if cfg.jobs > 0 else _cpu_count()
    jobs = min(jobs, max(1, len(todo)))

    errors: list[dict[str, Any]] = []

    def finished(summary: dict[str, Any]) -> None:
        summary["hand"] = names.get(summary["hand"], summary["hand"])
        if "error" in summary:
            errors.append(summary)
            bar.write(f"error: {summary['hand']}/{summary['object']} failed ({summary['error']}); re-run to retry it")
            return
        with root_lock(out_dir, "manifest.lock"):
            write_manifest(out_dir, update=load_grasps(summary["path"]))
        done_now.append(summary)
        bar.set_postfix_str(f"{summary['hand']}/{summary['object']} {summary['success']}/{summary['num']} pass")
        bar.update(1)

    tables = dataset_tables(cfg, objects, pcfg)

    def show(h: str, o: str, msg: str) -> None:  # one pair's progress message, in this process
        if on_progress is not None:
            on_progress(names.get(h, h), o, msg)

    try:
        if jobs <= 1 or physics is not None:
            # torch's default counts the host's cores, not this process's: on a loaded or limited machine
            # that oversubscribes; one process gets the CPUs it may run on
            torch.set_num_threads(cfg.threads if cfg.threads > 0 else _cpu_count())
            _worker_setup(dumps_tables(tables))

            def progress(msg: str, h: str, o: str) -> None:
                bar.set_postfix_str(f"{names[h]}/{o} {msg}")
                show(h, o, msg)

            for h, o in todo:
                bar.set_postfix_str(f"{names[h]}/{o}")
                finished(_make_pair(str(out_dir), h, o, physics=physics,
                                    progress=lambda msg, h=h, o=o: progress(msg, h, o)))
        else:
            tables["physics"]["workers"] = 1
            ctx = mp.get_context("spawn")
            messages = ctx.SimpleQueue()
            live: dict[tuple[str, str], str] = {}  # running pair -> its latest message
            shown = [""]

            def drain() -> None:
                while not messages.empty():
                    h, o, msg = messages.get()
                    show(h, o, msg)
                    if (h, o) in live:  # a late message of a finished pair is not shown in the bar
                        live[(h, o)] = msg
                text = "; ".join(f"{names[h]}/{o} {m}" for (h, o), m in live.items())
                if text and text != shown[0]:  # redraw only on news (a log file gets no line per poll)
                    bar.set_postfix_str(text)
                    shown[0] = text

            with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_worker_init,
                                     initargs=(dumps_tables(tables), messages, os.getpid())) as pool:
                queue = list(todo)
                running: dict[Any, tuple[str, str]] = {}
                while queue or running:
                    while queue and len(running) < jobs:
                        h, o = queue.pop(0)
                        running[pool.submit(_make_pair_safe, str(out_dir), h, o)] = (h, o)
                        live[(h, o)] = "started"
                    done, _ = wait(running, timeout=PROGRESS_POLL_S, return_when=FIRST_COMPLETED)
                    drain()  # a pair's messages are in the pipe before its result: all of them are read here
                    for fut in done:
                        live.pop(running.pop(fut), None)
                        finished(fut.result())
            drain()
    finally:
        bar.close()
        with root_lock(out_dir, "manifest.lock"):  # rebuilt from every file on disk, other shards' too
            write_manifest(out_dir)
    return {"pairs": len(pairs), "skipped": len(pairs) - len(todo), "made": done_now, "errors": errors,
            "time_s": time.perf_counter() - t0, "hands": [names[h] for h in hand_args], "shard": shard,
            "pairs_total": len(ids) * len(hand_args)}


def dumps_tables(tables: dict[str, Any]) -> str:
    """TOML text of dataset tables."""
    return dumps_toml(tables)
