"""The one way to judge grasps: ``judge(hand, obj, grasps, cfg) -> records``, whatever engine runs it.

Every caller (synthesis, evaluation, ``g2g translate --physics``, the VAE reconstruction check, ``g2g
physics test`` and ``rejudge``) comes here; ``cfg.engine`` picks the registered ``physics_engine``
(``sapien``, ``mujoco``, ``mujoco_warp``) and every record says which one judged it. There is no default
config: a caller passes the experiment's ``[physics]`` table, so no stage quietly judges with another
protocol than the one its config names.
"""

from __future__ import annotations

from typing import Any, Sequence

from g2g import registry
from g2g.physics.config import PhysicsTestConfig
from g2g.physics.record import PhysicsRecord

__all__ = ["judge", "judge_many", "engine", "judges_in_one_batch"]


def engine(cfg: PhysicsTestConfig) -> Any:
    """The engine object ``cfg.engine`` names (registry kind 'physics_engine')."""
    return registry.get("physics_engine", cfg.engine, where="[physics] engine").cls()


def judges_in_one_batch(cfg: PhysicsTestConfig) -> bool:
    """True for an engine that runs a call's grasps as one batch (``batched`` on its class: MuJoCo Warp's worlds),
    where splitting a batch into calls costs a model build and a graph capture each; a caller that would judge in
    small chunks (for a progress bar) then makes one call."""
    return bool(getattr(registry.get("physics_engine", cfg.engine, where="[physics] engine").cls, "batched", False))


def _check(cfg: Any, caller: str) -> None:
    if not isinstance(cfg, PhysicsTestConfig):
        raise TypeError(f"{caller} needs the experiment's physics config (a PhysicsTestConfig, the [physics] table), "
                        f"got {type(cfg).__name__}: there is no silent default")


def judge_many(hand: Any, jobs: Sequence[tuple[Any, Any]], cfg: PhysicsTestConfig,
               workers: int | None = None) -> list[list[PhysicsRecord]]:
    """Several objects at once, jobs = [(obj, grasps (N, 9 + dof)), ...] -> one record list per job.

    ``hand``: a HandModel or a registered hand name; ``workers`` overrides ``cfg.workers`` (engines that
    run in one process ignore it). Invalid rows and simulator blow-ups give failed records, never raise.
    """
    _check(cfg, "judge")
    if isinstance(hand, str):
        from g2g.hands import load_hand  # heavy: torch, trimesh

        hand = load_hand(hand)
    out = engine(cfg).judge(hand, jobs, cfg, workers)
    for recs in out:
        for rec in recs:
            rec.engine = cfg.engine
    return out


def judge(hand: Any, obj: Any, grasps: Any, cfg: PhysicsTestConfig, workers: int | None = None) -> list[PhysicsRecord]:
    """The six-push test of every grasp (N, 9 + dof) of ``hand`` on ``obj`` with ``cfg``'s engine; one record a row."""
    return judge_many(hand, [(obj, grasps)], cfg, workers)[0]
