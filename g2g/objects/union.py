"""Two object sets as one (registry name "union"): e.g. procedural shapes and pybullet's random_urdfs blobs.

    [objects]
    name = "union"
    first = { name = "procedural", count = 96 }
    second = { name = "random_urdfs", count = 144 }

Each object keeps its own set's build, settings and train/test split, so the union's split is the two
splits side by side (procedural: index % test_every == 1; random_urdfs: number % test_every == 1). Ids must
not collide (procedural ``box_000``, random_urdfs ``blob_000``, mesh_dir file stems: a mesh_dir holding
``box_000.obj`` cannot join a procedural set that has ``box_000``).
"""

from __future__ import annotations

import dataclasses

from g2g.config import ComponentConfig, component
from g2g.objects import load_object_set
from g2g.objects.base import GraspObject, ObjectSet, ObjectSetError
from g2g.registry import register


@dataclasses.dataclass
class UnionConfig(ComponentConfig):
    """Two registered object sets, each with its own Config."""

    first: ComponentConfig = component("object_set", "procedural")
    """The first object set (its ids come first)."""
    second: ComponentConfig = component("object_set", "random_urdfs")
    """The second object set."""


@register("object_set", "union", config=UnionConfig)
class UnionObjectSet(ObjectSet):
    """The objects of two object sets, in order, each built and split by its own set."""

    name = "union"

    def __init__(self, config: UnionConfig | None = None):
        config = config or UnionConfig(name="union")
        super().__init__(config)  # type: ignore[arg-type]
        for part in ("first", "second"):
            if getattr(getattr(config, part), "name", "") == "union":
                raise ObjectSetError(f"object set 'union': '{part}' is itself a union; nest at most one level")
        self.members = [load_object_set(config.first), load_object_set(config.second)]
        self._owner: dict[str, ObjectSet] = {}
        for member in self.members:
            for oid in member.ids():
                if oid in self._owner:
                    raise ObjectSetError(f"object set 'union': id {oid!r} is in both {self._owner[oid].name!r} and "
                                         f"{member.name!r}; expected sets with distinct ids")
                self._owner[oid] = member
        self._ids = list(self._owner)

    def ids(self) -> list[str]:
        return list(self._ids)

    def _check_id(self, id: str) -> None:
        if id not in self._owner:
            super()._check_id(id)

    def _split(self, id: str) -> str:
        return self._owner[id].split(id)

    def _build(self, id: str) -> GraspObject:
        return self._owner[id].get(id)
