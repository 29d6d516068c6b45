"""Observations of a grasp (what the encoder sees) and contact anchors.

* ``surface``: N points drawn from the whole posed hand surface, and separately from the object;
* ``depth``: one view from a random camera, ray-cast with trimesh against the posed hand collision
  primitives and the object mesh, segmented by which mesh each ray hit, optional Gaussian noise.

Anchors (paper, appendix): object points within 5 mm of the nearest hand point, reduced to 5 by
farthest-point sampling.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import trimesh

from g2g.data.config import ObservationConfig


@dataclass
class Observation:
    """Batched observations of B grasps of one object."""

    hand_points: torch.Tensor
    """(B, Nh, 3) observed hand points (object frame)."""
    object_points: torch.Tensor
    """(B, No, 3) observed object points (the same cloud for every grasp of the surface kind)."""
    anchors: torch.Tensor
    """(B, k, 3) contact anchors (padded by repetition when fewer contacts exist)."""
    anchor_count: torch.Tensor
    """(B,) long: how many distinct contacts the anchors came from (0 = none; anchors then are the
    object points nearest the hand)."""


# ----------------------------------------------------------------------------- point utilities


def farthest_point_sampling(points: torch.Tensor, k: int, start: int = 0) -> torch.Tensor:
    """Indices (k,) of k farthest points of (N, 3) (repeats the last index when N < k)."""
    n = points.shape[0]
    if n == 0:
        raise ValueError("farthest_point_sampling of an empty point set")
    idx = torch.zeros(k, dtype=torch.long)
    idx[0] = start % n
    dist = ((points - points[idx[0]]) ** 2).sum(-1)
    for i in range(1, k):
        if i >= n:
            idx[i:] = idx[i - 1]
            break
        idx[i] = torch.argmax(dist)
        dist = torch.minimum(dist, ((points - points[idx[i]]) ** 2).sum(-1))
    return idx


def _min_dists(object_points: torch.Tensor, hand_points: torch.Tensor, chunk: int = 1 << 24) -> torch.Tensor:
    """(B, No, 3), (B, Nh, 3) -> (B, No) distance of each object point to its nearest hand point.

    CPU tensors: a k-d tree per grasp (scipy; exact distances, ~10x cheaper than all No x Nh pairs);
    other devices: batched cdist.
    """
    B, No, _ = object_points.shape
    Nh = hand_points.shape[1]
    if object_points.device.type == "cpu" and Nh > 0:
        from scipy.spatial import cKDTree

        op, hp = object_points.detach().double().numpy(), hand_points.detach().double().numpy()
        d = np.stack([cKDTree(hp[b]).query(op[b], k=1)[0] for b in range(B)]) if B else np.zeros((0, No))
        return torch.as_tensor(d, dtype=torch.float32)
    step = max(1, chunk // max(1, No * Nh))
    return torch.cat([torch.cdist(object_points[s:s + step].float(), hand_points[s:s + step].float()).amin(-1)
                      for s in range(0, B, step)], 0)


def contact_anchors(object_points: torch.Tensor, hand_points: torch.Tensor, threshold: float = 0.005,
                    k: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    """Anchors (B, k, 3) and contact counts (B,) for object clouds (B, No, 3) and hand clouds (B, Nh, 3).

    Contacts: object points within ``threshold`` of the nearest hand point; anchors: their
    farthest-point sample (repeated when fewer than k) -- g2g.grasp.contacts' contact_map and
    contact_anchors. With no contact, the k object points nearest the hand stand in (count 0).
    Unbatched (No, 3), (Nh, 3) inputs give (k, 3) and a 0-d count.
    """
    single = object_points.dim() == 2
    if single:
        object_points, hand_points = object_points[None], hand_points[None]
    object_points, hand_points = object_points.float(), hand_points.float()
    d = _min_dists(object_points, hand_points)
    mask = d <= threshold
    counts = mask.sum(1)
    try:
        from g2g.grasp.contacts import contact_anchors as _fps_anchors  # guarded: its except is the fallback

        anchors, _ = _fps_anchors(object_points, mask, k)
    except ImportError:
        anchors = torch.stack([object_points[b][mask[b]][farthest_point_sampling(object_points[b][mask[b]], k)]
                               if counts[b] > 0 else object_points[b, :k] for b in range(len(mask))])
    for b in torch.nonzero(counts == 0).reshape(-1).tolist():  # no contact: the nearest object points
        near = object_points[b][torch.argsort(d[b])[:k]]
        anchors[b] = near[farthest_point_sampling(near, k)]
    return (anchors[0], counts[0]) if single else (anchors, counts)


def _resample(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    if len(points) == 0:
        return np.zeros((n, 3), np.float32)
    idx = rng.choice(len(points), size=n, replace=len(points) < n)
    return points[idx].astype(np.float32)


# ----------------------------------------------------------------------------- hand meshes for ray casting


def _origin(el: ET.Element | None) -> np.ndarray:
    if el is None:
        return np.eye(4)
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    T = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
    T[:3, 3] = xyz
    return T


def hand_collision_meshes(hand: Any) -> dict[str, trimesh.Trimesh]:
    """Link name -> its collision geometry as one mesh in the link frame (cached on the hand).

    Uses ``hand.link_meshes()`` when the hand provides it, else g2g.hands.collision's reader, else
    reads the URDF's <collision> elements here (box, sphere, cylinder, capsule, mesh).
    """
    cached = getattr(hand, "_g2g_collision_meshes", None)
    if cached is not None:
        return cached
    meshes: dict[str, trimesh.Trimesh] = {}
    try:
        from g2g.hands.collision import read_collision_geometry  # guarded: its except is the fallback
    except ImportError:
        read_collision_geometry = None
    if hasattr(hand, "link_meshes"):
        meshes = dict(hand.link_meshes())
    elif read_collision_geometry is not None:  # the hands module's reader (same primitives as its surface points)
        for name, geo in read_collision_geometry(hand.urdf_path).items():
            m = geo.trimesh(16)
            if m is not None:
                meshes[name] = m
    else:
        urdf = Path(hand.urdf_path)
        root = ET.parse(urdf).getroot()
        for link in root.findall("link"):
            parts = []
            for col in link.findall("collision"):
                geo = col.find("geometry")
                if geo is None or len(geo) == 0:
                    continue
                shape = geo[0]
                if shape.tag == "box":
                    m = trimesh.creation.box(extents=[float(v) for v in shape.get("size").split()])
                elif shape.tag == "sphere":
                    m = trimesh.creation.icosphere(subdivisions=2, radius=float(shape.get("radius")))
                elif shape.tag == "cylinder":
                    m = trimesh.creation.cylinder(radius=float(shape.get("radius")), height=float(shape.get("length")), sections=16)
                elif shape.tag == "capsule":
                    m = trimesh.creation.capsule(radius=float(shape.get("radius")), height=float(shape.get("length")), count=[12, 12])
                elif shape.tag == "mesh":
                    fname = shape.get("filename", "")
                    fname = fname.split("://", 1)[-1] if "://" in fname else fname
                    mpath = Path(fname) if Path(fname).is_absolute() else urdf.parent / fname
                    m = trimesh.load(mpath, force="mesh")
                    scale = shape.get("scale")
                    if scale:
                        m.apply_scale([float(v) for v in scale.split()])
                else:
                    continue
                m.apply_transform(_origin(col.find("origin")))
                parts.append(m)
            if parts:
                meshes[link.get("name")] = trimesh.util.concatenate(parts)
    try:
        hand._g2g_collision_meshes = meshes
    except AttributeError:
        pass
    return meshes


def posed_hand_mesh(hand: Any, g: torch.Tensor) -> trimesh.Trimesh:
    """The hand's collision primitives posed at one grasp g (9+dof,), in the object frame."""
    meshes = hand_collision_meshes(hand)
    with torch.no_grad():
        poses = hand.link_poses(g.reshape(1, -1).float())
    parts = []
    for name, mesh in meshes.items():
        if name not in poses:
            continue
        T = poses[name][0].double().cpu().numpy()
        parts.append((np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3], np.asarray(mesh.faces)))
    return _soup(parts)


