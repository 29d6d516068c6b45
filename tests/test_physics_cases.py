"""Constructed grasps whose verdict is known (issue 10), for the paper's success and the strict one.

| case | paper | strict |
| --- | --- | --- |
| far (5 cm gap), one fingertip, palm only, one side (palm + straight fingers against one side) | fail | fail |
| firm power grasp, also with 2x substeps, dt/2, 2x iterations, density x0.5 / x2 | pass | pass |
| power grasp with the palm 10 mm inside the object | pass | fail (penetration) |
| single-contact grasp whose object rattles 15 mm while settling (a stored allegro grasp) | pass | fail (drift) |
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from g2g.physics import PhysicsTestConfig, run_physics_test
from test_physics import POWER, R, Cylinder, TinyHand, grasp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_flips import variants  # noqa: E402  (the flip experiment's variants, so both test the same)

CFG = PhysicsTestConfig(workers=1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("cases")
    return TinyHand(d), Cylinder(d)


def test_failing_cases(setup):
    hand, obj = setup
    cases = {
        "far": grasp(POWER, t=(0.11, 0.0, -R)),
        "one_tip": grasp([math.pi / 2, math.pi / 2, 0.0, 0.0], t=(0.0, 0.02, math.sqrt(R * R - 0.0231 ** 2) + 0.0002 - 2 * R)),
        "palm_only": grasp([0.0, 0.0, 0.0, 0.0]),
        "one_side": grasp([0.0, 0.0, 0.0, 0.0], t=(0.0, R, 0.0), rot=[1, 0, 0, 0, 0, 1]),  # palm normal -> -y
    }
    recs = run_physics_test(hand, obj, np.stack(list(cases.values())), CFG)
    for name, r in zip(cases, recs):
        assert not r.success and not r.strict_success, (name, r)
        assert r.strict_reason == "failed"


def test_firm_power_grasp_passes_under_solver_changes(setup):
    hand, obj = setup
    for name, cfg in variants(CFG).items():
        (r,) = run_physics_test(hand, obj, grasp(POWER)[None], cfg)
        assert r.success and r.strict_success, (name, r)


def test_10mm_penetration_passes_the_paper_but_not_strict(setup):
    hand, obj = setup
    (r,) = run_physics_test(hand, obj, grasp(POWER, t=(0.0, 0.0, -R + 0.01))[None], CFG)
    assert r.penetration == pytest.approx(0.01, abs=2e-4)
    assert r.success and not r.strict_success and r.strict_reason == "penetration", r


# a stored allegro grasp of the procedural sphere_000 (default dataset): one contact; the object
# travels 15 mm while settling before another link stops it, then survives the six pushes
RATTLE = [0.026776127517223358, -0.06596215814352036, -0.01480872929096222, 0.6837934255599976, 0.5301795601844788,
          -0.5013343691825867, -0.7280570268630981, 0.5414776802062988, -0.4203985631465912, -0.3974158763885498,
          0.7597329020500183, 0.5295739769935608, 0.8072828054428101, 0.053908467292785645, 0.645609974861145,
          0.7786929607391357, 0.602053165435791, 0.3549637794494629, 0.6762258410453796, 0.8107919096946716,
          0.6675238013267517, 0.931877076625824, 0.6861032843589783, 0.6648948788642883, 0.48845016956329346]


def test_single_contact_rattling_grasp_fails_strict():
    from g2g.hands import load_hand
    from g2g.objects import load_object_set

    obj = load_object_set("procedural").get("sphere_000")
    (r,) = run_physics_test(load_hand("allegro"), obj, np.array([RATTLE], dtype=np.float32), CFG)
    assert r.penetration < CFG.strict_max_penetration
    assert r.settle_displacement > CFG.strict_max_drift
    assert r.success and not r.strict_success and r.strict_reason == "drift", r


def test_unanimous_flip_counts_follow_the_run_letters() -> None:
    """bench_flips' data-side table, on letters whose answer is counted by hand: a grasp is kept when its base
    runs agree, and a kept grasp flips when run 0 of the variant disagrees with it."""
    from bench_flips import unanimous_flips

    runs = {"base": ["SSSSS", "FFFFF", "SPFSS", "PPPPP", ""], "v": ["FSSSS", "SFFFF", "FFFFF", "PSSSS", "S"]}
    row = unanimous_flips(runs)["v"]
    # paper: SSSSS, FFFFF, PPPPP kept (SPFSS mixed, "" unjudged); SSSSS -> F and FFFFF -> S flip
    assert (row["kept"], row["flips"], row["valid"], row["valid_fail"]) == (3, 2, 2, 1)
    # strict: SSSSS, FFFFF, PPPPP have unanimous S-ness (PPPPP: none S); SPFSS does not
    assert (row["strict_kept"], row["strict_flips"], row["strict_valid"], row["strict_valid_fail"]) == (3, 2, 1, 1)
