"""The GPU judge: the MuJoCo protocol on MuJoCo Warp (pip ``mujoco-warp``, matching ``mujoco``), many grasps a launch.

One hand-frame model per (hand, object) (g2g.physics.hand_frame) with ``worlds`` copies of its state on
the device; the protocol (settle a batch, branch six pushes per settled grasp, early stops, damping as
generalised forces) is g2g.physics.mujoco_batch's, the same code that drives the CPU reference worlds.
What differs from the CPU judge is the arithmetic: MuJoCo Warp computes in float32, and its collision
and solver kernels are not CPU MuJoCo's, so verdicts near the threshold can differ (measured in
docs/PERFORMANCE.md, P3).

Buffers: MuJoCo Warp preallocates contacts (``naconmax`` shared by all worlds) and constraint rows
(``njmax`` per world). They are sized from the scene (hand collision geoms, object parts, limited
joints; :class:`MujocoWarpConfig`), and a batch whose buffers overflowed (dropped contacts) is rerun
with both doubled, at most ``grow_on_overflow`` times; then :class:`~g2g.physics.mujoco_batch.BufferOverflow`
is raised. An overflow is never a verdict.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from g2g.physics.config import MujocoWarpConfig, PhysicsTestConfig  # noqa: F401  (the engine's config, re-exported)
from g2g.physics.hand_frame import HandFrameScene
from g2g.physics.mujoco_batch import BufferOverflow, judge_batched
from g2g.physics.record import PhysicsRecord

__all__ = ["MujocoWarpConfig", "WarpWorlds", "buffer_sizes", "run_mujoco_warp_test", "warp_opener", "available",
           "prepare_device"]


def _overflow_bits() -> tuple[dict[int, str], int]:
    """({bit: buffer} for the overflows that drop contacts or constraint rows, the bad-acceleration bit).
    Solver iteration limits and EPA horizons are not buffers and stay out."""
    from mujoco_warp import OverflowType as O

    return ({int(O.NEFC): "constraint rows (njmax)", int(O.NJMAX_NNZ): "constraint non-zeros (njmax_nnz)",
             int(O.BROADPHASE): "broadphase pairs (nconmax)", int(O.NARROWPHASE): "contacts (nconmax)",
             int(O.CCD): "CCD contacts (nconmax)"}, int(O.BADQACC))


def available() -> str:
    """'' when mujoco_warp imports, else why not (for skips and errors)."""
    try:
        import mujoco_warp  # noqa: F401
        import warp  # noqa: F401
    except Exception as err:  # noqa: BLE001
        return f"mujoco_warp is not importable ({type(err).__name__}: {err}); pip install mujoco-warp==<your mujoco version>"
    return ""


def buffer_sizes(scene: HandFrameScene, ecfg: MujocoWarpConfig, scale: int = 1) -> tuple[int, int]:
    """(nconmax per world, njmax per world) for the scene, times ``scale``."""
    ncon = ecfg.contacts_per_pair * scene.hand_geoms * min(scene.object_parts, ecfg.parts_per_geom)
    nj = ecfg.rows_per_contact * ncon + scene.njoint_limits
    return scale * ncon, scale * nj


@functools.lru_cache(maxsize=None)
def _kernels() -> Any:
    """The Warp kernels of the judge (defined on first use: importing this module needs no Warp)."""
    import warp as wp

    @wp.kernel
    def damp_push(qvel: wp.array2d(dtype=float), push: wp.array2d(dtype=float), va: int, lin: float, ang: wp.vec3,
                  qfrc: wp.array2d(dtype=float)):
        """Object damping -c m v, -c I w and the push, as generalised forces (mujoco_engine._run_one)."""
        w = wp.tid()
        for j in range(3):
            qfrc[w, va + j] = -lin * qvel[w, va + j] + push[w, j]
            qfrc[w, va + 3 + j] = -ang[j] * qvel[w, va + 3 + j]

    @wp.kernel
    def gather(src: wp.array2d(dtype=float), rows: wp.array(dtype=int), slots: wp.array(dtype=int),
               dst: wp.array2d(dtype=float)):
        """dst[slots[i]] = src[rows[i]]: branch settled states into worlds."""
        i, j = wp.tid()
        dst[slots[i], j] = src[rows[i], j]

    @wp.kernel
    def clear_bits(slots: wp.array(dtype=int), keep: int, flags: wp.array(dtype=int)):
        """flags[slots[i]] &= keep: forget one world's flags when it takes a new trial."""
        i = wp.tid()
        flags[slots[i]] = flags[slots[i]] & keep

    return damp_push, gather, clear_bits


