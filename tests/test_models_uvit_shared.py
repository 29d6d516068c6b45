"""The object-shared U-ViT (object tokens once per distinct object) and activation checkpointing of every U-ViT."""

from __future__ import annotations

import pytest
import torch

from g2g import registry
from g2g.config import make_component_config
from g2g.method.bridge_stage import BridgeNets
from g2g.models.condition import BridgeCondition
from g2g.models.uvit import UViT, UViTConfig
from g2g.models.uvit_cached import CachedUViT, CachedUViTConfig
from g2g.models.uvit_shared import SharedUViT, SharedUViTConfig, distinct_objects
from test_models_bridge import DG, DL, K, M, Z  # tests/ is on sys.path under pytest
from test_models_uvit_cached import assert_depends_on_every_input_and_trains_every_parameter

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(cls=SharedUViTConfig, **kw):
    return cls(**{"depth": 4, "dim": 32, "heads": 4, "attn_dropout": 0.0, **kw})


def grouped_inputs(per_object=(3, 2, 4), seed: int = 0):
    """Conditions as object_condition builds them: one object's tokens expanded over its grasps, objects in turn."""
    gen = torch.Generator().manual_seed(seed)
    globs, locs = [], []
    for n in per_object:
        globs.append(torch.randn(1, DG, generator=gen).expand(n, -1))
        locs.append((torch.randn(1, M, DL, generator=gen) * 0.1).expand(n, -1, -1))
    B = sum(per_object)
    cond = BridgeCondition(torch.cat(globs), torch.cat(locs), torch.randn(B, K, 3, generator=gen) * 0.05)
    return torch.rand(B, generator=gen), torch.randn(B, Z, generator=gen), cond


def test_distinct_objects_groups_runs_of_equal_rows() -> None:
    g = torch.tensor([[1.0], [1.0], [2.0], [2.0], [2.0], [1.0]])
    loc = torch.zeros(6, 2, 1)
    first, which = distinct_objects(g, loc)
    assert first.tolist() == [0, 2, 5] and which.tolist() == [0, 0, 1, 1, 1, 2]
    loc[1] = 1.0  # same global features, different local ones: not the same object
    first, which = distinct_objects(g, loc)
    assert first.tolist() == [0, 1, 2, 5] and which.tolist() == [0, 1, 2, 2, 2, 3]
    first, which = distinct_objects(g[:0], loc[:0])
    assert first.numel() == 0 and which.numel() == 0


@pytest.mark.parametrize("per_object", [(3, 2, 4), (3, 3, 3), (5,)])  # a copy per row; GroupKV; one object
def test_sharing_changes_neither_outputs_nor_gradients(per_object) -> None:
    """Independent computation: every sample alone (a batch of one shares nothing) gives the same outputs, and the
    summed per-sample losses the same parameter gradients."""
    torch.manual_seed(0)
    t, z, cond = grouped_inputs(per_object)
    net = SharedUViT(tiny(), Z, DG, DL, num_anchors=K, num_outputs=2)
    out = net(t, z, cond)
    out.square().sum().backward()
    shared_grads = {n: p.grad.clone() for n, p in net.named_parameters()}
    net.zero_grad()
    alone = torch.cat([net(t[b:b + 1], z[b:b + 1], cond.select(slice(b, b + 1))) for b in range(len(t))])
    alone.square().sum().backward()
    assert out.shape == (len(t), 2, Z)
    assert torch.allclose(out, alone, atol=1e-5)
    for n, p in net.named_parameters():
        assert torch.allclose(shared_grads[n], p.grad, atol=1e-5, rtol=1e-4), n


