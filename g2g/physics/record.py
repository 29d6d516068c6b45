"""One physics-test result per grasp (JSON-able)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Iterable

from g2g.physics.config import DIRECTIONS

#: Failure reasons, in order of precedence (the first that applies is reported).
REASONS: tuple[str, ...] = (
    "ok",
    "invalid_grasp",  # non-finite or wrongly shaped grasp parameters (never simulated)
    "sim_error",  # the simulator raised
    "unstable_nan",  # NaN/inf in the object or hand state
    "flung",  # object moved more than cfg.flung_distance while settling
    "no_contact",  # failed and no hand-object contact after settling
) + tuple(f"moved_{d}" for d in DIRECTIONS)  # first direction whose push moved it > threshold


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


@dataclass
class PhysicsRecord:
    """Outcome of the six-push success test for one grasp."""

    success: bool
    """True only if all six pushes held the object within the threshold."""
    reason: str
    """'ok' or the failure reason (see REASONS)."""
    displacement: list[float] = field(default_factory=lambda: [math.nan] * 6)
    """Object displacement (m) at the end of each push, order +x,-x,+y,-y,+z,-z (NaN = not run)."""
    penetration: float = math.nan
    """Depth (m) of the deepest point of the hand's collision geometry inside the object at the stored grasp (exact: g2g.physics.penetration; surface points only when exact_penetration is off)."""
    penetration_volume: float = math.nan
    """Volume (m^3) of the hand's collision geometry inside the object at the stored grasp (grid estimate, 3 mm cells)."""
    strict_success: bool = False
    """success AND penetration <= strict_max_penetration AND settle drift <= strict_max_drift / strict_max_rotation."""
    strict_reason: str = ""
    """'ok', 'failed' (the six pushes did not pass), 'penetration', 'drift' or 'rotation' (first that applies)."""
    settle_displacement: float = math.nan
    """Object translation (m) during settling."""
    settle_rotation: float = math.nan
    """Object rotation (rad) during settling."""
    joint_error: float = math.nan
    """Max |settled joint - grasp joint| over the hand's joints (rad or m)."""
    num_contacts: int = 0
    """Hand-object contact points after settling."""
    index: int = -1
    """Position of the grasp in the input array."""
    object_id: str = ""
    """Object id."""
    hand: str = ""
    """Hand name."""
    engine: str = ""
    """Physics engine that judged it ([physics] engine: sapien, mujoco, mujoco_warp; '' = made before records said)."""
    settle_steps: int = 0
    """Control steps the settling took."""
    runs: str = ""
    """One letter per run of the ensemble (cfg.ensemble; 1 = the paper's single run), run 0 first: S = strictly successful, P = passed the six pushes only, F = failed ('' = never simulated). success = a majority passed (S or P), strict_success = a majority S; the other fields come from the first run that agrees with both verdicts."""
    detail: str = ""
    """Extra information for 'invalid_grasp' / 'sim_error' (the error message)."""

    @property
    def max_displacement(self) -> float:
        vals = [d for d in self.displacement if math.isfinite(d)]
        return max(vals) if vals else math.nan

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data (NaN -> null)."""
        return {k: _clean(v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PhysicsRecord":
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in data.items() if k in names}
        if "displacement" in kw:
            kw["displacement"] = [math.nan if v is None else float(v) for v in kw["displacement"]]
        for k in ("penetration", "penetration_volume", "settle_displacement", "settle_rotation", "joint_error"):
            if k in kw and kw[k] is None:
                kw[k] = math.nan
        return cls(**kw)


def run_letter(success: bool, strict_success: bool) -> str:
    """A run's letter in PhysicsRecord.runs."""
    return "S" if strict_success else ("P" if success else "F")


def majority_verdict(runs: str) -> tuple[bool, bool]:
    """(success, strict_success) of an ensemble from its run letters: a strict majority of passes / of S."""
    passed = sum(c in "SP" for c in runs)
    strict = runs.count("S")
    return 2 * passed > len(runs), 2 * strict > len(runs)


def valid_verdicts(cols: dict, require_strict: bool = False, require_unanimous: bool = False) -> Any:
    """Which judged grasps a dataset marks valid, from records_to_columns' columns.

    The verdict itself (the paper's ``success`` or ``strict_success``), or with ``require_unanimous`` only
    grasps whose every ensemble run passed (every run strict with ``require_strict``): an ensemble with mixed
    runs is a coin-toss grasp whose verdict a solver change re-tosses (physics README, "Verdict flips").
    Returns a bool array (numpy is imported here: the rest of this module needs none)."""
    import numpy as np

    verdict = np.asarray(cols["strict_success" if require_strict else "success"], bool)
    if not require_unanimous:
        return verdict
    letters = "S" if require_strict else "SP"
    runs = [str(r) for r in np.asarray(cols.get("runs", [""] * len(verdict)))]
    return verdict & np.array([bool(r) and all(c in letters for c in r) for r in runs], bool)


def success_rate(records: Iterable[PhysicsRecord]) -> float:
    """Fraction of successful records (the paper's success; NaN for none)."""
    recs = list(records)
    if not recs:
        return math.nan
    return sum(1 for r in recs if r.success) / len(recs)


def strict_verdict(success: bool, penetration: float, drift: float, rotation: float, cfg: Any) -> tuple[bool, str]:
    """(strict_success, strict_reason) from the paper's verdict and the grasp's penetration / settle drift.

    NaN measurements fail (an unmeasured grasp is not strictly successful)."""
    if not success:
        return False, "failed"
    if not penetration <= cfg.strict_max_penetration:
        return False, "penetration"
    if not drift <= cfg.strict_max_drift:
        return False, "drift"
    if not rotation <= cfg.strict_max_rotation:
        return False, "rotation"
    return True, "ok"


def strict_success_rate(records: Iterable[PhysicsRecord]) -> float:
    """Fraction of strictly successful records (NaN for none)."""
    recs = list(records)
    if not recs:
        return math.nan
    return sum(1 for r in recs if r.strict_success) / len(recs)
