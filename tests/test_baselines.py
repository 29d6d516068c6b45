"""Baselines (g2g/baselines): shapes and limits, and each one's own check against an independent computation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from g2g import registry
from g2g.baselines.common import BaselineError, joint_correspondence, palm_frame_keypoints
from g2g.baselines.dex_retargeting import available as dex_available
from g2g.baselines.rfp import haversine, mutual_nearest
from g2g.config import field_docs, make_component_config
from g2g.geometry import matrix_to_rot6d, random_rotations
from g2g.hands import load_hand
from g2g.translator import TranslationQuery

DEX_MISSING = dex_available()
needs_dex = pytest.mark.skipif(bool(DEX_MISSING), reason=DEX_MISSING or "")


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Small tensors: one thread is faster than two contending ones on a shared machine."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def hands():
    return {n: load_hand(n) for n in ("human", "allegro", "shadow")}


def posed(hand, n: int, seed: int, spread: float = 0.1) -> torch.Tensor:
    """n grasps with random palm poses and joints in the middle 60 % of their ranges."""
    gen = torch.Generator().manual_seed(seed)
    lo, hi = hand.joint_limits[:, 0], hand.joint_limits[:, 1]
    q = lo + (hi - lo) * (0.2 + 0.6 * torch.rand(n, hand.dof, generator=gen, dtype=torch.float64).to(lo))
    g = hand.canonical_g(q)
    g[:, 3:9] = matrix_to_rot6d(random_rotations(n, gen)).to(g)
    g[:, :3] = (torch.randn(n, 3, generator=gen) * spread).to(g)
    return g


def query(g: torch.Tensor) -> TranslationQuery:
    return TranslationQuery(object_id="none", obj=None, observation=None, source_g=g)


def make(name: str, src, tgt, **fields):
    cfg = make_component_config("baseline", name)
    for k, v in fields.items():
        setattr(cfg, k, v)
    return registry.build("baseline", cfg, source_hand=src, target_hand=tgt)


TINY = {
    "naive": {},
    "rfp": {"particles": 4, "iterations": 20},
    "crossdex": {"train_grasps": 64, "steps": 50, "hidden": [32]},
    "dex_retargeting": {},
}


def test_all_registered_with_documented_configs():
    assert {"naive", "rfp", "crossdex", "dex_retargeting"} <= set(registry.names("baseline"))
    for name in TINY:
        cls = registry.get("baseline", name).config_cls
        import dataclasses

        missing = [f.name for f in dataclasses.fields(cls) if f.name not in field_docs(cls)]
        assert not missing, f"{name}: undocumented fields {missing}"


@pytest.mark.parametrize("name", ["naive", "rfp", "crossdex", pytest.param("dex_retargeting", marks=needs_dex)])
def test_shapes_and_limits(hands, name):
    src, tgt = hands["human"], hands["allegro"]
    tr = make(name, src, tgt, **TINY[name])
    tr.fit(None, None)
    res = tr.translate(query(posed(src, 3, seed=1)), num_samples=2, generator=torch.Generator().manual_seed(0))
    assert res.g.shape == (3, 2, tgt.param_dim)
    assert torch.isfinite(res.g).all()
    assert bool(tgt.joints_within_limits(res.g).all())
    assert res.seconds > 0 and res.seconds_per_grasp == pytest.approx(res.seconds / 6)


def test_missing_source_g_is_a_clear_error(hands):
    tr = make("naive", hands["human"], hands["allegro"])
    with pytest.raises(BaselineError, match="source_g"):
        tr.translate(TranslationQuery(object_id="x", obj=None, observation=None))


def test_naive_copies_palm_and_matched_joints(hands):
    src, tgt = hands["human"], hands["shadow"]
    g = posed(src, 4, seed=2)
    out = make("naive", src, tgt).translate(query(g)).g[:, 0]
    assert torch.allclose(out[:, :9], g[:, :9].to(out))  # palm frames coincide
    # finger chains of equal length map in order; shadow's 5-joint thumb and little finger do not match
    pairs = dict((tgt.joint_names[t], src.joint_names[s]) for t, s in joint_correspondence(src, tgt))
    assert pairs["FFJ3"] == "index_mcp_flex" and pairs["RFJ1"] == "ring_dip"
    assert "THJ1" not in pairs and "LFJ1" not in pairs
    fi, si = tgt.joint_names.index("MFJ2"), src.joint_names.index("middle_pip")
    lo, hi = tgt.joint_limits[fi]
    assert torch.allclose(out[:, 9 + fi], g[:, 9 + si].to(out).clamp(lo, hi))
    th = tgt.joint_names.index("THJ1")
    assert torch.allclose(out[:, 9 + th], tgt.open_joints()[th].expand(4))
    # same hand: the identity
    same = make("naive", tgt, tgt).translate(query(posed(tgt, 2, seed=3))).g[:, 0]
    assert torch.allclose(same, posed(tgt, 2, seed=3).to(same))


@needs_dex
def test_dex_retargeting_reaches_a_reachable_pose(hands):
    """Retargeting Allegro keypoints onto Allegro: fingertips within 1.5 cm on average (package defaults)."""
    a = hands["allegro"]
    g = posed(a, 8, seed=4)
    tr = make("dex_retargeting", a, a)
    assert tr.config_path.is_file() and "g2g_kp04_thumb_tip" in tr.config_path.read_text()
    out = tr.translate(query(g)).g[:, 0]
    tip_err = (a.fingertips(out) - a.fingertips(g)).norm(dim=-1).mean()
    start = a.g_from_root_pose(a.root_pose(g), a.joint_limits.mean(-1).expand(8, -1))  # the optimiser's start
    start_err = (a.fingertips(start) - a.fingertips(g)).norm(dim=-1).mean()
    assert tip_err < 0.015, f"mean fingertip error {float(tip_err):.4f} m"
    assert tip_err < 0.5 * start_err


@needs_dex
def test_dex_retargeting_leaves_no_temporary_folder(hands, tmp_path, monkeypatch):
    """The package writes its URDF into a mkdtemp folder it never removes; building the baseline must not leave it."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    tr = make("dex_retargeting", hands["allegro"], hands["allegro"])
    assert tr.translate(query(posed(hands["allegro"], 1, seed=5))).g.shape[0] == 1  # built from the folder, then usable
    assert list(tmp_path.iterdir()) == [] and tempfile.tempdir == str(tmp_path)