_STATE = ("qpos", "qvel", "act", "qacc_warmstart", "ctrl")
"""What mj_setState(mjSTATE_INTEGRATION) restores and the protocol uses (no mocap, plugins or equality toggles)."""


class WarpWorlds:
    """Worlds on MuJoCo Warp: one Model, one Data of ``nworld`` worlds, stepped by one launch per kernel."""

    def __init__(self, scene: HandFrameScene, nworld: int, cfg: PhysicsTestConfig, ecfg: MujocoWarpConfig,
                 nconmax: int, njmax: int, opt: dict[str, Any] | None = None):
        """``opt``: MuJoCo Warp Option fields to set after put_model (benchmarks: bench/bench_warp.py --set opt.KEY=V)."""
        import mujoco
        import mujoco_warp as mjw
        import warp as wp

        self.wp, self.mjw = wp, mjw
        self.scene, self.cfg, self.nworld = scene, cfg, nworld
        self.nconmax, self.njmax = nconmax, njmax
        self.device = wp.get_device(ecfg.device or None)
        mjm = mujoco.MjModel.from_xml_string(scene.xml)
        with wp.ScopedDevice(self.device):
            self.m = mjw.put_model(mjm)
            self.m.opt.deterministic = int(getattr(mjw.DeterminismType, ecfg.determinism.upper()))  # ALL, CONTACTS, NONE
            for key, value in (opt or {}).items():
                _set_option(self.m.opt, key, value)
            self.d = mjw.make_data(mjm, nworld=nworld, nconmax=nconmax, njmax=njmax)
            self.push = wp.zeros((nworld, 3), dtype=float)
        self._lin = float(cfg.object_linear_damping * scene.mass)
        self._ang = wp.vec3(*(cfg.object_angular_damping * np.asarray(scene.inertia_diag, float)).tolist())
        self.graph = None
        if ecfg.cuda_graph and self.device.is_cuda:
            self._physics_step()  # compile and load every kernel before capturing (a capture must not load modules)
            with wp.ScopedDevice(self.device), wp.ScopedCapture() as cap:
                self._control_step()
            self.graph = cap.graph

    def _physics_step(self) -> None:
        damp = _kernels()[0]
        self.wp.launch(damp, dim=self.nworld, inputs=[self.d.qvel, self.push, self.scene.obj_dofadr, self._lin, self._ang],
                       outputs=[self.d.qfrc_applied])
        self.mjw.step(self.m, self.d)

    def _control_step(self) -> None:
        for _ in range(self.cfg.substeps):
            self._physics_step()

    def _set_rows(self, name: str, slots: np.ndarray, values: np.ndarray | float) -> None:
        arr = getattr(self.d, name) if name != "push" else self.push
        if arr.shape[1] == 0:
            return
        host = arr.numpy()
        host[slots] = values
        arr.assign(host)

    def reset(self, slots: np.ndarray, qpos: np.ndarray, ctrl: np.ndarray) -> None:
        with self.wp.ScopedDevice(self.device):
            self._set_rows("qpos", slots, qpos)
            self._set_rows("ctrl", slots, ctrl)
            for name in ("qvel", "act", "qacc_warmstart", "push"):
                self._set_rows(name, slots, 0.0)
            self.d.overflow.zero_()  # a batch starts clean: overflow() covers this batch only

    def set_push(self, slots: np.ndarray, force: np.ndarray) -> None:
        with self.wp.ScopedDevice(self.device):
            self._set_rows("push", slots, force)

    def step(self, n: int, live: np.ndarray) -> None:
        with self.wp.ScopedDevice(self.device):
            for _ in range(n):
                if self.graph is not None:
                    self.wp.capture_launch(self.graph)
                else:
                    self._control_step()

    def object_pose(self) -> np.ndarray:
        a = self.scene.obj_qadr
        q = self.d.qpos.numpy().astype(np.float64)
        out = q[:, a:a + 7]
        bad = ~np.all(np.isfinite(q), axis=1) | ((self.d.overflow.numpy() & _overflow_bits()[1]) != 0)
        out[bad] = np.nan
        return out

    def contacts(self) -> np.ndarray:
        n = min(int(self.d.nacon.numpy()[0]), self.d.naconmax)
        wid = self.d.contact.worldid.numpy()[:n]
        return np.bincount(wid[(wid >= 0) & (wid < self.nworld)], minlength=self.nworld)

    def snapshot(self) -> dict[str, Any]:
        with self.wp.ScopedDevice(self.device):
            return {k: self.wp.clone(getattr(self.d, k)) for k in _STATE if getattr(self.d, k).shape[1] > 0}

    def restore(self, slots: np.ndarray, snap: dict[str, Any], rows: np.ndarray) -> None:
        _, gather, clear_bits = _kernels()
        wp = self.wp
        with wp.ScopedDevice(self.device):
            r, s = wp.array(np.asarray(rows, np.int32), dtype=int), wp.array(np.asarray(slots, np.int32), dtype=int)
            for k, src in snap.items():
                wp.launch(gather, dim=(len(slots), src.shape[1]), inputs=[src, r, s], outputs=[getattr(self.d, k)])
            # A refilled world starts a new trial: its last occupant's bad acceleration (a per-world flag MuJoCo Warp
            # never clears) is not this trial's. Buffer overflows stay: they fail the whole batch (mujoco_batch._check).
            wp.launch(clear_bits, dim=len(slots), inputs=[s, ~_overflow_bits()[1]], outputs=[self.d.overflow])

    def overflow(self) -> str:
        ov = self.d.overflow.numpy()
        hit = [(name, int(np.count_nonzero(ov & bit))) for bit, name in _overflow_bits()[0].items() if np.any(ov & bit)]
        if not hit:
            return ""
        what = ", ".join(f"{name} in {k} worlds" for name, k in hit)
        return f"MuJoCo Warp buffers overflowed: {what} (nconmax {self.nconmax}, njmax {self.njmax} per world)"


