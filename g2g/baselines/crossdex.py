"""The CrossDex baseline: a small MLP from source keypoints to the target grasp, trained on a teacher baseline.

As in CrossDex (Yuan et al.), the network imitates retargeting: its labels are dex-retargeting's
outputs on source grasps (when the package is absent, the `teacher` falls back to the naive copy, and
``teacher_used`` says so). Input: the source hand's 21 MANO keypoints in its canonical palm frame
(63 numbers); output: the target palm pose relative to the source palm (translation + 6-D rotation)
and the target joints, squashed into their limits by a sigmoid. Translation is one forward pass.

``fit(data, run_dir)`` labels ``train_grasps`` source grasps of the dataset's train split (or, with no
dataset, random source joints), trains, and saves the network to ``run_dir``; a later fit with the same
settings loads it instead.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from g2g.atomic import atomic_path
from g2g.baselines.common import palm_frame_keypoints, repeat_samples, require_source_g
from g2g.baselines.dex_retargeting import available
from g2g.config import ComponentConfig, make_component_config
from g2g.geometry import matrix_to_rot6d, pose_from_g, rot6d_to_matrix
from g2g.registry import build, register
from g2g.translator import TranslationQuery, TranslationResult, Translator

log = logging.getLogger(__name__)


@dataclass
class CrossDexConfig(ComponentConfig):
    """Options of the CrossDex-style keypoints -> target-grasp network."""

    teacher: Literal["dex_retargeting", "naive", "rfp"] = "dex_retargeting"
    """Baseline whose outputs are the labels; 'dex_retargeting' falls back to 'naive' when the package is absent."""

    hidden: list[int] = field(default_factory=lambda: [256, 256])
    """Hidden layer widths of the MLP."""

    train_grasps: int = 2048
    """Source grasps labelled by the teacher for training (drawn from the dataset's train split)."""

    heldout_fraction: float = 0.1
    """Fraction of the labelled grasps kept out of training to report the imitation error."""

    steps: int = 3000
    """Adam steps."""

    batch_size: int = 256
    """Grasps per step."""

    lr: float = 1e-3
    """Adam learning rate (cosine-decayed to 0)."""

    seed: int = 0
    """Seed of the grasp subset, the network initialisation and the minibatches."""

    device: str = "cpu"
    """Torch device of the network."""


class KeypointMLP(nn.Module):
    """(B, 63) normalised keypoints -> (B, 9 + dof) raw outputs."""

    def __init__(self, out_dim: int, hidden: list[int]) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = 63
        for h in hidden:
            layers += [nn.Linear(width, h), nn.SiLU()]
            width = h
        layers.append(nn.Linear(width, out_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


@register("baseline", "crossdex", config=CrossDexConfig)
class CrossDexTranslator(Translator):
    """CrossDex-style MLP: source palm-frame keypoints -> target palm pose and joints, one forward pass."""

    learns = True

    def __init__(self, cfg: CrossDexConfig, source_hand: Any, target_hand: Any, **kwargs: Any) -> None:
        super().__init__(cfg, source_hand, target_hand)
        self.device = torch.device(cfg.device)
        self.net = KeypointMLP(9 + target_hand.dof, list(cfg.hidden)).to(self.device)
        self.norm: dict[str, torch.Tensor] = {}
        self.teacher_used = ""
        """The teacher that labelled the training grasps ('' before fit)."""
        self.heldout: dict[str, float] = {}
        """Imitation errors on the held-out labelled grasps (filled by fit)."""

    # ------------------------------------------------------------------ data

    def make_teacher(self) -> Translator:
        """The labelling baseline; dex_retargeting falls back to naive (stated) when the package is absent."""
        name = self.cfg.teacher
        if name == "dex_retargeting":
            why = available()
            if why:
                log.warning("crossdex: teacher 'dex_retargeting' unavailable (%s); labels come from 'naive'", why)
                name = "naive"
        self.teacher_used = name
        return build("baseline", make_component_config("baseline", name), source_hand=self.source_hand, target_hand=self.target_hand)

    def source_grasps(self, data: Any) -> torch.Tensor:
        """(N, 9 + source dof) grasps to label: the dataset's usable train grasps, else random joints."""
        gen = np.random.default_rng(self.cfg.seed)
        src = self.source_hand
        if data is not None:
            if data.source_hand != src.name:
                raise ValueError(f"crossdex: dataset source hand {data.source_hand!r} is not {src.name!r}")
            rows = [data.records[(src.name, oid)].g[data.usable[(src.name, oid)]] for oid in data.object_ids]
            g = np.concatenate(rows, 0) if rows else np.zeros((0, src.param_dim))
            if len(g) == 0:
                raise ValueError("crossdex: the dataset has no usable source grasps to train on")
            g = g[gen.permutation(len(g))[: self.cfg.train_grasps]]
            return torch.as_tensor(g).to(device=src.device, dtype=src.dtype)
        t = torch.Generator().manual_seed(self.cfg.seed)
        return src.canonical_g(src.random_joints(self.cfg.train_grasps, t))

    def inputs(self, source_g: torch.Tensor) -> torch.Tensor:
        """(B, 63) source keypoints in the source palm frame (un-normalised)."""
        with torch.no_grad():
            return palm_frame_keypoints(self.source_hand, source_g).reshape(len(source_g), -1).to(self.device, torch.float32)

    def targets(self, source_g: torch.Tensor, target_g: torch.Tensor) -> torch.Tensor:
        """(B, 9 + dof): target palm pose in the source palm frame (t, r6) and joints mapped to (0, 1) of their range."""
        T_rel = torch.linalg.inv(pose_from_g(source_g[:, :9])) @ pose_from_g(target_g[:, :9].to(source_g))
        lo, hi = self.target_hand.joint_limits[:, 0], self.target_hand.joint_limits[:, 1]
        u = ((target_g[:, 9:] - lo) / (hi - lo)).clamp(1e-3, 1 - 1e-3)
        return torch.cat([T_rel[:, :3, 3], matrix_to_rot6d(T_rel[:, :3, :3]), torch.logit(u.to(T_rel))], -1).to(self.device, torch.float32)

    # ------------------------------------------------------------------ model

    def predict(self, source_g: torch.Tensor) -> torch.Tensor:
        """(B, 9 + source dof) -> (B, 9 + target dof): one forward pass, joints within limits."""
        tgt = self.target_hand
        if not self.norm:
            raise RuntimeError("crossdex: call fit() before translate()")
        x = (self.inputs(source_g) - self.norm["x_mean"]) / self.norm["x_std"]
        with torch.no_grad():
            y = self.net(x) * self.norm["y_std"] + self.norm["y_mean"]
        y = y.to(device=tgt.device, dtype=tgt.dtype)
        T_rel = torch.eye(4, dtype=tgt.dtype, device=tgt.device).repeat(len(y), 1, 1)
        T_rel[:, :3, :3] = rot6d_to_matrix(y[:, 3:9])
        T_rel[:, :3, 3] = y[:, :3]
        T = pose_from_g(source_g[:, :9].to(y)) @ T_rel
        lo, hi = tgt.joint_limits[:, 0], tgt.joint_limits[:, 1]
        q = lo + torch.sigmoid(y[:, 9:]) * (hi - lo)
        return torch.cat([T[:, :3, 3], matrix_to_rot6d(T[:, :3, :3]), q], -1)

    def settings_key(self) -> str:
        """Digest of what determines the trained network (hands, teacher, sizes)."""
        d = {k: v for k, v in asdict(self.cfg).items() if k != "device"}
        d.update(source=self.source_hand.name, target=self.target_hand.name)
        return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]

    def checkpoint_path(self, run_dir: str | Path) -> Path:
        return Path(run_dir) / f"crossdex-{self.source_hand.name}-{self.target_hand.name}-{self.settings_key()}.pt"

    def fit(self, data: Any = None, run_dir: str | Path | None = None) -> None:
        """Label source grasps with the teacher, train the MLP, save it to ``run_dir`` (or load it from there)."""
        path = self.checkpoint_path(run_dir) if run_dir is not None else None
        if path is not None and path.is_file():
            state = torch.load(path, map_location=self.device, weights_only=True)
            self.net.load_state_dict(state["net"])
            self.norm = {k: v.to(self.device) for k, v in state["norm"].items()}
            self.teacher_used = state["teacher"]
            self.heldout = dict(state.get("heldout", {}))
            return
        source_g = self.source_grasps(data)
        teacher = self.make_teacher()
        query = TranslationQuery(object_id="", obj=None, observation=None, source_g=source_g)
        target_g = teacher.translate(query, num_samples=1, generator=torch.Generator().manual_seed(self.cfg.seed)).g[:, 0]
        self.train_on(source_g, target_g)
        if path is not None:
            with atomic_path(path) as tmp:
                torch.save({"net": self.net.state_dict(), "norm": self.norm, "teacher": self.teacher_used,
                            "heldout": self.heldout, "settings": self.settings_key()}, tmp)

    def train_on(self, source_g: torch.Tensor, target_g: torch.Tensor) -> None:
        """Train on (source, teacher target) pairs; fills ``heldout`` with the held-out imitation errors."""
        cfg = self.cfg
        n = len(source_g)
        gen = torch.Generator().manual_seed(cfg.seed)
        perm = torch.randperm(n, generator=gen)
        n_held = int(round(n * cfg.heldout_fraction)) if n > 1 else 0
        held, train = perm[:n_held], perm[n_held:]
        x, y = self.inputs(source_g), self.targets(source_g, target_g)
        xt, yt = x[train], y[train]
        self.norm = {"x_mean": xt.mean(0), "x_std": xt.std(0).clamp_min(1e-4),
                     "y_mean": yt.mean(0), "y_std": yt.std(0).clamp_min(1e-3)}
        xn = (xt - self.norm["x_mean"]) / self.norm["x_std"]
        yn = (yt - self.norm["y_mean"]) / self.norm["y_std"]
        torch.manual_seed(cfg.seed)
        for m in self.net.modules():
            if isinstance(m, nn.Linear):
                m.reset_parameters()
        opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, cfg.steps))
        self.net.train()
        for _ in range(cfg.steps):
            idx = torch.randint(len(xn), (min(cfg.batch_size, len(xn)),), generator=gen)
            loss = ((self.net(xn[idx]) - yn[idx]) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
        self.net.eval()
        self.heldout = self.imitation_error(source_g[held], target_g[held]) if n_held else {}

    def imitation_error(self, source_g: torch.Tensor, target_g: torch.Tensor) -> dict[str, float]:
        """Mean |joint| error (rad), palm translation error (m) and keypoint error (m) against the teacher."""
        pred = self.predict(source_g)
        tgt = self.target_hand
        target_g = target_g.to(pred)
        with torch.no_grad():
            kp = (tgt.keypoints(pred) - tgt.keypoints(target_g)).norm(dim=-1).mean()
        return {"joint_abs": float((pred[:, 9:] - target_g[:, 9:]).abs().mean()),
                "palm_translation": float((pred[:, :3] - target_g[:, :3]).norm(dim=-1).mean()),
                "keypoint": float(kp), "count": float(len(source_g))}

    def translate(self, query: TranslationQuery, num_samples: int = 1,
                  generator: torch.Generator | None = None, trajectory: bool = False) -> TranslationResult:
        source_g = require_source_g(query, self.source_hand, "crossdex")
        g, seconds = self.timed(self.predict, source_g)
        return TranslationResult(g=repeat_samples(g, num_samples), seconds=seconds, extras={"teacher": self.teacher_used})
