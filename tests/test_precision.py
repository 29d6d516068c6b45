"""Issue 30's precision options at tiny size: the parameter autoencoder (precise target latents) and the distilled
observation encoder, the object-aware head, and physics-guided sampling; each off by default."""

from __future__ import annotations

import pytest
import torch

import g2g.hands as H
from g2g.models.pointnet import PointNetConfig
from g2g.models.vae import HandVAE, VAEConfig, g_statistics

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY_POINTNET = PointNetConfig(name="pointnet", channels=[16, 32])


def tiny_cfg(**kw) -> VAEConfig:
    return VAEConfig(encoder=TINY_POINTNET, latent_dim=16, encoder_hidden=[64], decoder_hidden=[128, 128], **kw)


@pytest.fixture(scope="module")
def hand() -> H.HandModel:
    return H.load_hand("allegro")


@pytest.fixture(scope="module")
def scene(hand):
    """Four allegro grasps facing a box (the synthesis' initial grasps) and the box."""
    from g2g.data.config import SynthConfig
    from g2g.data.synth import initial_grasps
    from g2g.objects import load_object_set

    obj = load_object_set("procedural", count=16).get("box_000")
    g = initial_grasps(hand, obj, 4, SynthConfig(), torch.Generator().manual_seed(0))
    return obj, g


def _points(hand, g, n=64):
    idx = torch.randperm(hand.num_surface_points, generator=torch.Generator().manual_seed(1))[:n]
    with torch.no_grad():
        return hand.surface_points(g)[:, idx].float()