def test_rfp_sphere_geometry_and_matching():
    pole, equator = torch.tensor([[math.pi / 2, 0.0]]), torch.tensor([[0.0, 1.0], [0.0, 1.0 + math.pi]])
    assert torch.allclose(haversine(pole, equator), torch.full((1, 2), math.pi / 2), atol=1e-6)
    assert torch.allclose(haversine(equator[:1], equator[1:]), torch.tensor([[math.pi]]), atol=1e-5)
    d = torch.tensor([[0.1, 0.5, 0.9], [0.2, 0.3, 0.05], [0.4, 0.35, 0.1]])
    i, j = mutual_nearest(d)  # row 2's nearest is col 2, whose nearest is row 1: not mutual
    assert list(zip(i.tolist(), j.tolist())) == [(0, 0), (1, 2)]


def test_rfp_reduces_its_objective(hands):
    src, tgt = hands["human"], hands["allegro"]
    tr = make("rfp", src, tgt, particles=4, iterations=40)
    assert len(tr.target_index) >= 20
    res = tr.translate(query(posed(src, 2, seed=5)), num_samples=4, generator=torch.Generator().manual_seed(1))
    final, start = res.extras["objective"], res.extras["objective_start"]
    assert (final[:, 0] < 0.9 * start).all(), (final, start)
    assert (final[:, :-1] <= final[:, 1:]).all()  # samples sorted best first


