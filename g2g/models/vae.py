"""Per-hand VAE (stage 1): hand point cloud -> latent z -> grasp g = [t, r6, q].

Encoder: a registered point-cloud backbone (``pvcnn`` at paper size, ``pointnet`` for Table 6)
over the hand's points (metres, object frame, multiplied by ``input_scale``), then an MLP
``[out_dim, *encoder_hidden] -> (mu, logvar)`` of width ``latent_dim``. Decoder: an MLP
``[latent_dim, *decoder_hidden] -> 9 + dof`` in *normalised* units: ``g = raw * g_std + g_mean``
(buffers, saved with the model; pass the training set's :func:`g_statistics`).

Loss (paper eq. 3, per batch mean)::

    param_loss * mean_i (raw_i - (g_i - g_mean_i) / g_std_i)^2              (normalised units, mean over the 9+dof entries)
  + alpha * mesh_loss * mean_v |mesh_scale * (FK(g_hat)_v - FK(g)_v)|^2     (FK = hand.mesh_vertices; metres * mesh_scale)
  + beta * KL(q(z|o) || N(0, I))                                            (summed over latent dims)

``g_hat`` in the mesh term is the de-normalised decoder output *before* clamping the joints (FK
orthonormalises r6 itself), so joints outside their limits still get a gradient; :meth:`HandVAE.decode`
returns the usable grasp: r6 made orthonormal (Gram-Schmidt) and joints clamped to the limits.

Beyond the paper (issue 30, each off by default): ``latent_from = 'params'`` adds a deterministic encoder over
the exact (normalised) grasp parameters whose output is the latent the decoder is trained from (same parameter and
mesh losses; its KL becomes the mean term beta/2 |z|^2), and the point-cloud encoder's mean is distilled into it
(``distill_weight`` x mean squared distance, the parameter latent held fixed); ``object_head`` adds a learned head
after the decoder that sees the object (:mod:`g2g.models.object_head`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import torch
from torch import nn

from g2g.models.object_head import ObjectHead
from g2g.relevance import relevant
from g2g.config import check_ranges, component
from g2g.geometry import matrix_to_rot6d, rot6d_to_matrix
from g2g.registry import build

if TYPE_CHECKING:
    from g2g.hands.model import HandModel


@dataclass
class VAEConfig:
    """Per-hand grasp VAE (stage 1); defaults are the paper's sizes and loss weights."""

    encoder: Any = component("point_encoder", "pvcnn")
    """Hand point-cloud encoder (kind point_encoder): "pvcnn" (paper) or "pointnet" (Table 6 ablation)."""

    latent_dim: int = 768
    """Width of the latent z (the bridge's hand token)."""

    encoder_hidden: list[int] = field(default_factory=lambda: [2048, 1024])
    """Hidden layers of the MLP from the pooled point feature to (mu, logvar)."""

    decoder_hidden: list[int] = field(default_factory=lambda: [2048, 1024, 256])
    """Hidden layers of the MLP from z to the 9 + dof grasp parameters."""

    alpha: float = 0.6
    """Weight of the FK mesh-vertex loss."""

    beta: float = 1e-5
    """Weight of the KL term."""

    param_loss: bool = True
    """Use the grasp-parameter loss (false: Table 6 'w/o param loss')."""

    mesh_loss: bool = True
    """Use the FK mesh-vertex loss (false: Table 6 'w/o mesh loss')."""

    input_scale: float = 5.0
    """Hand points (metres) are multiplied by this before the encoder (hands lie within ~0.3 m of the object)."""

    mesh_scale: float = 10.0
    """Vertex coordinates are multiplied by this in the mesh loss (metres -> decimetres), to weigh it beside the normalised parameter loss."""

    activation: Literal["leaky_relu", "relu", "silu"] = "leaky_relu"
    """Activation of the latent MLPs."""

    logvar_range: tuple[float, float] = (-30.0, 20.0)
    """logvar is clamped into this range (keeps exp(logvar) finite)."""

    latent_from: Literal["points", "params"] = relevant("points", neutral="points")
    """Where a grasp's latent comes from (issue 30, beyond the paper): 'points' = the point-cloud encoder (the
    paper); 'params' = an autoencoder over the exact grasp parameters g (same decoder, same losses) gives the
    latent, and the point-cloud encoder is distilled into it (so the hand can still be a source)."""

    distill_weight: float = relevant(1.0, irrelevant_when={"latent_from": "points"})
    """With latent_from = 'params': weight of the distillation loss, the mean squared distance of the point-cloud
    encoder's mean to the parameter encoder's (held fixed) mean."""

    object_head: bool = relevant(False, neutral=False)
    """A small learned head after the decoder that sees the object (the SDF and normals at the hand's contact
    candidates) and corrects the decoded grasp, trained on the synthesis' penetration and contact-distance energies
    (issue 30, beyond the paper; off: the decoder's grasp as it is)."""

    object_head_hidden: list[int] = relevant(default_factory=lambda: [256, 256], irrelevant_when={"object_head": False})
    """Hidden layers of the object-aware head."""

    object_head_batch: int = relevant(32, irrelevant_when={"object_head": False})
    """Grasps of one training object per step for the object-aware head."""

    object_head_pen: float = relevant(100.0, irrelevant_when={"object_head": False})
    """Weight of the penetration energy (m, summed over points; the synthesis' w_pen) in the head's loss."""

    object_head_dis: float = relevant(10.0, irrelevant_when={"object_head": False})
    """Weight of the contact-distance energy (m, summed over the grasp's nearest contact candidates) in the head's loss."""

    object_head_contacts: int = relevant(4, irrelevant_when={"object_head": False})
    """Contact candidates per grasp pulled onto the surface by the contact-distance energy: those nearest it."""

    def __post_init__(self) -> None:
        check_ranges(self, distill_weight=">=0", object_head_batch=">=1", object_head_pen=">=0",
                     object_head_dis=">=0", object_head_contacts=">=1")


