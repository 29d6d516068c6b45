"""Score translated grasps with every registered metric; the oracle; metrics JSON and per-grasp records.

Translations folder (what a translate stage writes, ``RUN/translations/<object_id>.npz``), one file per
object, keys:

    object_id ()  str                 the object (an id of the run's object set)
    source_hand, target_hand ()  str  registered hand names
    source_g (S, 9+dof_s) float32     the source grasps that were translated
    source_index (S,) int             their rows in the source hand's dataset file (-1 if not from it)
    target_g (S, K, 9+dof_t) float32  K translated target grasps per source grasp
    seconds ()  float                 wall-clock seconds spent producing all S*K target grasps
    trajectory (S, K, T+1, 9+dof_t)   optional: the decoded target grasp at every integration step
    bridge_t (T+1,) float             optional: the integration times of ``trajectory``

:func:`select_source_grasps` is the one rule for which source rows are translated (translate stages and
the oracle use it, so every method sees the same sources).

Outputs (:func:`write_outputs`): ``metrics.json``::

    {"format": "g2g.metrics/1", "source_hand": .., "target_hand": .., "objects": [..],
     "num_sources": S_total, "samples_per_grasp": K, "num_grasps": N,
     "metrics": {name: MetricResult.as_dict()}, "per_object": {object_id: {name: value}}}

and ``records.jsonl``: one JSON object per target grasp: object_id, source (row in the translations
file), sample (k), source_index, success, reason, displacement (6 pushes, m; null = not run),
strict_success (when the physics records carry it), gwh_iou_6d (%), contact_alignment (cm^2) (null when
that pair was left out), g (the grasp parameters).
"""

from __future__ import annotations

import inspect
import json
import math
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch

from g2g import registry
from g2g.atomic import atomic_write_text
from g2g.config import from_dict
from g2g.data.storage import atomic_savez, grasp_path, load_grasps
from g2g.eval.config import EvalConfig
from g2g.eval.metrics import Metric, MetricResult, SuccessRate
from g2g.grasp.analysis import GraspAnalysisConfig, analyze_grasps
from g2g.grasp.contacts import ContactConfig
from g2g.hands import load_hand
from g2g.physics.cli import read_grasps_file
from g2g.physics.judging import judge_many

if TYPE_CHECKING:
    from g2g.physics.config import PhysicsTestConfig

__all__ = ["ObjectTranslations", "EvalResult", "evaluate", "read_translations", "write_translations",
           "select_source_grasps", "oracle_translations", "write_outputs", "evaluation_objects", "EvalError"]

FORMAT = "g2g.metrics/1"
LOWER_IS_BETTER = {"contact_alignment", "seconds_per_grasp", "vae_param_l2"}


class EvalError(ValueError):
    """Unusable evaluation input; the message names the file and the key."""


@dataclass
class ObjectTranslations:
    """Source grasps of one object and K translations each."""

    object_id: str
    source_g: np.ndarray
    """(S, Ps) source grasps."""
    target_g: np.ndarray
    """(S, K, Pt) translated grasps."""
    seconds: float = float("nan")
    """Seconds spent producing the S*K grasps (NaN = not measured)."""
    source_index: np.ndarray | None = None
    """(S,) rows in the source dataset file."""
    trajectory: np.ndarray | None = None
    """(S, K, T+1, Pt) optional integration path."""
    bridge_t: np.ndarray | None = None
    """(T+1,) optional integration times."""

    @property
    def num_sources(self) -> int:
        return int(self.target_g.shape[0])

    @property
    def k(self) -> int:
        return int(self.target_g.shape[1])


# ----------------------------------------------------------------------------- files


def write_translations(folder: str | Path, tr: ObjectTranslations, source_hand: str, target_hand: str) -> Path:
    """Write one object's translations (the format above) atomically; returns the file."""
    arrays: dict[str, np.ndarray] = {
        "object_id": np.asarray(tr.object_id), "source_hand": np.asarray(source_hand),
        "target_hand": np.asarray(target_hand), "source_g": np.asarray(tr.source_g, np.float32),
        "target_g": np.asarray(tr.target_g, np.float32), "seconds": np.asarray(float(tr.seconds)),
        "source_index": np.asarray(tr.source_index if tr.source_index is not None
                                   else np.full(tr.num_sources, -1), np.int64),
    }
    if tr.trajectory is not None:
        arrays["trajectory"] = np.asarray(tr.trajectory, np.float32)
    if tr.bridge_t is not None:
        arrays["bridge_t"] = np.asarray(tr.bridge_t, np.float64)
    path = Path(folder) / f"{tr.object_id}.npz"
    atomic_savez(path, arrays)
    return path


