"""Training-data access: per-object minibatches of unpaired source and target grasps.

Each item is one object: ``batch_size`` source-hand grasps and ``batch_size`` target-hand grasps of
that object (drawn independently, by success mask, with replacement when an object has fewer), each
with its observation, the object's point cloud and the contact anchors, plus the per-grasp cost
descriptors. Descriptors are computed once per (hand, object, cost config) over every stored grasp
and cached under ``{root}/cache/{hand}/{object}-{cost label}-{cost.descriptor_key()}.pt``.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch

from g2g import registry
from g2g.atomic import atomic_path
from g2g.config import ConfigError, from_dict, make_component_config
from g2g.costs import GraspBatch, index_descriptor
from g2g.data.config import LoaderConfig
from g2g.data.observe import Observation, observe
from g2g.data.storage import DatasetError, GraspRecordSet, grasp_path, load_grasps, read_manifest
from g2g.hands import load_hand
from g2g.objects import load_object_set, object_set_from_table

#: Descriptor variants that can be named in LoaderConfig.costs besides the registered costs (label ->
#: config table). Not in the default list: 6-D hulls have ~20k halfspaces a grasp (~0.5 MB each).
EXTRA_COSTS: dict[str, dict[str, Any]] = {"gwh6": {"name": "gwh", "dims": 6}}


@dataclass
class HandBatch:
    """B grasps of one hand on the batch's object."""

    hand: str
    g: torch.Tensor
    """(B, 9+dof) grasp parameters."""
    index: torch.Tensor
    """(B,) rows of the grasps in their (hand, object) file."""
    observation: Observation
    """Observed hand/object points and contact anchors of each grasp."""
    descriptors: dict[str, dict[str, torch.Tensor]] = field(default_factory=dict)
    """cost label -> descriptor dict, rows matching g."""


@dataclass
class ObjectBatch:
    """One training item: unpaired source and target grasps of one object."""

    object_id: str
    object_points: torch.Tensor
    """(P, 3) object surface points (object frame)."""
    object_normals: torch.Tensor
    """(P, 3) outward normals."""
    source: HandBatch
    target: HandBatch


