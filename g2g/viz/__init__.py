"""Visualisation: Rerun recordings of translations and bridge trajectories (g2g.viz.rerun_log)."""
