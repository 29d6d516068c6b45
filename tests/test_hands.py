"""Hand models: FK against SAPIEN, palm-frame convention, surface points, clamping, gradients, third-party specs."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

import g2g.hands as H
from g2g import registry
from g2g.config import field_docs
from g2g.geometry import g_from_pose, make_transform, random_rotations

BUILTIN = ("human", "allegro", "shadow")
DOF = {"human": 20, "allegro": 16, "shadow": 22}


@pytest.fixture(scope="module")
def hands64():
    return {n: H.load_hand(n, dtype=torch.float64) for n in BUILTIN}


def random_g(hand, n, seed=0):
    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(n, gen, dtype=torch.float64)
    t = torch.randn(n, 3, generator=gen, dtype=torch.float64) * 0.1
    q = hand.random_joints(n, gen).to(torch.float64)
    return g_from_pose(make_transform(R, t), q).to(hand.dtype)


@pytest.fixture(scope="module")
def sapien_scene():
    sapien = pytest.importorskip("sapien")
    return sapien.Scene(systems=[sapien.physx.PhysxCpuSystem()])


def sapien_fk_error(hand, scene, g) -> float:
    import sapien

    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    art = loader.load(str(hand.urdf_path))
    assert art is not None, f"SAPIEN could not load {hand.urdf_path}"
    sap_joints = [j.name for j in art.get_active_joints()]
    assert sorted(sap_joints) == sorted(hand.joint_names)
    sap_links = {link.name: link for link in art.get_links()}
    assert set(sap_links) == set(hand.link_names)
    roots = hand.root_pose(g).detach().cpu().double().numpy()
    poses = hand.link_poses(g)
    err = 0.0
    for b in range(g.shape[0]):
        q = g[b, 9:]
        art.set_root_pose(sapien.Pose(roots[b].astype(np.float32)))
        art.set_qpos(np.array([float(q[hand.joint_names.index(j)]) for j in sap_joints], dtype=np.float32))
        for name, link in sap_links.items():
            T_sapien = link.entity_pose.to_transformation_matrix()
            T_ours = poses[name][b].detach().cpu().double().numpy()
            err = max(err, float(np.abs(T_sapien[:3, 3] - T_ours[:3, 3]).max()))
            err = max(err, float(np.abs(T_sapien[:3, :3] - T_ours[:3, :3]).max()) * 0.1)  # rotation error x 10 cm lever
    scene.remove_articulation(art)
    return err


# ----------------------------------------------------------------------------- registry / describe


def test_registry_lists_builtin_hands():
    names = registry.names("hand")
    assert set(BUILTIN) <= set(names)
    for n in BUILTIN:
        entry = registry.get("hand", n)
        assert entry.cls is H.HandModel and entry.config_cls is H.HandConfig
        assert entry.description
    from g2g.config import make_component_config

    cfg = make_component_config("hand", "allegro")
    hand = registry.build("hand", cfg)
    assert hand.name == "allegro" and hand.dof == 16


def test_hand_config_fields_are_documented():
    docs = field_docs(H.HandConfig)
    import dataclasses

    for f in dataclasses.fields(H.HandConfig):
        assert f.name in docs and docs[f.name], f"HandConfig.{f.name} has no docstring"


@pytest.mark.parametrize("name", BUILTIN)
def test_describe(hands64, name):
    hand = hands64[name]
    d = hand.describe()
    assert d["name"] == name and d["dof"] == DOF[name] == hand.dof
    assert d["param_dim"] == 9 + DOF[name] == hand.param_dim
    assert len(d["joint_names"]) == len(d["joint_limits"]) == DOF[name]
    assert all(lo < hi for lo, hi in d["joint_limits"])
    assert set(d["links"]) == set(hand.link_names)
    assert d["palm_frame"]["link"] == hand.palm_link
    assert np.allclose(np.array(d["palm_frame"]["rotation"]) @ np.array(d["palm_frame"]["rotation"]).T, np.eye(3))
    assert [f["link"] for f in d["fingertips"]] == hand.fingertip_links
    import json

    json.dumps(d)  # plain data


def test_unknown_hand_name_suggests():
    with pytest.raises(KeyError, match="allegro"):
        H.load_hand("allegr")


# ----------------------------------------------------------------------------- FK vs SAPIEN


@pytest.mark.parametrize("name", BUILTIN)
def test_fk_matches_sapien(hands64, sapien_scene, name):
    hand = hands64[name]
    g = random_g(hand, 6, seed=1)
    assert sapien_fk_error(hand, sapien_scene, g) < 1e-5


def test_fk_float32_close_to_float64(hands64):
    for name in BUILTIN:
        h64 = hands64[name]
        h32 = H.load_hand(name)
        g = random_g(h64, 8, seed=2)
        p64 = h64.surface_points(g)
        p32 = h32.surface_points(g.float())
        assert p32.dtype == torch.float32
        assert (p64 - p32.double()).abs().max() < 1e-5


# ----------------------------------------------------------------------------- palm frame convention


@pytest.mark.parametrize("name", BUILTIN)
def test_palm_frame_convention(hands64, name):
    hand = hands64[name]
    g0 = hand.canonical_g()
    assert g0.shape == (hand.param_dim,)
    # the palm frame of g0 is the identity and the palm link holds it
    assert torch.allclose(hand.palm_pose(g0), torch.eye(4, dtype=torch.float64))
    tips = hand.fingertips(g0)
    names = hand.fingertip_names
    assert names[0] == "thumb"
    fingers = tips[1:]
    assert (fingers[:, 1] > 0.08).all(), f"{name}: open fingertips must lie well above the palm origin (+y): {fingers}"
    assert (fingers[:, 1] > 3 * fingers[:, 0].abs()).all() or (fingers[:, 1] > 0.1).all()
    assert tips[0, 0] > 0.03, f"{name}: right hand, thumb on the +x side"
    # the middle fingertip is (nearly) straight up +y from the palm centre
    middle = tips[names.index("middle")]
    assert middle[1] > 0.1 and abs(float(middle[0])) < 0.03 and abs(float(middle[2])) < 0.03
    # closing the fingers moves the fingertips toward +z (the palm faces +z)
    lo, hi = hand.joint_limits.T
    q_open = hand.open_joints()
    closed = hand.fingertips(hand.canonical_g(q_open + 0.7 * (hi - q_open)))
    dz = closed[:, 2] - tips[:, 2]
    assert (dz[1:] > 0.02).all(), f"{name}: closing must move fingertips to +z, got dz={dz}"
    assert dz[0] > 0.0
    # finger-pad normals (all but the thumb's) point out of the palm side when open
    cn = hand.contact_candidate_normals(g0)
    cp = hand.contact_candidates(g0)
    thumb_links = {hand.link_names[i] for i in hand.keypoint_link[1:5].tolist()} | {hand.fingertip_links[0]}
    not_thumb = torch.tensor([c.link not in thumb_links for c in hand.spec.contact_candidates])
    assert (cn[not_thumb, 2] > 0.8).all(), f"{name}: pad normals must point +z when open"
    assert torch.allclose(cn.norm(dim=-1), torch.ones(len(cn), dtype=torch.float64))
    # the pads are on the palm side of the hand: pad points are not behind the palm surface
    assert (cp[not_thumb, 2] > -0.02).all()
    # keypoints: 21, wrist below the palm centre
    kp = hand.keypoints(g0)
    assert kp.shape == (21, 3) and kp[0, 1] < -0.02
    assert kp[12, 1] > 0.08  # middle tip


def test_allegro_little_finger_repeats_ring(hands64):
    hand = hands64["allegro"]
    kp = hand.keypoints(random_g(hand, 3))
    assert torch.allclose(kp[:, 17:21], kp[:, 13:17])


def test_root_pose_composes_with_palm_frame(hands64):
    for hand in hands64.values():
        g = random_g(hand, 4, seed=3)
        T_palm = hand.link_poses(g)[hand.palm_link] @ torch.tensor(hand.spec.palm_frame)
        assert torch.allclose(T_palm, hand.palm_pose(g), atol=1e-10)
        g2 = hand.g_from_root_pose(hand.root_pose(g), g[:, 9:])
        assert torch.allclose(hand.root_pose(g2), hand.root_pose(g), atol=1e-10)
        g3 = hand.g_from_dataset(hand.root_pose7(g), hand.joints_to_dataset(g[:, 9:]))
        assert torch.allclose(hand.surface_points(g3), hand.surface_points(g), atol=1e-9)


# ----------------------------------------------------------------------------- points, shapes, clamping, gradients


@pytest.mark.parametrize("name", BUILTIN)
def test_surface_points_move_with_their_links(hands64, name):
    hand = hands64[name]
    g = random_g(hand, 3, seed=4)
    pts, nrm = hand.surface_points_and_normals(g)
    assert pts.shape == (3, hand.num_surface_points, 3) == nrm.shape
    assert hand.surface_point_link.shape == (hand.num_surface_points,)
    assert torch.allclose(nrm.norm(dim=-1), torch.ones_like(nrm[..., 0]))
    T = hand.link_pose_tensor(g)[:, hand.surface_point_link]  # (B, N, 4, 4)
    R, t = T[..., :3, :3], T[..., :3, 3]
    local = ((pts - t)[..., None, :] @ R).squeeze(-2)  # R^T (p - t)
    local_n = (nrm[..., None, :] @ R).squeeze(-2)
    # the same local coordinates for every configuration: point i is rigidly attached to its link
    assert torch.allclose(local, local[0].expand_as(local), atol=1e-10)
    assert torch.allclose(local_n, local_n[0].expand_as(local_n), atol=1e-10)
    # and every link with geometry got points
    assert len(set(hand.surface_point_link.tolist())) >= len(hand.link_names) // 2
    # fixed sample: a second model gives the same points
    again = H.load_hand(name, dtype=torch.float64)
    assert torch.equal(again.surface_points(g), pts)


@pytest.mark.parametrize("name", BUILTIN)
def test_shapes_and_batching(hands64, name):
    hand = hands64[name]
    g = random_g(hand, 6, seed=5).reshape(2, 3, hand.param_dim)
    assert hand.surface_points(g).shape == (2, 3, hand.num_surface_points, 3)
    assert hand.keypoints(g).shape == (2, 3, 21, 3)
    assert hand.fingertips(g).shape == (2, 3, len(hand.fingertip_links), 3)
    assert hand.contact_candidates(g).shape == (2, 3, hand.num_contact_candidates, 3)
    assert hand.contact_candidate_normals(g).shape == (2, 3, hand.num_contact_candidates, 3)
    V = hand.mesh_vertices(g)
    assert V.shape[:2] == (2, 3) and V.shape[-1] == 3
    assert int(hand.mesh_faces.max()) < V.shape[-2]
    assert hand.root_pose(g).shape == (2, 3, 4, 4)
    assert hand.link_poses(g)[hand.root_link].shape == (2, 3, 4, 4)
    single = hand.surface_points(g[0, 0])
    assert torch.allclose(single, hand.surface_points(g)[0, 0])
    with pytest.raises(ValueError, match="size"):
        hand.surface_points(g[..., :-1])


def test_clamp(hands64):
    for hand in hands64.values():
        g = random_g(hand, 5, seed=6)
        lo, hi = hand.joint_limits.T
        g_bad = g.clone()
        g_bad[:, 9:] = torch.where(torch.arange(hand.dof) % 2 == 0, hi + 0.5, lo - 0.5)
        assert not hand.joints_within_limits(g_bad).any()
        c = hand.clamp(g_bad)
        assert torch.equal(c[:, :9], g_bad[:, :9])
        assert torch.allclose(c[:, 9:], torch.where(torch.arange(hand.dof) % 2 == 0, hi, lo).expand(5, -1))
        assert hand.joints_within_limits(c).all()
        assert torch.equal(hand.clamp(g), g)
        assert hand.joints_within_limits(hand.canonical_g()).item()


def test_gradients_flow_from_surface_points_to_g(hands64):
    for hand in hands64.values():
        g = random_g(hand, 2, seed=7).requires_grad_(True)
        (hand.surface_points(g) ** 2).sum().backward()
        assert g.grad is not None and torch.isfinite(g.grad).all()
        assert (g.grad[:, :9].abs().sum(-1) > 0).all()
        moving = g.grad[:, 9:].abs() > 0
        assert moving.float().mean() > 0.9, f"{hand.name}: joints without gradient: {moving}"
    # against finite differences (float64)
    hand = hands64["shadow"]
    g = random_g(hand, 1, seed=8)[0]
    w = torch.randn(hand.num_surface_points, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)

    def f(x):
        return (hand.surface_points(x) * w).sum()

    gg = g.clone().requires_grad_(True)
    f(gg).backward()
    eps = 1e-6
    for i in (0, 4, 9, 12, hand.param_dim - 1):
        e = torch.zeros_like(g)
        e[i] = eps
        fd = (f(g + e) - f(g - e)) / (2 * eps)
        assert abs(float(fd) - float(gg.grad[i])) < 1e-5 * max(1.0, abs(float(fd)))


def test_to_device_dtype():
    hand = H.load_hand("allegro")
    assert hand.dtype == torch.float32
    g = hand.canonical_g()
    p32 = hand.surface_points(g)
    hand.to(dtype=torch.float64)
    assert hand.surface_points(hand.canonical_g()).dtype == torch.float64
    assert torch.allclose(hand.surface_points(hand.canonical_g()).float(), p32, atol=1e-6)


def test_config_options():
    cfg = H.HandConfig(name="human", num_surface_points=500, seed=3)
    hand = H.load_hand("human", config=cfg)
    assert hand.num_surface_points == 500
    assert hand.config.seed == 3


# ----------------------------------------------------------------------------- third-party URDF + spec


THIRD_URDF = """\
<?xml version="1.0"?>
<robot name="tiny_gripper">
  <link name="base">
    <inertial><origin xyz="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><geometry><box size="0.06 0.02 0.04"/></geometry></visual>
    <collision><origin xyz="0 0 0.02" rpy="0 0 0"/><geometry><box size="0.06 0.02 0.04"/></geometry></collision>
  </link>
  <link name="finger_a">
    <inertial><origin xyz="0 0 0.02"/><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.02"/><geometry><cylinder radius="0.006" length="0.04"/></geometry></collision>
    <collision><origin xyz="0 0 0.045"/><geometry><mesh filename="meshes/pad.obj" scale="0.5 0.5 0.5"/></geometry></collision>
  </link>
  <link name="finger_b">
    <inertial><origin xyz="0 0 0.02"/><mass value="0.02"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.015"/><geometry><capsule radius="0.006" length="0.02"/></geometry></collision>
    <collision><origin xyz="0 0 0.035"/><geometry><sphere radius="0.007"/></geometry></collision>
  </link>
  <joint name="j_a" type="revolute">
    <parent link="base"/><child link="finger_a"/>
    <origin xyz="0.02 0 0.04" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="1.2" effort="1" velocity="1"/>
  </joint>
  <joint name="j_b" type="revolute">
    <parent link="base"/><child link="finger_b"/>
    <origin xyz="-0.02 0 0.04" rpy="0 0 3.14159265"/><axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="1.2" effort="1" velocity="1"/>
  </joint>