def _atomic_torch_save(obj: Any, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _g_digest(g: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(g, np.float32).tobytes()).hexdigest()[:16]


def default_costs(names: list[str] | None = None) -> dict[str, Any]:
    """Label -> OTCost for every registered cost at its defaults, or for ``names`` (registered or EXTRA_COSTS)."""
    out: dict[str, Any] = {}
    wanted = list(names) if names else registry.names("cost")
    for label in wanted:
        if label in EXTRA_COSTS:
            table = dict(EXTRA_COSTS[label])
            name = table.pop("name")
            entry = registry.get("cost", name)
            cfg = from_dict(entry.config_cls, table, f"EXTRA_COSTS[{label}]")
            cfg.name = name
        else:
            cfg = make_component_config("cost", label)
        out[label] = registry.build("cost", cfg)
    return out


class DescriptorCache:
    """cost.descriptor(GraspBatch) of every grasp of a (hand, object) file, computed once and kept on disk."""

    def __init__(self, root: str | Path, device: str | torch.device = "cpu"):
        self.root = Path(root)
        self.device = torch.device(device)
        self._mem: dict[tuple[str, str, str], dict[str, torch.Tensor]] = {}

    def path(self, hand: str, object_id: str, label: str, cost: Any) -> Path:
        return self.root / "cache" / hand / f"{object_id}-{label}-{cost.descriptor_key()}.pt"

    def get(self, hand: Any, obj: Any, rs: GraspRecordSet, label: str, cost: Any,
            rows: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        """Descriptor of rows ``rows`` (default: all) of ``rs``; descriptor row j is file row rows[j]."""
        rows = np.arange(len(rs)) if rows is None else np.asarray(rows, np.int64)
        path = self.path(rs.hand, rs.object_id, label, cost)
        digest = _g_digest(rs.g[rows]) + f"-{len(rows)}"
        key = (rs.hand, rs.object_id, path.name, digest)
        if key in self._mem:
            return self._mem[key]
        desc = None
        if path.exists():
            try:
                stored = torch.load(path, map_location="cpu", weights_only=True)
                if stored.get("g_digest") == digest:
                    desc = stored["descriptor"]
            except Exception:  # a corrupt or stale cache entry is recomputed
                desc = None
        if desc is None:
            desc = self.compute(hand, obj, rs, cost, rows)
            _atomic_torch_save({"g_digest": digest, "rows": torch.as_tensor(rows), "cost": label,
                                "key": cost.descriptor_key(), "descriptor": desc}, path)
        self._mem[key] = desc
        return desc

    @staticmethod
    def compute(hand: Any, obj: Any, rs: GraspRecordSet, cost: Any, rows: np.ndarray | None = None) -> dict[str, torch.Tensor]:
        g = rs.g if rows is None else rs.g[rows]
        batch = GraspBatch(hand=hand, obj=obj, g=torch.as_tensor(g, dtype=torch.float32))
        desc = cost.describe_all(batch) if hasattr(cost, "describe_all") else cost.descriptor(batch)  # may need autograd
        return {k: v.detach().cpu() for k, v in desc.items()}


class GraspDataset:
    """Per-object minibatches (source hand, target hand) from a g2g data root.

    ``for batch in GraspDataset(root, "human", "allegro", "train")`` gives one ObjectBatch per object
    (shuffled, one epoch); ``dataset.batch(object_id)`` draws one for a given object.
    """

    def __init__(self, root: str | Path, source_hand: str, target_hand: str, split: str | None = "train",
                 cfg: LoaderConfig | None = None, device: str | torch.device = "cpu", object_set: Any = None,
                 hands: dict[str, Any] | None = None, costs: dict[str, Any] | None = None):
        """``costs`` (label -> OTCost) gives the descriptors to attach, e.g. the experiment's ``[bridge.cost]``;
        without it, ``cfg.costs`` names registered costs at their defaults."""
        self.root = Path(root)
        self.cfg = cfg or LoaderConfig()
        self.device = torch.device(device)
        self.source_hand, self.target_hand = source_hand, target_hand
        manifest = read_manifest(self.root)
        hands_m = manifest["hands"]
        for h in (source_hand, target_hand):
            if h not in hands_m:
                raise DatasetError(f"{self.root / 'manifest.json'}: no grasps of hand {h!r}; it has {sorted(hands_m)}")
        self.objects_set = object_set if object_set is not None else load_object_set(manifest_objects(self.root, manifest))
        hands = hands or {}
        specs = manifest.get("hand_specs", {})
        self.hands = {h: hands.get(h) or load_hand(h if h not in specs or _registered(h) else specs[h])
                      for h in {source_hand, target_hand}}
        self.records: dict[tuple[str, str], GraspRecordSet] = {}
        self.usable: dict[tuple[str, str], np.ndarray] = {}
        ids = []
        for oid in sorted(set(hands_m[source_hand]) & set(hands_m[target_hand])):
            if split is not None and hands_m[source_hand][oid].get("split", "") not in (split, ""):
                continue
            ok = True
            for h in {source_hand, target_hand}:
                rs = load_grasps(grasp_path(self.root, h, oid))
                rows = np.nonzero(rs.success)[0] if self.cfg.successful_only else np.arange(len(rs))
                if len(rows) < max(1, self.cfg.min_grasps):
                    ok = False
                self.records[(h, oid)] = rs
                self.usable[(h, oid)] = rows
            if ok:
                ids.append(oid)
        self.object_ids = ids
        if costs is not None:
            self.costs = dict(costs) if self.cfg.descriptors else {}
        else:
            self.costs = default_costs(self.cfg.costs) if self.cfg.descriptors else {}
        self.cache = DescriptorCache(self.root)
        self._rng = np.random.default_rng(self.cfg.seed)
        self._surface: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}

    def __len__(self) -> int:
        return len(self.object_ids)

    def object_cloud(self, object_id: str) -> tuple[torch.Tensor, torch.Tensor]:
        if object_id not in self._surface:
            p, n = self.objects_set.get(object_id).surface_samples(self.cfg.object_points, seed=0)
            self._surface[object_id] = (torch.as_tensor(p).float(), torch.as_tensor(n).float())
        return self._surface[object_id]

    def descriptors(self, hand: str, object_id: str) -> dict[str, dict[str, torch.Tensor]]:
        """cost label -> descriptor of the usable grasps of (hand, object) (row j = usable row j; cached on disk)."""
        rs = self.records[(hand, object_id)]
        obj = self.objects_set.get(object_id)
        rows = self.usable[(hand, object_id)]
        return {label: self.cache.get(self.hands[hand], obj, rs, label, cost, rows) for label, cost in self.costs.items()}

    def _hand_batch(self, hand: str, object_id: str, rng: np.random.Generator) -> HandBatch:
        rows = self.usable[(hand, object_id)]
        B = self.cfg.batch_size
        pos = rng.choice(len(rows), size=B, replace=len(rows) < B)  # positions among the usable rows
        pick = rows[pos]
        rs = self.records[(hand, object_id)]
        g = torch.as_tensor(rs.g[pick])
        obs = observe(self.hands[hand], self.objects_set.get(object_id), g, self.cfg.observation, seed=int(rng.integers(2**31)))
        descs = {label: index_descriptor(d, torch.as_tensor(pos)) for label, d in self.descriptors(hand, object_id).items()}
        return HandBatch(hand=hand, g=g.to(self.device), index=torch.as_tensor(pick), observation=_obs_to(obs, self.device),
                         descriptors={k: {kk: vv.to(self.device) for kk, vv in v.items()} for k, v in descs.items()})

    def batch(self, object_id: str, rng: np.random.Generator | None = None) -> ObjectBatch:
        """One ObjectBatch for ``object_id``."""
        rng = rng or self._rng
        pts, nrm = self.object_cloud(object_id)
        return ObjectBatch(
            object_id=object_id, object_points=pts.to(self.device), object_normals=nrm.to(self.device),
            source=self._hand_batch(self.source_hand, object_id, rng),
            target=self._hand_batch(self.target_hand, object_id, rng),
        )

    def __iter__(self) -> Iterator[ObjectBatch]:
        for i in self._rng.permutation(len(self.object_ids)):
            yield self.batch(self.object_ids[i])

    def precompute(self) -> None:
        """Fill the descriptor cache for every (hand, object) of this dataset."""
        for oid in self.object_ids:
            for h in {self.source_hand, self.target_hand}:
                self.descriptors(h, oid)


def manifest_objects(root: Path, manifest: dict[str, Any]) -> Any:
    """The object-set Config a data root was made with: its manifest's whole [objects] table
    (older roots: the set's name, at its defaults)."""
    try:
        if isinstance(manifest.get("objects"), dict):
            return object_set_from_table(manifest["objects"], f"{root / 'manifest.json'} [objects]")
        return make_component_config("object_set", manifest.get("object_set") or "procedural")
    except ConfigError as err:
        raise DatasetError(str(err)) from None


def _registered(hand: str) -> bool:
    try:
        registry.get("hand", hand)
    except registry.RegistryError:
        return False
    return True


def _obs_to(obs: Observation, device: torch.device) -> Observation:
    return Observation(*(getattr(obs, f.name).to(device) for f in dataclasses.fields(obs)))