def test_crossdex_reproduces_its_teacher_on_heldout_grasps(hands):
    """Held-out imitation: mean keypoint error < 2 cm; joint error < half that of predicting the mean joints."""
    src, tgt = hands["human"], hands["allegro"]
    tr = make("crossdex", src, tgt, train_grasps=300, steps=500, hidden=[64, 64], heldout_fraction=0.0)
    train = posed(src, 300, seed=6)
    teacher = tr.make_teacher()
    assert tr.teacher_used == ("naive" if DEX_MISSING else "dex_retargeting")
    train_label = teacher.translate(query(train)).g[:, 0]
    tr.train_on(train, train_label)
    held = posed(src, 40, seed=7)
    label = teacher.translate(query(held)).g[:, 0]
    err = tr.imitation_error(held, label)
    mean_joint_err = float((label[:, 9:] - train_label[:, 9:].mean(0)).abs().mean())
    assert err["keypoint"] < 0.02, err
    assert err["joint_abs"] < 0.5 * mean_joint_err, (err, mean_joint_err)
    # the network's input does not depend on where the palm is
    assert torch.allclose(palm_frame_keypoints(src, held), palm_frame_keypoints(src, src.canonical_g(held[:, 9:])), atol=1e-5)


def test_crossdex_fit_saves_and_loads(hands, tmp_path):
    src, tgt = hands["human"], hands["allegro"]
    a = make("crossdex", src, tgt, train_grasps=32, steps=10, hidden=[16], teacher="naive")
    a.fit(None, tmp_path)
    b = make("crossdex", src, tgt, train_grasps=32, steps=10, hidden=[16], teacher="naive")
    b.fit(None, tmp_path)  # loads: same settings
    g = posed(src, 3, seed=8)
    assert torch.equal(a.translate(query(g)).g, b.translate(query(g)).g)
    assert len(list(tmp_path.glob("crossdex-human-allegro-*.pt"))) == 1


@needs_dex
@pytest.mark.parametrize("pair", [("human", "shadow"), ("shadow", "allegro")])
def test_dex_retargeting_other_pairs(hands, pair):
    """The paper's H->S and S->A rows: a config is generated for any target; keypoints land near the source's."""
    src, tgt = hands[pair[0]], hands[pair[1]]
    res = make("dex_retargeting", src, tgt).translate(query(posed(src, 2, seed=9)))
    assert res.g.shape == (2, 1, tgt.param_dim) and bool(tgt.joints_within_limits(res.g).all())
    assert (res.extras["keypoint_error"] < 0.05).all(), res.extras["keypoint_error"]


def test_dex_retargeting_absent_is_reported(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "nlopt", None)  # import nlopt now raises ImportError
    why = dex_available()
    assert "nlopt" in why and "g2g[baselines]" in why


def test_dex_retargeting_config_names_every_unique_keypoint(hands, tmp_path):
    """The generated config targets one added link per distinct keypoint; Allegro's repeated little finger is dropped."""
    import yaml

    from g2g.baselines.dex_retargeting import DexRetargetingConfig, write_retargeting_config

    a = hands["allegro"]
    path = write_retargeting_config(a, DexRetargetingConfig(config_dir=str(tmp_path)))
    table = yaml.safe_load(path.read_text())["retargeting"]
    assert table["target_link_human_indices"] == [4, 8, 12, 16, 2, 6, 10, 14]
    assert table["add_dummy_free_joint"] is True and table["type"] == "position"
    urdf = Path(table["urdf_path"]).read_text()
    assert all(f'name="{link}"' in urdf for link in table["target_link_names"]) and "<collision" not in urdf
    with pytest.raises(BaselineError, match="keypoints"):
        write_retargeting_config(a, DexRetargetingConfig(keypoints=[4, 21], config_dir=str(tmp_path)))
