"""Rerun recordings of translations: object, source hand, the bridge trajectory on a ``bridge_t`` timeline,
contacts and anchors, and each grasp's physics verdict with its six push displacements.

Entity layout (one object per ``world/<object_id>``)::

    world/<obj>/object                               Mesh3D (static)
    world/<obj>/src<s>/source_hand                   Mesh3D of the source grasp (static)
    world/<obj>/src<s>/k<k>/target_hand              Mesh3D of the decoded target grasp, one per bridge_t step
    world/<obj>/src<s>/k<k>/trajectory               LineStrips3D: the palm's path over the steps (static)
    world/<obj>/src<s>/k<k>/contacts, .../anchors    Points3D of the final grasp's contacts / anchors (static)
    world/<obj>/src<s>/k<k>/verdict                  TextDocument (success, reason, displacements)
    world/<obj>/src<s>/k<k>/pushes                   Arrows3D: the six push displacements (x PUSH_SCALE), from the object centre

``g2g view RUN``: opens RUN/*.rrd (or logs RUN/translations into RUN/translations.rrd first) in the
native viewer (``--spawn``, default with a display) or the web viewer on loopback (``--serve``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["new_recording", "log_object", "log_hand", "log_trajectory", "log_contacts", "log_verdict",
           "log_translations", "view_command", "read_rrd_summary", "PUSH_SCALE"]

TIMELINE = "bridge_t"
PUSH_SCALE = 2.0
"""Push displacement arrows are drawn this many times longer than the displacement."""
_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float32)
SOURCE_COLOR = (80, 140, 230)
TARGET_COLOR = (240, 150, 60)


def new_recording(path: str | Path | None = None, app_id: str = "g2g") -> Any:
    """A Rerun recording stream, saving to ``path`` (an .rrd) when given."""
    import rerun as rr

    rec = rr.RecordingStream(app_id)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        rec.save(str(path))
    return rec


def log_object(rec: Any, obj: Any, entity: str = "world/object") -> None:
    """The object's mesh (a GraspObject or a trimesh), static."""
    import rerun as rr

    mesh = getattr(obj, "mesh", obj)
    rec.log(entity, rr.Mesh3D(vertex_positions=np.asarray(mesh.vertices, np.float32),
                              triangle_indices=np.asarray(mesh.faces, np.uint32),
                              vertex_colors=np.tile(np.array([[170, 170, 170]], np.uint8), (len(mesh.vertices), 1))),
            static=True)


