"""The Dex-Retargeting baseline: the dex-retargeting package (PyPI 0.5.0) run the way its users run it offline.

Position retargeting with a free base (``add_dummy_free_joint``): nlopt's SLSQP moves the target's
6-D dummy base joints and its finger joints so that target links land on the source hand's keypoints
(Huber loss), warm-started per grasp with the target's root link placed where the naive palm copy
puts it (``SeqRetargeting.warm_start``). Each grasp is retargeted from a fresh reset, so grasps are
independent of their order.

The package's YAML config is generated per target hand from its spec (:func:`write_retargeting_config`):
a kinematics-only copy of the target URDF gains one fixed link per spec keypoint (spec keypoints carry
link offsets, the package targets link origins), and ``target_link_human_indices`` are the MANO
indices of those keypoints. A newly registered hand therefore gets a config too. The source may be
any hand: its 21 MANO-order spec keypoints stand in for the human hand's.

The package is an optional extra (``pip install 'g2g[baselines]'``: dex_retargeting, pin, nlopt and
six, which dex-retargeting uses without declaring it).
"""

from __future__ import annotations

import hashlib
import tempfile
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.atomic import atomic_write_text
from g2g.baselines.common import TIP_AND_MIDDLE_KEYPOINTS, BaselineError, repeat_samples, require_source_g, unique_keypoints
from g2g.baselines.naive import NaiveConfig, NaiveTranslator
from g2g.config import ComponentConfig
from g2g.geometry import matrix_to_quat_wxyz
from g2g.registry import register
from g2g.runtime import cache_dir
from g2g.translator import TranslationQuery, TranslationResult, Translator

INSTALL_HINT = "pip install 'g2g[baselines]' (dex_retargeting==0.5.0, pin, nlopt, six)"


def available() -> str:
    """'' when dex-retargeting and its dependencies import, else why not (one line)."""
    try:
        import dex_retargeting  # noqa: F401
        import nlopt  # noqa: F401
        import pinocchio  # noqa: F401
        import six  # noqa: F401
        from dex_retargeting.retargeting_config import RetargetingConfig  # noqa: F401
    except Exception as err:  # ImportError, or a broken binary wheel
        return f"dex-retargeting is not usable ({type(err).__name__}: {err}); install it with {INSTALL_HINT}"
    return ""


@dataclass
class DexRetargetingConfig(ComponentConfig):
    """Options of the dex-retargeting baseline (position retargeting, free base, warm start)."""

    keypoints: list[int] = field(default_factory=lambda: list(TIP_AND_MIDDLE_KEYPOINTS))
    """MANO keypoint indices retargeted (default: fingertips and middle joints, as the package's offline
    configs); keypoints a hand repeats (Allegro's little finger) are dropped."""

    scale: float = 1.0
    """Source keypoints are scaled by this about the source wrist before retargeting (1 = as is)."""

    huber_delta: float = 0.02
    """Huber loss threshold (m) of the position objective (the package default)."""

    normal_delta: float = 4e-3
    """Weight of the pull toward the warm-start joints (the package's `normal_delta`)."""

    warm_start: bool = True
    """Place the target's root where the naive palm copy puts it before optimising (else start at the origin)."""

    config_dir: str = ""
    """Where the generated URDF and YAML go; empty: `<g2g cache>/dex_retargeting`."""


def keypoint_link_name(index: int, name: str) -> str:
    """Name of the fixed link added at keypoint ``index``."""
    return f"g2g_kp{index:02d}_{name}"


def retargeting_urdf_text(hand: Any, indices: list[int]) -> str:
    """The hand's URDF, kinematics only (no geometry), with a fixed link at each keypoint in ``indices``."""
    root = ET.parse(hand.urdf_path).getroot()
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    for i in indices:
        kp = hand.spec.keypoints[i]
        name = keypoint_link_name(i, kp.name)
        link = ET.SubElement(root, "link", name=name)
        inertial = ET.SubElement(link, "inertial")
        ET.SubElement(inertial, "mass", value="0.001")
        ET.SubElement(inertial, "inertia", ixx="1e-9", ixy="0", ixz="0", iyy="1e-9", iyz="0", izz="1e-9")
        joint = ET.SubElement(root, "joint", name=f"{name}_joint", type="fixed")
        ET.SubElement(joint, "parent", link=kp.link)
        ET.SubElement(joint, "child", link=name)
        ET.SubElement(joint, "origin", xyz=" ".join(repr(float(v)) for v in kp.offset), rpy="0 0 0")
    return ET.tostring(root, encoding="unicode")


def retargeting_config_dict(hand: Any, urdf_path: Path, indices: list[int], cfg: DexRetargetingConfig) -> dict[str, Any]:
    """The package's ``retargeting:`` table for position retargeting of ``hand`` with a free base."""
    return {
        "type": "position",
        "urdf_path": str(urdf_path),
        "add_dummy_free_joint": True,
        "target_joint_names": None,
        "target_link_names": [keypoint_link_name(i, hand.spec.keypoints[i].name) for i in indices],
        "target_link_human_indices": list(indices),
        "huber_delta": float(cfg.huber_delta),
        "normal_delta": float(cfg.normal_delta),
        "low_pass_alpha": 1.0,  # offline: every grasp on its own, no temporal filter
    }


