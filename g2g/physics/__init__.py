"""Physics success test (SAPIEN 3, CPU PhysX): the paper's six-push protocol after GenDexGrasp.

    from g2g.physics import PhysicsTestConfig, run_physics_test, success_rate
    records = run_physics_test(hand, obj, grasps)      # grasps: (N, 9 + dof)
    print(success_rate(records))

The runner (and with it torch) is imported lazily: spawned worker processes only import
``g2g.physics.sim`` (numpy + SAPIEN), which makes a worker start ~4x cheaper.
"""

from g2g.physics.config import DIRECTIONS, PhysicsTestConfig
from g2g.physics.record import REASONS, PhysicsRecord, strict_success_rate, strict_verdict, success_rate

_RUNNER_NAMES = ("run_physics_test", "run_physics_tests", "shutdown_pool", "start_pool")


def __getattr__(name: str):  # PEP 562: `from g2g.physics import run_physics_test` imports the runner here
    if name in _RUNNER_NAMES:
        from g2g.physics import runner

        return getattr(runner, name)
    raise AttributeError(f"module 'g2g.physics' has no attribute {name!r}")


__all__ = [
    "DIRECTIONS",
    "REASONS",
    "PhysicsRecord",
    "PhysicsTestConfig",
    "run_physics_test",
    "run_physics_tests",
    "shutdown_pool",
    "start_pool",
    "strict_success_rate",
    "strict_verdict",
    "success_rate",
]