def _fit(vae, pts, g, steps, lr=2e-3):
    torch.manual_seed(0)
    opt = torch.optim.Adam(vae.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    vae.train()
    for _ in range(steps):
        loss, metrics = vae.loss(pts, g)
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    return vae.eval()


def _latent_error(vae, pts, g) -> float:
    """Mean squared distance of the point encoder's mean to the parameter encoder's: computed here, not by the VAE."""
    with torch.no_grad():
        return float((vae.encode(pts)[0] - vae.encode_params(g)).square().mean())


def test_off_by_default_the_vae_is_the_papers(hand, scene):
    _, g = scene
    cfg = tiny_cfg()
    assert cfg.latent_from == "points" and not cfg.object_head
    torch.manual_seed(0)
    paper = HandVAE(cfg, hand, *g_statistics(g))
    torch.manual_seed(0)
    both = HandVAE(tiny_cfg(latent_from="params", object_head=True), hand, *g_statistics(g))
    assert paper.param_encoder is None and paper.object_head is None and not paper.encodes_params
    extra = {k for k in both.state_dict() if k.startswith(("param_encoder.", "object_head."))}
    assert set(both.state_dict()) - extra == set(paper.state_dict())
    for k, v in paper.state_dict().items():  # built after the paper's modules: those initialise as before
        assert torch.equal(v, both.state_dict()[k]), k
    with pytest.raises(ValueError, match="latent_from"):
        paper.encode_params(g)


def test_parameter_autoencoder_round_trips_grasps_and_distillation_lowers_the_latent_error(hand, scene):
    """Overfit four grasps: decode(encode_params(g)) within 1e-3 of g in every entry; the point encoder's latent
    error falls by more than 10x with distillation and not at all without it (it then gets no gradient)."""
    _, g = scene
    pts = _points(hand, g)
    torch.manual_seed(0)
    vae = HandVAE(tiny_cfg(latent_from="params"), hand, *g_statistics(g))
    before = _latent_error(vae, pts, g)
    _fit(vae, pts, g, 400)
    with torch.no_grad():
        out = vae.decode(vae.encode_params(g))
    err = float((out - g).abs().max())
    assert err < 1e-3, err
    after = _latent_error(vae, pts, g)
    assert after < 0.1 * before, (before, after)
    torch.manual_seed(0)
    control = HandVAE(tiny_cfg(latent_from="params", distill_weight=0.0), hand, *g_statistics(g))
    enc0 = {k: v.detach().clone() for k, v in control.named_parameters() if k.startswith(("encoder.", "to_latent."))}
    _fit(control, pts, g, 30)
    now = dict(control.named_parameters())
    assert all(torch.equal(v, now[k]) for k, v in enc0.items())  # no distillation: the point encoder is untouched


def _penetration(hand, obj, g) -> torch.Tensor:
    """Depth (m) summed over the hand's surface points inside the object, from the object's SDF."""
    with torch.no_grad():
        return torch.relu(-obj.sdf(hand.surface_points(g).float())).sum(-1)


def _pushed_in(scene, depth=0.05):
    """The scene's grasps moved 5 cm along the palm normal (+z of the palm frame), into the box."""
    from g2g.geometry import rot6d_to_matrix

    _, g = scene
    g = g.clone()
    g[:, :3] += depth * rot6d_to_matrix(g[:, 3:9])[:, :, 2]
    return g


def test_object_aware_head_starts_as_identity_and_its_loss_pushes_a_penetrating_grasp_out(hand, scene):
    from g2g.data.config import SynthConfig
    from g2g.method.object_energy import ContactEnergy, object_head_loss

    obj, _ = scene
    g_in = _pushed_in(scene)
    pen0 = _penetration(hand, obj, g_in)
    assert (pen0 > 0.05).all(), pen0  # every grasp is inside the box
    torch.manual_seed(0)
    vae = HandVAE(tiny_cfg(object_head=True), hand, *g_statistics(g_in))
    with torch.no_grad():
        assert torch.allclose(vae.object_head(vae, obj, g_in), g_in, atol=1e-6)  # zero last layer: identity
    c = vae.cfg
    energy = ContactEnergy(vae.hand, SynthConfig(), c.object_head_pen, c.object_head_dis, c.object_head_contacts)
    opt = torch.optim.Adam(vae.object_head.parameters(), lr=1e-3)
    for _ in range(60):
        # the worst case for the head: its mesh target is the penetrating grasp itself
        loss, metrics = object_head_loss(vae, energy, obj, g_in, g_in)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        out = vae.usable(vae.object_head(vae, obj, g_in))
    pen = _penetration(hand, obj, out)
    assert (pen < 0.5 * pen0).all(), (pen0, pen)


def test_guidance_lowers_the_energy_and_moves_samples_no_more_than_its_bound(hand, scene):
    """Pure Brownian bridge (v = s = 0) through an untrained decoder centred on penetrating grasps: guiding the last
    10 of 20 Euler-Maruyama steps lowers the mean contact energy, and every guided sample lies within
    scale * 10 / 20 (RMS over latent dimensions) of its unguided twin (same noise): the stated bound."""
    from g2g.bridge.samplers import EulerMaruyama, EulerMaruyamaConfig
    from g2g.data.config import SynthConfig
    from g2g.method.guidance import GuidanceConfig, energy_gradient
    from g2g.method.object_energy import ContactEnergy

    obj, _ = scene
    g_in = _pushed_in(scene)[:1]
    std = torch.cat([torch.full((3,), 0.03), torch.full((6,), 0.05), torch.full((hand.dof,), 0.1)])
    torch.manual_seed(0)
    vae = HandVAE(tiny_cfg(), hand, g_in[0], std).eval()
    synth = SynthConfig()
    gcfg = GuidanceConfig(steps=10, scale=1.0)
    energy = ContactEnergy(vae.hand, synth, synth.w_pen, synth.w_dis, gcfg.num_contacts)
    grad = energy_gradient(vae.decode, energy, obj)
    zero = lambda t, z: torch.zeros_like(z)  # noqa: E731
    sampler = EulerMaruyama(EulerMaruyamaConfig(steps=20))
    z0 = torch.randn(32, 16, generator=torch.Generator().manual_seed(2))
    plain, _ = sampler.sample(zero, zero, z0, 1.0, generator=torch.Generator().manual_seed(3))
    guided, _ = sampler.sample(zero, zero, z0, 1.0, generator=torch.Generator().manual_seed(3), guide=grad,
                               guide_steps=gcfg.steps, guide_scale=gcfg.scale)
    with torch.no_grad():
        e_plain = energy.terms(obj, vae.decode(plain))["total"]
        e_guided = energy.terms(obj, vae.decode(guided))["total"]
    assert e_guided.mean() < 0.9 * e_plain.mean(), (e_plain.mean(), e_guided.mean())
    bound = gcfg.scale * gcfg.steps / 20
    moved = (guided - plain).square().mean(-1).sqrt()
    assert (moved <= bound + 1e-5).all() and moved.max() > 0.5 * bound
    assert float((guided.mean(0) - plain.mean(0)).square().mean().sqrt()) <= bound  # the distribution's mean too
    off, _ = sampler.sample(zero, zero, z0, 1.0, generator=torch.Generator().manual_seed(3), guide=grad, guide_steps=0)
    assert torch.equal(off, plain)  # off: the sampler as before


def test_force_closure_weight_adds_the_net_wrench_of_the_contacts_to_the_guided_energy(hand, scene):
    """guidance.w_fc > 0 adds w_fc x |sum_i [n_i ; p_i x n_i]|^2 over the 4 candidates nearest the surface, computed
    here from the object's SDF normals; at 0 the energy is the contact energy alone (the guidance before w_fc)."""
    from g2g.data.config import SynthConfig
    from g2g.method.object_energy import ContactEnergy

    obj, g = scene
    synth = SynthConfig()
    plain = ContactEnergy(hand, synth, synth.w_pen, synth.w_dis, 4)
    closing = ContactEnergy(hand, synth, synth.w_pen, synth.w_dis, 4, w_fc=2.0)
    with torch.no_grad():
        a, b = plain.terms(obj, g), closing.terms(obj, g)
        cand = hand.contact_candidates(g)
        idx = obj.sdf(cand).abs().topk(4, dim=1, largest=False).indices
        p = torch.gather(cand, 1, idx[..., None].expand(-1, -1, 3))
        _, n = obj.sdf_and_normal(p)
        wrench = torch.cat([n.sum(1), torch.linalg.cross(p, n).sum(1)], -1)
    assert torch.allclose(a["total"], synth.w_pen * a["pen"] + synth.w_dis * a["dis"])
    assert torch.allclose(b["total"] - a["total"], 2.0 * wrench.square().sum(-1), rtol=1e-4, atol=1e-6)
    assert (wrench.square().sum(-1) > 0).all()


def test_all_three_options_train_and_translate_end_to_end(tmp_path):
    """A tiny human -> allegro run with the parameter latent, the object-aware head and guidance: the target
    latents the bridge learns are the parameter encoder's, the head is trained (it moved from zero) and is applied
    on the query's object, guidance changes the translations, and everything stays finite and within limits."""
    import dataclasses

    import numpy as np

    from g2g.config import load_config
    from g2g.data.observe import observe
    from g2g.experiment import ExperimentConfig
    from g2g.method import runs
    from g2g.method.coupling import encode_params_mean
    from g2g.method.translators import load_translator
    from g2g.objects import load_object_set
    from g2g.translator import TranslationQuery
    from test_method_pipeline import fake_dataset, tiny_overrides

    root, out = tmp_path / "data", tmp_path / "runs"
    fake_dataset(root)
    on = ["vae.latent_from=\"params\"", "vae.object_head=true", "vae.object_head_batch=4", "vae.object_head_hidden=[32]"]
    cfg = load_config(ExperimentConfig, None, tiny_overrides(root, out) + on)
    runs.train_vae(cfg, "source")
    summary = runs.train_vae(cfg, "target")
    assert np.isfinite(summary["val"]["latent_mse"]) and np.isfinite(summary["val"]["precise_param_l2"])
    runs.train_objects(cfg)
    runs.train_latent_stage(cfg, "bridge")
    tr = load_translator(out / "bridge")
    vae = tr.parts.tgt_vae
    assert vae.encodes_params and float(vae.object_head.net[-1].weight.abs().sum()) > 0
    # the bridge's target standardiser was fitted on parameter latents: their standardised mean is ~0
    from g2g.method.grasp_pool import HandGraspPool

    pool = HandGraspPool(root, tr.target_hand, load_object_set(cfg.objects), "train")
    z = tr.parts.tgt_std(encode_params_mean(vae, torch.as_tensor(pool.all_g())))
    assert float(z.mean(0).abs().max()) < 1e-3
    objects = load_object_set(cfg.objects)
    oid = objects.test_ids()[0]
    obj = objects.get(oid)
    g = torch.as_tensor(np.load(root / "grasps" / "human" / f"{oid}.npz")["g"][:3])
    query = TranslationQuery(oid, obj, observe(tr.source_hand, obj, g, cfg.loader.observation, seed=0), g)
    plain = tr.translate(query, num_samples=2, generator=torch.Generator().manual_seed(0)).g
    tr.configure_guidance(dataclasses.replace(cfg.guidance, steps=2), cfg.data)
    guided = tr.translate(query, num_samples=2, generator=torch.Generator().manual_seed(0)).g
    assert torch.isfinite(guided).all() and not torch.equal(guided, plain)
    flat = guided.reshape(-1, guided.shape[-1]).double()
    assert bool(tr.target_hand.joints_within_limits(flat).all())


def _pretrained_probe_observation(tmp_path):
    """(config, object set, object id, source grasps, observation file) of the shipped H->A pair's first probe
    object, the file as `g2g data observe` writes it; a skip without the package."""
    import json

    import numpy as np

    from g2g.data.observe import observe
    from g2g.method import pretrained as pt
    from g2g.objects import load_object_set, object_set_from_table

    if ("human", "allegro") not in pt.available_pairs():
        pytest.skip("no committed human -> allegro package")
    cfg = pt.pretrained_config("human", "allegro")
    probe = np.load(pt.package_dir() / pt.resolve("human", "allegro")["probe"])
    table = json.loads(str(probe["object_set"]))
    objects = load_object_set(object_set_from_table(table))
    oid = str(probe["object_id"][0])
    g = torch.as_tensor(probe["g"][probe["object_id"] == oid])
    obs = observe(H.load_hand("human"), objects.get(oid), g, cfg.loader.observation, seed=0)
    path = tmp_path / "obs.npz"
    np.savez(path, hand_points=obs.hand_points.numpy(), object_points=obs.object_points.numpy(),
             source_hand=np.array("human"), object_id=np.array(oid), object_set=np.array(json.dumps(table)))
    return cfg, objects, oid, g, path


def test_translate_guidance_steps_on_a_pretrained_pair(tmp_path):
    """`g2g translate --pretrained --guidance-steps K` guides the shipped bridge (no retraining): same seed, other
    grasps than unguided, lower mean contact energy; a bad value is one line."""
    import numpy as np

    from g2g.method.cli import TranslateError, translate_command
    from g2g.method.object_energy import ContactEnergy

    cfg, objects, oid, g, path = _pretrained_probe_observation(tmp_path)
    outs = {}
    for k in (0, 10):
        assert translate_command(None, path, tmp_path / f"out{k}.npz", pretrained=("human", "allegro"),
                                 guidance_steps=k, candidates=1, device="cpu") == 0
        outs[k] = torch.as_tensor(np.load(tmp_path / f"out{k}.npz")["g"]).reshape(len(g), -1)
    energy = ContactEnergy(H.load_hand("allegro"), cfg.data, cfg.data.w_pen, cfg.data.w_dis, 4)
    with torch.no_grad():
        e = {k: float(energy.terms(objects.get(oid), v)["total"].mean()) for k, v in outs.items()}
    assert not torch.equal(outs[0], outs[10]) and e[10] < e[0], e
    with pytest.raises(TranslateError, match="--guidance-steps must be >= 0"):
        translate_command(None, path, tmp_path / "bad.npz", pretrained=("human", "allegro"), guidance_steps=-1)


def test_translate_candidates_keeps_the_lowest_energy_of_the_same_draws(tmp_path):
    """`g2g translate --pretrained --candidates 4` on the shipped H->A pair: each grasp is the lowest-energy one of
    the 4 that `--samples 4` draws with the same seed (energies computed here); bad values are one line."""
    import numpy as np

    from g2g.method.cli import TranslateError, translate_command
    from g2g.method.object_energy import ContactEnergy

    cfg, objects, oid, g, path = _pretrained_probe_observation(tmp_path)
    assert translate_command(None, path, tmp_path / "all.npz", pretrained=("human", "allegro"), samples=4, candidates=1,
                             device="cpu") == 0
    assert translate_command(None, path, tmp_path / "best.npz", pretrained=("human", "allegro"), candidates=4,
                             device="cpu") == 0
    drawn = torch.as_tensor(np.load(tmp_path / "all.npz")["g"])  # (B, 4, P)
    best = torch.as_tensor(np.load(tmp_path / "best.npz")["g"])  # (B, 1, P)
    energy = ContactEnergy(H.load_hand("allegro"), cfg.data, cfg.data.w_pen, cfg.data.w_dis,
                           cfg.guidance.select_contacts or cfg.guidance.num_contacts)  # the pair's selection energy
    with torch.no_grad():
        e = energy.terms(objects.get(oid), drawn.reshape(-1, drawn.shape[-1]))["total"].reshape(len(g), 4)
    assert best.shape == (len(g), 1, drawn.shape[-1])
    assert torch.allclose(best[:, 0], drawn[torch.arange(len(g)), e.argmin(1)], atol=1e-6)
    assert len(set(e.argmin(1).tolist())) > 1 or len(g) < 3  # not always the first draw
    # --select-contacts N: the same draws scored over N contacts
    assert translate_command(None, path, tmp_path / "best2.npz", pretrained=("human", "allegro"), candidates=4,
                             select_contacts=2, device="cpu") == 0
    best2 = torch.as_tensor(np.load(tmp_path / "best2.npz")["g"])
    energy2 = ContactEnergy(H.load_hand("allegro"), cfg.data, cfg.data.w_pen, cfg.data.w_dis, 2)
    with torch.no_grad():
        e2 = energy2.terms(objects.get(oid), drawn.reshape(-1, drawn.shape[-1]))["total"].reshape(len(g), 4)
    assert torch.allclose(best2[:, 0], drawn[torch.arange(len(g)), e2.argmin(1)], atol=1e-6)
    # --sdf-grid N: the same draws scored on the object's N^3 SDF lattice (g2g.objects.sdfgrid)
    from g2g.objects.sdfgrid import cached_grid_object

    assert translate_command(None, path, tmp_path / "bestg.npz", pretrained=("human", "allegro"), candidates=4,
                             sdf_grid=24, device="cpu") == 0
    bestg = torch.as_tensor(np.load(tmp_path / "bestg.npz")["g"])
    with torch.no_grad():
        eg = energy.terms(cached_grid_object(objects.get(oid), 24), drawn.reshape(-1, drawn.shape[-1]))["total"]
    assert torch.allclose(bestg[:, 0], drawn[torch.arange(len(g)), eg.reshape(len(g), 4).argmin(1)], atol=1e-6)
    with pytest.raises(TranslateError, match="--candidates must be >= 1"):
        translate_command(None, path, tmp_path / "bad.npz", pretrained=("human", "allegro"), candidates=0)
    with pytest.raises(TranslateError, match="--select-contacts must be >= 1"):
        translate_command(None, path, tmp_path / "bad.npz", pretrained=("human", "allegro"), select_contacts=0)
    with pytest.raises(TranslateError, match="--sdf-grid must be 0"):
        translate_command(None, path, tmp_path / "bad.npz", pretrained=("human", "allegro"), sdf_grid=1)


def test_best_of_k_keeps_each_samples_lowest_energy_candidate_and_its_trajectory(hand, scene):
    """select_candidates on (B, n * k) grasps: for every (grasp, sample) the candidate of lowest contact energy,
    each energy computed here one grasp at a time; the trajectory follows the choice; a NaN grasp is never chosen
    over a finite one; k = 1 changes nothing."""
    from g2g.data.config import SynthConfig
    from g2g.experiment import GuidanceConfig
    from g2g.method.object_energy import ContactEnergy
    from g2g.method.select import select_candidates
    from g2g.translator import TranslationResult

    obj, g4 = scene
    synth, gcfg = SynthConfig(), GuidanceConfig()
    B, n, k = 2, 2, 3
    P = g4.shape[-1]
    gen = torch.Generator().manual_seed(3)
    cand = g4[torch.randint(0, 4, (B * n * k,), generator=gen)].clone()
    cand[:, :3] += 0.01 * torch.randn(B * n * k, 3, generator=gen)  # other distances to the box
    cand[1, 0] = float("nan")
    g = cand.reshape(B, n * k, P)
    traj = torch.arange(B * n * k, dtype=torch.float32)[:, None, None].expand(-1, 5, P).reshape(B, n * k, 5, P)
    res = select_candidates(TranslationResult(g=g, seconds=1.0, trajectory=traj), k, hand, obj, gcfg, synth)
    energy = ContactEnergy(hand, synth, synth.w_pen, synth.w_dis, gcfg.num_contacts)
    with torch.no_grad():
        e = torch.stack([energy.terms(obj, c[None])["total"][0] for c in cand]).reshape(B, n, k)
    e = torch.where(torch.isfinite(e), e, torch.full_like(e, float("inf")))
    assert res.g.shape == (B, n, P) and res.trajectory.shape == (B, n, 5, P) and res.seconds >= 1.0
    for b in range(B):
        for s in range(n):
            j = int(e[b, s].argmin())
            assert torch.equal(res.g[b, s], g[b, s * k + j])
            assert float(res.trajectory[b, s, 0, 0]) == (b * n + s) * k + j  # the chosen candidate's own trajectory
    assert torch.isfinite(res.g).all()  # the NaN candidate lost
    one = select_candidates(TranslationResult(g=g, seconds=0.0), 1, hand, obj, gcfg, synth)
    assert torch.equal(one.g.nan_to_num(7.0), g.nan_to_num(7.0))  # the NaN candidate included
    with pytest.raises(ValueError, match="multiple"):
        select_candidates(TranslationResult(g=g, seconds=0.0), 4, hand, obj, gcfg, synth)


def test_best_of_k_select_contacts_sets_the_contact_count_of_its_energy(hand, scene):
    """guidance.select_contacts = n: candidate_energy is the contact energy over the n contacts nearest the surface
    (computed here with ContactEnergy(n)), not over guidance.num_contacts; 0 keeps num_contacts; < 0 is refused."""
    from g2g.data.config import SynthConfig
    from g2g.experiment import GuidanceConfig
    from g2g.method.object_energy import ContactEnergy
    from g2g.method.select import candidate_energy

    obj, g4 = scene
    synth = SynthConfig()
    with torch.no_grad():
        want = {n: ContactEnergy(hand, synth, synth.w_pen, synth.w_dis, n).terms(obj, g4)["total"] for n in (4, 8)}
    assert not torch.allclose(want[4], want[8])  # the count matters on these grasps
    for sel, n in ((0, 4), (8, 8), (4, 4)):
        got = candidate_energy(hand, obj, g4, GuidanceConfig(num_contacts=4, select_contacts=sel), synth)
        assert torch.allclose(got, want[n].float()), sel
    with pytest.raises(ValueError, match="select_contacts"):
        GuidanceConfig(select_contacts=-1)


def test_translate_pretrained_samples_with_the_pairs_own_design(tmp_path, capsys):
    """A pretrained pair's [guidance] table is its sampling design: `g2g translate --pretrained` without flags gives
    what the same flags give explicitly, `--guidance-steps 0 --candidates 1` the plain sampler; with no object to
    guide or select by it says so in one line and samples plainly (not an error: nothing was asked for)."""
    import json

    import numpy as np

    from g2g.method.cli import translate_command

    cfg, objects, oid, g, path = _pretrained_probe_observation(tmp_path)
    gd = cfg.guidance
    assert gd.steps > 0 and gd.candidates > 1  # the shipped pairs sample with guidance and best of K
    pair = ("human", "allegro")
    runs = {"default": {}, "explicit": {"guidance_steps": gd.steps, "candidates": gd.candidates},
            "plain": {"guidance_steps": 0, "candidates": 1}}
    out = {}
    for name, kw in runs.items():
        assert translate_command(None, path, tmp_path / f"{name}.npz", pretrained=pair, device="cpu", **kw) == 0
        out[name] = np.load(tmp_path / f"{name}.npz")["g"]
    assert np.array_equal(out["default"], out["explicit"]) and not np.array_equal(out["default"], out["plain"])
    data = dict(np.load(path))
    data["object_id"] = np.array("not_in_the_set")
    np.savez(tmp_path / "unknown.npz", **data)
    capsys.readouterr()
    assert translate_command(None, tmp_path / "unknown.npz", tmp_path / "u.npz", pretrained=pair, device="cpu") == 0
    assert "plain sampler" in capsys.readouterr().out
    assert translate_command(None, tmp_path / "unknown.npz", tmp_path / "p.npz", pretrained=pair, device="cpu",
                             guidance_steps=0, candidates=1) == 0
    assert np.array_equal(np.load(tmp_path / "u.npz")["g"], np.load(tmp_path / "p.npz")["g"])
    assert json.loads(str(data["object_set"]))  # the file kept its object set: only the id is unknown
