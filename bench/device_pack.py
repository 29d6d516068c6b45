"""What bench/device_sweep.sh moves to and from the GPU machine, within its limits (64 MiB in, 16 MiB a file back).

  python3 bench/device_pack.py roots OUT.tar.xz ROOT [ROOT ...]
      the data roots a sweep reads: manifest, configs and every grasp file, each file slimmed to what training
      and evaluation read (all rows, in order: g of the successful rows, success, round, strict_success,
      configs); the physics records' other fields, the synthesis energies and the failed candidates' poses
      stay here, and so do the descriptor caches. Not for `g2g data` work on the failed candidates.
  python3 bench/device_pack.py prunable RUNS SWEEP [--preset P] [--set K=V ...] [--only NAME ...]
      the checkpoint folders of RUNS/stages a return trip can leave out: training stages that are done and
      whose dependent stages in this sweep are all done too (nothing left to run reads their weights).
  python3 bench/device_pack.py inference-only RUNS SWEEP [--preset P] [--set K=V ...] [--only NAME ...]
      rewrite the last checkpoint of every other done training stage to what its dependents load (the EMA
      weights as the model; no optimiser state, no EMA copy, no RNG): a third of the size, so that a VAE
      trained on the GPU machine can come back for a bridge trained in the next call. Prints each file.
  python3 bench/device_pack.py return-excludes RUNS KEEP_PRUNED_MIB MAX_PT_MIB NO_PARTIAL SWEEP [...]
      decide what of RUNS travels back (bench/device_sweep.sh): slims every done training stage to inference-only,
      leaves out the weights of prunable stages above KEEP_PRUNED_MIB (small ones come back: a VAE of
      conf/cpu.toml is a few MiB and worth checking here), every weights file above MAX_PT_MIB, numbered
      copies, and with NO_PARTIAL=1 the weights of unfinished training stages; writes LEFT_ON_DEVICE.txt where
      weights stay; prints the tar --exclude patterns (relative to RUNS).
"""

from __future__ import annotations

import io
import sys
import tarfile
from pathlib import Path

import numpy as np

KEEP_RECORDS = ("rec/strict_success",)
"""Physics-record columns kept in a slimmed grasp file (eval reads strict success when a file carries it)."""
SKIPPED_PREFIXES = ("rec/", "energy/")


def slim_grasp_file(path: Path) -> bytes:
    """The grasp file's bytes with only the fields the sweeps read: same rows in the same order, the failed
    candidates' poses zeroed (sweeps read successful rows only: ``loader.successful_only``, the eval's source
    and oracle draws), stored uncompressed so that the tarball's xz compresses across files."""
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files if k in KEEP_RECORDS or not k.startswith(SKIPPED_PREFIXES)}
    data["g"] = np.where(data["success"][:, None], data["g"], np.float32(0.0)).astype(data["g"].dtype)
    buf = io.BytesIO()
    np.savez(buf, **data)
    return buf.getvalue()


def pack_roots(out: Path, roots: list[Path]) -> int:
    """Write the slimmed roots to ``out`` (tar.xz, paths as given); returns the number of grasp files."""
    n = 0
    out.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(out, "w:xz", preset=6) as tar:
        for root in roots:
            for path in sorted(root.rglob("*")):
                rel = path.relative_to(root)
                if path.is_dir() or rel.parts[0] == "cache":
                    continue
                if rel.parts[0] == "grasps" and path.suffix == ".npz":
                    blob = slim_grasp_file(path)
                    info = tarfile.TarInfo(str(path))
                    info.size, info.mtime = len(blob), int(path.stat().st_mtime)
                    tar.addfile(info, io.BytesIO(blob))
                    n += 1
                else:
                    tar.add(path, arcname=str(path))
    return n


def _plan(runs_root: Path, sweep_args: list[str]) -> tuple[Path, dict, set[str]]:
    """(stage store, the sweep's stage nodes by id, the ids of those done) for `g2g sweep`'s own arguments."""
    from g2g.cli import build_parser
    from g2g.experiments.runner import DONE, plan_sweep
    from g2g.experiments.sweep import parse_sweep

    a = build_parser().parse_args(["sweep", *sweep_args])  # the same arguments `g2g sweep` took
    sweep = parse_sweep(a.file, smoke=a.smoke, base_preset=a.preset, extra=a.set)
    store = runs_root / "stages"
    nodes = {n.id: n for planned in plan_sweep(sweep, sweep.only(a.only), runs_root) for n in planned.nodes}
    return store, nodes, {i for i in nodes if (store / i / DONE).exists()}


def _prunable(store: Path, nodes: dict, done: set[str]) -> list[Path]:
    dependents: dict[str, list[str]] = {}
    for i, n in nodes.items():
        for c in n.inputs.values():
            dependents.setdefault(c.id, []).append(i)
    return [store / i / "checkpoints" for i in sorted(done)
            if (store / i / "checkpoints").is_dir() and all(d in done for d in dependents.get(i, []))]


