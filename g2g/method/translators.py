"""Trained g2g models as :class:`g2g.translator.Translator` s: the latent bridge and the diffusion baseline."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from g2g import registry
from g2g.bridge.diffusion import GaussianDiffusion
from g2g.method.coupling import encode_mean, object_condition
from g2g.method.guidance import energy_gradient
from g2g.method.object_energy import ContactEnergy
from g2g.method.runs import load_latent_stage
from g2g.objects.sdfgrid import cached_grid_object
from g2g.translator import TranslationQuery, TranslationResult, Translator

if TYPE_CHECKING:
    from g2g.data.config import SynthConfig
    from g2g.method.runs import TrainedParts


class _LatentTranslator(Translator):
    """Shared parts: encode the observation, condition on object tokens and source anchors, decode the target."""

    learns = True

    def __init__(self, parts: TrainedParts, sampler: Any = None, device: Any = "cpu") -> None:
        super().__init__(parts.cfg, parts.src_hand, parts.tgt_hand)
        self.parts = parts
        self.device = torch.device(device)
        self.sampler = sampler
        self.guidance: Any = None
        """(GuidanceConfig, SynthConfig) for physics-guided sampling (issue 30; the bridge only), or None."""
        self._energy: Any = None
        self._graphed: Any = None
        """A :class:`g2g.bridge.graphs.GraphedSampler` once ``use_cuda_graphs()`` is called (the bridge only)."""

    def _check(self, query: TranslationQuery) -> None:
        obs = query.observation
        if obs.hand_points.dim() != 3 or obs.hand_points.shape[-1] != 3:
            raise ValueError(f"hand_points must be (B, N, 3), got {tuple(obs.hand_points.shape)}")
        if not torch.isfinite(obs.hand_points).all() or not torch.isfinite(obs.object_points).all():
            raise ValueError("observation has NaN or infinite points")

    def _condition(self, query: TranslationQuery, k: int) -> tuple[torch.Tensor, Any]:
        obs = query.observation
        pts = obs.hand_points.float().to(self.device)
        anchors = obs.anchors.float().to(self.device).repeat_interleave(k, 0)
        objp = obs.object_points.float().to(self.device)
        if objp.shape[0] == 1 or _same(objp):  # one cloud for every grasp (the surface kind): encode it once
            cond = object_condition(self.parts.encoder, objp[:1], anchors)
        else:  # one cloud per observed grasp (depth views): repeat per sample
            cond = object_condition(self.parts.encoder, objp.repeat_interleave(k, 0), anchors)
        return pts, cond

    def _decode(self, z: torch.Tensor, obj: Any = None) -> torch.Tensor:
        """Target grasps of standardised latents; on ``obj`` with the VAE's object-aware head, when it has one."""
        return self.parts.tgt_vae.decode(self.parts.tgt_std.inverse(z), obj)

    def configure_guidance(self, guidance_cfg: Any, synth_cfg: SynthConfig) -> None:
        """Switch physics-guided sampling on (``guidance_cfg.steps > 0``) with the [data] energy weights."""
        self.guidance = (guidance_cfg, synth_cfg) if guidance_cfg.steps > 0 else None
        self._energy = None

    def _guide(self, obj: Any) -> dict[str, Any]:
        """The sampler's guidance arguments for one object ({} when off or without an object)."""
        if self.guidance is None or obj is None:
            return {}

        gcfg, synth = self.guidance
        if self._energy is None:
            self._energy = ContactEnergy(self.parts.tgt_vae.hand, synth, synth.w_pen, synth.w_dis, gcfg.num_contacts,
                                         gcfg.w_fc)
        grid_obj = cached_grid_object(obj, gcfg.sdf_grid)  # the energy's SDF; the decoder still sees obj itself
        return {"guide": energy_gradient(lambda z: self._decode(z, obj), self._energy, grid_obj),
                "guide_steps": gcfg.steps, "guide_scale": gcfg.scale}


def _same(x: torch.Tensor) -> bool:
    return bool((x == x[:1]).all())


