"""The cached-context U-ViT: the step-independent context runs once, and caching changes nothing."""

from __future__ import annotations

import math

import pytest
import torch

from g2g import registry
from g2g.config import make_component_config
from g2g.method.bridge_stage import BridgeNets
from g2g.models.condition import BridgeCondition
from g2g.models.uvit_cached import CachedUViT, CachedUViTConfig
from test_models_bridge import DG, DL, K, Z, inputs  # tests/ is on sys.path under pytest


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(**kw) -> CachedUViTConfig:
    return CachedUViTConfig(**{"depth": 2, "dim": 32, "heads": 4, "attn_dropout": 0.0, **kw})


def test_bind_equals_forward_at_every_step() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    net = CachedUViT(tiny(depth=4), Z, DG, DL, num_anchors=K, num_outputs=2).eval()
    f = net.bind(cond)
    for k in range(4):
        tk, zk = t * (k + 1) / 4, z + k
        assert torch.allclose(f(tk, zk), net(tk, zk, cond), atol=1e-6)
    assert net(t, z, cond).shape == (3, 2, Z)


def test_query_attention_against_explicit_softmax() -> None:
    """One query block: softmax(q k^T / sqrt(d)) v over [own tokens; the context's projected tokens]."""
    torch.manual_seed(0)
    net = CachedUViT(tiny(), Z, DG, DL, num_anchors=K).eval()
    blk = net.mid_block
    x, c = torch.randn(2, 2, 32), torch.randn(2, 9, 32)
    D, H = 32, 4
    W, bias = blk.attn.qkv.weight, blk.attn.qkv.bias
    xn, cn = blk.norm1(x), blk.norm1(c)
    q = (xn @ W[:D].T).reshape(2, 2, H, D // H).transpose(1, 2)
    keys = torch.cat([xn @ W[D:2 * D].T, cn @ W[D:2 * D].T], 1).reshape(2, 11, H, D // H).transpose(1, 2)
    vals = torch.cat([xn @ W[2 * D:].T, cn @ W[2 * D:].T], 1).reshape(2, 11, H, D // H).transpose(1, 2)
    att = torch.softmax(q @ keys.transpose(-1, -2) / math.sqrt(D // H), -1) @ vals
    x1 = x + blk.attn.proj(att.transpose(1, 2).reshape(2, 2, D))
    expected = x1 + blk.mlp(blk.norm2(x1))
    assert bias is None
    assert torch.allclose(blk(x, kv=blk.context_kv(c)), expected, atol=1e-5)


def assert_depends_on_every_input_and_trains_every_parameter(net, t, z, cond) -> None:
    """Changing t, z or any condition tensor changes the output; one backward pass reaches every parameter."""
    ref = net.eval()(t, z, cond)
    for name, out in {
        "t": net(t * 0.5, z, cond), "z": net(t, z + 1, cond),
        "global": net(t, z, BridgeCondition(cond.object_global + 1, cond.object_local, cond.anchors)),
        "local": net(t, z, BridgeCondition(cond.object_global, cond.object_local + 0.1, cond.anchors)),
        "anchors": net(t, z, BridgeCondition(cond.object_global, cond.object_local, cond.anchors + 0.02)),
    }.items():
        assert not torch.allclose(out, ref, atol=1e-6), name
    net.train()(t, z, cond).square().sum().backward()
    dead = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not dead, dead


def test_depends_on_every_input_and_trains_every_parameter() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    assert_depends_on_every_input_and_trains_every_parameter(CachedUViT(tiny(), Z, DG, DL, num_anchors=K), t, z, cond)


def test_sampler_through_drift_fns_runs_context_once_and_matches_plain_calls() -> None:
    torch.manual_seed(0)
    _, _, cond = inputs(B=4)
    cfg = tiny()
    nets = BridgeNets(cfg, latent_dim=Z, object_global_dim=DG, object_local_dim=DL, num_anchors=K).eval()
    scfg = make_component_config("sampler", "euler_maruyama")
    scfg.steps = 5
    sampler = registry.build("sampler", scfg)
    z0 = torch.randn(4, Z)
    calls = {"n": 0}
    context = nets.v.context

    def counting(c):
        calls["n"] += 1
        return context(c)

    nets.v.context = counting
    with torch.no_grad():
        v, s = nets.drift_fns(cond)
        cached = sampler.sample(v, s, z0, 0.1, generator=torch.Generator().manual_seed(1))[0]
        assert calls["n"] == 1  # once for the whole sampling, not once per step
        plain = sampler.sample(lambda t, z: nets.v(t, z, cond)[:, 0], lambda t, z: nets.s(t, z, cond)[:, 0], z0, 0.1,
                               generator=torch.Generator().manual_seed(1))[0]
    assert calls["n"] == 1 + scfg.steps
    assert torch.allclose(cached, plain, atol=1e-5)


def test_registered() -> None:
    cfg = make_component_config("bridge_net", "uvit_cached")
    assert (cfg.depth, cfg.dim, cfg.heads) == (12, 512, 8)  # the paper's sizes by default
    net = registry.build("bridge_net", tiny(), latent_dim=Z, object_global_dim=DG, object_local_dim=DL, num_anchors=K)
    assert isinstance(net, CachedUViT)
