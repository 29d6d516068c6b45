"""Write the built-in hands' URDFs and spec files: ``python -m g2g.hands.build_urdfs``.

Everything here is written in this project from published kinematic dimensions;
no mesh or URDF file of anyone else is used. The generated files are committed
(``g2g/hands/urdf/*.urdf``, ``g2g/hands/specs/*.toml``): edit this script, rerun it,
and commit its output together with it.

Conventions of the generated files:

* collision geometry is primitives only (box, sphere, capsule, cylinder); there is
  no ``<visual>`` element (SAPIEN cannot load visuals without a render device);
* every link has an ``<inertial>`` computed from its primitives (mass given per
  link, or from a density), so SAPIEN does not have to guess;
* joints are written depth first, so the hand's joint order (pytorch-kinematics'
  DFS order) is the order in which they appear in the file.

Sources of the dimensions:

* ``allegro``: Allegro Hand v4 (right). Joint origins, axes and limits are the
  published values also found in dexsuite/dex-urdf ``allegro_hand_right.urdf``
  (Wonik Robotics datasheet: phalanges 54.0 / 38.4 / 26.7 mm (+ tip), finger
  spacing 43.5 mm, 5 degree finger roll); collision boxes follow the same source;
  link masses are the datasheet values quoted there; fingertips are capsules.
* ``shadow``: Shadow Dexterous Hand E3M5 (right), the two wrist joints left out.
  Joint origins, axes and limits from Shadow's published description (also in
  dexsuite/dex-urdf ``shadow_hand_right.urdf``): proximal 45 mm, middle 25 mm,
  distal 26 mm; thumb 38 / 32 / 27.5 mm. Coupled J1/J2 joints are independent
  joints within their limits. Phalanges are capsules (the original uses meshes).
* ``human``: an adult right hand, hand length 18.5 cm, phalanx lengths from the
  ratios of Buchholz, Armstrong & Goldstein (1992), "Anthropometric data for
  describing the kinematics of the human hand", Ergonomics 35(3); joint limits
  are typical active ranges of motion. Its palm link frame already is the
  canonical palm orientation (x toward the thumb side, y toward the fingers, z
  out of the palm) with the origin at the wrist.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from g2g.frames import rpy_to_matrix

HERE = Path(__file__).resolve().parent
URDF_DIR = HERE / "urdf"
SPEC_DIR = HERE / "specs"

# ----------------------------------------------------------------------------- small description language


@dataclass
class Geom:
    """One collision primitive: kind in box/sphere/capsule/cylinder, in the link frame."""

    kind: str
    size: tuple  # box: (sx, sy, sz); sphere: (r,); capsule/cylinder: (r, length) along local z
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)


@dataclass
class Link:
    name: str
    geoms: list = field(default_factory=list)
    mass: float | None = None  # None: from the density of the robot


@dataclass
class Joint:
    name: str
    parent: str
    child: str
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple | None = None  # None: fixed joint
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 10.0
    velocity: float = 3.0




def matrix_to_rpy(R: np.ndarray) -> tuple:
    """URDF rpy (fixed-axis x, y, z) of a rotation matrix."""
    sp = -R[2, 0]
    if abs(sp) < 1 - 1e-9:
        p = math.asin(sp)
        r = math.atan2(R[2, 1], R[2, 2])
        y = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock
        p = math.copysign(math.pi / 2, sp)
        r = 0.0
        y = math.atan2(-R[0, 1], R[1, 1])
    return (r, p, y)


def _geom_mass_props(g: Geom, density: float):
    """(mass, com (3,), inertia about com in link axes (3,3)) of one primitive."""
    R = rpy_to_matrix(g.rpy)
    if g.kind == "box":
        sx, sy, sz = g.size
        vol = sx * sy * sz
        m = density * vol
        I = np.diag([sy * sy + sz * sz, sx * sx + sz * sz, sx * sx + sy * sy]) * m / 12.0
    elif g.kind == "sphere":
        (r,) = g.size
        vol = 4 / 3 * math.pi * r**3
        m = density * vol
        I = np.eye(3) * 0.4 * m * r * r
    elif g.kind in ("capsule", "cylinder"):
        r, L = g.size
        vc = math.pi * r * r * L
        vs = 4 / 3 * math.pi * r**3 if g.kind == "capsule" else 0.0
        mc, ms = density * vc, density * vs
        m = mc + ms
        Ixx = mc * (3 * r * r + L * L) / 12.0
        Izz = mc * r * r / 2.0
        if g.kind == "capsule":  # two hemispheres at +-L/2 (parallel-axis from their own centroids)
            Izz += ms * 0.4 * r * r
            Ixx += ms * (0.4 * r * r + L * L / 4 + 3 * L * r / 8)
        I = np.diag([Ixx, Ixx, Izz])
    else:
        raise ValueError(g.kind)
    return m, np.asarray(g.xyz, float), R @ I @ R.T


def link_inertial(link: Link, density: float):
    """(mass, com, inertia about com) of a link from its primitives (overlaps counted twice: fine)."""
    if not link.geoms:
        m = link.mass if link.mass is not None else 1e-3
        r = 0.005
        return m, np.zeros(3), np.eye(3) * 0.4 * m * r * r
    props = [_geom_mass_props(g, density) for g in link.geoms]
    m = sum(p[0] for p in props)
    com = sum(p[0] * p[1] for p in props) / m
    I = np.zeros((3, 3))
    for mi, ci, Ii in props:
        d = ci - com
        I += Ii + mi * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    if link.mass is not None:
        I *= link.mass / m
        m = link.mass
    return m, com, I


def _f(x: float) -> str:
    if abs(x) < 1e-15:
        x = 0.0
    s = f"{x:.8g}"
    return "0" if s in ("-0", "0") else s


def _v(v) -> str:
    return " ".join(_f(float(x)) for x in v)


def write_urdf(name: str, links: list[Link], joints: list[Joint], density: float, header: str) -> str:
    out = ['<?xml version="1.0"?>', f"<!-- {header} -->", f'<robot name="{name}">']
    for link in links:
        m, com, I = link_inertial(link, density)
        out.append(f'  <link name="{link.name}">')
        out.append("    <inertial>")
        out.append(f'      <origin xyz="{_v(com)}" rpy="0 0 0"/>')
        out.append(f'      <mass value="{_f(m)}"/>')
        out.append(
            f'      <inertia ixx="{_f(I[0, 0])}" ixy="{_f(I[0, 1])}" ixz="{_f(I[0, 2])}" '
            f'iyy="{_f(I[1, 1])}" iyz="{_f(I[1, 2])}" izz="{_f(I[2, 2])}"/>'
        )
        out.append("    </inertial>")
        for g in link.geoms:
            out.append("    <collision>")
            out.append(f'      <origin xyz="{_v(g.xyz)}" rpy="{_v(g.rpy)}"/>')
            if g.kind == "box":
                geo = f'<box size="{_v(g.size)}"/>'
            elif g.kind == "sphere":
                geo = f'<sphere radius="{_f(g.size[0])}"/>'
            else:
                geo = f'<{g.kind} radius="{_f(g.size[0])}" length="{_f(g.size[1])}"/>'
            out.append(f"      <geometry>{geo}</geometry>")
            out.append("    </collision>")
        out.append("  </link>")
    for j in joints:
        kind = "fixed" if j.axis is None else "revolute"
        out.append(f'  <joint name="{j.name}" type="{kind}">')
        out.append(f'    <parent link="{j.parent}"/>')
        out.append(f'    <child link="{j.child}"/>')
        out.append(f'    <origin xyz="{_v(j.xyz)}" rpy="{_v(j.rpy)}"/>')
        if j.axis is not None:
            out.append(f'    <axis xyz="{_v(j.axis)}"/>')
            out.append(
                f'    <limit lower="{_f(j.lower)}" upper="{_f(j.upper)}" effort="{_f(j.effort)}" velocity="{_f(j.velocity)}"/>'
            )
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"


def capsule_between(a, b, r: float) -> Geom:
    """A capsule whose two sphere centres are the points a and b (link frame)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    L = float(np.linalg.norm(d))
    z = d / L
    # any rotation taking local z to the direction z
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    return Geom("capsule", (r, L), tuple((a + b) / 2), matrix_to_rpy(R))


