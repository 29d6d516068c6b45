"""The hand URDF as the simulator gets it: collision-only, fixed joints merged, optional mass reset.

* ``<visual>`` elements are dropped (no renderer).
* Links hanging on a fixed joint are merged into their parent (collision shapes moved with the
  joint's origin, grandchildren re-parented): PhysX articulations pay per link, and fixed links
  only cost time. Active joints are untouched.
* Without ``drop_inertials`` a merged child's own inertial is dropped (the parent keeps its own).
* With ``drop_inertials`` every ``<inertial>`` is removed, so SAPIEN computes each link's mass and
  inertia from its collision shapes at the loader's density (GenDexGrasp's IsaacGym assets use
  density 10000 with override_inertia).
* Mesh file names are made absolute, so the derived file can live in the cache.

The result is written once per (source file content, options) under ``$G2G_CACHE/physics_urdf``.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from g2g.atomic import atomic_write_text
from g2g.frames import rpy_to_matrix
from g2g.runtime import cache_dir


def _matrix_to_rpy(R: np.ndarray) -> np.ndarray:
    sp = -R[2, 0]
    if abs(sp) < 1 - 1e-9:
        p = np.arcsin(sp)
        r = np.arctan2(R[2, 1], R[2, 2])
        y = np.arctan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything in yaw
        p = np.pi / 2 * np.sign(sp)
        r = 0.0
        y = np.arctan2(-R[0, 1], R[1, 1])
    return np.array([r, p, y])


def _origin(el: ET.Element | None) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    o = el.find("origin")
    if o is None:
        return T
    xyz = np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in o.get("rpy", "0 0 0").split()])
    T[:3, :3] = rpy_to_matrix(rpy)
    T[:3, 3] = xyz
    return T


def _set_origin(el: ET.Element, T: np.ndarray) -> None:
    o = el.find("origin")
    if o is None:
        o = ET.Element("origin")
        el.insert(0, o)
    o.set("xyz", " ".join(repr(float(v)) for v in T[:3, 3]))
    o.set("rpy", " ".join(repr(float(v)) for v in _matrix_to_rpy(T[:3, :3])))


def simplify_urdf_text(text: str, base_dir: Path, merge_fixed: bool = True, drop_inertials: bool = True) -> str:
    """The transformed URDF text (see module doc)."""
    root = ET.fromstring(text)
    links = {l.get("name"): l for l in root.findall("link")}
    for link in links.values():
        for v in link.findall("visual"):
            link.remove(v)
        if drop_inertials:
            for i in link.findall("inertial"):
                link.remove(i)
        for mesh in link.iter("mesh"):
            fn = mesh.get("filename", "")
            if fn.startswith("package://"):
                fn = fn[len("package://"):]
            if fn and not os.path.isabs(fn):
                mesh.set("filename", str((base_dir / fn).resolve()))
    if merge_fixed:
        while True:
            joints = root.findall("joint")
            fixed = next((j for j in joints if j.get("type") == "fixed" and j.find("mimic") is None), None)
            if fixed is None:
                break
            parent = fixed.find("parent").get("link")
            child = fixed.find("child").get("link")
            T = _origin(fixed)
            plink, clink = links[parent], links[child]
            for col in clink.findall("collision"):
                _set_origin(col, T @ _origin(col))
                plink.append(col)
            for j in joints:
                if j.find("parent") is not None and j.find("parent").get("link") == child:
                    j.find("parent").set("link", parent)
                    _set_origin(j, T @ _origin(j))
            root.remove(fixed)
            root.remove(clink)
            del links[child]
    return ET.tostring(root, encoding="unicode")


def _cache_dir() -> Path:
    return cache_dir() / "physics_urdf"


def sim_urdf(urdf_path: str | Path, merge_fixed: bool = True, drop_inertials: bool = True) -> Path:
    """Path of the simulator's version of ``urdf_path`` (written on first use, atomically)."""
    src = Path(urdf_path).resolve()
    text = src.read_text()
    h = hashlib.sha1(f"{text}\0{src.parent}\0{merge_fixed}\0{drop_inertials}\0v1".encode()).hexdigest()[:16]
    out = _cache_dir() / f"{src.stem}-{h}.urdf"
    if not out.exists():
        atomic_write_text(out, simplify_urdf_text(text, src.parent, merge_fixed, drop_inertials))
    return out