def _read_one(path: Path) -> tuple[ObjectTranslations, str, str]:
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except Exception as err:  # noqa: BLE001
        raise EvalError(f"{path}: cannot read translations file ({err})") from None
    if "target_g" not in d and "g" in d:  # what `g2g translate --out` writes: g (S, K, P) and hand
        if "source_g" not in d:
            raise EvalError(f"{path}: a `g2g translate` output without key 'source_g' (its observation had none; "
                            "`g2g data observe` writes it): nothing to compare the translations with")
        d["target_g"], d["target_hand"] = d.pop("g"), d.get("hand", d.get("target_hand"))
    for key in ("object_id", "source_hand", "target_hand", "source_g", "target_g"):
        if key not in d:
            raise EvalError(f"{path}: key {key!r} missing (translations files need object_id, source_hand, "
                            "target_hand, source_g, target_g)")
    src, tgt = d["source_g"], d["target_g"]
    if src.ndim != 2 or tgt.ndim != 3 or tgt.shape[0] != src.shape[0]:
        raise EvalError(f"{path}: key 'target_g' must be (S, K, P) with S = source_g rows {src.shape[0]}, got {tgt.shape}")
    tr = ObjectTranslations(str(d["object_id"]), src.astype(np.float32), tgt.astype(np.float32),
                            float(d.get("seconds", np.nan)), d.get("source_index"), d.get("trajectory"),
                            d.get("bridge_t"))
    return tr, str(d["source_hand"]), str(d["target_hand"])


def read_translations(folder: str | Path) -> tuple[list[ObjectTranslations], str, str]:
    """All ``*.npz`` of a translations folder (or one file) -> (per object, source hand, target hand)."""
    folder = Path(folder)
    files = [folder] if folder.is_file() else sorted(folder.glob("*.npz"))
    if not files:
        raise EvalError(f"{folder}: no translations (*.npz) found")
    out, hands = [], set()
    for f in files:
        tr, s, t = _read_one(f)
        out.append(tr)
        hands.add((s, t))
    if len(hands) != 1:
        raise EvalError(f"{folder}: key 'source_hand'/'target_hand' differ between files: {sorted(hands)}")
    s, t = hands.pop()
    check_columns(folder, out, s, t)
    return out, s, t


def check_columns(folder: Path, items: list[ObjectTranslations], source: str, target: str) -> None:
    """Each file's grasps have the columns of the hands it names (9 + dof): another hand's file, or a file
    whose 'hand' key is wrong, is refused here rather than deep inside a metric."""
    for key, name, arrays in (("source_hand", source, [it.source_g for it in items]),
                              ("target_hand", target, [it.target_g for it in items])):
        if name not in registry.names("hand"):
            try:
                registry.get("hand", name, where=f"{folder} key {key!r}")  # a spec path registers here
            except registry.RegistryError as err:
                raise EvalError(str(err)) from None
        want = load_hand(name).param_dim
        bad = next((a for a in arrays if a.shape[-1] != want), None)
        if bad is not None:
            raise EvalError(f"{folder}: grasps with {bad.shape[-1]} columns, but key {key!r} names {name!r} "
                            f"(param_dim {want})")


def pair_grasps_files(grasps: Path, source: Path) -> list[ObjectTranslations]:
    """--grasps/--source-grasps (physics-test layouts): target row i pairs with source row i // K per object."""
    tg, sg = read_grasps_file(grasps), read_grasps_file(source)
    seconds = float("nan")
    with np.load(grasps, allow_pickle=False) as z:
        if "seconds" in z.files:
            seconds = float(z["seconds"])
    out = []
    total = sum(len(v[0]) for v in tg.values())
    for oid, (g, _) in tg.items():
        if oid not in sg:
            raise EvalError(f"{source}: no source grasps for object {oid!r} (it is in {grasps})")
        s = sg[oid][0]
        if len(s) == 0 or len(g) % len(s):
            raise EvalError(f"{grasps}: object {oid!r} has {len(g)} grasps, not a multiple of its {len(s)} source grasps")
        k = len(g) // len(s)
        out.append(ObjectTranslations(oid, s, g.reshape(len(s), k, -1), seconds * len(g) / total, sg[oid][1]))
    return out


