"""Physics success test: the paper's six-push protocol after GenDexGrasp, behind one judge interface.

    from g2g.physics import PhysicsTestConfig, judge, success_rate
    records = judge(hand, obj, grasps, PhysicsTestConfig())     # grasps: (N, 9 + dof); engine = cfg.engine
    print(success_rate(records))

Engines (registry kind ``physics_engine``, ``[physics] engine``): ``sapien`` (SAPIEN 3 CPU PhysX, the
tables' judge), ``mujoco`` (CPU MuJoCo); each has its own settings table ([physics.sapien], ...).

The runner (and with it torch) is imported lazily: spawned worker processes only import
``g2g.physics.sim`` (numpy + SAPIEN), which makes a worker start ~4x cheaper.
"""

from g2g.physics.config import DIRECTIONS, PhysicsTestConfig
from g2g.physics.record import REASONS, PhysicsRecord, strict_success_rate, strict_verdict, success_rate

_RUNNER_NAMES = ("run_physics_test", "run_physics_tests", "shutdown_pool", "start_pool")
_JUDGE_NAMES = ("judge", "judge_many")


def __getattr__(name: str):  # PEP 562: `from g2g.physics import judge` imports the judge (and torch) here
    if name in _RUNNER_NAMES:
        from g2g.physics import runner  # lazy attribute (PEP 562)

        return getattr(runner, name)
    if name in _JUDGE_NAMES:
        import importlib

        return getattr(importlib.import_module("g2g.physics.judging"), name)
    raise AttributeError(f"module 'g2g.physics' has no attribute {name!r}")


__all__ = [
    "DIRECTIONS",
    "REASONS",
    "PhysicsRecord",
    "PhysicsTestConfig",
    "judge",
    "judge_many",
    "run_physics_test",
    "run_physics_tests",
    "shutdown_pool",
    "start_pool",
    "strict_success_rate",
    "strict_verdict",
    "success_rate",
]