class BridgeTranslator(_LatentTranslator):
    """g2g: z0 = Enc_source(observation), integrate the learned SDE (or ODE) to z1, g = Dec_target(z1)."""

    def use_cuda_graphs(self, on: bool = True) -> None:
        """Sample unguided translations through CUDA graphs of the whole sampler loop (one capture per input
        shape; :mod:`g2g.bridge.graphs`): for a process that translates many observations on a GPU."""
        if on and self.device.type != "cuda":
            raise ValueError(f"use_cuda_graphs: the translator is on {self.device}; CUDA graphs need a CUDA device")
        from g2g.bridge.graphs import GraphedSampler  # the bridge room sits above the models the translator loads

        self._graphed = GraphedSampler(self.parts.nets, self.sampler, self.cfg.bridge.sigma) if on else None

    @torch.no_grad()
    def translate(self, query: TranslationQuery, num_samples: int = 1, generator: torch.Generator | None = None,
                  trajectory: bool = False) -> TranslationResult:
        self._check(query)

        def run() -> tuple[torch.Tensor, torch.Tensor | None]:
            pts, cond = self._condition(query, num_samples)
            z0 = self.parts.src_std(encode_mean(self.parts.src_vae, pts)).repeat_interleave(num_samples, 0)
            guide = self._guide(query.obj)
            if self._graphed is not None and not guide and not trajectory:
                z1 = self._graphed.sample(cond, z0, generator)
                return self._decode(z1, query.obj), None
            v_fn, s_fn = self.parts.nets.drift_fns(cond)
            z1, traj = self.sampler.sample(v_fn, s_fn, z0, self.cfg.bridge.sigma, generator=generator, trajectory=trajectory,
                                           **guide)
            g = self._decode(z1, query.obj)
            gt = None
            if trajectory and traj is not None:
                gt = torch.stack([self._decode(zs) for zs in traj], 1)  # (B*K, S+1, P)
            return g, gt

        (g, gt), seconds = self.timed(run)
        B = len(query)
        P = g.shape[-1]
        return TranslationResult(g=g.reshape(B, num_samples, P).cpu(), seconds=seconds,
                                 trajectory=None if gt is None else gt.reshape(B, num_samples, -1, P).cpu())


class DiffusionTranslator(_LatentTranslator):
    """The diffusion baseline: z1 from noise, conditioned on the object and the source contact anchors."""

    @torch.no_grad()
    def translate(self, query: TranslationQuery, num_samples: int = 1, generator: torch.Generator | None = None,
                  trajectory: bool = False) -> TranslationResult:
        self._check(query)
        diffusion = self.parts.diffusion

        def run() -> tuple[torch.Tensor, torch.Tensor | None]:
            _, cond = self._condition(query, num_samples)
            n = len(query) * num_samples
            nets = self.parts.nets
            z1, traj = diffusion.sample(lambda t, x: nets(t, x, cond), (n, self.cfg.vae.latent_dim), generator,
                                        trajectory=trajectory, device=self.device)
            g = self._decode(z1, query.obj)
            gt = torch.stack([self._decode(zs) for zs in traj], 1) if (trajectory and traj is not None) else None
            return g, gt

        (g, gt), seconds = self.timed(run)
        B, P = len(query), g.shape[-1]
        return TranslationResult(g=g.reshape(B, num_samples, P).cpu(), seconds=seconds,
                                 trajectory=None if gt is None else gt.reshape(B, num_samples, -1, P).cpu())


def load_translator(run_dir: str | Path, device: Any = "cpu", steps: int | None = None,
                    sampler_cfg: Any = None) -> Translator:
    """The translator of a trained bridge or diffusion folder (EMA weights); ``steps`` overrides the sampler's."""
    return translator_from_parts(load_latent_stage(run_dir, device), device, steps=steps, sampler_cfg=sampler_cfg)


def translator_from_parts(parts: TrainedParts, device: Any = "cpu", steps: int | None = None,
                          sampler_cfg: Any = None) -> Translator:
    """A translator from loaded parts (:func:`g2g.method.runs.load_latent_stage` or a pretrained package)."""
    cfg = parts.cfg
    if parts.stage == "bridge":
        scfg = sampler_cfg or cfg.bridge.sampler
        if steps is not None:
            scfg = dataclasses.replace(scfg, steps=int(steps))
        return BridgeTranslator(parts, registry.build("sampler", scfg), device)

    dcfg = cfg.diffusion if steps is None else dataclasses.replace(cfg.diffusion, steps=int(steps))
    parts.diffusion = GaussianDiffusion(dcfg)
    return DiffusionTranslator(parts, None, device)
