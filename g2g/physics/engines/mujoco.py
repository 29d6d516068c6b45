"""CPU MuJoCo: the same protocol in another contact model, the cross-check judge (g2g.physics.mujoco_engine)."""

from __future__ import annotations

from typing import Any, Sequence

from g2g.physics.config import MujocoEngineConfig, PhysicsTestConfig
from g2g.physics.record import PhysicsRecord
from g2g.registry import register


@register("physics_engine", "mujoco", config=MujocoEngineConfig)
class MujocoEngine:
    """CPU MuJoCo (the `mujoco` extra), one scene per grasp, in this process ([physics.mujoco])."""

    name = "mujoco"

    def judge(self, hand: Any, jobs: Sequence[tuple[Any, Any]], cfg: PhysicsTestConfig,
              workers: int | None = None) -> list[list[PhysicsRecord]]:
        try:
            from g2g.physics.mujoco_engine import run_mujoco_test  # heavy: mujoco (the except names the extra)
        except ModuleNotFoundError as err:
            raise RuntimeError(f"physics.engine = 'mujoco' needs the mujoco package ({err}); "
                               "install the extra: pip install -e '.[mujoco]'") from None
        return [run_mujoco_test(hand, obj, grasps, cfg) for obj, grasps in jobs]
