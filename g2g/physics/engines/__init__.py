"""The engines that run the six-push protocol, one module each (registry kind ``physics_engine``).

An engine is a class with ``judge(hand, jobs, cfg, workers) -> records per job``; callers never use one
directly but go through :func:`g2g.physics.judging.judge`. Each module stays light at import (the simulator
is imported when judging), so listing or validating engines costs nothing.
"""