# ----------------------------------------------------------------------------- spec writing


@dataclass
class SpecData:
    name: str
    description: str
    urdf: str
    palm_link: str
    palm_origin: tuple
    palm_y: tuple
    palm_z: tuple
    fingertips: list  # (name, link, offset)
    keypoints: list  # (name, link, offset)  21, MANO order
    contacts: list  # (link, offset, normal, to | None, count)
    opened: dict
    dataset_joint_order: list | None = None
    notes: str = ""


def _tv(v) -> str:
    return "[" + ", ".join(_f(float(x)) for x in v) + "]"


def write_spec(s: SpecData) -> str:
    lines = [
        f"# Hand spec for {s.name!r}; written by `python -m g2g.hands.build_urdfs` (edit that script, not this file).",
        "# Keys are described in docs/add_a_hand.md.",
    ]
    if s.notes:
        lines += ["#", *[f"# {ln}" if ln else "#" for ln in s.notes.strip().splitlines()]]
    lines += [
        f'name = "{s.name}"',
        f'description = "{s.description}"',
        f'urdf = "{s.urdf}"',
        f'palm_link = "{s.palm_link}"',
        "",
        "# fingertips, thumb first then index..little (those the hand has)",
        "fingertips = [",
    ]
    for n, link, off in s.fingertips:
        lines.append(f'  {{ name = "{n}", link = "{link}", offset = {_tv(off)} }},')
    lines += ["]", "", "# 21 keypoints in MANO order: wrist, thumb (CMC, MCP, IP, tip), then MCP, PIP, DIP, tip per finger", "keypoints = ["]
    for n, link, off in s.keypoints:
        lines.append(f'  {{ name = "{n}", link = "{link}", offset = {_tv(off)} }},')
    lines += ["]", "", "# contact candidates on the pads: link, local offset, local outward normal;", "# with `to` and `count`, `count` points evenly spaced from offset to to", "contact_candidates = ["]
    for link, off, nrm, to, count in s.contacts:
        extra = f", to = {_tv(to)}, count = {count}" if to is not None else ""
        lines.append(f'  {{ link = "{link}", offset = {_tv(off)}, normal = {_tv(nrm)}{extra} }},')
    lines.append("]")
    if s.dataset_joint_order:
        lines += ["", "dataset_joint_order = [" + ", ".join(f'"{j}"' for j in s.dataset_joint_order) + "]"]
    lines += [
        "",
        "# canonical palm frame in palm_link coordinates: origin at the palm centre (on the palm surface),",
        "# +y toward the middle fingertip with the fingers open, +z out of the palm; x = y cross z",
        "[palm_frame]",
        f"origin = {_tv(s.palm_origin)}",
        f"y_axis = {_tv(s.palm_y)}",
        f"z_axis = {_tv(s.palm_z)}",
    ]
    if s.opened:
        lines += ["", "# joints of the open hand (others: 0 clamped into their limits)", "[opened_joints]"]
        for k, v in s.opened.items():
            lines.append(f'"{k}" = {_f(v)}')
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- human