def test_group_attention_against_sdpa_over_copied_keys() -> None:
    """GroupKV.attend = softmax attention over [own keys; the object's keys copied to every row] (SDPA)."""
    import torch.nn.functional as F

    from g2g.models.uvit_shared import GroupKV

    torch.manual_seed(0)
    U, n, H, T, C, d = 3, 4, 2, 7, 11, 8
    q, k, v = (torch.randn(U * n, H, T, d) for _ in range(3))
    kc, vc = torch.randn(U, H, C, d), torch.randn(U, H, C, d)
    which = torch.arange(U).repeat_interleave(n)
    expected = F.scaled_dot_product_attention(q, torch.cat([k, kc[which]], 2), torch.cat([v, vc[which]], 2))
    assert torch.allclose(GroupKV(kc, vc, n).attend(q, k, v), expected, atol=1e-5)
    torch.manual_seed(1)  # dropout keeps the expectation: mean over draws -> the plain output
    drops = torch.stack([GroupKV(kc, vc, n).attend(q, k, v, 0.5) for _ in range(400)]).mean(0)
    assert (drops - expected).abs().mean() < 0.1 * expected.abs().mean()


def test_context_runs_once_per_object() -> None:
    t, z, cond = grouped_inputs((3, 2, 4))
    net = SharedUViT(tiny(), Z, DG, DL, num_anchors=K).eval()
    seen = []
    net.context_blocks[0].register_forward_hook(lambda m, args, out: seen.append(args[0].shape))
    query_rows = []
    net.mid_block.register_forward_hook(lambda m, args, out: query_rows.append(args[0].shape))
    net(t, z, cond)
    assert seen == [torch.Size([3, 1 + M, 32])]      # 3 objects, global + M local tokens
    assert query_rows == [torch.Size([9, 2 + K, 32])]  # 9 samples: time, hand, K anchors


def test_depends_on_every_input_and_trains_every_parameter() -> None:
    torch.manual_seed(0)
    t, z, cond = grouped_inputs()
    assert_depends_on_every_input_and_trains_every_parameter(SharedUViT(tiny(), Z, DG, DL, num_anchors=K), t, z, cond)


@pytest.mark.parametrize("cls,cfg_cls", [(UViT, UViTConfig), (CachedUViT, CachedUViTConfig), (SharedUViT, SharedUViTConfig)])
def test_activation_checkpointing_gives_the_same_gradients(cls, cfg_cls) -> None:
    torch.manual_seed(0)
    t, z, cond = grouped_inputs()
    plain = cls(tiny(cfg_cls), Z, DG, DL, num_anchors=K).train()
    ckpt = cls(tiny(cfg_cls, checkpoint=True), Z, DG, DL, num_anchors=K).train()
    ckpt.load_state_dict(plain.state_dict())
    grads = []
    for net in (plain, ckpt):
        out = net(t, z, cond)
        out.square().sum().backward()
        grads.append({n: p.grad for n, p in net.named_parameters()})
    assert torch.allclose(plain(t, z, cond), ckpt(t, z, cond))
    for n in grads[0]:
        assert torch.allclose(grads[0][n], grads[1][n], atol=1e-6, rtol=1e-5), n
    with torch.no_grad():  # no recording: no checkpointing either
        assert torch.allclose(ckpt(t, z, cond), plain(t, z, cond))


def test_registered_and_samples_through_bridge_nets() -> None:
    torch.manual_seed(0)
    _, _, cond = grouped_inputs((4,))
    assert isinstance(make_component_config("bridge_net", "uvit_shared"), SharedUViTConfig)
    cfg = tiny(depth=2)
    nets = BridgeNets(cfg, latent_dim=Z, object_global_dim=DG, object_local_dim=DL, num_anchors=K).eval()
    scfg = make_component_config("sampler", "euler_maruyama")
    scfg.steps = 5
    sampler = registry.build("sampler", scfg)
    z0 = torch.randn(4, Z)
    v_fn, s_fn = nets.drift_fns(cond)
    plain_v = lambda t, z: nets(t, z, cond)[0]  # noqa: E731
    plain_s = lambda t, z: nets(t, z, cond)[1]  # noqa: E731
    gen = [torch.Generator().manual_seed(1) for _ in range(2)]
    with torch.no_grad():
        a = sampler.sample(v_fn, s_fn, z0, 0.1, generator=gen[0])[0]
        b = sampler.sample(plain_v, plain_s, z0, 0.1, generator=gen[1])[0]
    assert torch.allclose(a, b, atol=1e-5)