# ----------------------------------------------------------------------------- selection + oracle


def evaluation_objects(objects: Any, cfg: EvalConfig) -> list[str]:
    """Object ids of the evaluation split (capped by max_objects)."""
    ids = {"test": objects.test_ids, "train": objects.train_ids, "all": objects.ids}[cfg.split]()
    return list(ids)[: cfg.max_objects] if cfg.max_objects > 0 else list(ids)


def select_source_grasps(cfg: EvalConfig, root: str | Path, hand: str, object_id: str) -> tuple[np.ndarray, np.ndarray]:
    """The source grasps to translate for one object: (g (S, P), rows in the dataset file).

    Rows drawn without replacement with seed (cfg.seed, object id) among the file's grasps (the
    successful ones when source_success_only); sorted, so the choice is stable across methods.
    """
    rs = load_grasps(grasp_path(Path(root), hand, object_id))
    rows = np.nonzero(rs.success)[0] if cfg.source_success_only else np.arange(len(rs))
    n = len(rows) if cfg.source_grasps <= 0 else min(cfg.source_grasps, len(rows))
    rng = np.random.default_rng([cfg.seed, _stable(object_id)])
    pick = np.sort(rng.choice(rows, size=n, replace=False)) if n < len(rows) else rows
    return rs.g[pick], pick


def _stable(text: str) -> int:
    return zlib.crc32(text.encode())


def oracle_translations(cfg: EvalConfig, source_root: str | Path, target_root: str | Path, source_hand: str,
                        target_hand: str, object_ids: list[str]) -> list[ObjectTranslations]:
    """The oracle: for every selected source grasp, K of the target hand's own dataset grasps on that object.

    Drawn (with replacement only when the file has fewer than S*K successful grasps) among the target
    file's physics-passing grasps, seed (cfg.seed + 1, object id); seconds = NaN (nothing generated).
    """
    out = []
    for oid in object_ids:
        src, rows = select_source_grasps(cfg, source_root, source_hand, oid)
        rs = load_grasps(grasp_path(Path(target_root), target_hand, oid))
        ok = np.nonzero(rs.success)[0]
        pool = ok if len(ok) else np.arange(len(rs))
        need = len(src) * cfg.samples_per_grasp
        rng = np.random.default_rng([cfg.seed + 1, _stable(oid)])
        pick = rng.choice(pool, size=need, replace=need > len(pool))
        out.append(ObjectTranslations(oid, src, rs.g[pick].reshape(len(src), cfg.samples_per_grasp, -1), float("nan"), rows))
    return out


# ----------------------------------------------------------------------------- scoring


@dataclass
class EvalResult:
    """Metrics of one evaluation, plus the per-grasp records."""

    metrics: dict[str, MetricResult]
    records: list[dict[str, Any]]
    per_object: dict[str, dict[str, float]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, **self.info, "metrics": {k: _clean(v.as_dict()) for k, v in self.metrics.items()},
                "per_object": _clean(self.per_object)}


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return _clean(x.item())
    return x


def _strict_of(rec: Any) -> Any:
    return rec.get("strict_success") if isinstance(rec, dict) else getattr(rec, "strict_success", None)


