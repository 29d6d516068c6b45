"""Grasp datasets: synthesis, storage, the MultiGripperGrasp reader, observations, training batches.

    from g2g.data import SynthConfig, synthesize, GraspDataset, load_grasps, read_mgg_file, observe
    synthesize(SynthConfig(), "data/g2g-default", ["human", "allegro", "shadow"], physics_config=PhysicsTestConfig())
    for batch in GraspDataset("data/g2g-default", "human", "allegro", "train"):
        batch.source.observation.hand_points, batch.target.g, batch.source.descriptors["gwh"]

See docs/DATASET.md.
"""

from g2g.data.config import LoaderConfig, ObservationConfig, SynthConfig
from g2g.data.storage import (
    FORMAT_VERSION,
    DatasetError,
    GraspRecordSet,
    available,
    grasp_path,
    load_grasps,
    read_manifest,
    save_grasps,
    write_manifest,
)

__all__ = [
    "FORMAT_VERSION", "DatasetError", "GraspRecordSet", "LoaderConfig", "ObservationConfig", "SynthConfig",
    "available", "grasp_path", "load_grasps", "read_manifest", "save_grasps", "write_manifest",
    "synthesize", "synthesize_pair", "GraspDataset", "ObjectBatch", "HandBatch", "DescriptorCache",
    "observe", "Observation", "contact_anchors", "read_mgg_file", "read_mgg_dir", "dataset_stats",
]

_LAZY = {
    "synthesize": "g2g.data.synth", "synthesize_pair": "g2g.data.synth",
    "GraspDataset": "g2g.data.loader", "ObjectBatch": "g2g.data.loader", "HandBatch": "g2g.data.loader",
    "DescriptorCache": "g2g.data.loader",
    "observe": "g2g.data.observe", "Observation": "g2g.data.observe", "contact_anchors": "g2g.data.observe",
    "read_mgg_file": "g2g.data.mgg", "read_mgg_dir": "g2g.data.mgg", "dataset_stats": "g2g.data.stats",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'g2g.data' has no attribute {name!r}")
