"""Experiments: sweep files (one per paper table), the stage graph with shared stages, the resumable runner."""