class _Inputs:
    """The named inputs every metric may ask for, computed on first use (physics, analysis, joints, time)."""

    def __init__(self, cfg: EvalConfig, physics_cfg: PhysicsTestConfig, src_hand: Any, tgt_hand: Any, objects: Any,
                 items: list[ObjectTranslations], progress: Callable[[str], None]):
        self.cfg, self.physics_cfg, self.src_hand, self.tgt_hand = cfg, physics_cfg, src_hand, tgt_hand
        self.objects, self.items, self.progress = objects, items, progress
        self._cache: dict[str, Any] = {}

    def object_of_row(self) -> list[str]:
        return [it.object_id for it in self.items for _ in range(it.num_sources * it.k)]

    def get(self, name: str) -> Any:
        if name not in self._cache:
            fn = getattr(self, f"_make_{name}", None)
            if fn is None:
                raise EvalError(f"metric input {name!r} is not provided by g2g.eval.evaluate (known: "
                                + ", ".join(k[6:] for k in dir(self) if k.startswith("_make_")) + ")")
            self._cache[name] = fn()
        return self._cache[name]

    def _make_records(self) -> list[Any]:
        self.progress(f"physics test of {sum(it.num_sources * it.k for it in self.items)} grasps")
        jobs = [(self.objects.get(it.object_id), it.target_g.reshape(-1, it.target_g.shape[-1])) for it in self.items]
        workers = self.cfg.physics_workers or None
        return [r for recs in judge_many(self.tgt_hand, jobs, self.physics_cfg, workers) for r in recs]

    def _make_strict_records(self) -> list[dict[str, bool]]:
        return [{"success": bool(_strict_of(r))} for r in self.get("records")]

    def _make_joints(self) -> np.ndarray:
        return np.concatenate([it.target_g.reshape(-1, it.target_g.shape[-1])[:, 9:] for it in self.items])

    def _make_revolute(self) -> None:
        return None  # every joint of the registered hands is revolute

    def _make_groups(self) -> list[str]:
        return self.object_of_row()

    def _analysis(self) -> dict[str, Any]:
        if "_analysis" not in self._cache:
            acfg = GraspAnalysisConfig(contacts=ContactConfig(threshold=self.cfg.contact_threshold), hulls_3d=False)
            sh, th, sm, tm = [], [], [], []
            self.progress("contacts and wrench hulls")
            for it in self.items:
                obj = self.objects.get(it.object_id)
                sa = analyze_grasps(self.src_hand, obj, torch.as_tensor(it.source_g, dtype=torch.float32), acfg)
                ta = analyze_grasps(self.tgt_hand, obj, torch.as_tensor(it.target_g.reshape(-1, it.target_g.shape[-1]),
                                                                         dtype=torch.float32), acfg)
                for j in range(it.num_sources * it.k):
                    s = j // it.k
                    sh.append(sa.hulls_6d[s])
                    th.append(ta.hulls_6d[j])
                    sm.append(sa.contacts.contact_map_points(s))
                    tm.append(ta.contacts.contact_map_points(j))
            self._cache["_analysis"] = {"source_hulls": sh, "target_hulls": th, "source_maps": sm, "target_maps": tm}
        return self._cache["_analysis"]

    def _make_source_hulls(self) -> list[Any]:
        return self._analysis()["source_hulls"]

    def _make_target_hulls(self) -> list[Any]:
        return self._analysis()["target_hulls"]

    def _make_source_maps(self) -> list[Any]:
        return self._analysis()["source_maps"]

    def _make_target_maps(self) -> list[Any]:
        return self._analysis()["target_maps"]

    def _make_seconds(self) -> list[float]:
        return [it.seconds for it in self.items if math.isfinite(it.seconds)]

    def _make_num_grasps(self) -> list[int]:
        return [it.num_sources * it.k for it in self.items if math.isfinite(it.seconds)]


def metric_names(cfg: EvalConfig) -> list[str]:
    """The metrics to compute: cfg.metrics, or every registered metric class (g2g.eval.metrics.Metric)."""
    return list(cfg.metrics) or [e.name for e in registry.entries("metric")
                                 if isinstance(e.cls, type) and issubclass(e.cls, Metric)]


def build_metric(name: str, cfg: EvalConfig) -> Any:
    """A registered metric with its eval.options applied."""
    entry = registry.get("metric", name, where="eval.metrics")
    mcfg = from_dict(entry.config_cls, dict(cfg.options.get(name, {})), "eval.options", name) if entry.config_cls else None
    if mcfg is not None and hasattr(mcfg, "name"):
        mcfg.name = name
    return entry.cls(mcfg)


def score(metric: Any, inputs: _Inputs) -> MetricResult:
    """The one metric interface: fill each parameter of metric.compute from the named inputs."""
    params = inspect.signature(metric.compute).parameters
    kwargs = {}
    for p in params.values():
        if p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
            continue
        try:
            kwargs[p.name] = inputs.get(p.name)
        except EvalError:
            if p.default is p.empty:
                raise
    return metric(**kwargs)


def _pair_kept(a: Any, b: Any, kind: str) -> bool:
    if kind == "hull":
        return not (a is None or b is None or a.degenerate or b.degenerate)
    return len(a) > 0 and len(b) > 0