def prunable(runs_root: Path, sweep_args: list[str]) -> list[Path]:
    """Checkpoint folders of done training stages none of whose dependents in the sweep are left to run."""
    return _prunable(*_plan(runs_root, sweep_args))


def slimmable(runs_root: Path, sweep_args: list[str]) -> list[Path]:
    """Last checkpoints of the done training stages that are not prunable (a stage left to run reads them)."""
    store, nodes, done = _plan(runs_root, sweep_args)
    pruned = set(_prunable(store, nodes, done))
    return [store / i / "checkpoints" / "last.pt" for i in sorted(done)
            if (store / i / "checkpoints" / "last.pt").is_file() and store / i / "checkpoints" not in pruned]


def inference_only(checkpoint: Path) -> None:
    """Rewrite a done stage's checkpoint (atomically) to what `g2g.train.trainer.load_weights(ema=True)` returns,
    stored as the model with no EMA: every reader of a done stage loads exactly the same tensors."""
    import torch

    from g2g.atomic import atomic_path
    from g2g.train.trainer import checkpoint_weights, load_checkpoint

    state = load_checkpoint(checkpoint)
    slim = {k: state[k] for k in ("format", "version", "step", "world_size", "config")}
    slim.update(model=checkpoint_weights(state, ema=True), optimizer=None, scheduler=None, ema=None, rng=None,
                inference_only=True)
    with atomic_path(checkpoint) as tmp:
        torch.save(slim, tmp)


def return_excludes(runs_root: Path, sweep_args: list[str], keep_pruned_mib: float = 8.0, max_pt_mib: float = 30.0,
                    no_partial: bool = False) -> list[str]:
    """The tar --exclude patterns (relative to ``runs_root``) of a return trip; see the module docstring."""
    from g2g.experiments.runner import DONE

    store, nodes, done = _plan(runs_root, sweep_args)
    pruned = set(_prunable(store, nodes, done))
    mib = 2 ** 20
    excludes: list[str] = []

    def leave(path: Path, why: str, pattern: str) -> None:
        excludes.append(str(path.relative_to(runs_root) / pattern) if pattern else str(path.relative_to(runs_root)))
        (path if path.is_dir() else path.parent).joinpath("LEFT_ON_DEVICE.txt").write_text(why + "\n")

    for ck in sorted(store.glob("*/checkpoints")):
        last = ck / "last.pt"
        if (ck.parent / DONE).exists():
            excludes.append(str(ck.relative_to(runs_root) / "step_*.pt"))  # numbered copies of a finished run
            if last.is_file():
                try:
                    inference_only(last)
                except ValueError:  # not a Trainer checkpoint (a baseline's own file): it travels as it is
                    pass
            if ck in pruned and last.is_file() and last.stat().st_size > keep_pruned_mib * mib:
                leave(ck, "weights left on the GPU machine (its dependents were all done there)", "*.pt")
        elif no_partial:
            leave(ck, "an unfinished stage's weights left on the GPU machine (NO_PARTIAL)", "*.pt")
    for pt in sorted(store.glob("*/checkpoints/*.pt")):
        rel = str(pt.relative_to(runs_root))
        covered = any(Path(rel).match(e) for e in excludes)
        if not covered and pt.stat().st_size > max_pt_mib * mib:
            leave(pt, f"weights over {max_pt_mib:g} MiB left on the GPU machine (MAX_PT_MIB)", "")
    return excludes


def main(argv: list[str]) -> int:
    if len(argv) >= 3 and argv[0] == "roots":
        roots = [Path(r) for r in argv[2:]]
        for r in roots:
            if not (r / "manifest.json").is_file():
                print(f"device_pack.py roots: {r}: no manifest.json (not a data root)", file=sys.stderr)
                return 2
        n = pack_roots(Path(argv[1]), roots)
        print(f"{argv[1]}: {n} grasp files, {Path(argv[1]).stat().st_size / 2**20:.1f} MiB")
        return 0
    if len(argv) >= 3 and argv[0] == "prunable":
        for path in prunable(Path(argv[1]), argv[2:]):
            print(path)
        return 0
    if len(argv) >= 3 and argv[0] == "inference-only":
        for checkpoint in slimmable(Path(argv[1]), argv[2:]):
            inference_only(checkpoint)
            print(checkpoint)
        return 0
    if len(argv) >= 6 and argv[0] == "return-excludes":
        for pattern in return_excludes(Path(argv[1]), argv[5:], float(argv[2]), float(argv[3]), argv[4] == "1"):
            print(pattern)
        return 0
    print(__doc__.strip(), file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