def write_retargeting_config(hand: Any, cfg: DexRetargetingConfig | None = None) -> Path:
    """Write (once, atomically) the URDF and YAML config for retargeting onto ``hand``; the YAML's path."""
    import yaml

    cfg = cfg or DexRetargetingConfig()
    bad = [i for i in cfg.keypoints if not 0 <= int(i) < 21]
    if bad or not cfg.keypoints:
        raise BaselineError(f"[baseline] keypoints: expected MANO indices 0..20, got {list(cfg.keypoints)}")
    indices = unique_keypoints(hand, tuple(int(i) for i in cfg.keypoints))
    urdf_text = retargeting_urdf_text(hand, indices)
    base = Path(cfg.config_dir).expanduser() if cfg.config_dir else cache_dir() / "dex_retargeting"
    digest = hashlib.sha1((urdf_text + repr(retargeting_config_dict(hand, Path(), indices, cfg))).encode()).hexdigest()[:12]
    folder = base / f"{hand.name}-{digest}"
    urdf_path = folder / f"{hand.name}.urdf"
    yaml_path = folder / f"{hand.name}.yml"
    if not urdf_path.is_file():
        atomic_write_text(urdf_path, urdf_text)
    if not yaml_path.is_file():
        table = retargeting_config_dict(hand, urdf_path, indices, cfg)
        header = f"# dex-retargeting config for g2g hand {hand.name!r}, generated from {hand.spec.path}\n"
        atomic_write_text(yaml_path, header + yaml.safe_dump({"retargeting": table}, sort_keys=False))
    return yaml_path


def _build_without_leaving_files(config: Any) -> Any:
    """``RetargetingConfig.build`` writes its URDF into a fresh ``tempfile.mkdtemp`` folder and never removes it (one
    folder a baseline, left in /tmp by every sweep and test run); pinocchio has parsed the file when build returns."""
    with tempfile.TemporaryDirectory(prefix="g2g_dex_retargeting_") as folder:
        before, tempfile.tempdir = tempfile.tempdir, folder
        try:
            return config.build()
        finally:
            tempfile.tempdir = before


@register("baseline", "dex_retargeting", config=DexRetargetingConfig)
class DexRetargetingTranslator(Translator):
    """dex-retargeting 0.5.0 position retargeting of the source keypoints, free base, warm-started."""

    def __init__(self, cfg: DexRetargetingConfig, source_hand: Any, target_hand: Any, **kwargs: Any) -> None:
        super().__init__(cfg, source_hand, target_hand)
        why = available()
        if why:
            raise BaselineError(f"baseline 'dex_retargeting': {why}")
        from dex_retargeting.retargeting_config import RetargetingConfig

        self.config_path = write_retargeting_config(target_hand, cfg)
        self.retargeting = _build_without_leaving_files(RetargetingConfig.load_from_file(self.config_path))
        self.indices = list(self.retargeting.optimizer.target_link_human_indices.reshape(-1).astype(int))
        robot = self.retargeting.optimizer.robot
        self.robot = robot
        names = robot.dof_joint_names
        missing = [j for j in target_hand.joint_names if j not in names]
        if missing:
            raise BaselineError(f"baseline 'dex_retargeting': joints {missing} of {target_hand.name!r} are not in the generated model")
        self._joint_index = np.array([names.index(j) for j in target_hand.joint_names])
        self._root_frame = robot.get_link_index(target_hand.root_link)

        self._naive = NaiveTranslator(NaiveConfig(name="naive"), source_hand, target_hand)

    def source_keypoints(self, source_g: torch.Tensor) -> np.ndarray:
        """(B, n, 3) float64 source keypoints the target links are pulled to (scaled about the wrist)."""
        kp = self.source_hand.keypoints(source_g)
        kp = kp[:, :1] + float(self.cfg.scale) * (kp - kp[:, :1])
        return kp[:, self.indices].detach().cpu().double().numpy()

    def retarget_one(self, ref: np.ndarray, warm_root: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Retarget one grasp: (root pose (4, 4), joints (dof,) in target joint order)."""
        seq = self.retargeting
        seq.reset()
        with warnings.catch_warnings():  # pinocchio 3+ deprecates Frame.previousFrame, read by the package
            warnings.simplefilter("ignore", DeprecationWarning)
            if warm_root is not None:
                R = torch.as_tensor(warm_root[:3, :3])
                seq.warm_start(warm_root[:3, 3], matrix_to_quat_wxyz(R).numpy())
            qpos = seq.retarget(ref)
        self.robot.compute_forward_kinematics(qpos)
        T_root = np.asarray(self.robot.get_link_pose(self._root_frame), dtype=np.float64)
        return T_root, np.asarray(qpos, dtype=np.float64)[self._joint_index]

    def retarget(self, source_g: torch.Tensor) -> tuple[torch.Tensor, np.ndarray]:
        """(B, 9 + source dof) -> (B, 9 + target dof) grasps within limits, and (B,) mean keypoint errors (m)."""
        tgt = self.target_hand
        refs = self.source_keypoints(source_g)
        warm = tgt.root_pose(self._naive.map_grasps(source_g)).detach().cpu().double().numpy() if self.cfg.warm_start else None
        roots, joints = [], []
        for b in range(len(refs)):
            T, q = self.retarget_one(refs[b], None if warm is None else warm[b])
            roots.append(T)
            joints.append(q)
        g = tgt.g_from_root_pose(torch.as_tensor(np.stack(roots)), torch.as_tensor(np.stack(joints)))
        g = tgt.clamp(g)
        err = (tgt.keypoints(g)[:, self.indices] - torch.as_tensor(refs).to(g)).norm(dim=-1).mean(-1)
        return g, err.detach().cpu().numpy()

    def translate(self, query: TranslationQuery, num_samples: int = 1,
                  generator: torch.Generator | None = None, trajectory: bool = False) -> TranslationResult:
        source_g = require_source_g(query, self.source_hand, "dex_retargeting")
        (g, err), seconds = self.timed(self.retarget, source_g)
        return TranslationResult(g=repeat_samples(g, num_samples), seconds=seconds,
                                 extras={"keypoint_error": torch.as_tensor(err)})