def build_human():
    HL = 0.185  # hand length, wrist crease to middle fingertip (adult, ~50th percentile)
    # Buchholz et al. 1992 segment lengths / hand length: (metacarpal, proximal, middle, distal)
    ratios = {
        "index": (0.463, 0.245, 0.143, 0.097),
        "middle": (0.446, 0.266, 0.170, 0.108),
        "ring": (0.421, 0.244, 0.165, 0.107),
        "little": (0.414, 0.204, 0.117, 0.093),
    }
    thumb_ratios = (0.251, 0.196, 0.158)  # metacarpal, proximal, distal
    # MCP joint centres (palm link frame: x thumb side, y toward fingers, z out of the palm), splay (rad about -z)
    mcp = {
        "index": ((0.027, 0.085, 0.0), -0.10),
        "middle": ((0.009, 0.083, 0.0), -0.02),
        "ring": ((-0.009, 0.078, 0.0), 0.06),
        "little": ((-0.026, 0.070, 0.0), 0.14),
    }
    radii = {  # proximal, middle, distal phalanx radius
        "index": (0.0100, 0.0090, 0.0080),
        "middle": (0.0100, 0.0090, 0.0080),
        "ring": (0.0095, 0.0085, 0.0078),
        "little": (0.0085, 0.0078, 0.0070),
    }
    abd = {"index": (-0.35, 0.35), "middle": (-0.30, 0.30), "ring": (-0.30, 0.30), "little": (-0.45, 0.30)}
    flex_limits = [(-0.35, 1.57), (0.0, 1.75), (0.0, 1.40)]  # MCP, PIP, DIP
    palm_half_thickness = 0.013

    links = [
        Link(
            "palm",
            [
                Geom("box", (0.074, 0.080, 2 * palm_half_thickness), (0.0, 0.040, 0.0)),
                # heel of the hand / wrist
                Geom("capsule", (0.012, 0.044), (0.0, 0.006, 0.0), (0.0, math.pi / 2, 0.0)),
            ],
        )
    ]
    joints: list[Joint] = []
    keypoints = [("wrist", "palm", (0.0, 0.0, 0.0))]
    fingertips = []
    contacts = []
    finger_kp = []

    # thumb: CMC at the base of the thenar eminence, metacarpal at rest 40 deg from +y toward +x, 20 deg palmar
    L_mc, L_p, L_d = (r * HL for r in thumb_ratios)
    r_mc, r_p, r_d = 0.0125, 0.0110, 0.0095
    cmc = np.array([0.021, 0.020, 0.004])
    a, tilt = math.radians(40), math.radians(20)
    z0 = np.array([math.sin(a) * math.cos(tilt), math.cos(a) * math.cos(tilt), math.sin(tilt)])
    n = np.array([0.0, 0.0, 1.0])
    y0 = n - n.dot(z0) * z0
    y0 /= np.linalg.norm(y0)
    x0 = np.cross(y0, z0)
    R0 = np.stack([x0, y0, z0], axis=1)
    psi = math.radians(45)  # pronation of the thumb: its pad faces between the palm normal and the fingers
    curl_axis = (-math.cos(psi), math.sin(psi), 0.0)  # rotation about it moves the bone (z) toward the pad side
    pad = (math.sin(psi), math.cos(psi), 0.0)  # where the bone tip moves when flexing (= curl_axis x z): pad normal
    links += [
        Link("thumb_cmc", [], mass=0.002),
        Link("thumb_metacarpal", [capsule_between((0, 0, 0.004), (0, 0, L_mc), r_mc)]),
        Link("thumb_proximal", [capsule_between((0, 0, 0), (0, 0, L_p), r_p)]),
        Link("thumb_distal", [capsule_between((0, 0, 0), (0, 0, L_d - r_d), r_d)]),
        Link("thumb_tip", [], mass=0.001),
    ]
    joints += [
        Joint("thumb_cmc_abd", "palm", "thumb_cmc", tuple(cmc), matrix_to_rpy(R0), (-1.0, 0.0, 0.0), -0.35, 1.00),
        Joint("thumb_cmc_flex", "thumb_cmc", "thumb_metacarpal", axis=(0.0, 1.0, 0.0), lower=-0.50, upper=1.00),
        Joint("thumb_mcp", "thumb_metacarpal", "thumb_proximal", (0, 0, L_mc), axis=curl_axis, lower=-0.20, upper=1.00),
        Joint("thumb_ip", "thumb_proximal", "thumb_distal", (0, 0, L_p), axis=curl_axis, lower=-0.30, upper=1.40),
        Joint("thumb_tip_joint", "thumb_distal", "thumb_tip", (0, 0, L_d)),
    ]
    keypoints += [
        ("thumb_cmc", "thumb_metacarpal", (0, 0, 0)),
        ("thumb_mcp", "thumb_proximal", (0, 0, 0)),
        ("thumb_ip", "thumb_distal", (0, 0, 0)),
        ("thumb_tip", "thumb_tip", (0, 0, 0)),
    ]
    fingertips.append(("thumb", "thumb_tip", (0.0, 0.0, 0.0)))
    padv = np.array(pad)
    contacts += [
        ("thumb_distal", tuple(padv * r_d + [0, 0, 0.003]), pad, tuple(padv * r_d + [0, 0, L_d - r_d]), 3),
        ("thumb_proximal", tuple(padv * r_p + [0, 0, 0.008]), pad, tuple(padv * r_p + [0, 0, L_p - 0.008]), 2),
    ]

    for f, (mc_r, p_r, m_r, d_r) in ratios.items():
        Lp, Lm, Ld = p_r * HL, m_r * HL, d_r * HL
        rp, rm, rd = radii[f]
        pos, splay = mcp[f]
        links += [
            Link(f"{f}_knuckle", [], mass=0.002),
            Link(f"{f}_proximal", [capsule_between((0, 0, 0), (0, Lp, 0), rp)]),
            Link(f"{f}_middle", [capsule_between((0, 0, 0), (0, Lm, 0), rm)]),
            Link(f"{f}_distal", [capsule_between((0, 0, 0), (0, Ld - rd, 0), rd)]),
            Link(f"{f}_tip", [], mass=0.001),
        ]
        joints += [
            Joint(f"{f}_mcp_abd", "palm", f"{f}_knuckle", pos, (0, 0, splay), (0.0, 0.0, -1.0), *abd[f]),
            Joint(f"{f}_mcp_flex", f"{f}_knuckle", f"{f}_proximal", axis=(1.0, 0, 0), lower=flex_limits[0][0], upper=flex_limits[0][1]),
            Joint(f"{f}_pip", f"{f}_proximal", f"{f}_middle", (0, Lp, 0), axis=(1.0, 0, 0), lower=flex_limits[1][0], upper=flex_limits[1][1]),
            Joint(f"{f}_dip", f"{f}_middle", f"{f}_distal", (0, Lm, 0), axis=(1.0, 0, 0), lower=flex_limits[2][0], upper=flex_limits[2][1]),
            Joint(f"{f}_tip_joint", f"{f}_distal", f"{f}_tip", (0, Ld, 0)),
        ]
        finger_kp += [
            (f"{f}_mcp", f"{f}_proximal", (0, 0, 0)),
            (f"{f}_pip", f"{f}_middle", (0, 0, 0)),
            (f"{f}_dip", f"{f}_distal", (0, 0, 0)),
            (f"{f}_tip", f"{f}_tip", (0, 0, 0)),
        ]
        fingertips.append((f, f"{f}_tip", (0.0, 0.0, 0.0)))
        contacts += [
            (f"{f}_distal", (0, 0.003, rd), (0, 0, 1), (0, Ld - rd, rd), 3),
            (f"{f}_middle", (0, 0.006, rm), (0, 0, 1), (0, Lm - 0.006, rm), 2),
            (f"{f}_proximal", (0, 0.010, rp), (0, 0, 1), (0, Lp - 0.010, rp), 2),
        ]
    keypoints += finger_kp
    # palm pads: a 3 x 3 grid on the palm surface
    for x in (-0.022, 0.0, 0.022):
        contacts.append(("palm", (x, 0.025, palm_half_thickness), (0, 0, 1), (x, 0.065, palm_half_thickness), 3))
    spec = SpecData(
        name="human",
        description="Adult right human hand, 20 DoF, capsule phalanges (Buchholz et al. 1992 proportions, hand length 18.5 cm)",
        urdf="../urdf/human.urdf",
        palm_link="palm",
        palm_origin=(0.0, 0.045, palm_half_thickness),
        palm_y=(0.0, 1.0, 0.0),
        palm_z=(0.0, 0.0, 1.0),
        fingertips=fingertips,
        keypoints=keypoints,
        contacts=contacts,
        opened={},
        notes=(
            "Joint signs: flexion positive toward the palm; MCP abduction positive toward the thumb;\n"
            "thumb_cmc_abd positive lifts the thumb out of the palm plane, thumb_cmc_flex positive moves it\n"
            "toward the fingers. The palm link frame is the wrist, axes already canonical."
        ),
    )
    return links, joints, spec, 1000.0