def evaluate(cfg: EvalConfig, physics_cfg: PhysicsTestConfig, source_hand: Any, target_hand: Any, objects: Any,
             items: list[ObjectTranslations], progress: Callable[[str], None] | None = None) -> EvalResult:
    """Score translations with every requested metric; per-grasp records for the viewer."""
    progress = progress or (lambda s: None)
    src = load_hand(source_hand) if isinstance(source_hand, str) else source_hand
    tgt = load_hand(target_hand) if isinstance(target_hand, str) else target_hand
    inputs = _Inputs(cfg, physics_cfg, src, tgt, objects, items, progress)
    results: dict[str, MetricResult] = {}
    t0 = time.time()
    for name in metric_names(cfg):
        metric = build_metric(name, cfg)
        if name == "seconds_per_grasp" and not inputs.get("seconds"):
            results[name] = MetricResult(name, float("nan"), metric.unit)
            continue
        progress(f"metric {name}")
        results[name] = score(metric, inputs)
    if "records" in inputs._cache and any(_strict_of(r) is not None for r in inputs.get("records")):
        res = SuccessRate()(records=inputs.get("strict_records"))
        res.name = "strict_success_rate"
        results["strict_success_rate"] = res

    # per-grasp records
    n = sum(it.num_sources * it.k for it in items)
    per_pair: dict[str, list[Any]] = {}
    for name, kind, a_key, b_key in (("gwh_iou_6d", "hull", "source_hulls", "target_hulls"),
                                     ("contact_alignment", "map", "source_maps", "target_maps")):
        if name in results and "_analysis" in inputs._cache:
            a, b = inputs.get(a_key), inputs.get(b_key)
            vals = iter(results[name].per_item)
            zero = getattr(build_metric(name, cfg).config, "degenerate", "") == "zero"
            per_pair[name] = [next(vals, None) if (zero or _pair_kept(x, y, kind)) else None for x, y in zip(a, b)]
    recs = inputs._cache.get("records")
    records: list[dict[str, Any]] = []
    j = 0
    for it in items:
        flat = it.target_g.reshape(-1, it.target_g.shape[-1])
        for r in range(it.num_sources * it.k):
            row: dict[str, Any] = {"object_id": it.object_id, "source": r // it.k, "sample": r % it.k,
                                   "source_index": int(it.source_index[r // it.k]) if it.source_index is not None else -1}
            if recs is not None:
                rec = recs[j]
                d = rec.to_dict() if hasattr(rec, "to_dict") else dict(rec)
                row.update(success=bool(d.get("success")), reason=d.get("reason"), displacement=d.get("displacement"))
                if _strict_of(rec) is not None:
                    row["strict_success"] = bool(_strict_of(rec))
            for name, vals in per_pair.items():
                row[name] = vals[j]
            row["g"] = [float(v) for v in flat[r]]
            records.append(_clean(row))
            j += 1
    per_object: dict[str, dict[str, float]] = {}
    start = 0
    for it in items:
        m = it.num_sources * it.k
        block = records[start:start + m]
        po: dict[str, float] = {"num_grasps": m}
        if recs is not None:
            po["success_rate"] = 100.0 * sum(1 for b in block if b.get("success")) / max(1, m)
        for name in per_pair:
            v = [b[name] for b in block if b.get(name) is not None]
            po[name] = float(np.mean(v)) if v else float("nan")
        per_object[it.object_id] = po
        start += m
    info = {"source_hand": src.name, "target_hand": tgt.name, "objects": [it.object_id for it in items],
            "num_sources": sum(it.num_sources for it in items),
            "samples_per_grasp": items[0].k if items else 0, "num_grasps": n, "eval_seconds": time.time() - t0,
            "physics_engine": getattr(physics_cfg, "engine", "")}
    return EvalResult(results, records, per_object, info)


def write_outputs(result: EvalResult, out_dir: str | Path, records: bool = True, name: str = "metrics") -> dict[str, str]:
    """metrics JSON (+ records JSONL) into out_dir, atomically; returns their paths."""
    out_dir = Path(out_dir)
    paths = {"metrics_file": str(out_dir / f"{name}.json")}
    atomic_write_text(paths["metrics_file"], json.dumps(result.to_json(), indent=2))
    if records:
        paths["records_file"] = str(out_dir / f"{name}.records.jsonl")
        atomic_write_text(paths["records_file"], "".join(json.dumps(r) + "\n" for r in result.records))
    return paths
