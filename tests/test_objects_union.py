"""The union object set: two registered sets as one, each object built and split by its own set."""

from __future__ import annotations

import numpy as np
import pytest

from g2g.config import ConfigError, load_config
from g2g.objects import ObjectSetError, load_object_set, object_set_from_table, object_set_table
from g2g.objects.procedural import ProceduralConfig
from g2g.objects.union import UnionConfig

pytest.importorskip("pybullet_data")


def _union(n_proc: int = 8, n_blobs: int = 6):
    from g2g.objects.random_urdfs import RandomURDFsConfig

    return UnionConfig(name="union", first=ProceduralConfig(name="procedural", count=n_proc),
                       second=RandomURDFsConfig(name="random_urdfs", count=n_blobs))


def test_union_ids_splits_and_objects_are_the_members():
    cfg = _union()
    union = load_object_set(cfg)
    proc, blobs = load_object_set(cfg.first), load_object_set(cfg.second)
    assert union.ids() == proc.ids() + blobs.ids() and len(union) == 14
    assert union.train_ids() == proc.train_ids() + blobs.train_ids()
    assert union.test_ids() == proc.test_ids() + blobs.test_ids()
    for oid, member in [(proc.ids()[1], proc), (blobs.ids()[1], blobs)]:
        a, b = union.get(oid), member.get(oid)
        assert a.split == b.split and np.array_equal(a.mesh.vertices, b.mesh.vertices)


def test_union_table_round_trip_and_experiment_config():
    cfg = _union()
    back = object_set_from_table(object_set_table(cfg))
    assert back == cfg
    from g2g.experiment import ExperimentConfig

    exp = load_config(ExperimentConfig, None, ["objects.name='union'", "objects.first.count=4", "objects.second.count=3"])
    assert load_object_set(exp.objects).ids()[:4] == ["box_000", "cylinder_000", "sphere_000", "capsule_000"]
    assert len(load_object_set(exp.objects)) == 7


def test_union_errors_name_the_problem():
    with pytest.raises(ObjectSetError, match="'box_000' is in both 'procedural' and 'procedural'"):
        load_object_set(UnionConfig(name="union", first=ProceduralConfig(name="procedural", count=4),
                                    second=ProceduralConfig(name="procedural", count=2)))
    with pytest.raises(ObjectSetError, match="itself a union"):
        load_object_set(UnionConfig(name="union", first=_union()))
    with pytest.raises(ConfigError, match="unknown key 'cuont'"):
        from g2g.experiment import ExperimentConfig

        load_config(ExperimentConfig, None, ["objects.name='union'", "objects.first.cuont=4"])