# ----------------------------------------------------------------------------- allegro


def build_allegro():
    # Allegro v4 right: base_link frame has fingers along +z, palm normal +x, index at +y.
    links = [
        Link(
            "base_link",
            [
                Geom("box", (0.0414, 0.112, 0.0448), (-0.009, 0.0, -0.023)),
                Geom("box", (0.0414, 0.0538, 0.0428), (-0.009, -0.0253, -0.0667)),
                Geom("box", (0.0414, 0.0720, 0.013), (-0.0093, -0.00557, -0.08874)),
            ],
            mass=0.4154,
        )
    ]
    joints: list[Joint] = []
    W = 0.0196  # finger width (x) ; depth 0.0275 (y)
    tip_r = 0.012
    finger_bases = [  # (finger, first joint index, base origin xyz, rpy)
        ("index", 0, (0.0, 0.0435, -0.001542), (-0.08726646255, 0.0, 0.0)),
        ("middle", 4, (0.0, 0.0, 0.0007), (0.0, 0.0, 0.0)),
        ("ring", 8, (0.0, -0.0435, -0.001542), (0.08726646255, 0.0, 0.0)),
    ]
    limits = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
    keypoints = [("wrist", "base_link", (0.0, 0.0, -0.095))]
    finger_kp = {}
    fingertips = []
    contacts = []
    pad_x = W / 2  # pad surface of a phalanx box: +x face (the palm side)

    def tip_pad(link):  # on the fingertip capsule (cylinder z in [-0.008, 0], cap above): exact surface points
        return [
            (link, (tip_r, 0, -0.008), (1, 0, 0), None, 1),
            (link, (tip_r, 0, 0.0), (1, 0, 0), None, 1),
            (link, (tip_r * math.cos(0.5), 0, tip_r * math.sin(0.5)), (math.cos(0.5), 0, math.sin(0.5)), None, 1),
        ]
    for f, i0, xyz, rpy in finger_bases:
        n = [f"link_{i0 + k}.0" for k in range(4)]
        tip = f"link_{i0 + 3}.0_tip"
        links += [
            Link(n[0], [Geom("box", (W, 0.0275, 0.0164), (0, 0, 0.0082))], mass=0.0119),
            Link(n[1], [Geom("box", (W, 0.0275, 0.054), (0, 0, 0.027))], mass=0.065),
            Link(n[2], [Geom("box", (W, 0.0275, 0.0384), (0, 0, 0.0192))], mass=0.0355),
            Link(n[3], [Geom("box", (W, 0.0269, 0.022), (0, 0, 0.0047))], mass=0.0096),
            Link(tip, [Geom("capsule", (tip_r, 0.008), (0, 0, -0.004))], mass=0.0168),
        ]
        joints += [
            Joint(f"joint_{i0}.0", "base_link", n[0], xyz, rpy, (0, 0, 1), *limits[0]),
            Joint(f"joint_{i0 + 1}.0", n[0], n[1], (0, 0, 0.0164), axis=(0, 1, 0), lower=limits[1][0], upper=limits[1][1]),
            Joint(f"joint_{i0 + 2}.0", n[1], n[2], (0, 0, 0.054), axis=(0, 1, 0), lower=limits[2][0], upper=limits[2][1]),
            Joint(f"joint_{i0 + 3}.0", n[2], n[3], (0, 0, 0.0384), axis=(0, 1, 0), lower=limits[3][0], upper=limits[3][1]),
            Joint(f"joint_{i0 + 3}.0_tip", n[3], tip, (0, 0, 0.0267)),
        ]
        finger_kp[f] = [
            (f"{f}_mcp", n[1], (0, 0, 0)),
            (f"{f}_pip", n[2], (0, 0, 0)),
            (f"{f}_dip", n[3], (0, 0, 0)),
            (f"{f}_tip", tip, (0, 0, tip_r)),
        ]
        fingertips.append((f, tip, (0.0, 0.0, tip_r)))
        contacts += tip_pad(tip) + [
            (n[2], (pad_x, 0, 0.008), (1, 0, 0), (pad_x, 0, 0.032), 2),
            (n[1], (pad_x, 0, 0.012), (1, 0, 0), (pad_x, 0, 0.046), 2),
        ]
    # thumb
    links += [
        Link("link_12.0", [Geom("box", (0.0358, 0.034, 0.0455), (-0.0179, 0.009, 0.0145))], mass=0.0176),
        Link("link_13.0", [Geom("box", (W, 0.0275, 0.0177), (0, 0, 0.00885))], mass=0.0119),
        Link("link_14.0", [Geom("box", (W, 0.0275, 0.0514), (0, 0, 0.0257))], mass=0.038),
        Link("link_15.0", [Geom("box", (W, 0.0269, 0.04), (0, 0, 0.01125))], mass=0.0388),
        Link("link_15.0_tip", [Geom("capsule", (tip_r, 0.008), (0, 0, -0.004))], mass=0.0168),
    ]
    joints += [
        Joint("joint_12.0", "base_link", "link_12.0", (-0.0182, 0.019333, -0.045987), (0.0, -1.65806278845, -1.5707963259), (-1, 0, 0), 0.263, 1.396),
        Joint("joint_13.0", "link_12.0", "link_13.0", (-0.027, 0.005, 0.0399), axis=(0, 0, 1), lower=-0.105, upper=1.163),
        Joint("joint_14.0", "link_13.0", "link_14.0", (0, 0, 0.0177), axis=(0, 1, 0), lower=-0.189, upper=1.644),
        Joint("joint_15.0", "link_14.0", "link_15.0", (0, 0, 0.0514), axis=(0, 1, 0), lower=-0.162, upper=1.719),
        Joint("joint_15.0_tip", "link_15.0", "link_15.0_tip", (0, 0, 0.0423)),
    ]
    thumb_kp = [
        ("thumb_cmc", "link_12.0", (0, 0, 0)),
        ("thumb_mcp", "link_14.0", (0, 0, 0)),
        ("thumb_ip", "link_15.0", (0, 0, 0)),
        ("thumb_tip", "link_15.0_tip", (0, 0, tip_r)),
    ]
    fingertips.insert(0, ("thumb", "link_15.0_tip", (0.0, 0.0, tip_r)))
    contacts = tip_pad("link_15.0_tip") + [
        ("link_15.0", (pad_x, 0, 0.006), (1, 0, 0), (pad_x, 0, 0.028), 2),
        ("link_14.0", (pad_x, 0, 0.012), (1, 0, 0), (pad_x, 0, 0.042), 2),
    ] + contacts
    palm_x = -0.009 + 0.0414 / 2
    for y in (-0.035, 0.0, 0.035):
        contacts.append(("base_link", (palm_x, y, -0.040), (1, 0, 0), (palm_x, y, -0.006), 2))
    # Allegro has no little finger: its 4 keypoints repeat the ring finger's (documented in the spec).
    little = [(k.replace("ring", "little"), link, off) for k, link, off in finger_kp["ring"]]
    keypoints += thumb_kp + finger_kp["index"] + finger_kp["middle"] + finger_kp["ring"] + little
    spec = SpecData(
        name="allegro",
        description="Allegro Hand v4, right, 16 DoF (datasheet link lengths and joint limits)",
        urdf="../urdf/allegro.urdf",
        palm_link="base_link",
        palm_origin=(palm_x, 0.0, -0.0475),
        palm_y=(0.0, 0.0, 1.0),
        palm_z=(1.0, 0.0, 0.0),
        fingertips=fingertips,
        keypoints=keypoints,
        contacts=contacts,
        opened={"joint_12.0": 0.263},
        notes=(
            "Fingers: index = joints 0-3, middle = 4-7, ring = 8-11, thumb = 12-15.\n"
            "The hand has no little finger: keypoints 17-20 (little MCP, PIP, DIP, tip) repeat the ring\n"
            "finger's keypoints 13-16."
        ),
    )
    return links, joints, spec, 1000.0


