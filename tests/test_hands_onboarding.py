"""Onboarding a hand nobody here wrote (issue 33): branching chains, the closing side of each joint, mimic joints.

The fixture URDFs in tests/fixtures/hands/ (written by build.py there, primitives only) each reproduce
one way `g2g hands init` / `check` went wrong on a public hand: Schunk SVH's shared ring/little chain,
D'Claw's symmetric ranges, a gripper whose joints open toward the larger side of their range, and the
mimic joints of Inspire / Ability / SVH.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import torch

from g2g.cli import main

FIXTURES = Path(__file__).parent / "fixtures" / "hands"


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    """A fresh cache; the fixture hands a test registers are forgotten after it."""
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    yield
    _forget()


def _forget() -> None:
    """Unregister the fixture hands (a spec path registers its hand's name; a test drafts several)."""
    from g2g import registry
    from g2g.hands import spec as spec_module

    for name in ("mimic_hand", "branching_hand", "claw_symmetric", "gripper_positive_opens"):
        registry._entries["hand"].pop(name, None)
        spec_module._spec_paths.pop(name, None)


def _draft(name: str, tmp_path: Path, *extra: str) -> Path:
    spec = tmp_path / f"{name}.toml"
    assert main(["hands", "init", str(FIXTURES / f"{name}.urdf"), "--out", str(spec), *extra]) == 0
    return spec


def _check(spec: Path, capsys) -> tuple[int, dict]:
    _forget()
    capsys.readouterr()
    code = main(["hands", "check", str(spec), "--json"])
    return code, {r["name"]: r for r in json.loads(capsys.readouterr().out)}


def _closing_table(spec: Path) -> dict[str, int]:
    import tomllib

    return tomllib.loads(spec.read_text())["closing"]


def test_fixtures_are_up_to_date_and_small(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_fixture_hands", FIXTURES / "build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for fn in (mod.mimic_hand, mod.branching_hand, mod.claw_symmetric, mod.gripper_positive_opens):
        assert (FIXTURES / f"{fn.__name__}.urdf").read_text() == fn(), f"run python {FIXTURES / 'build.py'}"
    assert sum(f.stat().st_size for f in FIXTURES.iterdir() if f.is_file()) < 200_000


# ----------------------------------------------------------------------------- branching chains


def test_init_follows_a_branching_chain(tmp_path, capsys):
    """Ring and little finger share the palm-arch link: both are fingers (before: the little finger was lost)."""
    spec = _draft("branching_hand", tmp_path)
    from g2g.hands import load_hand

    hand = load_hand(spec)
    assert hand.fingertip_links == ["thumb_tip", "index_tip", "middle_tip", "ring_tip", "little_tip"]
    code, results = _check(spec, capsys)
    assert code == 0 and results["fingers_covered"]["passed"], results["fingers_covered"]
    assert results["fingers_covered"]["value"].startswith("5 of 5")


def test_check_fails_a_distal_link_no_finger_covers(tmp_path, capsys):
    """A distal link with collision geometry that is no fingertip fails, naming the line to add; listed as
    ignored it passes."""
    spec = _draft("branching_hand", tmp_path)
    text = spec.read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith('  { name = "little", link = "little_tip"')]
    assert len(lines) == len(text.splitlines()) - 1
    spec.write_text("\n".join(lines) + "\n")
    code, results = _check(spec, capsys)
    r = results["fingers_covered"]
    assert code == 1 and not r["passed"] and "little_1" in r["detail"] and 'ignored_links = ["little_1"]' in r["detail"]
    assert r["value"].startswith("4 of 5")
    spec.write_text('ignored_links = ["little_1"]\n' + spec.read_text())
    code, results = _check(spec, capsys)
    assert results["fingers_covered"]["passed"] and code == 0, results


# ----------------------------------------------------------------------------- closing side


def _tip_radius(hand, q: torch.Tensor, axis_point: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Distance of every fingertip from a line (in the root link frame), computed from the link poses."""
    poses = hand.link_poses(hand.canonical_g(q))
    T_root = torch.linalg.inv(hand.root_pose(hand.canonical_g(q)))
    out = []
    for link, p in zip(hand.fingertip_links, hand.spec.fingertips):
        T = (T_root @ poses[link]).numpy()
        x = T[:3, :3] @ np.asarray(p.offset) + T[:3, 3] - axis_point
        out.append(np.linalg.norm(x - (x @ axis) * axis))
    return np.array(out)


def test_closing_side_from_geometry_with_symmetric_ranges(tmp_path, capsys):
    """D'Claw-like: every flexion range is symmetric, so the larger side says nothing; the geometry says
    which side brings the tips toward the claw's axis, and check passes (before: palm_frame failed)."""
    spec = _draft("claw_symmetric", tmp_path)
    closing = _closing_table(spec)
    from g2g.hands import load_hand

    hand = load_hand(spec, dtype=torch.float64)
    axis_point, axis = np.zeros(3), np.array([0.0, 0.0, 1.0])  # the base's z axis (URDF)
    r0 = _tip_radius(hand, hand.open_joints(), axis_point, axis)
    for j, name in enumerate(hand.joint_names):  # independently: the closing side moves the tips inward
        q = hand.open_joints().clone()
        q[j] += 0.3 * closing[name]
        k = int(name[1])
        assert closing[name] != 0 and _tip_radius(hand, q, axis_point, axis)[hand.fingertip_links.index(f"f{k}_tip")] \
            < r0[hand.fingertip_links.index(f"f{k}_tip")] - 0.005, name
    code, results = _check(spec, capsys)
    assert code == 0, [r for r in results.values() if not r["passed"]]


def test_closing_side_where_positive_rotation_opens(tmp_path, capsys):
    """A gripper whose joints open toward the larger side of their ranges: every joint closes at -1, +z of
    the palm frame points where the two fingers close (toward the third, URDF -y)."""
    spec = _draft("gripper_positive_opens", tmp_path)
    assert set(_closing_table(spec).values()) == {-1}
    from g2g.hands import load_hand

    hand = load_hand(spec, dtype=torch.float64)
    z = hand.spec.palm_frame[:3, 2]
    assert z @ np.array([0.0, -1.0, 0.0]) > 0.99, z
    code, results = _check(spec, capsys)
    assert code == 0, [r for r in results.values() if not r["passed"]]


def test_closing_and_palm_frame_overrides_and_the_fix_check_prints(tmp_path, capsys):
    overridden = _draft("gripper_positive_opens", tmp_path / "a", "--closing", "f1_j0=+", "--closing", "f2_j0=+")
    assert _closing_table(overridden)["f1_j0"] == 1 and "f1_j0 = +1  # --closing" in overridden.read_text()
    assert _closing_table(overridden)["f3_j0"] == -1  # the others as inferred
    # a spec whose [closing] disagrees with its palm frame fails, and check prints the lines to change
    spec = _draft("gripper_positive_opens", tmp_path)
    spec.write_text(spec.read_text().replace("f1_j0 = -1", "f1_j0 = +1").replace("f2_j0 = -1", "f2_j0 = +1"))
    capsys.readouterr()
    _forget()
    assert main(["hands", "check", str(spec)]) == 1
    out = capsys.readouterr().out
    assert "FAIL  palm_frame" in out and "change these lines of" in out
    fix = out[out.index("change these lines of"):]
    assert "f1_j0 = -1" in fix and "f2_j0 = -1" in fix and "[palm_frame]" in fix and "z_axis = " in fix

    spec2 = _draft("gripper_positive_opens", tmp_path / "b", "--palm-frame", "z=0,-1,0 y=0,0,1")
    assert "z_axis = [0, -1, 0]" in spec2.read_text() and "y_axis = [0, 0, 1]" in spec2.read_text()
    code, _ = _check(spec2, capsys)
    assert code == 0

    for bad in (["--closing", "f1_j0"], ["--closing", "nope=+"], ["--palm-frame", "z=1,2"]):
        capsys.readouterr()
        out = tmp_path / "bad.toml"
        assert main(["hands", "init", str(FIXTURES / "gripper_positive_opens.urdf"), "--out", str(out), *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0] and not out.exists(), err


def test_builtin_closing_inference_agrees_with_their_flexion_ranges():
    """On the built-ins (whose flexion ranges are right), every asymmetric joint the geometry closes closes
    toward the larger side of its range; abduction joints (human's *_abd) are left out: the geometry adducts
    them, toward the other fingers, whichever side of their range is larger."""
    from g2g.hands import load_hand
    from g2g.hands.closing import infer_closing, range_sign

    for name in ("human", "allegro", "shadow"):
        hand = load_hand(name, dtype=torch.float64)
        signs = infer_closing(hand)
        q0, lim = hand.open_joints(), hand.joint_limits
        by_range = {j: range_sign(float(lim[i, 0]), float(lim[i, 1]), float(q0[i])) for i, j in enumerate(hand.joint_names)}
        flex = [j for j, s in by_range.items() if s != 0 and "_abd" not in j]
        disagree = [j for j in flex if signs[j] not in (0, by_range[j])]
        assert not disagree, (name, disagree)
        assert sum(signs[j] != 0 for j in flex) >= 0.75 * len(flex), (name, signs)


# ----------------------------------------------------------------------------- mimic joints


def _mimic_rules(urdf: Path) -> dict[str, tuple[str, float, float]]:
    root = ET.parse(urdf).getroot()
    return {j.get("name"): (j.find("mimic").get("joint"), float(j.find("mimic").get("multiplier")),
                            float(j.find("mimic").get("offset")))
            for j in root.findall("joint") if j.find("mimic") is not None}


def test_mimic_joints_follow_their_parents_in_fk_against_sapien(tmp_path):
    sapien = pytest.importorskip("sapien")
    spec = _draft("mimic_hand", tmp_path)
    from g2g.geometry import g_from_pose, make_transform, random_rotations
    from g2g.hands import load_hand

    hand = load_hand(spec, dtype=torch.float64)
    assert hand.dof == 3 and hand.param_dim == 12
    assert hand.joint_names == ["index_j0", "middle_j0", "thumb_j0"]
    assert set(hand.mimic_joints) == {"index_j1", "index_j2", "middle_j1", "thumb_j1"}
    assert hand.describe()["dof"] == 3 and "index_j2" in hand.describe()["mimic_joints"]

    rules = _mimic_rules(FIXTURES / "mimic_hand.urdf")
    gen = torch.Generator().manual_seed(3)
    n = 5
    g = g_from_pose(make_transform(random_rotations(n, gen, dtype=torch.float64), 0.1 * torch.randn(n, 3, generator=gen,
                    dtype=torch.float64)), hand.random_joints(n, gen))
    scene = sapien.Scene(systems=[sapien.physx.PhysxCpuSystem()])
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    art = loader.load(str(hand.urdf_path))
    names = [j.name for j in art.get_active_joints()]
    assert len(names) == 7
    links = {link.name: link for link in art.get_links()}
    poses = hand.link_poses(g)
    roots = hand.root_pose(g).numpy()
    for b in range(n):
        value = {j: float(g[b, 9 + hand.joint_names.index(j)]) for j in hand.joint_names}
        while len(value) < len(names):  # independently: q = multiplier * parent + offset, through chains
            for j, (parent, m, o) in rules.items():
                if parent in value and j not in value:
                    value[j] = m * value[parent] + o
        art.set_root_pose(sapien.Pose(roots[b].astype(np.float32)))
        art.set_qpos(np.array([value[j] for j in names], dtype=np.float32))
        for name, link in links.items():
            T_s = link.entity_pose.to_transformation_matrix()
            assert np.abs(T_s[:3, 3] - poses[name][b].numpy()[:3, 3]).max() < 1e-5, name
            assert np.abs(T_s[:3, :3] - poses[name][b].numpy()[:3, :3]).max() < 1e-4, name


def test_mimic_hand_gradients_vae_and_specs(tmp_path):
    spec = _draft("mimic_hand", tmp_path)
    text = spec.read_text()
    assert "DoF" in text and "3 DoF" in text and "index_j1" not in text.split("[closing]")[1].split("[opened_joints]")[0]
    from g2g.hands import load_hand
    from g2g.hands.spec import HandSpecError, load_spec
    from g2g.models.pvcnn import PVCNNConfig
    from g2g.models.vae import HandVAE, VAEConfig

    hand = load_hand(spec)
    g = hand.canonical_g(hand.open_joints() + 0.2).requires_grad_(True)
    hand.fingertips(g).sum().backward()
    assert g.grad.shape == (12,) and torch.isfinite(g.grad).all() and g.grad[9:].abs().min() > 0
    # a distal (mimic) link moves with its parent's actuated joint
    q = hand.open_joints().clone()
    before = hand.link_poses(hand.canonical_g(q))["index_2"]
    q[hand.joint_names.index("index_j0")] += 0.3
    assert (hand.link_poses(hand.canonical_g(q))["index_2"] - before).abs().max() > 0.01

    torch.manual_seed(0)
    tiny = PVCNNConfig(name="pvcnn", channels=[8, 16], layers=[1, 1], resolutions=[8, 4], point_mlp=32, head=[16], pooled_blocks=[0])
    vae = HandVAE(VAEConfig(encoder=tiny, latent_dim=4, encoder_hidden=[16], decoder_hidden=[16]), hand)
    assert vae.param_dim == 12 and vae.decode(torch.zeros(2, 4)).shape == (2, 12)
    gb = torch.cat([hand.canonical_g(hand.random_joints(2, torch.Generator().manual_seed(1)))])
    loss, metrics = vae.loss(hand.surface_points(gb).float(), gb)
    loss.backward()
    assert torch.isfinite(loss) and metrics["mesh"] > 0
    from g2g.baselines.common import finger_joints

    fj = finger_joints(hand)  # the baselines' joint groups: actuated joints only (mimic ones follow)
    assert [hand.joint_names[i] for i in fj["thumb"]] == ["thumb_j0"] and [hand.joint_names[i] for i in fj["index"]] == ["index_j0"]
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[opened_joints]\n", '[opened_joints]\n"index_j1" = 0.1\n'))
    with pytest.raises(HandSpecError, match="index_j1.*mimic joint.*index_j0"):
        load_spec(bad)
    bad.write_text(text.replace("[closing]\n", "[closing]\nindex_j1 = 1\n"))
    with pytest.raises(HandSpecError, match=r"\[closing\].*index_j1.*mimic joint"):
        load_spec(bad)
    bad.write_text(text.replace("index_j0 = +1", "index_j0 = 2"))
    with pytest.raises(HandSpecError, match=r"closing.index_j0.*expected \+1, -1 or 0"):
        load_spec(bad)


def test_mimic_hand_in_both_physics_judges(tmp_path):
    """The tiny two-finger hand of test_physics with its distal joints mimicking the proximal ones: a mimic
    hand with q = (pi/2, pi/2) holds the cylinder as the independent hand with all four at pi/2 does, in
    SAPIEN and in MuJoCo, and the mimic joints start where their parents put them."""
    pytest.importorskip("sapien")
    from test_physics import POWER, Cylinder, R, TinyHand, grasp

    from g2g.physics import PhysicsTestConfig, run_physics_test
    from g2g.physics.sim import GraspScene, HandSpec, ObjectSpec

    class MimicTinyHand(TinyHand):
        joint_names = ("a_j1", "b_j1")

        def __init__(self, directory: Path):
            super().__init__(directory)
            self.dof, self.param_dim = 2, 11
            self.joint_limits = torch.tensor([[0.0, 2.5]] * 2)
            text = self.urdf_path.read_text()
            for side in ("a", "b"):
                text = text.replace(f'<joint name="{side}_j2" type="revolute">',
                                    f'<joint name="{side}_j2" type="revolute"><mimic joint="{side}_j1" multiplier="1" offset="0"/>')
            self.urdf_path = directory / "tiny_mimic.urdf"
            self.urdf_path.write_text(text)

        def link_poses(self, g):
            q = g[:, 9:]
            return super().link_poses(torch.cat([g[:, :9], q[:, :1], q[:, :1], q[:, 1:], q[:, 1:]], dim=1))

    hand, obj, plain = MimicTinyHand(tmp_path), Cylinder(tmp_path), TinyHand(tmp_path)
    cfg = PhysicsTestConfig(workers=1)
    g4 = np.stack([grasp(POWER), grasp(POWER, t=(0.11, 0.0, -R))])
    g2 = np.concatenate([g4[:, :9], g4[:, 9:10], g4[:, 11:12]], axis=1)
    ref = [r.success for r in run_physics_test(plain, obj, g4, cfg)]
    assert ref == [True, False]
    assert [r.success for r in run_physics_test(hand, obj, g2, cfg)] == ref

    scene = GraspScene(HandSpec("tiny", str(hand.urdf_path), tuple(hand.joint_names)),
                       ObjectSpec("cyl", tuple(str(f) for f in obj.convex_part_files()), 0.1, (1e-5, 0, 0, 0, 1e-5, 0, 0, 0, 1e-5)), cfg)
    names = [j.name for j in scene.joints]
    q = scene._sapien_joints(np.array([0.3, 1.1]))
    assert {n: v for n, v in zip(names, q)} == pytest.approx({"a_j1": 0.3, "a_j2": 0.3, "b_j1": 1.1, "b_j2": 1.1})

    pytest.importorskip("mujoco")
    from g2g.physics.mujoco_engine import hand_mjcf, run_mujoco_test

    _, act, joints = hand_mjcf(hand.urdf_path, cfg)
    assert joints == ["a_j1", "b_j1"] and act.count("<joint joint1=") == 2
    assert [r.success for r in run_mujoco_test(hand, obj, g2, cfg)] == [r.success for r in run_mujoco_test(plain, obj, g4, cfg)] == ref


# ----------------------------------------------------------------------------- end to end


def test_fixture_hand_onboarded_end_to_end_as_target(tmp_path, capsys):
    """init -> check -> data synth (real optimisation and physics, tiny) -> train (VAEs, object encoder, bridge)
    -> translate from the human hand, with the mimic fixture hand as the target (3 DoF: g has 12 entries).
    Training data beside the synthesised pair are plausible fake grasps (as in test_method_pipeline): this
    tests the plumbing a new hand goes through, not its grasp quality."""
    from test_method_pipeline import tiny_overrides

    from g2g.config import load_config
    from g2g.data.storage import (
        GraspRecordSet,
        load_grasps,
        save_grasps,
        write_manifest,
    )
    from g2g.experiment import ExperimentConfig
    from g2g.geometry import matrix_to_rot6d
    from g2g.hands import load_hand
    from g2g.method import runs
    from g2g.objects import load_object_set

    spec = _draft("mimic_hand", tmp_path)
    assert _check(spec, capsys)[0] == 0
    objects = load_object_set("procedural", count=16)
    ids = objects.train_ids()[:3] + objects.test_ids()[:1]
    root, out = tmp_path / "data", tmp_path / "runs"
    _forget()
    code = main(["data", "synth", "--hands", str(spec), "--out", str(root),
                 "--set", f"data.objects=['{ids[0]}']", "--set", "data.candidates=4", "--set", "data.iterations=5",
                 "--set", "data.rounds=1", "--set", "data.num_valid=1", "--set", "data.jobs=1",
                 "--set", "data.object_points=64", "--set", "data.hand_points=64", "--set", "physics.workers=1",
                 "--set", "physics.settle_steps=10", "--set", "physics.settle_min_steps=5", "--set", "physics.push_steps=5"])
    assert code == 0, capsys.readouterr().err
    synthesised = load_grasps(root / "grasps" / "mimic_hand" / f"{ids[0]}.npz")
    assert synthesised.g.shape[1] == 12

    rng = np.random.default_rng(0)
    for hname, key in (("human", "human"), (str(spec), "mimic_hand")):
        hand = load_hand(hname)
        lo, hi = hand.joint_limits[:, 0].numpy(), hand.joint_limits[:, 1].numpy()
        for oid in ids[1:] if key == "mimic_hand" else ids:
            n = 12
            d = rng.normal(size=(n, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            z = -d
            y = np.cross(z, rng.normal(size=(n, 3)))
            y /= np.linalg.norm(y, axis=1, keepdims=True)
            R = torch.as_tensor(np.stack([np.cross(y, z), y, z], -1))
            q = lo + (hi - lo) * rng.uniform(0.2, 0.6, size=(n, len(lo)))
            g = np.concatenate([d * 0.07, matrix_to_rot6d(R).numpy(), q], 1).astype(np.float32)
            save_grasps(root / "grasps" / key / f"{oid}.npz", GraspRecordSet(
                hand=key, object_id=oid, g=g, success=np.ones(n, bool), object_set="procedural", split=objects.split(oid)))
    if not synthesised.success.any():  # the tiny synthesis may hold nothing: one plausible grasp keeps the VAE fed
        save_grasps(root / "grasps" / "mimic_hand" / f"{ids[0]}.npz", GraspRecordSet(
            hand="mimic_hand", object_id=ids[0], g=g[:4], success=np.ones(4, bool), object_set="procedural",
            split=objects.split(ids[0])))
    write_manifest(root)

    _forget()
    cfg = load_config(ExperimentConfig, None, [*tiny_overrides(root, out), f"target_hand.name={json.dumps(str(spec))}"])
    for stage in ("source", "target"):
        runs.train_vae(cfg, stage)
    runs.train_objects(cfg)
    runs.train_latent_stage(cfg, "bridge")
    obs, res = tmp_path / "obs.npz", tmp_path / "res.npz"
    over = [arg for o in tiny_overrides(root, out) for arg in ("--set", o)]
    capsys.readouterr()
    _forget()
    assert main(["data", "observe", "--hand", "human", "--grasps", str(root / "grasps" / "human" / f"{ids[-1]}.npz"),
                 "--rows", "0:2", "--out", str(obs), *over]) == 0, capsys.readouterr().err
    _forget()
    assert main(["translate", "--run", str(out), "--obs", str(obs), "--out", str(res), "--samples", "2", "--steps", "3"]) == 0, \
        capsys.readouterr().err
    g = np.load(res)["g"]
    assert g.shape == (2, 2, 12) and np.isfinite(g).all()