_ACTIVATIONS: dict[str, type[nn.Module]] = {"leaky_relu": nn.LeakyReLU, "relu": nn.ReLU, "silu": nn.SiLU}


def _mlp(dims: list[int], activation: type[nn.Module]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


def g_statistics(g: torch.Tensor, min_std: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-entry mean and std (clamped to ``min_std``) of training grasps (N, 9 + dof): HandVAE's normalisation."""
    g = torch.as_tensor(g, dtype=torch.float32).reshape(-1, g.shape[-1])
    return g.mean(dim=0), g.std(dim=0, unbiased=False).clamp_min(min_std)


class HandVAE(nn.Module):
    """VAE of one hand's grasps: encode(points) -> (mu, logvar), decode(z) -> g, loss(points, g).

    ``hand`` is copied (float32, its own buffers) into the module, so it moves with ``.to()``/DDP and
    is not saved in the state dict. ``g_mean``/``g_std`` (9 + dof,) normalise g (None: 0 and 1).
    """

    def __init__(self, cfg: VAEConfig, hand: "HandModel", g_mean: torch.Tensor | None = None,
                 g_std: torch.Tensor | None = None) -> None:
        super().__init__()
        if not (cfg.param_loss or cfg.mesh_loss):
            raise ValueError("VAEConfig: param_loss and mesh_loss are both off; the VAE would learn nothing")
        self.cfg = cfg
        self.hand = hand.cpu_copy(torch.float32)
        self.param_dim: int = hand.param_dim
        """9 + dof of the hand."""
        self.latent_dim: int = cfg.latent_dim
        """Width of z."""
        try:
            self.encoder = build("point_encoder", cfg.encoder)
        except TypeError as err:
            raise ValueError(f"vae.encoder {cfg.encoder.name!r} is not a point-cloud encoder (pvcnn, pointnet): {err}") from None
        if not hasattr(self.encoder, "out_dim"):
            raise ValueError(f"vae.encoder {cfg.encoder.name!r} is not a point-cloud encoder (no out_dim)")
        act = _ACTIVATIONS[cfg.activation]
        self.to_latent = _mlp([self.encoder.out_dim, *cfg.encoder_hidden, 2 * cfg.latent_dim], act)
        self.decoder = _mlp([cfg.latent_dim, *cfg.decoder_hidden, self.param_dim], act)
        mean = torch.zeros(self.param_dim) if g_mean is None else torch.as_tensor(g_mean, dtype=torch.float32).reshape(-1)
        std = torch.ones(self.param_dim) if g_std is None else torch.as_tensor(g_std, dtype=torch.float32).reshape(-1)
        if mean.shape != (self.param_dim,) or std.shape != (self.param_dim,):
            raise ValueError(f"g_mean and g_std need {self.param_dim} entries (9 + dof of {hand.name!r})")
        if not (std > 0).all():
            raise ValueError("g_std must be positive")
        self.register_buffer("g_mean", mean.clone())
        self.register_buffer("g_std", std.clone())
        # beyond the paper (issue 30); built after the paper's modules, so those initialise as before
        self.param_encoder = _mlp([self.param_dim, *cfg.encoder_hidden, cfg.latent_dim], act) \
            if cfg.latent_from == "params" else None
        if cfg.object_head:
            self.object_head = ObjectHead(self.param_dim, hand.num_contact_candidates, cfg.object_head_hidden, act)
        else:
            self.object_head = None

    @property
    def encodes_params(self) -> bool:
        """Whether the latent of a known grasp comes from its parameters (latent_from = 'params')."""
        return self.param_encoder is not None

    # ------------------------------------------------------------------ normalisation

    def normalise(self, g: torch.Tensor) -> torch.Tensor:
        """g (..., 9 + dof) -> normalised units (what the decoder outputs)."""
        return (g - self.g_mean) / self.g_std

    def denormalise(self, raw: torch.Tensor) -> torch.Tensor:
        """Decoder output in normalised units -> g (no orthonormalisation, no clamping)."""
        return raw * self.g_std + self.g_mean

    # ------------------------------------------------------------------ encode / decode

    def encode(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Hand points (B, N, 3), metres -> (mu, logvar), each (B, latent_dim)."""
        h = self.encoder(points * self.cfg.input_scale)
        mu, logvar = self.to_latent(h).chunk(2, dim=-1)
        lo, hi = self.cfg.logvar_range
        return mu, logvar.clamp(lo, hi)

    def encode_params(self, g: torch.Tensor) -> torch.Tensor:
        """Grasps g (B, 9 + dof) -> their latents (B, latent_dim) by the parameter autoencoder (latent_from =
        'params'). It is deterministic: a precise latent is the point, so nothing is sampled around it."""
        if self.param_encoder is None:
            raise ValueError("encode_params needs vae.latent_from = 'params'")
        return self.param_encoder(self.normalise(g.to(self.g_mean)))

    @staticmethod
    def reparameterise(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
        """z = mu + exp(logvar / 2) * eps."""
        return mu + torch.exp(0.5 * logvar) * torch.randn_like(mu)

    def decode_raw(self, z: torch.Tensor) -> torch.Tensor:
        """z (B, latent_dim) -> (B, 9 + dof) in normalised units (for the loss)."""
        return self.decoder(z)

    def decode(self, z: torch.Tensor, obj: Any = None) -> torch.Tensor:
        """z (B, latent_dim) -> usable g (B, 9 + dof): r6 orthonormal (Gram-Schmidt), joints within limits.

        With an object-aware head (vae.object_head) and the object given, the head corrects the decoded grasp
        on that object first."""
        g = self.denormalise(self.decode_raw(z))
        if obj is not None and self.object_head is not None:
            g = self.object_head(self, obj, self.usable(g))
        return self.usable(g)

    def usable(self, g: torch.Tensor) -> torch.Tensor:
        """g with r6 made orthonormal (Gram-Schmidt) and the joints clamped to the limits."""
        r6 = matrix_to_rot6d(rot6d_to_matrix(g[..., 3:9]))
        lim = self.hand.joint_limits.to(g.dtype)
        q = torch.clamp(g[..., 9:], lim[:, 0], lim[:, 1])
        return torch.cat([g[..., :3], r6, q], dim=-1)

    def reconstruct(self, points: torch.Tensor) -> torch.Tensor:
        """decode(mu): the deterministic reconstruction of the grasps seen in points (B, N, 3)."""
        return self.decode(self.encode(points)[0])

    # ------------------------------------------------------------------ loss

    def loss(self, points: torch.Tensor, g: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """(loss, metrics) for hand points (B, N, 3) of grasps g (B, 9 + dof).

        Training mode samples z (reparameterised); eval mode decodes mu. Metrics (detached 0-d tensors):
        loss, param (normalised mean-squared error), kl, and when FK runs (mesh_loss on, or eval mode)
        mesh (the scaled mean squared vertex distance) and vertex_error_m (mean vertex distance, metres).
        """
        cfg = self.cfg
        g = g.to(self.g_mean)
        mu, logvar = self.encode(points)
        distill = None
        if self.param_encoder is not None:  # the parameter autoencoder; the point encoder learns its latent
            z = self.encode_params(g)
            distill = (mu - z.detach()).square().mean()
            kl = 0.5 * z.square().sum(dim=-1).mean()  # the KL's mean term: keeps the latents' scale
        else:
            z = self.reparameterise(mu, logvar) if self.training else mu
            kl = 0.5 * (mu.square() + logvar.exp() - 1.0 - logvar).sum(dim=-1).mean()
        raw = self.decode_raw(z)
        param = (raw - self.normalise(g)).square().mean(dim=-1).mean()
        loss = cfg.beta * kl
        if cfg.param_loss:
            loss = loss + param
        metrics: dict[str, torch.Tensor] = {"param": param.detach(), "kl": kl.detach()}
        if distill is not None:
            loss = loss + cfg.distill_weight * distill
            metrics["latent_mse"] = distill.detach()
        if cfg.mesh_loss or not self.training:
            with torch.set_grad_enabled(cfg.mesh_loss and torch.is_grad_enabled()):
                v_hat = self.hand.mesh_vertices(self.denormalise(raw))
            with torch.no_grad():
                v = self.hand.mesh_vertices(g)
            diff = v_hat - v
            mesh = (cfg.mesh_scale * diff).square().sum(dim=-1).mean()
            if cfg.mesh_loss:
                loss = loss + cfg.alpha * mesh
            metrics["mesh"] = mesh.detach()
            metrics["vertex_error_m"] = diff.detach().norm(dim=-1).mean()
        metrics["loss"] = loss.detach()
        return loss, metrics