# ----------------------------------------------------------------------------- shadow


def build_shadow():
    # Shadow E3M5 right, palm link frame: fingers along +z, palm normal -y, thumb at +x (wrist joints removed).
    links = [
        Link(
            "palm",
            [
                Geom("box", (0.062, 0.007, 0.090), (0.011, 0.0085, 0.042)),
                Geom("box", (0.036, 0.017, 0.090), (-0.002, -0.0035, 0.042)),
                Geom("box", (0.026, 0.017, 0.010), (0.029, -0.0035, 0.082)),
                Geom("box", (0.026, 0.014, 0.018), (0.0265, -0.001, 0.070), (0.2, 0.0, 0.25)),
                Geom("box", (0.021, 0.027, 0.016), (0.0315, -0.0085, 0.005)),
                Geom("box", (0.022, 0.005, 0.032), (0.0125, -0.015, 0.013), (0.0, 0.0, -0.48)),
                Geom("box", (0.018, 0.024, 0.004), (0.011, 0.0, 0.089)),
                Geom("box", (0.020, 0.024, 0.032), (-0.03, 0.0, 0.013)),
            ],
            mass=0.3,
        )
    ]
    joints: list[Joint] = []
    Lp, Lm, Ld = 0.045, 0.025, 0.026
    rp, rm, rd = 0.0095, 0.0090, 0.0085
    keypoints = [("wrist", "palm", (0.0, 0.0, 0.0))]
    finger_kp = []
    fingertips = []
    contacts = []
    j3, j2, j1 = (-0.261799387799, 1.57079632679), (0.0, 1.57079632679), (0.0, 1.57079632679)
    j4 = (-0.349065850399, 0.349065850399)
    fingers = [
        ("ff", "index", (0.033, 0.0, 0.095), (0, -1, 0)),
        ("mf", "middle", (0.011, 0.0, 0.099), (0, -1, 0)),
        ("rf", "ring", (-0.011, 0.0, 0.095), (0, 1, 0)),
        ("lf", "little", None, (0, 1, 0)),
    ]
    thumb_links = [
        Link("thbase", [Geom("sphere", (0.011,))], mass=0.010),
        Link("thproximal", [capsule_between((0, 0, 0), (0, 0, 0.038), 0.011)], mass=0.040),
        Link("thhub", [Geom("sphere", (0.010,))], mass=0.005),
        Link("thmiddle", [capsule_between((0, 0, 0), (0, 0, 0.032), 0.010)], mass=0.020),
        Link("thdistal", [capsule_between((0, 0, 0), (0, 0, 0.0275 - 0.0095), 0.0095)], mass=0.016),
        Link("thtip", [], mass=0.001),
    ]
    for p, f, base, ax4 in fingers:
        U = p.upper()
        parent = "palm"
        if base is None:
            links.append(Link("lfmetacarpal", [Geom("box", (0.018, 0.024, 0.040), (0.026986375, 0.0, 0.019), (0.0, 0.9599, 0.0))], mass=0.030))
            joints.append(Joint("LFJ5", "palm", "lfmetacarpal", (-0.033, 0.0, 0.02071), (0.0, -0.9599, 0.0), (1, 0, 0), 0.0, 0.785398163397, 2.0, 2.0))
            parent, base, rpy = "lfmetacarpal", (0.05397275, 0.0, 0.03779463), (0.0, 0.9599, 0.0)
        else:
            rpy = (0.0, 0.0, 0.0)
        links += [
            Link(f"{p}knuckle", [Geom("sphere", (0.009,))], mass=0.008),
            Link(f"{p}proximal", [capsule_between((0, 0, 0), (0, 0, Lp), rp)], mass=0.030),
            Link(f"{p}middle", [capsule_between((0, 0, 0), (0, 0, Lm), rm)], mass=0.017),
            Link(f"{p}distal", [capsule_between((0, 0, 0), (0, 0, Ld - rd), rd)], mass=0.012),
            Link(f"{p}tip", [], mass=0.001),
        ]
        joints += [
            Joint(f"{U}J4", parent, f"{p}knuckle", base, rpy, ax4, *j4, 2.0, 2.0),
            Joint(f"{U}J3", f"{p}knuckle", f"{p}proximal", axis=(1, 0, 0), lower=j3[0], upper=j3[1], effort=2.0, velocity=2.0),
            Joint(f"{U}J2", f"{p}proximal", f"{p}middle", (0, 0, Lp), axis=(1, 0, 0), lower=j2[0], upper=j2[1], effort=2.0, velocity=2.0),
            Joint(f"{U}J1", f"{p}middle", f"{p}distal", (0, 0, Lm), axis=(1, 0, 0), lower=j1[0], upper=j1[1], effort=2.0, velocity=2.0),
            Joint(f"{U}tip", f"{p}distal", f"{p}tip", (0, 0, Ld)),
        ]
        finger_kp += [
            (f"{f}_mcp", f"{p}proximal", (0, 0, 0)),
            (f"{f}_pip", f"{p}middle", (0, 0, 0)),
            (f"{f}_dip", f"{p}distal", (0, 0, 0)),
            (f"{f}_tip", f"{p}tip", (0, 0, 0)),
        ]
        fingertips.append((f, f"{p}tip", (0.0, 0.0, 0.0)))
        contacts += [
            (f"{p}distal", (0, -rd, 0.002), (0, -1, 0), (0, -rd, Ld - rd), 3),
            (f"{p}middle", (0, -rm, 0.006), (0, -1, 0), (0, -rm, Lm - 0.006), 2),
            (f"{p}proximal", (0, -rp, 0.010), (0, -1, 0), (0, -rp, Lp - 0.010), 2),
        ]
    links += thumb_links
    joints += [
        Joint("THJ5", "palm", "thbase", (0.034, -0.00858, 0.029), (-0.785398163397, 0.0, -1.57079632679), (0, 0, -1), -1.0471975512, 1.0471975512, 5.0, 4.0),
        Joint("THJ4", "thbase", "thproximal", axis=(0, 1, 0), lower=0.0, upper=1.2217304764, effort=3.0, velocity=4.0),
        Joint("THJ3", "thproximal", "thhub", (0, 0, 0.038), axis=(0, 1, 0), lower=-0.209439510239, upper=0.209439510239, effort=2.0, velocity=4.0),
        Joint("THJ2", "thhub", "thmiddle", axis=(1, 0, 0), lower=-0.698131700798, upper=0.698131700798, effort=2.0, velocity=2.0),
        Joint("THJ1", "thmiddle", "thdistal", (0, 0, 0.032), axis=(1, 0, 0), lower=-0.261799387799, upper=1.57079632679, effort=1.0, velocity=4.0),
        Joint("THtip", "thdistal", "thtip", (0, 0, 0.0275)),
    ]
    thumb_kp = [
        ("thumb_cmc", "thproximal", (0, 0, 0)),
        ("thumb_mcp", "thmiddle", (0, 0, 0)),
        ("thumb_ip", "thdistal", (0, 0, 0)),
        ("thumb_tip", "thtip", (0, 0, 0)),
    ]
    fingertips.insert(0, ("thumb", "thtip", (0.0, 0.0, 0.0)))
    contacts = [
        ("thdistal", (0, -0.0095, 0.002), (0, -1, 0), (0, -0.0095, 0.018), 3),
        ("thmiddle", (0, -0.010, 0.006), (0, -1, 0), (0, -0.010, 0.026), 2),
    ] + contacts
    # palm pads: 3 columns on the palm's front face (the box at x in [-0.020, 0.016], y = -0.012), 4 mm in
    # from its sides; beside it, the little-finger side above z = 0.029 is lfmetacarpal's and the thenar
    # side is recessed to the thumb base (columns at x = -0.025 and 0.022 were up to 6 mm off the surface)
    for x in (-0.016, -0.002, 0.012):
        contacts.append(("palm", (x, -0.012, 0.030), (0, -1, 0), (x, -0.012, 0.075), 3))
    keypoints += thumb_kp + finger_kp
    spec = SpecData(
        name="shadow",
        description="Shadow Dexterous Hand E3M5, right, 22 DoF (wrist joints left out; J1/J2 independent)",
        urdf="../urdf/shadow.urdf",
        palm_link="palm",
        palm_origin=(0.0, -0.012, 0.045),
        palm_y=(0.0, 0.0, 1.0),
        palm_z=(0.0, -1.0, 0.0),
        fingertips=fingertips,
        keypoints=keypoints,
        contacts=contacts,
        opened={},
        notes=(
            "Joint names follow Shadow's: FF/MF/RF J4..J1, LF J5..J1, TH J5..J1. In the real hand J1 and J2 of\n"
            "FF, MF, RF and LF are coupled; here they are independent joints within their limits."
        ),
    )
    return links, joints, spec, 1000.0


BUILDERS = {"human": build_human, "allegro": build_allegro, "shadow": build_shadow}


def build_all(urdf_dir: Path = URDF_DIR, spec_dir: Path = SPEC_DIR) -> list[Path]:
    """Write every built-in hand's URDF and spec; returns the written paths."""
    urdf_dir.mkdir(parents=True, exist_ok=True)
    spec_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, builder in BUILDERS.items():
        links, joints, spec, density = builder()
        header = f"{name}: generated by `python -m g2g.hands.build_urdfs`; collision primitives only, no visuals"
        up = urdf_dir / f"{name}.urdf"
        up.write_text(write_urdf(name, links, joints, density, header))
        sp = spec_dir / f"{name}.toml"
        sp.write_text(write_spec(spec))
        written += [up, sp]
    return written


def main() -> None:
    for p in build_all():
        print(p)


if __name__ == "__main__":
    main()
