"""Every registered point encoder and bridge net, built at a tiny size, keeps its kind's Protocol
(g2g/models/contracts.py), and a name of the wrong kind fails at config load with one line."""

from __future__ import annotations

import dataclasses
import inspect

import pytest
import torch

from g2g import registry
from g2g.cli import main
from g2g.config import make_component_config
from g2g.models.condition import BridgeCondition
from g2g.models.contracts import BridgeNet, PointEncoder

pytestmark = pytest.mark.usefixtures("one_torch_thread")

#: Tiny sizes per registered name; a new entry must add its own here (the test below says so).
TINY: dict[str, dict[str, dict]] = {
    "point_encoder": {
        "pvcnn": {"channels": [8, 8, 16], "layers": [1, 2, 1], "resolutions": [8, 4, 4], "point_mlp": 32, "head": [16, 8]},
        "pointnet": {"channels": [8, 12]},
    },
    "bridge_net": {
        "uvit": {"depth": 2, "dim": 32, "heads": 4},
        "uvit_cached": {"depth": 2, "dim": 32, "heads": 4},
        "uvit_shared": {"depth": 2, "dim": 32, "heads": 4},
        "mlp": {"hidden": 16, "blocks": 1, "time_dim": 8},
    },
}
PROTOCOLS = {"point_encoder": PointEncoder, "bridge_net": BridgeNet}
Z, DG, DL, M, K, B = 8, 7, 3 + 5, 6, 5, 3


def _tiny(kind: str, name: str):
    return dataclasses.replace(make_component_config(kind, name), **TINY[kind][name])


def _forward_params(cls: type) -> list[str]:
    return list(inspect.signature(cls.forward).parameters)[1:]  # without self


@pytest.mark.parametrize("kind", sorted(TINY))
def test_every_entry_has_a_tiny_size(kind: str) -> None:
    assert set(registry.names(kind)) == set(TINY[kind]), f"add tiny sizes of the new {kind} to TINY here"


@pytest.mark.parametrize("name", sorted(TINY["point_encoder"]))
def test_point_encoders_keep_the_protocol(name: str) -> None:
    enc = registry.build("point_encoder", _tiny("point_encoder", name))
    assert isinstance(enc, PointEncoder) and not isinstance(enc, BridgeNet)
    assert len(_forward_params(type(enc))) == len(_forward_params(PointEncoder)) == 1
    pts = torch.randn(B, 64, 3, generator=torch.Generator().manual_seed(0)) * 0.05
    enc.eval()
    with torch.no_grad():
        out = enc(pts)
    assert out.shape == (B, enc.out_dim) and torch.isfinite(out).all()


@pytest.mark.parametrize("name", sorted(TINY["bridge_net"]))
def test_bridge_nets_keep_the_protocol(name: str) -> None:
    gen = torch.Generator().manual_seed(0)
    cond = BridgeCondition(torch.randn(B, DG, generator=gen), torch.randn(B, M, DL, generator=gen) * 0.1,
                           torch.randn(B, K, 3, generator=gen) * 0.05)
    t, z = torch.rand(B, generator=gen), torch.randn(B, Z, generator=gen)
    for n in (1, 2):
        net = registry.build("bridge_net", _tiny("bridge_net", name), latent_dim=Z, object_global_dim=DG,
                             object_local_dim=DL, num_anchors=K, num_outputs=n)
        assert isinstance(net, BridgeNet) and (net.latent_dim, net.num_outputs) == (Z, n)
        assert len(_forward_params(type(net))) == len(_forward_params(BridgeNet)) == 3
        with torch.no_grad():
            assert net(t, z, cond).shape == (B, n, Z)
            assert net(0.5, z, cond).shape == (B, n, Z)  # a scalar time


@pytest.mark.parametrize("key, name, allowed", [
    ("bridge.backbone.name", "pointnet", "known: mlp, uvit, uvit_cached, uvit_shared"),
    ("diffusion.backbone.name", "pvcnn", "known: mlp, uvit, uvit_cached, uvit_shared"),
    ("vae.encoder.name", "uvit", "known: pointnet, pvcnn"),
])
def test_a_name_of_the_other_kind_fails_at_config_load(capsys, key: str, name: str, allowed: str) -> None:
    assert main(["config", "--set", f"{key}={name}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{name!r}" in err and allowed in err, err


def test_the_old_kind_says_it_was_split() -> None:
    with pytest.raises(registry.RegistryError, match="'backbone' was split: use point_encoder .* or bridge_net"):
        registry.names("backbone")