def _set_option(opt: Any, key: str, value: Any) -> None:
    """opt.KEY = value on a MuJoCo Warp Option: per-world arrays (tolerances) filled, ints and bools cast."""
    if not hasattr(opt, key):
        raise ValueError(f"MuJoCo Warp's Option has no field {key!r}")
    cur = getattr(opt, key)
    if hasattr(cur, "fill_"):
        cur.fill_(float(value))
    elif isinstance(cur, bool):
        setattr(opt, key, bool(int(value)))
    elif isinstance(cur, int):  # ints and IntEnums (broadphase)
        setattr(opt, key, type(cur)(int(value)))
    else:
        setattr(opt, key, value)


def warp_opener(cfg: PhysicsTestConfig, ecfg: MujocoWarpConfig, opt: dict[str, Any] | None = None) -> tuple[Any, Any]:
    """(open_worlds, on_overflow) for mujoco_batch: WarpWorlds sized by buffer_sizes, doubled per overflow; ``opt``
    as WarpWorlds'."""
    scale = [1]

    def open_worlds(scene: HandFrameScene, nworld: int) -> WarpWorlds:
        nconmax, njmax = buffer_sizes(scene, ecfg, scale[0])
        return WarpWorlds(scene, nworld, cfg, ecfg, nconmax, njmax, opt)

    def on_overflow(err: BufferOverflow, attempt: int) -> Any:
        if attempt > ecfg.grow_on_overflow:
            raise BufferOverflow(f"{err}; still after {ecfg.grow_on_overflow} doublings "
                                 "(raise physics.mujoco_warp.contacts_per_pair / parts_per_geom)") from None
        scale[0] *= 2
        return open_worlds

    return open_worlds, on_overflow


def prepare_device(ecfg: MujocoWarpConfig, warp_device: Any = None) -> str:
    """The torch device of runner.prepare for this engine: ``ecfg.prepare_device``, where "auto" is the torch name
    of Warp's device (``warp_device``, default: the one ``ecfg.device`` picks) when it is a GPU that torch sees, else
    "cpu"."""
    if ecfg.prepare_device != "auto":
        return ecfg.prepare_device
    if warp_device is None:
        import warp as wp

        warp_device = wp.get_device(ecfg.device or None)
    if getattr(warp_device, "is_cuda", False):
        import torch

        if torch.cuda.is_available():
            return f"cuda:{int(warp_device.ordinal)}"
    return "cpu"


def run_mujoco_warp_test(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig,
                         engine_cfg: MujocoWarpConfig) -> list[PhysicsRecord]:
    """The six-push test of grasps (N, 9 + dof) on MuJoCo Warp; records as run_mujoco_test's.

    Grasps are prepared (runner.prepare) on ``prepare_device(engine_cfg)``. Raises RuntimeError when mujoco_warp
    is missing, BufferOverflow when the buffers overflow even after ``engine_cfg.grow_on_overflow`` doublings."""
    why = available()
    if why:
        raise RuntimeError(why)
    open_worlds, on_overflow = warp_opener(cfg, engine_cfg)
    return judge_batched(hand, obj, grasps, cfg, open_worlds, max(1, engine_cfg.worlds), on_overflow,
                         prepare_device=prepare_device(engine_cfg))