def _soup(parts: list[tuple[np.ndarray, np.ndarray]]) -> trimesh.Trimesh:
    """One unprocessed mesh of (vertices, faces) parts, faces in part order (what trimesh's concatenate
    gives, without copying and re-validating every part: ~10x cheaper per grasp)."""
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    verts = np.concatenate([v for v, _ in parts]) if parts else np.zeros((0, 3))
    faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets)]) if parts else np.zeros((0, 3), np.int64)
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


# ----------------------------------------------------------------------------- cameras and rays


def random_camera(rng: np.random.Generator, distance: tuple[float, float], target: np.ndarray | None = None) -> np.ndarray:
    """(4,4) camera-to-object pose looking at ``target`` (default origin) from a random direction.

    Camera axes: +z forward (toward the target), +x right, +y down (OpenCV).
    """
    target = np.zeros(3) if target is None else np.asarray(target, float)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    eye = target + d * rng.uniform(*distance)
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, eye
    return T


def camera_rays(cam: np.ndarray, size: int, fov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and unit directions (size*size, 3) of a pinhole camera."""
    f = 0.5 * size / math.tan(math.radians(fov_deg) / 2)
    u, v = np.meshgrid(np.arange(size) + 0.5 - size / 2, np.arange(size) + 0.5 - size / 2)
    R = cam[:3, :3]
    dirs = (u.ravel() / f)[:, None] * R[:, 0] + (v.ravel() / f)[:, None] * R[:, 1] + R[:, 2]  # R @ [u/f, v/f, 1]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return np.repeat(cam[None, :3, 3], len(dirs), 0), dirs


def raycast_first(vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray, dirs: np.ndarray,
                  chunk: int = 1 << 22) -> tuple[np.ndarray, np.ndarray]:
    """First hit of each ray on a triangle soup (Moller-Trumbore, batched in torch).

    Returns (t (R,), face (R,)); rays that miss get t = inf and face = -1.
    """
    V = torch.as_tensor(vertices, dtype=torch.float64)
    Fc = torch.as_tensor(np.asarray(faces), dtype=torch.long)
    v0, v1, v2 = V[Fc[:, 0]], V[Fc[:, 1]], V[Fc[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    O = torch.as_tensor(origins, dtype=torch.float64)
    D = torch.as_tensor(dirs, dtype=torch.float64)
    R, F = len(O), len(Fc)
    t_best = torch.full((R,), math.inf, dtype=torch.float64)
    f_best = torch.full((R,), -1, dtype=torch.long)
    step = max(1, chunk // max(1, F))
    for s in range(0, R, step):
        o, d = O[s:s + step, None, :], D[s:s + step, None, :]
        p = torch.cross(d.expand(-1, F, -1), e2[None].expand(len(o), -1, -1), dim=-1)
        det = (e1[None] * p).sum(-1)
        ok = det.abs() > 1e-12
        inv = 1.0 / torch.where(ok, det, torch.ones_like(det))
        sv = o - v0[None]
        u = (sv * p).sum(-1) * inv
        q = torch.cross(sv, e1[None].expand(len(o), -1, -1), dim=-1)
        v = (d * q).sum(-1) * inv
        t = (e2[None] * q).sum(-1) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        t = torch.where(hit, t, torch.full_like(t, math.inf))
        tmin, fidx = t.min(1)
        t_best[s:s + step] = tmin
        f_best[s:s + step] = torch.where(torch.isfinite(tmin), fidx, torch.full_like(fidx, -1))
    return t_best.numpy(), f_best.numpy()


def ray_intersector(mesh: trimesh.Trimesh, engine: str = "trimesh") -> Any:
    """trimesh ray intersector of ``mesh``: its default ('trimesh'), embree ('embree') or pure Python ('triangle')."""
    if engine == "trimesh":
        return mesh.ray
    if engine == "triangle":
        from trimesh.ray.ray_triangle import RayMeshIntersector

        return RayMeshIntersector(mesh)
    if engine == "embree":
        try:
            import embreex  # noqa: F401
        except ImportError as err:
            raise ValueError("ray_engine 'embree' needs the embreex package (pip install 'g2g[fast]')") from err
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        return RayMeshIntersector(mesh)
    raise ValueError(f"unknown ray engine {engine!r}; allowed: 'trimesh', 'embree', 'triangle'")


def depth_view(hand_mesh: trimesh.Trimesh, object_mesh: trimesh.Trimesh, cam: np.ndarray, size: int,
               fov: float, engine: str = "torch") -> tuple[np.ndarray, np.ndarray]:
    """First hits of the camera's rays: (hand points (H,3), object points (O,3)), segmented.

    ``engine``: 'torch' (batched Moller-Trumbore here), 'trimesh' (trimesh's choice: embree when
    embreex is installed, else its pure-Python caster), 'embree' (requires embreex; ~5 ms a
    96 x 96 view) or 'triangle' (trimesh's pure-Python caster, 0.5-2 s a view).
    """
    scene = _soup([(np.asarray(object_mesh.vertices), np.asarray(object_mesh.faces)),
                   (np.asarray(hand_mesh.vertices), np.asarray(hand_mesh.faces))])
    n_obj_faces = len(object_mesh.faces)
    origins, dirs = camera_rays(cam, size, fov)
    if engine == "torch":
        t, tri = raycast_first(scene.vertices, scene.faces, origins, dirs)
        keep = tri >= 0
        locs = origins[keep] + dirs[keep] * t[keep, None]
        tri_idx = tri[keep]
    elif engine in ("trimesh", "embree", "triangle"):
        locs, _, tri_idx = ray_intersector(scene, engine).intersects_location(origins, dirs, multiple_hits=False)
    else:
        raise ValueError(f"unknown ray engine {engine!r}; allowed: 'torch', 'trimesh', 'embree', 'triangle'")
    is_hand = tri_idx >= n_obj_faces
    return locs[is_hand].astype(np.float32), locs[~is_hand].astype(np.float32)


# ----------------------------------------------------------------------------- observations


def observe(hand: Any, obj: Any, g: torch.Tensor, cfg: ObservationConfig | None = None, seed: int = 0) -> Observation:
    """Observations of grasps g (B, 9+dof) of one object, with their contact anchors."""
    cfg = cfg or ObservationConfig()
    g = torch.as_tensor(g).float()
    g = g.reshape(-1, g.shape[-1])
    B = g.shape[0]
    rng = np.random.default_rng(seed)
    if cfg.kind == "surface":
        with torch.no_grad():
            surf = hand.surface_points(g).float()  # (B, N, 3)
        n_surf = surf.shape[1]
        if n_surf >= cfg.hand_points:
            idx = np.stack([rng.permutation(n_surf)[: cfg.hand_points] for _ in range(B)])
        else:
            idx = rng.integers(0, n_surf, size=(B, cfg.hand_points))
        idx = torch.as_tensor(idx)
        hand_pts = torch.gather(surf, 1, idx[..., None].expand(-1, -1, 3))
        obj_surface = torch.as_tensor(obj.surface_samples(cfg.object_points, seed=seed)[0]).float()
        obj_pts = obj_surface[None].expand(B, -1, -1)
        anchor_hand = surf  # contacts against the whole hand surface
    elif cfg.kind == "depth":
        hps, ops = [], []
        radius = float(np.linalg.norm(np.asarray(obj.mesh.vertices), axis=1).max())
        for b in range(B):
            cam = random_camera(rng, cfg.camera_distance)
            fov = cfg.fov
            if fov <= 0:
                dist = float(np.linalg.norm(cam[:3, 3]))
                fov = math.degrees(2 * math.atan(min(0.99 * dist, cfg.view_scale * radius) / dist))
            h, o = depth_view(posed_hand_mesh(hand, g[b]), obj.mesh, cam, cfg.image_size, fov, cfg.ray_engine)
            if cfg.noise > 0:
                h = h + rng.normal(scale=cfg.noise, size=h.shape).astype(np.float32)
                o = o + rng.normal(scale=cfg.noise, size=o.shape).astype(np.float32)
            hps.append(_resample(h, cfg.hand_points, rng))
            ops.append(_resample(o, cfg.object_points, rng))
        hand_pts = torch.as_tensor(np.stack(hps))
        obj_pts = torch.as_tensor(np.stack(ops))
        anchor_hand = hand_pts  # contacts from what the camera saw
    else:
        raise ValueError(f"unknown observation kind {cfg.kind!r}; allowed: 'surface', 'depth'")
    anchors, counts = contact_anchors(obj_pts, anchor_hand, cfg.anchor_threshold, cfg.num_anchors)
    return Observation(hand_pts.contiguous(), obj_pts.contiguous(), anchors, counts)
