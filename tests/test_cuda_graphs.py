"""The sampler's given-noise path (CPU) and its whole-loop CUDA graph (GPU only: skips without CUDA)."""

from __future__ import annotations

import math

import pytest
import torch

from g2g.bridge.graphs import GraphedSampler
from g2g.bridge.samplers import EulerMaruyama, EulerMaruyamaConfig, draw_noise
from g2g.models.condition import BridgeCondition


def _fns():
    a = torch.tensor([0.5, -1.0, 2.0])
    return (lambda t, z: -z * a + t[:, None]), (lambda t, z: 0.1 * torch.sin(z))


def test_given_noise_is_the_euler_maruyama_recursion():
    """sample(noise=N) follows z_{k+1} = z_k + (v + s) dt + σ √dt N_k, computed here by hand."""
    v, s = _fns()
    sampler = EulerMaruyama(EulerMaruyamaConfig(steps=5))
    z0 = torch.randn(4, 3, generator=torch.Generator().manual_seed(1))
    noise = draw_noise(5, (4, 3), torch.Generator().manual_seed(2), torch.device("cpu"))
    z1, _ = sampler.sample(v, s, z0, 0.3, noise=noise)
    z = z0.clone()
    for k in range(5):
        t = torch.full((4,), k / 5)
        z = z + (v(t, z) + s(t, z)) * 0.2 + 0.3 * math.sqrt(0.2) * noise[k]
    assert torch.allclose(z1, z, atol=1e-6)
    with pytest.raises(ValueError, match="noise must be"):
        sampler.sample(v, s, z0, 0.3, noise=noise[:4])


def test_graphed_sampler_refuses_cpu_tensors():
    graphed = GraphedSampler(None, EulerMaruyama(EulerMaruyamaConfig(steps=2)), 0.1)
    cond = BridgeCondition(torch.zeros(1, 2), torch.zeros(1, 3, 4), torch.zeros(1, 2, 3))
    with pytest.raises(ValueError, match="CUDA graphs need CUDA tensors"):
        graphed.sample(cond, torch.zeros(1, 3))


class _Nets(torch.nn.Module):
    """A small conditioned drift pair with the bridge nets' drift_fns contract."""

    def __init__(self) -> None:
        super().__init__()
        self.v, self.s = torch.nn.Linear(3 + 2 + 1, 3), torch.nn.Linear(3 + 2 + 1, 3)

    def drift_fns(self, cond: BridgeCondition):
        def f(net):
            return lambda t, z: net(torch.cat([z, cond.object_global + cond.object_local.mean(1)[:, :2], t[:, None]], -1))
        return f(self.v), f(self.s)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA graphs need a GPU")
def test_graph_replay_equals_eager_on_the_same_noise():
    dev = torch.device("cuda")
    torch.manual_seed(0)
    nets = _Nets().to(dev)
    sampler = EulerMaruyama(EulerMaruyamaConfig(steps=20))
    graphed = GraphedSampler(nets, sampler, 0.1)
    for seed in (0, 1):  # the second call replays with another condition and start
        g = torch.Generator(device=dev).manual_seed(seed)
        cond = BridgeCondition(torch.randn(2, 2, device=dev, generator=g), torch.randn(2, 5, 4, device=dev, generator=g),
                               torch.randn(2, 3, 3, device=dev, generator=g))
        z0 = torch.randn(2, 3, device=dev, generator=g)
        noise = draw_noise(20, (2, 3), g, dev)
        eager = sampler.sample(*nets.drift_fns(cond), z0, 0.1, noise=noise)[0]
        assert torch.allclose(graphed.sample(cond, z0, noise=noise), eager, atol=1e-5)
    assert graphed.captured == 1
