"""``g2g pretrained build SWEEP``: run a sweep, then export each of its bridge runs as a shipped checkpoint.

It sits here, above both rooms it joins: the sweep runner (this package) and the export
(:mod:`g2g.method.pretrained`).
"""

from __future__ import annotations

import os
from pathlib import Path

from g2g.experiments import runner
from g2g.experiments.sweep import parse_sweep
from g2g.method.pretrained import export_run


def build_command(sweep_file: str | os.PathLike, folder: str | os.PathLike | None = None, smoke: bool = False,
                  root: str | os.PathLike | None = None, workers: int = 1, note: str = "") -> int:
    """``g2g pretrained build SWEEP``: run the sweep (resumable), then export every bridge run it made."""
    sweep = parse_sweep(sweep_file, smoke=smoke)
    runs = sweep.only([])
    out_root = Path(root) if root else runner.default_root()
    outcome = runner.run_sweep(sweep, runs, out_root, workers=workers)
    if not outcome.ok:
        print(f"g2g pretrained build: {len(runs) - len(outcome.runs_done)} runs did not finish; nothing exported "
              "(run the same command again to resume)")
        return 1
    base = runner.sweep_dir(sweep, out_root)
    for r in runs:
        export_run(base / r.name, folder, note=note or f"{Path(sweep_file).name}:{r.name}")
    return 0
