"""The ensemble verdict (PhysicsTestConfig.ensemble): majority over runs with the hand root shifted by
a fraction of a millimetre (issue 10's flips)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from g2g.physics import PhysicsTestConfig, run_physics_test
from g2g.physics.config import ENSEMBLE_DIRECTIONS
from g2g.physics.record import PhysicsRecord, majority_verdict
from g2g.physics.runner import ensemble_roots, majority
from test_physics import POWER, R, Cylinder, TinyHand, grasp


@pytest.mark.parametrize("letters, verdict", [
    ("S", (True, True)), ("P", (True, False)), ("F", (False, False)),
    ("SPF", (True, False)), ("SSF", (True, True)), ("PPS", (True, False)), ("FFS", (False, False)),
    ("SFPFS", (True, False)), ("SFFFS", (False, False)), ("SSPFS", (True, True)), ("SPPFF", (True, False)),
])
def test_majority_verdict(letters, verdict):
    assert majority_verdict(letters) == verdict


def test_majority_record_takes_the_first_run_that_agrees():
    F = PhysicsRecord(success=False, reason="moved_+x", strict_reason="failed", runs="F", num_contacts=1)
    P = PhysicsRecord(success=True, reason="ok", strict_reason="drift", runs="P", num_contacts=2)
    S = PhysicsRecord(success=True, reason="ok", strict_reason="ok", strict_success=True, runs="S", num_contacts=3)
    for runs, want in [([F, P, S], P), ([S, F, P], P), ([S, F, F], F), ([P, S, S], S), ([F, S, P, S, F], P)]:
        rec = majority(runs)
        assert rec.runs == "".join(r.runs for r in runs)
        assert dataclasses.replace(rec, runs=want.runs) == want
        assert (rec.success, rec.strict_success) == majority_verdict(rec.runs)


def test_ensemble_roots_shift_only_the_position():
    root7 = np.array([[0.01, 0.02, 0.03, 1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5]])
    assert ensemble_roots(root7, 0, 0.001) is root7
    for m in range(1, len(ENSEMBLE_DIRECTIONS) + 1):
        r = ensemble_roots(root7, m, 0.001)
        np.testing.assert_allclose(np.linalg.norm(r[:, :3] - root7[:, :3], axis=1), 0.001)
        np.testing.assert_array_equal(r[:, 3:], root7[:, 3:])
    # opposite pairs: runs 1 and 2 shift in opposite directions
    np.testing.assert_allclose(ensemble_roots(root7, 1, 1e-3) + ensemble_roots(root7, 2, 1e-3), 2 * root7)


@pytest.mark.parametrize("k", [0, 2, 4, 16, 17])
def test_bad_ensemble_size(k):
    with pytest.raises(ValueError, match="ensemble"):
        PhysicsTestConfig(ensemble=k)


def test_ensemble_on_constructed_grasps(tmp_path):
    hand, obj = TinyHand(tmp_path), Cylinder(tmp_path)
    cfg1 = PhysicsTestConfig(workers=1)
    cfg3 = dataclasses.replace(cfg1, ensemble=3)
    g = np.stack([grasp(POWER), grasp(POWER, t=(0.11, 0.0, -R)), grasp(POWER, t=(0.0, 0.0, -R + 0.01))])
    one = run_physics_test(hand, obj, g, cfg1)
    three = run_physics_test(hand, obj, g, cfg3)
    assert [r.runs for r in one] == ["S", "F", "P"]
    assert [r.runs for r in three] == ["SSS", "FFF", "PPP"]
    for a, b in zip(one, three):  # a unanimous ensemble reports run 0, the single run
        assert dataclasses.replace(b, runs=a.runs) == a
