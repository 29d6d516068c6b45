"""The whole bridge sampler as one CUDA graph: a batch-1 translation is one replay instead of ~10^4 launches.

At batch 1 the paper's sampler (100 Euler–Maruyama steps of two 12-block U-ViTs) is launch-bound: the GPU waits
on Python and the driver for each of its tens of thousands of small kernels (issue 33: 1028 ms on an H100 eager).
:class:`GraphedSampler` captures the loop once per input shape (condition, latents, steps) with static input
buffers, and afterwards copies each call's inputs into them and replays the graph. What is captured is exactly
:meth:`g2g.bridge.samplers.Sampler.sample` with the noise given as an input (:func:`draw_noise`: the same
distribution as the eager sampler's step-by-step draws, not the same numbers), so a replay equals an eager run
on the same noise to float rounding (tests/test_cuda_graphs.py, on a GPU).

Unguided sampling only: guidance differentiates through the decoder and picks contacts on the data, which a
static graph cannot hold; so do nets whose step or ``bind`` has a data-dependent shape (``uvit_shared`` groups the
batch's distinct objects with ``nonzero()``: its capture fails, with a one-line ValueError). CUDA only. A capture costs about two eager runs (warm-up and capture), so it pays
in a process that translates many observations of one shape (a service, a benchmark), not in one CLI call.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import torch
from torch import Tensor

from g2g.bridge.samplers import Sampler, draw_noise
from g2g.models.condition import BridgeCondition

__all__ = ["GraphedSampler"]


class GraphedSampler:
    """``sample(cond, z0, generator)`` of a bridge (``nets.drift_fns``) and sampler through cached CUDA graphs."""

    def __init__(self, nets: Any, sampler: Sampler, sigma: float, steps: int | None = None,
                 warmup: int = 2) -> None:
        self.nets, self.sampler, self.sigma = nets, sampler, float(sigma)
        self.steps = int(sampler.cfg.steps if steps is None else steps)
        self.noise_steps = sampler.total_steps(self.steps)  # a two-rate grid adds its fine steps
        self.warmup = int(warmup)
        self._graphs: dict[tuple, tuple[torch.cuda.CUDAGraph, dict[str, Any], Tensor]] = {}

    @staticmethod
    def _key(cond: BridgeCondition, z0: Tensor) -> tuple:
        return (tuple(z0.shape), z0.dtype, z0.device,
                *((tuple(getattr(cond, f.name).shape), getattr(cond, f.name).dtype) for f in fields(cond)))

    def _capture(self, cond: BridgeCondition, z0: Tensor) -> tuple[torch.cuda.CUDAGraph, dict[str, Any], Tensor]:
        static = {"cond": BridgeCondition(*(getattr(cond, f.name).clone() for f in fields(cond))),
                  "z0": z0.clone(), "noise": torch.zeros((self.noise_steps, *z0.shape), device=z0.device, dtype=z0.dtype)}

        def run() -> Tensor:
            v_fn, s_fn = self.nets.drift_fns(static["cond"])
            return self.sampler.sample(v_fn, s_fn, static["z0"], self.sigma, steps=self.steps,
                                       noise=static["noise"])[0]

        side = torch.cuda.Stream(device=z0.device)
        side.wait_stream(torch.cuda.current_stream(z0.device))
        with torch.cuda.stream(side):  # warm-up off the capture stream (cuBLAS workspaces, lazy inits)
            for _ in range(self.warmup):
                run()
        torch.cuda.current_stream(z0.device).wait_stream(side)
        graph = torch.cuda.CUDAGraph()
        try:
            with torch.cuda.graph(graph):
                out = run()
        except RuntimeError as err:  # a data-dependent op (a sync, a dynamic shape) in the nets' step
            raise ValueError(f"GraphedSampler: this bridge's sampler step cannot be captured in a CUDA graph "
                             f"({str(err).splitlines()[0]}); use the eager sampler") from None
        return graph, static, out

    @torch.no_grad()
    def sample(self, cond: BridgeCondition, z0: Tensor, generator: torch.Generator | None = None,
               noise: Tensor | None = None) -> Tensor:
        """z1 (B, Z) from z0 (B, Z) under ``cond``; ``noise`` (steps, B, Z) or drawn from ``generator``."""
        if z0.device.type != "cuda":
            raise ValueError(f"GraphedSampler: CUDA graphs need CUDA tensors, got z0 on {z0.device}")
        key = self._key(cond, z0)
        if key not in self._graphs:
            self._graphs[key] = self._capture(cond, z0)
        graph, static, out = self._graphs[key]
        for f in fields(cond):
            getattr(static["cond"], f.name).copy_(getattr(cond, f.name))
        static["z0"].copy_(z0)
        static["noise"].copy_(draw_noise(self.noise_steps, tuple(z0.shape), generator, z0.device, z0.dtype)
                              if noise is None else noise)
        graph.replay()
        return out.clone()

    @property
    def captured(self) -> int:
        """How many graphs (input shapes) are held."""
        return len(self._graphs)
