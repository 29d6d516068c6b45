"""Bridge backbones (uvit, mlp): shapes, long skips, gradients, dropout, conditioning, paper-size token/param counts."""

from __future__ import annotations

import pytest
import torch

from g2g import registry
from g2g.models.condition import BridgeCondition
from g2g.models.mlp_bridge import MLPBridge, MLPBridgeConfig
from g2g.models.object_encoder import ObjectTokens
from g2g.models.uvit import UViT, UViTConfig

Z, DG, DL, M, K = 8, 7, 3 + 5, 6, 5


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_uvit(**kw) -> UViTConfig:
    return UViTConfig(**{"depth": 2, "dim": 32, "heads": 4, "attn_dropout": 0.0, **kw})


def inputs(B: int = 3, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    cond = BridgeCondition(
        object_global=torch.randn(B, DG, generator=gen),
        object_local=torch.randn(B, M, DL, generator=gen) * 0.1,
        anchors=torch.randn(B, K, 3, generator=gen) * 0.05,
    )
    return torch.rand(B, generator=gen), torch.randn(B, Z, generator=gen), cond


def test_uvit_shapes_and_outputs() -> None:
    t, z, cond = inputs()
    for n in (1, 2):
        net = UViT(tiny_uvit(), Z, DG, DL, num_anchors=K, num_outputs=n)
        assert net(t, z, cond).shape == (3, n, Z)
    assert net(0.5, z, cond).shape == (3, 2, Z)  # a scalar time is broadcast
    out = net(t, z, cond)
    assert not torch.allclose(out[:, 0], out[:, 1])  # two heads, two outputs
    assert net.tokens(t, z, cond).shape == (3, 1 + 1 + 1 + M + K, 32)
    with pytest.raises(ValueError, match="anchors"):
        net(t, z, BridgeCondition(cond.object_global, cond.object_local, cond.anchors[:, :3]))


def test_uvit_long_skips_are_used() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    net = UViT(tiny_uvit(depth=4), Z, DG, DL).eval()
    assert len(net.in_blocks) == len(net.out_blocks) == 2
    ref = net(t, z, cond)
    with torch.no_grad():
        for blk in net.out_blocks:
            blk.skip_linear.weight[:, 32:] = 0  # the columns that read the skip
    assert not torch.allclose(net(t, z, cond), ref, atol=1e-6)
    plain = UViT(tiny_uvit(depth=4, skips=False), Z, DG, DL)
    assert all(blk.skip_linear is None for blk in plain.out_blocks)
    assert plain(t, z, cond).shape == (3, 1, Z)


def test_uvit_gradient_reaches_every_parameter() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    for norm in ("pre", "post"):
        net = UViT(tiny_uvit(norm=norm), Z, DG, DL, num_outputs=2)
        net(t, z, cond).square().sum().backward()
        dead = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
        assert not dead, (norm, dead)


def test_uvit_depends_on_time_latent_and_every_condition() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    net = UViT(tiny_uvit(), Z, DG, DL).eval()
    ref = net(t, z, cond)
    changed = {
        "t": net(t * 0.5, z, cond),
        "z": net(t, z + 1, cond),
        "global": net(t, z, BridgeCondition(cond.object_global + 1, cond.object_local, cond.anchors)),
        "local": net(t, z, BridgeCondition(cond.object_global, cond.object_local + 0.1, cond.anchors)),
        "anchors": net(t, z, BridgeCondition(cond.object_global, cond.object_local, cond.anchors + 0.02)),
    }
    for name, out in changed.items():
        assert not torch.allclose(out, ref, atol=1e-6), name
    # rows are independent samples: changing one row's condition leaves the others
    other = net(t, z, BridgeCondition(cond.object_global, cond.object_local, cond.anchors.clone().index_fill_(0, torch.tensor([0]), 0.3)))
    assert torch.allclose(other[1:], ref[1:], atol=1e-6) and not torch.allclose(other[0], ref[0], atol=1e-6)


def test_uvit_attention_dropout_only_in_training() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    net = UViT(tiny_uvit(attn_dropout=0.5), Z, DG, DL)
    net.eval()
    assert torch.equal(net(t, z, cond), net(t, z, cond))
    net.train()
    assert not torch.allclose(net(t, z, cond), net(t, z, cond))


def _expected_uvit_params(D: int, depth: int, mlp_ratio: float, latent: int, dg: int, dl: int, outputs: int) -> int:
    """Independent count: per block qkv (no bias), proj, MLP, two LayerNorms; skip linears; embeddings; heads."""
    H = int(D * mlp_ratio)
    block = 3 * D * D + (D * D + D) + (D * H + H) + (H * D + D) + 2 * 2 * D
    blocks = (2 * (depth // 2) + 1) * block + (depth // 2) * (2 * D * D + D)
    embed = (D * 4 * D + 4 * D) + (4 * D * D + D) + (latent * D + D) + (dg * D + D) + (dl * D + D) + (3 * D + D) + 5 * D
    return blocks + embed + 2 * D + outputs * (D * latent + latent)


def test_uvit_paper_size_tokens_and_parameters() -> None:
    cfg = UViTConfig()
    dl = 3 + 32  # xyz + the object encoder's default local_dim
    net = UViT(cfg, 768, 128, dl, num_anchors=5, num_outputs=1)
    assert net.num_tokens(512) == 1 + 1 + 1 + 512 + 5 == 520
    n = sum(p.numel() for p in net.parameters())
    assert n == _expected_uvit_params(512, 12, 4.0, 768, 128, dl, 1)
    assert n == 47_087_360  # 47.1M at latent 768, local tokens 3 + 32: docs/METHOD.md
    gen = torch.Generator().manual_seed(0)
    cond = BridgeCondition(torch.randn(1, 128, generator=gen), torch.randn(1, 512, dl, generator=gen), torch.randn(1, 5, 3, generator=gen))
    with torch.no_grad():
        assert net.tokens(torch.rand(1), torch.randn(1, 768), cond).shape == (1, 520, 512)


def test_mlp_bridge() -> None:
    torch.manual_seed(0)
    t, z, cond = inputs()
    net = MLPBridge(MLPBridgeConfig(hidden=32, blocks=2, time_dim=16), Z, DG, DL, num_anchors=K, num_outputs=2)
    out = net(t, z, cond)
    assert out.shape == (3, 2, Z)
    out.square().sum().backward()
    dead = [n for n, p in net.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not dead, dead
    with torch.no_grad():
        ref = net(t, z, cond)
        assert not torch.allclose(net(t * 0.5, z, cond), ref)
        assert not torch.allclose(net(t, z, BridgeCondition(cond.object_global, cond.object_local, cond.anchors + 0.02)), ref)
        assert not torch.allclose(net(t, z, BridgeCondition(cond.object_global + 1, cond.object_local, cond.anchors)), ref)


def test_registered_and_built_from_config() -> None:
    assert {"uvit", "mlp"} <= set(registry.names("bridge_net"))
    t, z, cond = inputs()
    for cfg in (tiny_uvit(name="uvit"), MLPBridgeConfig(name="mlp", hidden=16, blocks=1, time_dim=8)):
        net = registry.build("bridge_net", cfg, latent_dim=Z, object_global_dim=DG, object_local_dim=DL, num_anchors=K, num_outputs=2)
        assert net(t, z, cond).shape == (3, 2, Z)


def test_condition_helpers() -> None:
    _, _, cond = inputs(B=2)
    tok = ObjectTokens(global_=cond.object_global, centres=cond.object_local[..., :3], local=cond.object_local[..., 3:])
    again = BridgeCondition.from_tokens(tok, cond.anchors)
    assert torch.equal(again.object_local, cond.object_local)
    rep = cond.repeat_interleave(3)
    assert rep.batch_size == 6 and torch.equal(rep.anchors[3], cond.anchors[1])
    assert cond.select(torch.tensor([1])).batch_size == 1
    assert cond.to(dtype=torch.float64).object_global.dtype == torch.float64
