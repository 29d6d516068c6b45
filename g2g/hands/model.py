"""HandModel: a URDF plus its hand spec, with batched differentiable kinematics (torch).

Grasp parameters are ``g = [t (3), r6 (6), q (dof)]``: ``(t, R)`` is the pose of the
hand's canonical palm frame in the object frame, ``q`` the joints in
:attr:`HandModel.joint_names` order. Every method takes ``g`` with any leading
batch shape ``(..., 9 + dof)`` and returns tensors with the same leading shape;
all of them are differentiable with respect to ``g``.

Forward kinematics is pytorch-kinematics' (``build_chain_from_urdf``); the root
link's pose comes from the palm frame: ``root_pose(g) = pose_from_g(g) @
inv(T_root_palm)``, where ``T_root_palm`` is the (joint-independent) canonical palm
frame in the root link's frame.

``HandModel`` is a ``torch.nn.Module`` without parameters: its fixed tensors (local
surface samples, mesh vertices, joint limits, ...) are non-persistent buffers, so a
network that holds a hand as a submodule (the VAE's FK layer) moves it with
``.to()``/``.cuda()``/DDP, and the pytorch-kinematics chain is moved along
(:meth:`HandModel._apply`). Nothing of the hand is saved in a state dict: it is
rebuilt from its spec. Code that needs a CPU hand next to a device one (physics
workers, CPU SDF code) takes :meth:`HandModel.cpu_copy`.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import importlib.util
import io
import sys
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.autograd.forward_ad as fwAD

from g2g.config import ComponentConfig, atomic_write_text
from g2g.runtime import cache_dir as _cache_dir
from g2g.geometry import make_transform, matrix_to_quat_wxyz, pose_from_g, quat_wxyz_to_matrix
from g2g.hands.collision import LinkGeometry, _find_mesh_file, _origin, allot, read_collision_geometry
from g2g.hands.spec import KEYPOINT_NAMES, HandSpec, HandSpecError, load_spec, mimic_sources, read_urdf_info, spec_path_for


@dataclass
class HandConfig(ComponentConfig):
    """Options of a hand model (which spec, how many surface points, mesh resolution)."""

    spec_path: str = ""
    """Hand spec TOML to load; empty: the spec registered under `name`."""

    num_surface_points: int = 2048
    """Surface points of the whole hand, shared among links by surface area (fixed per link)."""

    min_points_per_link: int = 16
    """Fewest surface points given to a link that has collision geometry."""

    exclude_interior: bool = True
    """Drop surface samples that lie inside another primitive of the same link."""

    mesh_sections: int = 12
    """Segments around capsules and cylinders in mesh_vertices (the FK mesh loss)."""

    seed: int = 0
    """Seed of the surface sampling (the sample is part of the model: keep it fixed)."""

    analytical_fk_grad: bool = True
    """Fast analytical FK backward; false: plain autograd (for double backward / create_graph)."""


def _pytorch_kinematics():
    """pytorch_kinematics, without loading matplotlib's pyplot and cm: its ``ik`` module imports both at import
    time (about 0.45 s of a one-grasp ``g2g translate``'s start-up, issue 33) for plotting that g2g never calls.
    Unless something imported them already, they are registered as lazy modules (importlib.util.LazyLoader):
    the first attribute anyone reads loads them for real, so pyplot still works wherever it is used."""
    if "pytorch_kinematics" not in sys.modules:
        for name in ("matplotlib.pyplot", "matplotlib.cm"):
            if name in sys.modules:
                continue
            spec = importlib.util.find_spec(name)
            if spec is None or spec.loader is None:
                continue
            spec.loader = importlib.util.LazyLoader(spec.loader)
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            spec.loader.exec_module(module)
            # on the parent too: ``from matplotlib import pyplot`` then finds it without the import system
            # reading the lazy module's __spec__, which would load it
            setattr(sys.modules["matplotlib"], name.rsplit(".", 1)[1], module)
    import pytorch_kinematics

    return pytorch_kinematics


def _quiet_chain(urdf_text: str):
    pk = _pytorch_kinematics()

    # the parser writes one stderr line per tag it does not know (e.g. LEAP's <joint_properties>)
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        return pk.build_chain_from_urdf(urdf_text)


def cache_dir() -> Path:
    """The g2g cache directory (env G2G_CACHE, default ~/.cache/g2g)."""
    return _cache_dir()


def collision_only_urdf(urdf_path: Path) -> Path:
    """``urdf_path`` if it has no <visual>; else a cached copy without visuals, mesh paths made absolute."""
    text = urdf_path.read_text()
    if "<visual" not in text:
        return urdf_path
    root = ET.fromstring(text)
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            link.remove(vis)
        for mesh in link.iter("mesh"):
            fn = mesh.get("filename", "")
            try:
                mesh.set("filename", str(_find_mesh_file(fn, urdf_path.parent).resolve()))
            except FileNotFoundError:
                pass  # left as is; reading the collision geometry reports it
    out_text = ET.tostring(root, encoding="unicode")
    digest = hashlib.sha1((str(urdf_path.resolve()) + out_text).encode()).hexdigest()[:12]
    out = cache_dir() / "hands" / f"{urdf_path.stem}-{digest}.urdf"
    if not out.is_file() or out.read_text() != out_text:
        atomic_write_text(out, out_text)
    return out


def _refine_precision(chain, urdf_path: Path) -> None:
    """Recompute the chain's joint origins and axes in float64 from the URDF.

    pytorch-kinematics parses origins in float32 (rotations orthonormal only to ~1e-7);
    this restores full float64 precision. It touches private attributes of
    pytorch-kinematics 0.10 and does nothing if they are not there or disagree.
    """
    if not (hasattr(chain, "_static_offsets") and hasattr(chain, "axes") and hasattr(chain, "idx_to_frame")):
        return
    root = ET.parse(urdf_path).getroot()
    by_child = {el.find("child").get("link"): el for el in root.findall("joint") if el.find("child") is not None}
    static = chain._static_offsets.detach().clone().to(torch.float64)
    axes = chain.axes.detach().clone().to(torch.float64)
    names = chain.get_joint_parameter_names()
    for i, frame in chain.idx_to_frame.items():
        el = by_child.get(frame)
        if el is None:
            continue
        static[i] = torch.tensor(_origin(el.find("origin")), dtype=torch.float64)
        if el.get("type") != "fixed" and el.get("name") in names:
            ax = el.find("axis")
            a = np.array([float(v) for v in (ax.get("xyz", "1 0 0") if ax is not None else "1 0 0").split()])
            axes[names.index(el.get("name"))] = torch.tensor(a / np.linalg.norm(a), dtype=torch.float64)
    if (static - chain._static_offsets.to(torch.float64)).abs().max() > 1e-5 or (axes - chain.axes.to(torch.float64)).abs().max() > 1e-5:
        return  # not the layout we expect: keep pytorch-kinematics' own values
    chain._static_offsets = static.to(chain._static_offsets.device)
    chain.axes = axes.to(chain.axes.device)


class HandModel(torch.nn.Module):
    """An articulated hand: FK, surface points, keypoints, contacts and fingertips of grasps g.

    An ``nn.Module`` whose tensors are buffers (see the module docstring); ``to`` moves it
    in place and returns it, like ``nn.Module.to``.
    """

    def __init__(
        self,
        config: HandConfig | None = None,
        *,
        spec: HandSpec | str | Path | None = None,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        config = config if config is not None else HandConfig()
        if spec is None:
            if config.spec_path:
                spec = config.spec_path
            elif config.name:
                spec = spec_path_for(config.name)
            else:
                raise HandSpecError("HandConfig needs a name or a spec_path")
        if not isinstance(spec, HandSpec):
            spec = load_spec(spec)
        self.config = dataclasses.replace(config, name=config.name or spec.name)
        self.spec = spec
        self.name = spec.name
        self.source_urdf_path: Path = spec.urdf_path
        self.urdf_path: Path = collision_only_urdf(spec.urdf_path)
        """URDF without <visual> elements (a cached copy when the source has visuals): load this in SAPIEN."""
        self.device = torch.device("cpu")
        self.dtype = torch.float64

        # ---- kinematic chain (built in float64 on the CPU, moved at the end)
        self.chain = _quiet_chain(self.urdf_path.read_text()).to(dtype=torch.float64)
        _refine_precision(self.chain, self.urdf_path)
        info = read_urdf_info(self.urdf_path)
        self.chain_joint_names: list[str] = list(self.chain.get_joint_parameter_names())
        """Every movable joint of the URDF (what the FK chain and SAPIEN take), mimic joints included."""
        self.mimic_joints = {j: m for j, m in info.mimic.items() if j in self.chain_joint_names}
        """mimic joint -> its rule (MimicJoint): it follows its parent and is no degree of freedom."""
        self.joint_names: list[str] = [j for j in self.chain_joint_names if j not in self.mimic_joints]
        """The actuated joints: the order of q in g."""
        self.dof = len(self.joint_names)
        self.param_dim = 9 + self.dof
        n_frames = len(self.chain.idx_to_frame)
        self.link_names: list[str] = [self.chain.idx_to_frame[i] for i in range(n_frames)]
        self.root_link = self.link_names[0]
        self.palm_link = spec.palm_link
        self._link_index = {n: i for i, n in enumerate(self.link_names)}
        for lp in [*spec.fingertips, *spec.keypoints]:
            if lp.link not in self._link_index:
                raise HandSpecError(f"{spec.path}: link {lp.link!r} is not in the kinematic tree of {self.urdf_path}")

        lim = np.array([info.joints[j][1:] for j in self.joint_names], dtype=np.float64).reshape(-1, 2)
        self.joint_limits = torch.tensor(lim, dtype=torch.float64)

        # ---- mimic joints: q_chain = q @ _mimic_matrix.T + _mimic_offset (None without mimic joints: q_chain = q)
        self._mimic_matrix: torch.Tensor | None = None
        self._mimic_offset: torch.Tensor | None = None
        if self.mimic_joints:
            index, mult, off = mimic_sources(self.chain_joint_names, self.joint_names, self.mimic_joints)
            M = torch.zeros(len(self.chain_joint_names), self.dof, dtype=torch.float64)
            M[torch.arange(len(index)), torch.tensor(index)] = torch.tensor(mult, dtype=torch.float64)
            self._mimic_matrix, self._mimic_offset = M, torch.tensor(off, dtype=torch.float64)

        # ---- palm frame in the root frame (must not move with the joints)
        q0 = torch.zeros(1, self.dof, dtype=torch.float64)
        gen = torch.Generator().manual_seed(1)
        q1 = (self.joint_limits[:, 0] + torch.rand(self.dof, generator=gen, dtype=torch.float64) * (self.joint_limits[:, 1] - self.joint_limits[:, 0]))[None]
        q0, q1 = self.chain_joints(q0), self.chain_joints(q1)
        pi = self._link_index[self.palm_link]
        T0 = self.chain.forward_kinematics_tensor(q0)[pi, 0]
        T1 = self.chain.forward_kinematics_tensor(q1)[pi, 0]
        if not torch.allclose(T0, T1, atol=1e-9):
            raise HandSpecError(f"{spec.path} [palm_link]: {self.palm_link!r} moves with the joints; the palm link must be fixed to the root link")
        self._T_root_palm = T0 @ torch.tensor(spec.palm_frame, dtype=torch.float64)
        self._T_palm_root = torch.linalg.inv(self._T_root_palm)

        # ---- fixed per-link samples: surface points, mesh vertices
        geometry = read_collision_geometry(self.urdf_path)
        self.link_geometry: dict[str, LinkGeometry] = {n: geometry[n] for n in self.link_names if n in geometry}
        """link name -> its collision primitives (link frame), as read from the URDF."""
        rng = np.random.default_rng(self.config.seed)
        areas = np.array([geometry[n].area() if n in geometry else 0.0 for n in self.link_names])
        if not (areas > 0).any():
            raise HandSpecError(f"{self.urdf_path}: no link has collision geometry; surface points need some")
        counts = allot(self.config.num_surface_points, areas, self.config.min_points_per_link)
        pts, nrms, idx = [], [], []
        verts, faces, vidx, voff = [], [], [], 0
        for li, (name, c) in enumerate(zip(self.link_names, counts)):
            geo = geometry.get(name)
            if geo is None or not geo.primitives:
                continue
            p, n = geo.sample(int(c), rng, exclude_interior=self.config.exclude_interior)
            pts.append(p)
            nrms.append(n)
            idx.append(np.full(len(p), li))
            m = geo.trimesh(self.config.mesh_sections)
            verts.append(np.asarray(m.vertices))
            faces.append(np.asarray(m.faces) + voff)
            vidx.append(np.full(len(m.vertices), li))
            voff += len(m.vertices)
        self._sp_local = torch.tensor(np.concatenate(pts), dtype=torch.float64)
        self._sn_local = torch.tensor(np.concatenate(nrms), dtype=torch.float64)
        self.surface_point_link = torch.tensor(np.concatenate(idx), dtype=torch.long)
        self._mv_local = torch.tensor(np.concatenate(verts), dtype=torch.float64)
        self.mesh_faces = torch.tensor(np.concatenate(faces), dtype=torch.long)
        """(F, 3) triangles of mesh_vertices (vertex indices)."""
        self.mesh_vertex_link = torch.tensor(np.concatenate(vidx), dtype=torch.long)
        # both are grouped by link: transform them link by link
        self._link_runs = {"surface": self._runs(self.surface_point_link), "mesh": self._runs(self.mesh_vertex_link)}

        # ---- points from the spec
        def link_points(points):
            return (
                torch.tensor([p.offset for p in points], dtype=torch.float64).reshape(-1, 3),
                torch.tensor([self._link_index[p.link] for p in points], dtype=torch.long),
            )

        self._kp_local, self.keypoint_link = link_points(spec.keypoints)
        self._ft_local, self.fingertip_link = link_points(spec.fingertips)
        for c in spec.contact_candidates:
            if c.link not in self._link_index:
                raise HandSpecError(f"{spec.path}: contact link {c.link!r} is not in the kinematic tree")
        self._cc_local = torch.tensor([c.offset for c in spec.contact_candidates], dtype=torch.float64).reshape(-1, 3)
        self._cn_local = torch.tensor([c.normal for c in spec.contact_candidates], dtype=torch.float64).reshape(-1, 3)
        self.contact_candidate_link = torch.tensor([self._link_index[c.link] for c in spec.contact_candidates], dtype=torch.long)
        self.fingertip_links: list[str] = [p.link for p in spec.fingertips]
        self.fingertip_names: list[str] = [p.name for p in spec.fingertips]
        self.keypoint_names: list[str] = list(KEYPOINT_NAMES)

        # ---- dataset joint order
        if spec.dataset_joint_order is not None:
            self._from_dataset = torch.tensor([spec.dataset_joint_order.index(j) for j in self.joint_names], dtype=torch.long)
            self._to_dataset = torch.tensor([self.joint_names.index(j) for j in spec.dataset_joint_order], dtype=torch.long)
        else:
            self._from_dataset = self._to_dataset = torch.arange(self.dof)

        # every fixed tensor becomes a (non-persistent) buffer, so that it moves with the module
        for name in (*self._TENSORS, *self._INDEX_TENSORS):
            tensor = self.__dict__.pop(name)
            self.register_buffer(name, tensor, persistent=False)
        self.to(device, dtype)

    # ------------------------------------------------------------------ basics

    _TENSORS = (
        "joint_limits", "_T_root_palm", "_T_palm_root", "_sp_local", "_sn_local", "_mv_local",
        "_kp_local", "_ft_local", "_cc_local", "_cn_local", "_mimic_matrix", "_mimic_offset",
    )
    _INDEX_TENSORS = (
        "surface_point_link", "mesh_faces", "mesh_vertex_link", "keypoint_link", "fingertip_link",
        "contact_candidate_link", "_from_dataset", "_to_dataset",
    )

    def to(self, *args: Any, **kwargs: Any) -> "HandModel":
        """Move the model in place (nn.Module.to semantics: ``to(device)``, ``to(dtype=...)``, ``to(device, dtype)``); returns it."""
        _, dtype, _, _ = torch._C._nn._parse_to(*args, **kwargs)
        if dtype is not None and not dtype.is_floating_point:
            raise TypeError(f"HandModel dtype must be floating point, got {dtype}")
        return super().to(*args, **kwargs)

    def _apply(self, fn: Any, recurse: bool = True) -> "HandModel":
        """nn.Module's hook behind to/cuda/cpu/double (also when a parent module moves): move the chain too."""
        super()._apply(fn, recurse)
        device, dtype = self.joint_limits.device, self.joint_limits.dtype
        self.chain = self.chain.to(dtype=dtype, device=device)
        self.device, self.dtype = device, dtype
        return self

    def cpu_copy(self, dtype: torch.dtype | None = None) -> "HandModel":
        """An independent copy on the CPU (dtype: this model's unless given); this model is not touched.

        The one way to hand a model to CPU-side code (physics workers, SDF grids) while the original
        stays where a network put it.
        """
        return copy.deepcopy(self).to("cpu", dtype if dtype is not None else self.dtype)

    @property
    def num_surface_points(self) -> int:
        return int(self._sp_local.shape[0])

    @property
    def num_contact_candidates(self) -> int:
        return int(self._cc_local.shape[0])

    # fixed local samples (link frames), public read-only views
    @property
    def surface_points_local(self) -> torch.Tensor:
        """(N, 3) surface points in their link's frame (link: surface_point_link)."""
        return self._sp_local

    @property
    def surface_normals_local(self) -> torch.Tensor:
        """(N, 3) outward normals of surface_points_local, in their link's frame."""
        return self._sn_local

    @property
    def keypoints_local(self) -> torch.Tensor:
        """(21, 3) keypoint offsets in their link's frame (link: keypoint_link)."""
        return self._kp_local

    @property
    def contact_candidates_local(self) -> torch.Tensor:
        """(C, 3) contact candidates in their link's frame (link: contact_candidate_link)."""
        return self._cc_local

    @property
    def contact_normals_local(self) -> torch.Tensor:
        """(C, 3) contact candidate normals in their link's frame."""
        return self._cn_local

    @property
    def mesh_vertices_local(self) -> torch.Tensor:
        """(V, 3) mesh vertices in their link's frame (link: mesh_vertex_link)."""
        return self._mv_local

    def link_meshes(self, sections: int | None = None) -> dict:
        """link name -> trimesh.Trimesh of its collision geometry in the link frame (links with geometry only)."""
        sec = self.config.mesh_sections if sections is None else sections
        return {n: geo.trimesh(sec) for n, geo in self.link_geometry.items() if geo.primitives}

    def __repr__(self) -> str:
        return f"HandModel({self.name!r}, dof={self.dof}, links={len(self.link_names)}, device={self.device}, dtype={self.dtype})"

    def _flat(self, g: torch.Tensor) -> tuple[torch.Tensor, tuple[int, ...]]:
        g = torch.as_tensor(g)
        if g.shape[-1] != self.param_dim:
            raise ValueError(f"hand {self.name!r} takes g of size {self.param_dim} (9 + {self.dof} joints), got shape {tuple(g.shape)}")
        g = g.to(device=self.device, dtype=self.dtype)
        lead = tuple(g.shape[:-1])
        return g.reshape(-1, self.param_dim), lead

    # ------------------------------------------------------------------ kinematics

    def root_pose(self, g: torch.Tensor) -> torch.Tensor:
        """(..., 4, 4) pose of the URDF root link in the object frame (what SAPIEN's fixed root gets)."""
        gf, lead = self._flat(g)
        return (pose_from_g(gf[:, :9]) @ self._T_palm_root).reshape(*lead, 4, 4)

    def palm_pose(self, g: torch.Tensor) -> torch.Tensor:
        """(..., 4, 4) pose of the canonical palm frame in the object frame (= pose_from_g(g))."""
        gf, lead = self._flat(g)
        return pose_from_g(gf[:, :9]).reshape(*lead, 4, 4)

    def link_pose_tensor(self, g: torch.Tensor) -> torch.Tensor:
        """(..., L, 4, 4) pose of every link (in link_names order) in the object frame. Always in the hand's own
        precision, also inside a bf16 autocast region (a training step on a GPU): poses in bf16 are off by
        millimetres, and pytorch-kinematics' FK writes its results into float tensors."""
        with _no_autocast(g.device.type):
            return self._link_pose_tensor(self._full_precision(g))

    def _full_precision(self, g: torch.Tensor) -> torch.Tensor:
        """g as the hand's dtype when it comes in half precision (bf16 autocast output); otherwise unchanged."""
        return g.to(self.dtype) if g.dtype in (torch.bfloat16, torch.float16) else g

    def _link_pose_tensor(self, g: torch.Tensor) -> torch.Tensor:
        gf, lead = self._flat(g)
        B = gf.shape[0]
        if B == 0:
            return torch.zeros(*lead, len(self.link_names), 4, 4, device=self.device, dtype=self.dtype)
        root = pose_from_g(gf[:, :9]) @ self._T_palm_root  # (B, 4, 4)
        q = self.chain_joints(gf[:, 9:])
        analytical = self.config.analytical_fk_grad and fwAD.unpack_dual(q).tangent is None  # forward-mode: autograd
        local = self.chain.forward_kinematics_tensor(q, analytical_grad=analytical).permute(1, 0, 2, 3)  # (B, L, 4, 4)
        return (root[:, None] @ local).reshape(*lead, len(self.link_names), 4, 4)

    def chain_joints(self, q: torch.Tensor) -> torch.Tensor:
        """(..., dof) actuated joints -> (..., len(chain_joint_names)) every movable joint, mimic joints
        following their parents (multiplier * parent + offset); q itself when the hand has no mimic joints."""
        if self._mimic_matrix is None:
            return q
        return q @ self._mimic_matrix.to(q.dtype).T + self._mimic_offset.to(q.dtype)

    def link_poses(self, g: torch.Tensor) -> dict[str, torch.Tensor]:
        """link name -> (..., 4, 4) pose in the object frame."""
        T = self.link_pose_tensor(g)
        return {n: T[..., i, :, :] for i, n in enumerate(self.link_names)}

    @staticmethod
    def _runs(link: torch.Tensor) -> list[tuple[int, int, int]] | None:
        """(link, start, end) runs of a link-index vector, or None when the links repeat (not grouped)."""
        li = link.tolist()
        runs: list[tuple[int, int, int]] = []
        for i, v in enumerate(li):
            if runs and runs[-1][0] == v:
                runs[-1] = (v, runs[-1][1], i + 1)
            else:
                runs.append((v, i, i + 1))
        return runs if len({r[0] for r in runs}) == len(runs) else None

    def _points(self, g: torch.Tensor, local: torch.Tensor, link: torch.Tensor, normals: torch.Tensor | None = None, kind: str = ""):
        with _no_autocast(g.device.type):  # full precision (link_pose_tensor)
            return self._points_fp(self._full_precision(g), local, link, normals, kind)

    def _points_fp(self, g: torch.Tensor, local: torch.Tensor, link: torch.Tensor, normals: torch.Tensor | None, kind: str):
        gf, lead = self._flat(g)
        T = self._link_pose_tensor(gf)  # (B, L, 4, 4); already in full precision (_points)
        runs = self._link_runs.get(kind)
        if runs is not None:
            # grouped by link: one small matmul per link (much faster than gathering a pose per point)
            ps, ns = [], []
            for li, a, b in runs:
                R = T[:, li, :3, :3]  # (B, 3, 3)
                ps.append(local[a:b] @ R.transpose(-1, -2) + T[:, li, None, :3, 3])
                if normals is not None:
                    ns.append(normals[a:b] @ R.transpose(-1, -2))
            p = torch.cat(ps, dim=1)
            n = torch.cat(ns, dim=1) if normals is not None else None
        else:
            R = T[:, link, :3, :3]  # (B, N, 3, 3)
            p = (R @ local[None, :, :, None]).squeeze(-1) + T[:, link, :3, 3]
            n = (R @ normals[None, :, :, None]).squeeze(-1) if normals is not None else None
        p = p.reshape(*lead, local.shape[0], 3)
        if normals is None:
            return p
        return p, n.reshape(*lead, local.shape[0], 3)

    def surface_points(self, g: torch.Tensor) -> torch.Tensor:
        """(..., N, 3) surface points of the posed hand; point i always lies on link surface_point_link[i]."""
        return self._points(g, self._sp_local, self.surface_point_link, kind="surface")

    def surface_normals(self, g: torch.Tensor) -> torch.Tensor:
        """(..., N, 3) outward unit normals at surface_points(g)."""
        return self.surface_points_and_normals(g)[1]

    def surface_points_and_normals(self, g: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Both at the cost of one FK."""
        return self._points(g, self._sp_local, self.surface_point_link, self._sn_local, kind="surface")

    def mesh_vertices(self, g: torch.Tensor) -> torch.Tensor:
        """(..., V, 3) vertices of the collision primitives' meshes (faces: mesh_faces), for the FK mesh loss."""
        return self._points(g, self._mv_local, self.mesh_vertex_link, kind="mesh")

    def keypoints(self, g: torch.Tensor) -> torch.Tensor:
        """(..., 21, 3) MANO-order keypoints: wrist, thumb(4), index(4), middle(4), ring(4), little(4)."""
        return self._points(g, self._kp_local, self.keypoint_link)

    def contact_candidates(self, g: torch.Tensor) -> torch.Tensor:
        """(..., C, 3) contact candidate points on the finger pads (and palm)."""
        return self._points(g, self._cc_local, self.contact_candidate_link)

    def contact_candidate_normals(self, g: torch.Tensor) -> torch.Tensor:
        """(..., C, 3) outward pad normals at contact_candidates(g)."""
        return self._points(g, self._cc_local, self.contact_candidate_link, self._cn_local)[1]

    def fingertips(self, g: torch.Tensor) -> torch.Tensor:
        """(..., F, 3) fingertip points (fingertip_names order: thumb first)."""
        return self._points(g, self._ft_local, self.fingertip_link)

    # ------------------------------------------------------------------ joints

    def clamp(self, g: torch.Tensor) -> torch.Tensor:
        """g with the joints clamped to their limits (pose untouched)."""
        g = torch.as_tensor(g).to(device=self.device, dtype=self.dtype)
        q = torch.clamp(g[..., 9:], self.joint_limits[:, 0], self.joint_limits[:, 1])
        return torch.cat([g[..., :9], q], dim=-1)

    def joints_within_limits(self, g: torch.Tensor, tol: float = 1e-6) -> torch.Tensor:
        """(...,) bool: every joint of g within its limits (+- tol)."""
        q = torch.as_tensor(g).to(device=self.device, dtype=self.dtype)[..., 9:]
        return ((q >= self.joint_limits[:, 0] - tol) & (q <= self.joint_limits[:, 1] + tol)).all(-1)

    def open_joints(self) -> torch.Tensor:
        """(dof,) joints of the open hand: the spec's opened_joints, others 0 clamped into the limits."""
        q = torch.zeros(self.dof, device=self.device, dtype=self.dtype)
        for j, v in self.spec.opened_joints.items():
            q[self.joint_names.index(j)] = v
        return torch.clamp(q, self.joint_limits[:, 0], self.joint_limits[:, 1])

    def canonical_g(self, joints: torch.Tensor | None = None) -> torch.Tensor:
        """g with the palm frame at the identity: (param_dim,), or (..., param_dim) for joints (..., dof)."""
        q = self.open_joints() if joints is None else torch.as_tensor(joints).to(device=self.device, dtype=self.dtype)
        pose = torch.tensor([0, 0, 0, 1, 0, 0, 0, 1, 0], device=self.device, dtype=self.dtype)
        return torch.cat([pose.expand(*q.shape[:-1], 9), q], dim=-1)

    def random_joints(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """(n, dof) joints uniform within the limits."""
        u = torch.rand(n, self.dof, generator=generator, dtype=torch.float64).to(device=self.device, dtype=self.dtype)
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        return lo + u * (hi - lo)

    # ------------------------------------------------------------------ external data

    def dataset_to_joints(self, dofs: torch.Tensor) -> torch.Tensor:
        """(..., dof) in the spec's dataset_joint_order -> (..., dof) in joint_names order."""
        return torch.as_tensor(dofs).to(device=self.device, dtype=self.dtype)[..., self._from_dataset]

    def joints_to_dataset(self, q: torch.Tensor) -> torch.Tensor:
        """(..., dof) in joint_names order -> (..., dof) in the dataset joint order."""
        return torch.as_tensor(q).to(device=self.device, dtype=self.dtype)[..., self._to_dataset]

    def g_from_root_pose(self, T_root: torch.Tensor, joints: torch.Tensor) -> torch.Tensor:
        """g from the root link's pose (..., 4, 4) in the object frame and joints (..., dof)."""
        T_root = torch.as_tensor(T_root).to(device=self.device, dtype=self.dtype)
        T = T_root @ self._T_root_palm
        q = torch.as_tensor(joints).to(device=self.device, dtype=self.dtype)
        return torch.cat([T[..., :3, 3], T[..., :3, 0], T[..., :3, 1], q], dim=-1)

    def g_from_dataset(self, pose: torch.Tensor, dofs: torch.Tensor) -> torch.Tensor:
        """g from a MultiGripperGrasp-style root pose (..., 7) = xyz + quaternion (w, x, y, z) and dofs in dataset order."""
        pose = torch.as_tensor(pose).to(device=self.device, dtype=self.dtype)
        T = make_transform(quat_wxyz_to_matrix(pose[..., 3:7]), pose[..., :3])
        return self.g_from_root_pose(T, self.dataset_to_joints(dofs))

    def root_pose7(self, g: torch.Tensor) -> torch.Tensor:
        """(..., 7) root link pose as xyz + quaternion (w, x, y, z)."""
        T = self.root_pose(g)
        return torch.cat([T[..., :3, 3], matrix_to_quat_wxyz(T[..., :3, :3])], dim=-1)

    # ------------------------------------------------------------------ description

    def describe(self) -> dict[str, Any]:
        """Plain-data summary for `g2g hands show NAME [--json]`."""
        T = self.spec.palm_frame
        lim = self.joint_limits.detach().cpu().double().tolist()
        return {
            "name": self.name,
            "description": self.spec.description,
            "dof": self.dof,
            "param_dim": self.param_dim,
            "joint_names": list(self.joint_names),
            "mimic_joints": {j: {"parent": m.parent, "multiplier": m.multiplier, "offset": m.offset}
                             for j, m in self.mimic_joints.items()},
            "joint_limits": [[float(a), float(b)] for a, b in lim],
            "open_joints": [float(v) for v in self.open_joints().detach().cpu().tolist()],
            "links": list(self.link_names),
            "root_link": self.root_link,
            "palm_frame": {
                "link": self.palm_link,
                "origin": [float(v) for v in T[:3, 3]],
                "rotation": [[float(v) for v in row] for row in T[:3, :3]],
                "convention": "origin at the palm centre, +z out of the palm, +y toward the middle fingertip",
            },
            "fingertips": [{"name": p.name, "link": p.link, "offset": list(p.offset)} for p in self.spec.fingertips],
            "num_keypoints": len(self.keypoint_names),
            "num_surface_points": self.num_surface_points,
            "num_contact_candidates": self.num_contact_candidates,
            "num_mesh_vertices": int(self._mv_local.shape[0]),
            "dataset_joint_order": list(self.spec.dataset_joint_order) if self.spec.dataset_joint_order else None,
            "urdf": str(self.urdf_path),
            "source_urdf": str(self.source_urdf_path),
            "spec": str(self.spec.path),
        }


def _no_autocast(device_type: str) -> Any:
    """Autocast switched off on ``device_type``; nothing to switch off where there is no autocast (e.g. meta)."""
    if torch.amp.is_autocast_available(device_type):
        return torch.autocast(device_type=device_type, enabled=False)
    return contextlib.nullcontext()
