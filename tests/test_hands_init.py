"""`g2g hands init` drafts a spec from a URDF this test writes, `g2g hands check` passes it, and it synthesises."""

from __future__ import annotations

import json

import pytest

from g2g.cli import main

INERTIAL = '<inertial><mass value="0.03"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>'


def _finger(prefix: str, parent: str, xyz: str, rpy: str, lengths=(0.04, 0.03)) -> str:
    """Two capsule phalanges flexing about local x toward -y, and a fixed tip link."""
    out, link = [], parent
    z = xyz
    for k, L in enumerate(lengths):
        name = f"{prefix}_{k}"
        out.append(f'<link name="{name}">{INERTIAL}<collision><origin xyz="0 0 {L / 2}"/>'
                   f'<geometry><capsule radius="0.008" length="{L - 0.016}"/></geometry></collision></link>')
        origin = f'<origin xyz="{z}" rpy="{rpy if k == 0 else "0 0 0"}"/>'
        out.append(f'<joint name="{prefix}_j{k}" type="revolute"><parent link="{link}"/><child link="{name}"/>{origin}'
                   f'<axis xyz="1 0 0"/><limit lower="-0.2" upper="1.5" effort="1" velocity="1"/></joint>')
        link, z = name, f"0 0 {L}"
    out.append(f'<link name="{prefix}_tip">{INERTIAL}</link>')
    out.append(f'<joint name="{prefix}_tipj" type="fixed"><parent link="{link}"/><child link="{prefix}_tip"/>'
               f'<origin xyz="0 0 {lengths[-1]}"/></joint>')
    return "\n".join(out)


def three_finger_urdf() -> str:
    parts = [
        '<?xml version="1.0"?>', '<robot name="trident">',
        f'<link name="mount">{INERTIAL}</link>',
        f'<link name="palm">{INERTIAL}<collision><geometry><box size="0.07 0.02 0.08"/></geometry></collision></link>',
        '<joint name="mount_palm" type="fixed"><parent link="mount"/><child link="palm"/><origin xyz="0 0 0.01"/></joint>',
        _finger("finger_a", "palm", "0.018 0 0.04", "0 0 0"),
        _finger("finger_b", "palm", "-0.018 0 0.04", "0 0 0"),
        _finger("thumb", "palm", "0.035 -0.01 -0.015", "0 0.9 0", lengths=(0.035, 0.03)),
        "</robot>",
    ]
    return "\n".join(parts)


@pytest.fixture
def urdf(tmp_path, monkeypatch):
    from g2g import registry
    from g2g.hands import spec as spec_module

    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "robot" / "trident.urdf"
    path.parent.mkdir()
    path.write_text(three_finger_urdf())
    yield path
    registry._entries["hand"].pop("trident", None)
    spec_module._spec_paths.pop("trident", None)


def test_init_drafts_a_spec_that_passes_check_and_synthesises(urdf, tmp_path, capsys):
    spec = tmp_path / "specs" / "trident.toml"
    assert main(["hands", "init", str(urdf), "--out", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "palm link 'palm'" in out and "thumb -> thumb_tip" in out and "right hand" in out
    assert "finger_a_1" in out  # the link-frame table
    text = spec.read_text()
    assert 'urdf = "../robot/trident.urdf"' in text and "# Guessed" in text
    assert main(["hands", "init", str(urdf), "--out", str(spec)]) == 2  # no silent overwrite
    capsys.readouterr()

    from g2g.hands import load_hand

    hand = load_hand(spec)
    assert hand.name == "trident" and hand.fingertip_links[0] == "thumb_tip"
    assert hand.fingertip_links[1] == "finger_a_tip"  # index: the finger on the thumb's side
    # +y along the fingers (URDF +z), +z out of the palm toward where they close (URDF -y)
    R = hand.spec.palm_frame[:3, :3]
    assert R[2, 1] > 0.99 and R[1, 2] < -0.99

    assert main(["hands", "check", str(spec), "--json"]) == 0
    results = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert set(results) == {"fk_vs_sapien", "fingers_covered", "palm_frame", "self_collision", "contacts_on_surface",
                            "joint_limits"}
    assert all(r["passed"] for r in results.values()), results

    # the spec path works where a hand name does: show, and synthesis on one object (real physics, tiny)
    assert main(["hands", "show", str(spec), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["name"] == "trident"
    root = tmp_path / "data"
    code = main(["data", "synth", "--hands", str(spec), "--out", str(root),
                 "--set", "data.objects=['sphere_000']", "--set", "data.candidates=4", "--set", "data.iterations=5",
                 "--set", "data.rounds=1", "--set", "data.num_valid=1", "--set", "data.jobs=1",
                 "--set", "data.object_points=64", "--set", "data.hand_points=64",
                 "--set", "physics.workers=1", "--set", "physics.settle_steps=10", "--set", "physics.settle_min_steps=5",
                 "--set", "physics.push_steps=5"])
    assert code == 0, capsys.readouterr().err
    assert (root / "grasps" / "trident" / "sphere_000.npz").exists()
    capsys.readouterr()
    assert main(["data", "show", str(root)]) == 0
    assert "trident" in capsys.readouterr().out


def test_check_fails_a_wrong_palm_frame(urdf, tmp_path, capsys):
    from g2g.hands.init import write_draft

    spec = tmp_path / "trident.toml"
    write_draft(urdf, spec)
    text = spec.read_text()
    start = text.index("z_axis = ")
    line = text[start:text.index("\n", start)]
    flipped = "z_axis = [" + ", ".join(str(-float(v)) for v in line.split("[")[1].rstrip("]").split(",")) + "]"
    spec.write_text(text.replace(line, flipped))
    assert main(["hands", "check", str(spec)]) == 1
    out = capsys.readouterr().out
    assert "FAIL  palm_frame" in out and "closing must raise" in out


def test_hand_folder_from_env_and_config(urdf, tmp_path, monkeypatch):
    from g2g.config import load_config
    from g2g.experiment import ExperimentConfig
    from g2g.hands import init as hand_init

    folder = tmp_path / "my_hands"
    folder.mkdir()
    hand_init.write_draft(urdf, folder / "trident.toml")
    monkeypatch.setenv("G2G_HAND_PATH", str(folder))
    cfg = load_config(ExperimentConfig, None, ["target_hand.name=trident"])
    assert cfg.target_hand.name == "trident"


def test_hand_folder_config_key(urdf, tmp_path, monkeypatch):
    from g2g.config import load_config
    from g2g.experiment import ExperimentConfig
    from g2g.hands import init as hand_init

    monkeypatch.delenv("G2G_HAND_PATH", raising=False)
    folder = tmp_path / "more_hands"
    folder.mkdir()
    hand_init.write_draft(urdf, folder / "t.toml")
    conf = tmp_path / "exp.toml"
    conf.write_text(f'hand_path = ["{folder}"]\n\n[source_hand]\nname = "trident"\n')
    assert load_config(ExperimentConfig, conf).source_hand.name == "trident"
