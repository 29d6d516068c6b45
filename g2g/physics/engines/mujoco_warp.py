"""MuJoCo Warp on the GPU (g2g.physics.mujoco_warp_engine): one model per (hand, object) in the hand frame, many
worlds at once, six pushes branched from each settled state (extra ``mujoco_warp``)."""

from __future__ import annotations

from typing import Any, Sequence

from g2g.physics.config import MujocoWarpConfig, PhysicsTestConfig
from g2g.physics.mujoco_warp_engine import run_mujoco_warp_test
from g2g.physics.record import PhysicsRecord
from g2g.registry import register


@register("physics_engine", "mujoco_warp", config=MujocoWarpConfig)
class MujocoWarpEngine:
    """MuJoCo Warp, batched worlds on the GPU (or Warp's CPU device), [physics.mujoco] contacts, [physics.mujoco_warp]."""

    name = "mujoco_warp"
    batched = True
    """A call's grasps run as one batch of worlds: callers judge a round at once, not in progress-bar chunks."""

    def judge(self, hand: Any, jobs: Sequence[tuple[Any, Any]], cfg: PhysicsTestConfig,
              workers: int | None = None) -> list[list[PhysicsRecord]]:
        return [run_mujoco_warp_test(hand, obj, grasps, cfg, cfg.mujoco_warp) for obj, grasps in jobs]
