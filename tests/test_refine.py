"""Test-time refinement (g2g.method.refine): it lowers each grasp's synthesis energy, pulls the grasp's own
nearest contacts onto the surface (checked with the object's SDF, independently of the energy), keeps
grasps valid, and is off by default."""

from __future__ import annotations

import pytest
import torch

from g2g.data.config import SynthConfig
from g2g.data.energy import grasp_energy, make_context
from g2g.data.synth import initial_grasps
from g2g.hands import load_hand
from g2g.method.refine import RefineConfig, nearest_contacts, refine_grasps
from g2g.objects import load_object_set


@pytest.fixture(scope="module")
def scene():
    hand = load_hand("allegro")
    obj = load_object_set("procedural", count=16).get("box_000")
    cfg = SynthConfig()
    g0 = initial_grasps(hand, obj, 6, cfg, torch.Generator().manual_seed(0))
    return hand, obj, cfg, g0


def test_off_by_default_and_zero_steps_return_the_grasps(scene):
    hand, obj, cfg, g0 = scene
    assert RefineConfig().steps == 0
    g, info = refine_grasps(hand, obj, g0, RefineConfig(), cfg)
    assert torch.equal(g, g0) and info == {}


def test_refinement_lowers_every_energy_and_pulls_its_contacts_to_the_surface(scene):
    hand, obj, cfg, g0 = scene
    rcfg = RefineConfig(steps=25)
    g, info = refine_grasps(hand, obj, g0, rcfg, cfg)
    assert g.shape == g0.shape and torch.isfinite(g).all()
    assert (info["after"] <= info["before"]).all() and (info["after"] < info["before"]).any()
    # the energy of the returned grasps, recomputed here, is the one reported
    idx = nearest_contacts(hand, obj, g0, rcfg.num_contacts)
    ctx = make_context(hand, obj, cfg, torch.device("cpu"))
    again = grasp_energy(hand, obj, g.clone().requires_grad_(True), idx, ctx, cfg)["total"].detach()
    assert torch.allclose(again, info["after"], rtol=1e-4, atol=1e-4)
    # independent of the energy: the chosen contacts' distance to the surface shrinks on the whole
    def contact_distance(x):
        cand = hand.contact_candidates(x)
        return obj.sdf(torch.gather(cand, 1, idx[..., None].expand(-1, -1, 3))).abs().sum(-1)
    with torch.no_grad():
        assert contact_distance(g).mean() < 0.7 * contact_distance(g0).mean()
    # valid grasps: orthonormal rotations, joints within their limits
    from g2g.geometry import rot6d_to_matrix
    R = rot6d_to_matrix(g[:, 3:9])
    assert torch.allclose(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5)
    lim = hand.joint_limits
    assert (g[:, 9:] >= lim[:, 0] - 1e-6).all() and (g[:, 9:] <= lim[:, 1] + 1e-6).all()


def test_bad_settings_name_the_field():
    with pytest.raises(ValueError, match="steps"):
        RefineConfig(steps=-1)
    with pytest.raises(ValueError, match="step_size"):
        RefineConfig(steps=5, step_size=0)


def test_refine_command_refines_stored_translations_as_refine_grasps_does(scene, tmp_path):
    """`g2g refine`: stored translations (any translator's, weights or not) come out refined exactly as
    refine_grasps refines them, resumably, with a config for `g2g eval --run OUT`; bad input is one line."""
    import subprocess
    import sys

    import numpy as np

    from g2g.config import load_config
    from g2g.eval.evaluate import ObjectTranslations, read_translations, write_translations
    from g2g.experiment import ExperimentConfig
    from g2g.method.refine import RefineError, refine_command

    hand, obj, cfg, g0 = scene
    run = tmp_path / "run"
    src = np.zeros((3, 29), np.float32)  # human grasps (9 + 20 joints)
    write_translations(run / "translations", ObjectTranslations("box_000", src, g0.numpy().reshape(3, 2, -1), 0.5,
                                                                np.arange(3)), "human", "allegro")
    exp = load_config(ExperimentConfig, None, ["objects.count=16"])
    assert refine_command(exp, run, tmp_path / "out", steps=3) == 0
    (item,), s, t = read_translations(tmp_path / "out" / "translations")
    expected, _ = refine_grasps(hand, obj, g0, RefineConfig(steps=3), exp.data)
    assert (s, t) == ("human", "allegro") and item.target_g.shape == (3, 2, g0.shape[1])
    assert np.array_equal(item.target_g.reshape(6, -1), expected.numpy())  # bit for bit
    assert not np.allclose(item.target_g.reshape(6, -1), g0.numpy()) and item.seconds > 0.5
    assert np.array_equal(item.source_index, np.arange(3))
    saved = load_config(ExperimentConfig, tmp_path / "out" / "config.toml")
    assert saved.refine.steps == 3 and saved.objects.count == 16
    stamp = (tmp_path / "out" / "translations" / "box_000.npz").stat().st_mtime_ns
    assert refine_command(exp, run, tmp_path / "out", steps=3) == 0  # resumed: nothing redone
    assert (tmp_path / "out" / "translations" / "box_000.npz").stat().st_mtime_ns == stamp
    with pytest.raises(RefineError, match="--steps must be >= 1"):
        refine_command(exp, run, tmp_path / "other")
    with pytest.raises(RefineError, match="would overwrite"):
        refine_command(exp, run, run, steps=3)
    r = subprocess.run([sys.executable, "-m", "g2g", "refine", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o"),
                        "--steps", "2"], capture_output=True, text=True)
    assert r.returncode == 2 and "no translations" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_refinement_on_the_sdf_lattice_is_refinement_of_the_lattice_object(tmp_path, monkeypatch):
    """refine.sdf_grid = N refines against the object's cached N^3 SDF lattice (g2g.objects.sdfgrid): the same
    grasps as refining the lattice object itself, the lattice kept on disk, the energy still lowered; 1 is an error."""
    from g2g.objects import sdfgrid

    monkeypatch.setenv("G2G_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(sdfgrid, "_MEMO", {})
    hand, cfg = load_hand("allegro"), SynthConfig()
    mug = load_object_set("procedural", count=16).get("mug_000")
    assert mug.sdf_kind == "mesh"
    g0 = initial_grasps(hand, mug, 4, cfg, torch.Generator().manual_seed(0))
    g, info = refine_grasps(hand, mug, g0, RefineConfig(steps=5, sdf_grid=24), cfg)
    assert list((tmp_path / "cache" / "objects" / "sdfgrid").glob("*.npz"))
    want, _ = refine_grasps(hand, sdfgrid.cached_grid_object(mug, 24), g0, RefineConfig(steps=5), cfg)
    assert torch.equal(g, want)
    assert (info["after"] < info["before"]).any()
    with pytest.raises(ValueError, match="sdf_grid"):
        RefineConfig(sdf_grid=1)