def _hand_mesh(hand: Any, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import torch

    with torch.no_grad():
        v = hand.mesh_vertices(torch.as_tensor(np.asarray(g, np.float32))[None])[0]
    return v.cpu().numpy().astype(np.float32), hand.mesh_faces.cpu().numpy().astype(np.uint32)


def log_hand(rec: Any, hand: Any, g: np.ndarray, entity: str = "world/source_hand",
             color: Sequence[int] = SOURCE_COLOR, static: bool = True) -> None:
    """A hand mesh (HandModel.mesh_vertices / mesh_faces) at grasp g (P,)."""
    import rerun as rr

    v, f = _hand_mesh(hand, g)
    rec.log(entity, rr.Mesh3D(vertex_positions=v, triangle_indices=f,
                              vertex_colors=np.tile(np.asarray(color, np.uint8)[None], (len(v), 1))), static=static)


def log_trajectory(rec: Any, hand: Any, traj: np.ndarray, entity: str = "world/target", times: np.ndarray | None = None,
                   color: Sequence[int] = TARGET_COLOR) -> int:
    """The decoded target hand at every integration step: traj (S+1, 9+dof) on the bridge_t timeline.

    Logs ``<entity>/target_hand`` once per step (sequence = step index; ``<entity>/t`` holds the time
    value when ``times`` is given) and the palm path as ``<entity>/trajectory``. Returns the step count.
    """
    import rerun as rr

    traj = np.asarray(traj, np.float32)
    if traj.ndim != 2:
        raise ValueError(f"trajectory must be (steps+1, 9+dof), got {traj.shape}")
    for i, g in enumerate(traj):
        rec.set_time(TIMELINE, sequence=i)
        log_hand(rec, hand, g, f"{entity}/target_hand", color, static=False)
        if times is not None:
            rec.log(f"{entity}/t", rr.Scalars(float(times[i])))
    rec.log(f"{entity}/trajectory", rr.LineStrips3D([traj[:, :3]], colors=[color]), static=True)
    return len(traj)


def log_contacts(rec: Any, points: np.ndarray, anchors: np.ndarray | None = None, entity: str = "world/target") -> None:
    """Contact points (n, 3) and anchors (k, 3) of a grasp, static."""
    import rerun as rr

    rec.log(f"{entity}/contacts", rr.Points3D(np.asarray(points, np.float32).reshape(-1, 3), radii=0.002,
                                              colors=[(230, 60, 60)]), static=True)
    if anchors is not None:
        rec.log(f"{entity}/anchors", rr.Points3D(np.asarray(anchors, np.float32).reshape(-1, 3), radii=0.005,
                                                 colors=[(250, 220, 40)]), static=True)


def log_verdict(rec: Any, record: Any, entity: str = "world/target", origin: Sequence[float] = (0, 0, 0)) -> None:
    """A physics record's verdict as text, and its six push displacements as arrows (x PUSH_SCALE)."""
    import rerun as rr

    d = record.to_dict() if hasattr(record, "to_dict") else dict(record)
    disp = np.array([np.nan if v is None else float(v) for v in (d.get("displacement") or [None] * 6)], np.float32)
    ok = bool(d.get("success"))
    text = (f"**{'success' if ok else 'failure'}** ({d.get('reason', '?')})\n\n"
            + "\n".join(f"- push {n}: {'not run' if not np.isfinite(x) else f'{1000 * x:.1f} mm'}"
                        for n, x in zip(("+x", "-x", "+y", "-y", "+z", "-z"), disp)))
    rec.log(f"{entity}/verdict", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    vec = _DIRS * np.nan_to_num(disp, nan=0.0)[:, None] * PUSH_SCALE
    rec.log(f"{entity}/pushes", rr.Arrows3D(origins=np.tile(np.asarray(origin, np.float32), (6, 1)), vectors=vec,
                                            colors=[(60, 200, 90) if ok else (220, 50, 50)] * 6,
                                            labels=["+x", "-x", "+y", "-y", "+z", "-z"]), static=True)


def _records_by_grasp(path: Path | None) -> dict[tuple[str, int, int], dict[str, Any]]:
    out: dict[tuple[str, int, int], dict[str, Any]] = {}
    if path is None or not path.exists():
        return out
    for line in path.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            out[(r["object_id"], int(r["source"]), int(r["sample"]))] = r
    return out


def log_translations(translations: str | Path, out: str | Path, objects: Any = None, records: str | Path | None = None,
                     max_sources: int = 2, max_samples: int = 2, contacts: bool = True) -> Path:
    """Log a translations folder/file (g2g.eval.evaluate format) into an .rrd; returns its path.

    ``records``: a records.jsonl from g2g eval (default: metrics.records.jsonl beside the folder) for the
    verdicts. Only the first ``max_sources`` sources and ``max_samples`` samples per object are logged.
    """
    from g2g.eval.evaluate import read_translations  # heavy: torch, trimesh
    from g2g.hands import load_hand

    translations = Path(translations)
    items, src_name, tgt_name = read_translations(translations)
    src, tgt = load_hand(src_name), load_hand(tgt_name)
    if objects is None:
        from g2g.objects import load_object_set

        objects = load_object_set("procedural")
    if records is None:
        cand = (translations if translations.is_dir() else translations.parent).parent / "metrics.records.jsonl"
        records = cand if cand.exists() else None
    verdicts = _records_by_grasp(Path(records) if records else None)
    rec = new_recording(out)
    for it in items:
        obj = objects.get(it.object_id)
        base = f"world/{it.object_id}"
        log_object(rec, obj, f"{base}/object")
        for s in range(min(it.num_sources, max_sources)):
            log_hand(rec, src, it.source_g[s], f"{base}/src{s}/source_hand")
            for k in range(min(it.k, max_samples)):
                ent = f"{base}/src{s}/k{k}"
                traj = it.trajectory[s, k] if it.trajectory is not None else it.target_g[s, k][None]
                log_trajectory(rec, tgt, traj, ent, it.bridge_t)
                if contacts:
                    import torch

                    from g2g.grasp.contacts import compute_contacts  # heavy: torch

                    c = compute_contacts(tgt, obj, torch.as_tensor(it.target_g[s, k][None], dtype=torch.float32))
                    log_contacts(rec, c.contacts(0)[0].numpy(), c.anchors[0][c.anchor_valid[0]].numpy(), ent)
                v = verdicts.get((it.object_id, s, k))
                if v is not None and "success" in v:
                    log_verdict(rec, v, ent)
    rec.flush()
    rec.disconnect()
    return Path(out)


def read_rrd_summary(path: str | Path) -> dict[str, dict[str, Any]]:
    """entity path -> {rows, timelines, steps (distinct bridge_t values)} of an .rrd (for tests and checks)."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(str(path)).stream():
        e = out.setdefault(str(chunk.entity_path), {"rows": 0, "timelines": set(), "steps": set(), "columns": set()})
        e["rows"] += chunk.num_rows
        e["timelines"].update(chunk.timeline_names)
        rb = chunk.to_record_batch()
        e["columns"].update(n for n in rb.schema.names if ":" in n)
        if TIMELINE in rb.schema.names:
            e["steps"].update(int(v) for v in rb.column(TIMELINE).to_pylist() if v is not None)
    return out


RRD_MAGIC = b"RRF"
"""How every Rerun recording file starts (then a format version digit)."""


def _check_rrd(path: Path) -> None:
    """A Rerun recording, or ValueError naming the file (the viewer would open an empty window on anything else)."""
    from g2g.eval.evaluate import EvalError  # heavy: torch, trimesh

    if path.is_dir():
        raise EvalError(f"g2g view: {path} is a folder, not a .rrd recording")
    with open(path, "rb") as fh:
        head = fh.read(4)
    if len(head) < 4 or not head.startswith(RRD_MAGIC):
        raise EvalError(f"g2g view: {path} is not a Rerun recording (an .rrd starts with 'RRF', got {head!r})")


def _recordings_in(folder: Path) -> list[Path]:
    """The .rrd recordings of a run folder (translations.rrd first), else of its run sub-folders (a sweep folder
    that `g2g run` wrote): the folder `g2g run` prints opens its recording."""
    found = sorted(folder.glob("*.rrd"), key=lambda p: (p.name != "translations.rrd", p.name))
    return found or sorted(folder.glob("*/translations.rrd"))


def rerun_binary() -> str:
    """The rerun viewer binary itself (rerun_cli's), so that stopping it stops the server.

    The ``rerun`` script in the venv's bin is a Python wrapper that starts this binary as a child:
    terminating the wrapper would leave the server running.
    """
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    exe = Path(sys.executable).parent / "rerun"
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def view_command(target: str | Path, out: str | Path | None = None, serve: bool = False, spawn: bool = False,
                 port: int = 9090, log_only: bool = False) -> int:
    """Open (or first write) a run's .rrd: a .rrd file, a run folder, or a translations file/folder."""
    target = Path(target)
    if not target.exists():
        raise FileNotFoundError(f"g2g view: {target} does not exist (expected a run folder, .rrd or translations .npz)")
    recorded = _recordings_in(target) if target.is_dir() and not (target / "translations").is_dir() else []
    if target.suffix == ".rrd" or (recorded and not out):
        rrd = target if target.suffix == ".rrd" else recorded[0]
        _check_rrd(rrd)
    elif target.is_dir() and (target / "translations").is_dir():
        existing = sorted(target.glob("*.rrd"))
        rrd = Path(out) if out else (existing[0] if existing else target / "translations.rrd")
        if out or not existing:
            log_translations(target / "translations", rrd)
    else:
        rrd = Path(out) if out else (target.with_suffix(".rrd") if target.is_file() else target.parent / f"{target.name}.rrd")
        log_translations(target, rrd)
    print(f"recording: {rrd}")
    if log_only:
        return 0
    if not serve and not spawn:
        spawn = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        serve = not spawn
    cmd = [rerun_binary(), str(rrd)]
    if serve:
        cmd += ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(port)]
        print(f"web viewer: http://127.0.0.1:{port}  (Ctrl-C to stop)")
    return subprocess.call(cmd)