</robot>
"""


def third_party_spec(name: str) -> str:
    kp = ['{ link = "base", offset = [0, 0, 0] }'] + ['{ link = "finger_b", offset = [0, 0, 0.04] }'] * 4
    kp += ['{ link = "finger_a", offset = [0, 0, 0.04] }'] * 16
    return textwrap.dedent(
        f"""\
        name = "{name}"
        description = "a two-finger test gripper"
        urdf = "urdf/tiny.urdf"
        palm_link = "base"
        fingertips = [ {{ name = "thumb", link = "finger_b", offset = [0, 0, 0.042] }}, "finger_a" ]
        keypoints = [ {", ".join(kp)} ]
        contact_candidates = [
          {{ link = "finger_a", offset = [-0.006, 0, 0.01], normal = [-1, 0, 0], to = [-0.006, 0, 0.035], count = 3 }},
          {{ link = "finger_b", offset = [-0.006, 0, 0.02], normal = [-1, 0, 0] }},
        ]
        dataset_joint_order = ["j_b", "j_a"]

        [palm_frame]
        origin = [0, 0, 0.04]
        y_axis = [0, 0, 1]
        z_axis = [0, -1, 0]

        [opened_joints]
        j_a = -0.2
        """
    )


@pytest.fixture
def third_party(tmp_path, monkeypatch):
    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    name = "tiny_gripper_test"
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "tiny.urdf").write_text(THIRD_URDF)
    (tmp_path / "urdf" / "meshes").mkdir()
    import trimesh

    trimesh.creation.box(extents=(0.02, 0.02, 0.01)).export(tmp_path / "urdf" / "meshes" / "pad.obj")
    spec = tmp_path / "tiny.toml"
    spec.write_text(third_party_spec(name))
    yield name, spec
    # leave the process-wide registry as it was (tests elsewhere list it)
    registry._entries["hand"].pop(name, None)
    H.spec._spec_paths.pop(name, None)


def test_third_party_urdf_and_spec(third_party, sapien_scene):
    name, spec_path = third_party
    assert H.register_hand_spec(spec_path) == name
    assert H.register_hand_spec(spec_path) == name  # again: no-op
    assert name in registry.names("hand")
    hand = H.load_hand(name, dtype=torch.float64)
    same = H.load_hand(spec_path, dtype=torch.float64)
    assert same.joint_names == hand.joint_names == ["j_a", "j_b"]
    assert hand.dof == 2 and hand.param_dim == 11
    assert hand.fingertip_links == ["finger_b", "finger_a"]
    assert hand.num_contact_candidates == 4
    assert hand.keypoints(hand.canonical_g()).shape == (21, 3)
    assert torch.allclose(hand.open_joints(), torch.tensor([-0.2, 0.0], dtype=torch.float64))
    # dataset order is [j_b, j_a]
    assert torch.equal(hand.dataset_to_joints(torch.tensor([2.0, 1.0])), torch.tensor([1.0, 2.0], dtype=torch.float64))
    assert torch.equal(hand.joints_to_dataset(torch.tensor([1.0, 2.0])), torch.tensor([2.0, 1.0], dtype=torch.float64))
    # the palm frame: +y along the fingers
    tips = hand.fingertips(hand.canonical_g(torch.zeros(2)))
    assert tips[0, 1] > 0.03  # finger_b's tip, 4.2 cm up the fingers
    assert abs(float(tips[1, 1])) < 1e-12  # a bare link name: the link origin, level with the palm origin
    g = random_g(hand, 4, seed=9)
    assert sapien_fk_error(hand, sapien_scene, g) < 1e-5
    assert set(hand.link_names[i] for i in hand.surface_point_link.tolist()) == {"base", "finger_a", "finger_b"}
    # the source has a <visual>: the model's urdf_path is a collision-only copy (what SAPIEN can load)
    assert hand.source_urdf_path == (spec_path.parent / "urdf" / "tiny.urdf").resolve()
    assert hand.urdf_path != hand.source_urdf_path and "<visual" not in hand.urdf_path.read_text()
    # the mesh collision (scaled 0.5) is part of finger_a's surface sample
    local = hand.surface_points_local[hand.surface_point_link == hand.link_names.index("finger_a")]
    assert (local[:, 2] > 0.0424).any() and local[:, 2].max() <= 0.0475 + 1e-9
    on_mesh = float((local[:, 2] > 0.0424).double().mean())  # primitives share points by area: 0.0004 / 0.00213
    assert 0.12 < on_mesh < 0.26, on_mesh
    meshes = hand.link_meshes()
    assert set(meshes) == {"base", "finger_a", "finger_b"}


def test_bad_specs_name_the_key(third_party, tmp_path):
    name, spec_path = third_party
    text = spec_path.read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('palm_link = "base"', 'palm_link = "bse"'))
    with pytest.raises(H.HandSpecError, match=r"palm_link.*did you mean 'base'"):
        H.load_spec(bad)
    bad.write_text(text.replace('dataset_joint_order = ["j_b", "j_a"]', 'dataset_joint_order = ["j_b"]'))
    with pytest.raises(H.HandSpecError, match="dataset_joint_order"):
        H.load_spec(bad)
    bad.write_text(text.replace("keypoints = [", "keypoints = [ { link = \"base\" },"))
    with pytest.raises(H.HandSpecError, match="21 keypoints"):
        H.load_spec(bad)
    bad.write_text(text + "\nsurface = 3\n")
    with pytest.raises(H.HandSpecError):
        H.load_spec(bad)
    bad.write_text(text.replace("j_a = -0.2", "j_a = -3.0"))
    with pytest.raises(H.HandSpecError, match="outside the joint limits"):
        H.load_spec(bad)
    # another file cannot take a registered name
    H.register_hand_spec(spec_path)
    other = tmp_path / "other.toml"
    other.write_text(text.replace('urdf = "urdf/tiny.urdf"', f'urdf = "{(tmp_path / "urdf" / "tiny.urdf").as_posix()}"'))
    with pytest.raises(H.HandSpecError, match="already registered"):
        H.register_hand_spec(other)


def test_generated_files_are_up_to_date(tmp_path):
    from g2g.hands import build_urdfs

    build_urdfs.build_all(tmp_path / "urdf", tmp_path / "specs")
    for kind, ext in (("urdf", "urdf"), ("specs", "toml")):
        for name in BUILTIN:
            new = (tmp_path / kind / f"{name}.{ext}").read_text()
            old = (getattr(H, "URDF_DIR" if kind == "urdf" else "SPECS_DIR") / f"{name}.{ext}").read_text()
            assert new == old, f"{kind}/{name}.{ext} is stale: run `python -m g2g.hands.build_urdfs`"
    for name in BUILTIN:
        assert "<visual" not in (H.URDF_DIR / f"{name}.urdf").read_text()


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_hands_pass_hands_check(name, capsys):
    """`g2g hands check` passes every check for every built-in hand (shadow's palm candidates were 6 mm off)."""
    import json

    import trimesh

    from g2g.cli import main

    assert registry.names("hand") and name in registry.names("hand")
    code = main(["hands", "check", name, "--json"])
    results = json.loads(capsys.readouterr().out)
    assert code == 0 and all(r["passed"] for r in results), [r for r in results if not r["passed"]]
    assert {r["name"] for r in results} >= {"fk_vs_sapien", "palm_frame", "self_collision", "contacts_on_surface", "joint_limits"}
    # independently: every contact candidate lies on its link's collision surface, its normal along the face's
    hand = H.load_hand(name, dtype=torch.float64)
    meshes = hand.link_meshes(sections=32)
    for c in hand.spec.contact_candidates:
        _, dist, face = trimesh.proximity.closest_point(meshes[c.link], np.asarray([c.offset]))
        assert dist[0] < 2e-4, (c.link, c.offset, dist[0])
        assert np.dot(meshes[c.link].face_normals[face[0]], c.normal) > 0.9, (c.link, c.offset)


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # torch's own forward-AD decompositions use torch.jit
def test_forward_mode_and_double_backward():
    import torch.autograd.forward_ad as fwAD

    hand = H.load_hand("allegro", dtype=torch.float64)
    g = random_g(hand, 2, seed=10)
    t = torch.zeros_like(g)
    t[:, 12] = 1.0  # one joint's tangent
    with fwAD.dual_level():
        tangent = fwAD.unpack_dual(hand.fingertips(fwAD.make_dual(g, t))).tangent
    fd = (hand.fingertips(g + 1e-6 * t) - hand.fingertips(g - 1e-6 * t)) / 2e-6
    assert torch.allclose(tangent, fd, atol=1e-8)
    plain = H.load_hand("allegro", dtype=torch.float64, config=H.HandConfig(analytical_fk_grad=False))
    gg = g.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(plain.surface_points(gg).square().sum(), gg, create_graph=True)
    (hess_row,) = torch.autograd.grad(grad[:, 12].sum(), gg)
    assert torch.isfinite(hess_row).all() and hess_row.abs().sum() > 0


@pytest.mark.parametrize(
    "kind,size",
    [("box", (0.04, 0.02, 0.03)), ("sphere", (0.015,)), ("cylinder", (0.01, 0.04)), ("capsule", (0.01, 0.04))],
)
def test_primitive_contains_matches_trimesh(kind: str, size: tuple) -> None:
    """Interior test of each collision primitive agrees with trimesh's exact point containment."""
    from scipy.spatial.transform import Rotation

    from g2g.hands.collision import Primitive

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix()
    T[:3, 3] = [0.01, -0.02, 0.005]
    prim = Primitive(kind, T, size)
    mesh = prim.trimesh(sections=64)
    rng = np.random.default_rng(0)
    pts = T[:3, 3] + rng.uniform(-0.04, 0.04, size=(4000, 3))
    inside = prim.contains(pts)
    expected = mesh.contains(pts)
    # Tessellation of curved shapes differs from the exact surface only in a thin shell.
    assert (inside == expected).mean() > 0.99
    assert inside.sum() > 100 and (~inside).sum() > 100


def test_loading_a_hand_leaves_matplotlib_unloaded_until_used() -> None:
    """pytorch_kinematics imports pyplot and cm for plotting g2g never calls (0.45 s of a translate call's
    start-up): building a hand's chain must not load them, and pyplot must still work when someone uses it."""
    code = ("import sys; from g2g.hands import load_hand; load_hand('allegro'); "
            "print('matplotlib.figure' in sys.modules, 'matplotlib.backend_bases' in sys.modules); "
            "import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot as plt; fig, ax = plt.subplots(); "
            "ax.plot([0, 1], c=matplotlib.cm.GnBu(0.5)); print(type(fig).__name__, 'matplotlib.figure' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "Figure", "True"]
