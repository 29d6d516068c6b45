"""Object sets: registry kind "object_set" (procedural, mesh_dir, random_urdfs), SDFs, convex decomposition cache, splits.

    from g2g.objects import load_object_set
    objects = load_object_set("procedural")          # or a ProceduralConfig / MeshDirConfig
    obj = objects.get(objects.train_ids()[0])
    sdf, normal = obj.sdf_and_normal(points)          # torch (..., 3) -> (...), (..., 3)
    files = obj.convex_part_files()                   # cached OBJ parts for SAPIEN
"""

from __future__ import annotations

import dataclasses
from typing import Any

from g2g import registry
from g2g.config import ConfigError, from_dict_component, make_component_config, to_dict
from g2g.objects.base import GraspObject, ObjectSet, ObjectSetConfig, ObjectSetError, prepare_mesh
from g2g.objects.convex import Decomposition, DecompositionSettings, cache_dir, convex_decomposition
from g2g.objects.sdf import SDF, AnalyticSDF, MeshSDF

__all__ = [
    "AnalyticSDF",
    "Decomposition",
    "DecompositionSettings",
    "GraspObject",
    "MeshSDF",
    "ObjectSet",
    "ObjectSetConfig",
    "ObjectSetError",
    "SDF",
    "cache_dir",
    "convex_decomposition",
    "load_object_set",
    "object_set_from_table",
    "object_set_table",
    "prepare_mesh",
]


def load_object_set(cfg_or_name: Any = "procedural", **overrides: Any) -> ObjectSet:
    """Build an object set from its registered name or its Config; ``overrides`` replace Config fields.

    ``load_object_set("mesh_dir", path="meshes/", target_size=0.12)``
    """
    if isinstance(cfg_or_name, str):
        cfg = make_component_config("object_set", cfg_or_name)
    elif dataclasses.is_dataclass(cfg_or_name) and not isinstance(cfg_or_name, type):
        cfg = cfg_or_name
    else:
        raise TypeError(f"load_object_set expects a name or an object-set Config, got {type(cfg_or_name).__name__}")
    if overrides:
        fields = {f.name for f in dataclasses.fields(cfg)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise ObjectSetError(
                f"unknown option {unknown[0]!r} for object set {registry.name_of(cfg, 'object_set')!r}"
                f"{registry.suggest(unknown[0], fields)}; allowed: {', '.join(sorted(fields))}"
            )
        cfg = dataclasses.replace(cfg, **overrides)
    return registry.build("object_set", cfg)


def object_set_table(cfg: Any) -> dict[str, Any]:
    """The whole Config of an object set as a plain table with its ``name`` (stored in dataset manifests)."""
    return {**to_dict(cfg), "name": registry.name_of(cfg, "object_set")}


def object_set_from_table(table: dict[str, Any], source: str = "<table>") -> Any:
    """The object-set Config that :func:`object_set_table` wrote (ConfigError naming ``source`` if unusable)."""
    if not isinstance(table, dict) or not table.get("name"):
        raise ConfigError(f"{source}: expected an object-set table with a 'name', got {table!r}")
    return from_dict_component("object_set", table, source)
