"""SAPIEN 3 (CPU PhysX) over a process pool: the tables' judge (g2g.physics.runner, g2g.physics.sim)."""

from __future__ import annotations

from typing import Any, Sequence

from g2g.physics.config import PhysicsTestConfig, SapienEngineConfig
from g2g.physics.record import PhysicsRecord
from g2g.registry import register


@register("physics_engine", "sapien", config=SapienEngineConfig)
class SapienEngine:
    """SAPIEN 3 CPU PhysX (TGS), one fresh scene per grasp, batches over worker processes ([physics.sapien])."""

    name = "sapien"

    def judge(self, hand: Any, jobs: Sequence[tuple[Any, Any]], cfg: PhysicsTestConfig,
              workers: int | None = None) -> list[list[PhysicsRecord]]:
        from g2g.physics.runner import run_physics_tests  # late: tests patch g2g.physics.runner.run_physics_tests

        return run_physics_tests(hand, jobs, cfg, workers)
