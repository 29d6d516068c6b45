"""Draft a hand spec from a URDF alone (`g2g hands init URDF --out SPEC.toml`).

Everything a spec needs is guessed from the kinematic tree and the collision geometry, and the
file says what was guessed and how to change it:

* palm link: the first link (following fixed joints from the root) where two or more chains of
  movable joints start -- one chain per finger;
* fingers: one per chain, split where a chain branches below a movable joint (Schunk SVH's ring
  and little finger); below its last movable joint a finger ends at the deepest leaf; the thumb is
  the chain whose name says so, else the one pointing furthest away from the others;
* closing side of each actuated joint: inferred from the geometry (g2g.hands.closing), written as the
  ``[closing]`` table; ``--closing JOINT=+|-`` overrides one;
* palm frame: +y along the mean direction of the other fingers (base to tip, open hand), +z the
  palm's thinnest extent signed toward where the fingers close, or the closing motion itself where
  that extent runs along the fingers or disagrees with it (claws, grippers); origin the palm's
  centre on that surface; ``--palm-frame`` overrides any of origin / y / z;
* keypoints: joint centres along each finger (the last three distinct ones), its tip, the wrist;
* contact candidates: surface points of the two distal links of each finger whose normals face the
  way the link moves when it closes, plus three on the palm.

It prints the link frames in palm coordinates so a wrong guess is easy to see.
"""

from __future__ import annotations

import math
import re
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.atomic import atomic_write_text
from g2g.hands.closing import closing_joints, infer_closing
from g2g.hands.model import HandConfig, HandModel
from g2g.hands.spec import KEYPOINT_NAMES, ContactPoint, HandSpec, HandSpecError, LinkPoint, load_spec, read_urdf_info

FINGER_NAMES = ("index", "middle", "ring", "little")


@dataclass
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    lower: float = 0.0
    upper: float = 0.0


@dataclass
class Draft:
    """A drafted spec: its TOML text and what was found (for the printout and the tests)."""

    text: str
    name: str
    palm_link: str
    fingers: dict[str, list[str]]  # finger name (thumb first) -> its links, base to tip
    handedness: str
    link_frames: dict[str, np.ndarray] = field(default_factory=dict)  # link -> (4, 4) in palm coordinates
    notes: list[str] = field(default_factory=list)
    closing: dict[str, int] = field(default_factory=dict)  # joint -> +1/-1/0 as written to [closing]


def _tree(urdf: Path) -> tuple[str, dict[str, list[_Joint]]]:
    root = ET.parse(urdf).getroot()
    joints = []
    for el in root.findall("joint"):
        lim = el.find("limit")
        lo = float(lim.get("lower", 0)) if lim is not None else 0.0
        hi = float(lim.get("upper", 0)) if lim is not None else 0.0
        if el.get("type") == "continuous":
            lo, hi = -math.pi, math.pi
        joints.append(_Joint(el.get("name", ""), el.get("type", ""), el.find("parent").get("link"),
                             el.find("child").get("link"), lo, hi))
    links = [el.get("name") for el in root.findall("link")]
    children: dict[str, list[_Joint]] = {n: [] for n in links}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    child_links = {j.child for j in joints}
    roots = [n for n in links if n not in child_links]
    if len(roots) != 1:
        raise HandSpecError(f"{urdf}: expected one root link, found {roots}")
    return roots[0], children


def _movable_below(link: str, children: dict[str, list[_Joint]]) -> bool:
    return any(j.kind != "fixed" or _movable_below(j.child, children) for j in children.get(link, []))


def _deepest_path(link: str, children: dict[str, list[_Joint]]) -> list[str]:
    best: list[str] = [link]
    for j in children.get(link, []):
        path = [link, *_deepest_path(j.child, children)]
        if len(path) > len(best):
            best = path
    return best


def _finger_chains(link: str, children: dict[str, list[_Joint]], prefix: list[str]) -> list[list[str]]:
    """The finger chains from ``link`` down, each from the palm's child to its tip link.

    A chain splits where two or more subtrees hold movable joints (Schunk SVH: ring and little finger
    share one link on a palm-arch joint), so every finger is found; below the last movable joint it
    ends along the deepest run of fixed links (the tip link)."""
    path = [*prefix, link]
    branches = [j for j in children.get(link, []) if j.kind != "fixed" or _movable_below(j.child, children)]
    if len(branches) >= 2:
        return [c for j in branches for c in _finger_chains(j.child, children, path)]
    if len(branches) == 1:
        return _finger_chains(branches[0].child, children, path)
    return [[*prefix, *_deepest_path(link, children)]]


def _find_palm(root: str, children: dict[str, list[_Joint]], urdf: Path) -> str:
    link = root
    while True:
        branches = [j for j in children.get(link, []) if j.kind != "fixed" or _movable_below(j.child, children)]
        if len(branches) >= 2:
            return link
        if len(branches) == 1 and branches[0].kind == "fixed":
            link = branches[0].child
            continue
        raise HandSpecError(f"{urdf}: no link fixed to the root where two or more fingers start "
                            f"(stopped at {link!r}); write palm_link by hand")


def _provisional(name: str, urdf: Path, palm: str, tips: list[str], frame: np.ndarray) -> Any:
    spec = HandSpec(name=name, path=urdf, urdf_path=urdf, palm_link=palm, palm_frame=frame,
                    fingertips=[LinkPoint(t, t, (0.0, 0.0, 0.0)) for t in tips],
                    keypoints=[LinkPoint(k, palm, (0.0, 0.0, 0.0)) for k in KEYPOINT_NAMES],
                    contact_candidates=[ContactPoint(palm, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))])
    return HandModel(HandConfig(name=name, num_surface_points=4096, min_points_per_link=32), spec=spec, dtype=torch.float64)


def _fps(points: np.ndarray, k: int) -> list[int]:
    """Farthest-point sample of k indices (first: the point nearest the mean)."""
    if len(points) == 0:
        return []
    picked = [int(np.argmin(np.linalg.norm(points - points.mean(0), axis=1)))]
    d = np.linalg.norm(points - points[picked[0]], axis=1)
    while len(picked) < min(k, len(points)):
        i = int(np.argmax(d))
        picked.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return picked


def _fmt(v: Any) -> str:
    return "[" + ", ".join(f"{float(x):.5g}" if abs(float(x)) > 1e-9 else "0" for x in v) + "]"


def parse_closing(items: list[str] | None, where: str = "--closing") -> dict[str, int]:
    """``["JOINT=+", "JOINT=-", "JOINT=0"]`` -> {joint: +1/-1/0}."""
    out: dict[str, int] = {}
    for item in items or []:
        joint, sep, sign = item.rpartition("=")
        value = {"+": 1, "+1": 1, "-": -1, "-1": -1, "0": 0}.get(sign.strip())
        if not sep or not joint or value is None:
            raise HandSpecError(f"{where} {item!r}: expected JOINT=+ or JOINT=- (or JOINT=0: takes no part in closing)")
        out[joint] = value
    return out


def parse_palm_frame(text: str | None, where: str = "--palm-frame") -> dict[str, np.ndarray]:
    """``"z=0,-1,0 y=0,0,1 origin=0,0,0.01"`` (any of the three keys, palm_link coordinates) -> {key: vector}."""
    out: dict[str, np.ndarray] = {}
    for item in (text or "").replace(";", " ").split():
        key, sep, value = item.partition("=")
        key = {"y": "y_axis", "z": "z_axis"}.get(key, key)
        try:
            vec = np.array([float(v) for v in value.split(",")])
        except ValueError:
            vec = np.zeros(0)
        if not sep or key not in ("origin", "y_axis", "z_axis") or vec.shape != (3,) or not np.isfinite(vec).all():
            raise HandSpecError(f"{where} {item!r}: expected origin=X,Y,Z, y=X,Y,Z or z=X,Y,Z (palm_link coordinates, m)")
        if key != "origin" and np.linalg.norm(vec) < 1e-9:
            raise HandSpecError(f"{where} {item!r}: zero axis")
        out[key] = vec
    return out


def _toml_key(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z0-9_\-]+", name) else '"' + name.replace('"', '\\"') + '"'


def draft_spec(urdf_path: str | Path, spec_path: str | Path, name: str | None = None,
               closing: dict[str, int] | None = None, palm_frame: dict[str, np.ndarray] | None = None) -> Draft:
    """Draft the spec of the hand in ``urdf_path`` as it would be written to ``spec_path``.

    ``closing``: joint -> +1/-1/0 overriding the inferred closing side (``--closing``); ``palm_frame``:
    any of origin / y_axis / z_axis (palm_link coordinates) overriding the inferred frame (``--palm-frame``).
    """
    urdf = Path(urdf_path).resolve()
    if not urdf.is_file():
        raise HandSpecError(f"URDF not found: {urdf}")
    info = read_urdf_info(urdf)
    name = name or re.sub(r"[^A-Za-z0-9_\-]", "_", info.robot_name or urdf.stem) or "my_hand"
    root, children = _tree(urdf)
    palm = _find_palm(root, children, urdf)
    chains = [c for j in children[palm] if j.kind != "fixed" or _movable_below(j.child, children)
              for c in _finger_chains(j.child, children, [])]
    tips = [c[-1] for c in chains]
    notes: list[str] = []

    # --- FK at the open pose in palm_link coordinates (the palm frame is the identity for now)
    hand = _provisional(name, urdf, palm, tips, np.eye(4))
    for j in closing or {}:
        if j not in hand.joint_names:
            what = f"a mimic joint (it follows {hand.mimic_joints[j].parent!r})" if j in hand.mimic_joints else "not a joint"
            raise HandSpecError(f"--closing {j}: {what} of {urdf.name}; actuated joints: {', '.join(hand.joint_names)}")
    g0 = hand.canonical_g()
    poses = {k: v.numpy() for k, v in hand.link_poses(g0).items()}
    sp = hand.surface_points(g0).numpy()
    sn = hand.surface_normals(g0).numpy()
    sl = np.array([hand.link_names[i] for i in hand.surface_point_link.tolist()])

    def extreme(links: list[str], direction: np.ndarray) -> np.ndarray:
        mask = np.isin(sl, links)
        if not mask.any():
            return poses[links[-1]][:3, 3]
        pts = sp[mask]
        return pts[np.argmax(pts @ direction)]

    base = [poses[c[0]][:3, 3] for c in chains]
    tip_pos = []
    for c, b in zip(chains, base):
        d = poses[c[-1]][:3, 3] - b
        d = d / max(np.linalg.norm(d), 1e-9)
        tip_pos.append(extreme(c, d))
    dirs = [(t - b) / max(np.linalg.norm(t - b), 1e-9) for t, b in zip(tip_pos, base)]

    # --- closing side of each joint, judged by the fingertips' extreme surface points (not the leaf origins)
    leaf = torch.tensor([hand.link_names.index(c[-1]) for c in chains])
    tip_local = torch.tensor(np.stack([poses[c[-1]][:3, :3].T @ (p - poses[c[-1]][:3, 3]) for c, p in zip(chains, tip_pos)]))

    def tips_of(g: torch.Tensor) -> torch.Tensor:
        T = hand.link_pose_tensor(g)[..., leaf, :, :]
        return (T[..., :3, :3] @ tip_local[..., None]).squeeze(-1) + T[..., :3, 3]

    inferred = infer_closing(hand, tips_of)
    signs = {**inferred, **(closing or {})}
    closed = {k: v.numpy() for k, v in hand.link_poses(hand.canonical_g(closing_joints(hand, signs))).items()}

    # --- which chain is the thumb
    named = [i for i, c in enumerate(chains) if any("thumb" in link.lower() or re.search(r"(^|_)th", link.lower()) for link in c)]
    if named:
        thumb = named[0]
        notes.append(f"thumb: the chain whose links are named so ({chains[thumb][-1]})")
    elif len(chains) >= 3:
        mean = np.mean(dirs, axis=0)
        thumb = int(np.argmin([d @ mean for d in dirs]))
        notes.append(f"thumb: the finger pointing furthest from the others ({chains[thumb][-1]}); no link is named 'thumb'")
    else:
        thumb = 0
        notes.append(f"thumb: {len(chains)} fingers, the first ({chains[0][-1]}) plays the thumb")
    others = [i for i in range(len(chains)) if i != thumb] or [thumb]

    # --- palm frame: y along the fingers, z out of the palm toward where the fingers close, origin on the palm
    y = np.mean([dirs[i] for i in others], axis=0)
    y = y / max(np.linalg.norm(y), 1e-9)
    palm_pts = sp[sl == palm] if (sl == palm).any() else np.array([poses[palm][:3, 3]])
    move = np.sum([closed[chains[i][-1]][:3, 3] - poses[chains[i][-1]][:3, 3] for i in others], axis=0)
    move_perp = move - (move @ y) * y
    if len(palm_pts) >= 3:
        centred = palm_pts - palm_pts.mean(0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        z = vt[-1]
    else:
        z = np.cross(y, [1.0, 0, 0]) if abs(y[0]) < 0.9 else np.cross(y, [0, 1.0, 0])
    z = z - (z @ y) * y
    along = np.linalg.norm(z) < 0.5  # the palm's thin direction runs along the fingers (a claw)
    if np.linalg.norm(z) < 1e-6:  # take any normal
        z = np.cross(y, [1.0, 0, 0]) if abs(y[0]) < 0.9 else np.cross(y, [0, 1.0, 0])
    z = z / np.linalg.norm(z)
    if move @ z < 0:
        z = -z
    if np.linalg.norm(move_perp) > 1e-3 and (along or (move_perp @ z) < 0.5 * np.linalg.norm(move_perp)):
        # the palm's thin side is not where the fingers close (a claw whose fingers stand out of the palm,
        # a gripper): z is the closing motion itself
        z = move_perp / np.linalg.norm(move_perp)
        notes.append("palm frame: +z along the closing motion of the fingertips (the palm's thinnest extent is not where they close)")
    if palm_frame:
        if "z_axis" in palm_frame:
            z = palm_frame["z_axis"] / np.linalg.norm(palm_frame["z_axis"])
        if "y_axis" in palm_frame:
            y = palm_frame["y_axis"]
        y = y - (y @ z) * z
        if np.linalg.norm(y) < 1e-6:
            raise HandSpecError("--palm-frame: y is parallel to z; give both y=... and z=...")
        y = y / np.linalg.norm(y)
        notes.append(f"palm frame: {', '.join(sorted(palm_frame))} from --palm-frame")
    x = np.cross(y, z)
    handedness = "right" if (tip_pos[thumb] - palm_pts.mean(0)) @ x > 0 else "left"
    R = np.stack([x, y, z], axis=1)
    local = (palm_pts - palm_pts.mean(0)) @ R
    origin = palm_pts.mean(0) + R @ np.array([0.0, 0.0, float(np.percentile(local[:, 2], 98))])
    # put the origin at the middle of the finger bases across the palm (x), halfway up to them (y)
    across = [(base[i] - origin) @ x for i in others]
    origin = origin + x * float(np.mean(across)) * (len(others) > 1)
    if palm_frame and "origin" in palm_frame:
        origin = np.asarray(palm_frame["origin"], dtype=float)
    frame = np.eye(4)
    frame[:3, :3], frame[:3, 3] = R, origin

    def to_palm(p: np.ndarray) -> np.ndarray:
        return R.T @ (p - origin)

    # order the other fingers across the palm from the thumb's side (index nearest the thumb)
    side = 1.0 if handedness == "right" else -1.0
    if len(chains) > 1:
        others.sort(key=lambda i: -side * float((base[i] - origin) @ x))
    fingers = {"thumb": chains[thumb]}
    finger_names = list(FINGER_NAMES) + [f"finger{k}" for k in range(5, 5 + len(others))]
    for k, i in enumerate(others):
        fingers[finger_names[k]] = chains[i]

    def in_link(link: str, p: np.ndarray) -> np.ndarray:
        T = poses[link]
        return T[:3, :3].T @ (p - T[:3, 3])

    def dir_in_link(link: str, v: np.ndarray) -> np.ndarray:
        return poses[link][:3, :3].T @ v

    # --- fingertips (thumb first)
    tip_of = {fname: tip_pos[chains.index(links)] for fname, links in fingers.items()}
    ft_lines = [f'  {{ name = "{f}", link = "{links[-1]}", offset = {_fmt(in_link(links[-1], tip_of[f]))} }},'
                for f, links in fingers.items()]

    # --- keypoints: joint centres along each finger
    def joints_of(links: list[str]) -> list[str]:
        """Links whose origin is a distinct movable-joint centre along the finger (child links of movable joints)."""
        movable = {j.child for js in children.values() for j in js if j.kind != "fixed"}
        out: list[str] = []
        for link in links:
            if link in movable and (not out or np.linalg.norm(poses[link][:3, 3] - poses[out[-1]][:3, 3]) > 0.005):
                out.append(link)
        return out

    kp_lines = [f'  {{ name = "wrist", link = "{palm}", offset = '
                f'{_fmt(origin + y * float(np.min(local[:, 1])) if len(local) else origin)} }},']
    kp_comment = []
    for fname in ("thumb", *FINGER_NAMES):
        source = fname
        if fname not in fingers:  # fewer fingers than MANO: repeat the last one
            source = [f for f in fingers if f != "thumb"][-1] if len(fingers) > 1 else "thumb"
            kp_comment.append(f"{fname} repeats {source}")
        links = fingers[source]
        centres = joints_of(links)
        while len(centres) < 3:  # too few joints: repeat the first
            centres = [centres[0] if centres else links[0], *centres]
        joint_names = ("cmc", "mcp", "ip") if fname == "thumb" else ("mcp", "pip", "dip")
        for jn, link in zip(joint_names, centres[-3:]):
            kp_lines.append(f'  {{ name = "{fname}_{jn}", link = "{link}", offset = [0, 0, 0] }},')
        kp_lines.append(f'  {{ name = "{fname}_tip", link = "{links[-1]}", offset = {_fmt(in_link(links[-1], tip_of[source]))} }},')

    # --- contact candidates: pads of the two distal links with geometry, and the palm
    cc_lines = []
    for fname, links in fingers.items():
        with_geo = [link for link in links if (sl == link).any()][-2:]
        for link in with_geo:
            mask = sl == link
            pts, nrm = sp[mask], sn[mask]
            if fname == "thumb":  # the thumb's pad faces where it moves when the hand closes
                moved = closed[link][:3, :3] @ in_link(link, pts.mean(0)) + closed[link][:3, 3] - pts.mean(0)
                if np.linalg.norm(moved) < 1e-6:
                    continue
                d = moved / np.linalg.norm(moved)
            else:  # finger pads face out of the palm (+z) in the open hand
                d = z
            pad = (nrm @ d) > 0.7
            if not pad.any():
                continue
            for i in _fps(pts[pad], 3):
                p, n = pts[pad][i], nrm[pad][i]
                cc_lines.append(f'  {{ link = "{link}", offset = {_fmt(in_link(link, p))}, '
                                f'normal = {_fmt(dir_in_link(link, n))} }},  # {fname}')
    palm_mask = (sl == palm) & ((sn @ z) > 0.8) & ((sp - origin) @ z > -0.005)
    for i in _fps(sp[palm_mask], 3):
        p, n = sp[palm_mask][i], sn[palm_mask][i]
        cc_lines.append(f'  {{ link = "{palm}", offset = {_fmt(in_link(palm, p))}, normal = {_fmt(dir_in_link(palm, n))} }},  # palm')
    if not cc_lines:
        raise HandSpecError(f"{urdf}: found no pad-side surface points for contact candidates; write them by hand")

    # URDF path relative to the spec
    spec_dir = Path(spec_path).resolve().parent
    try:
        rel = Path(__import__("os").path.relpath(urdf, spec_dir))
    except ValueError:
        rel = urdf
    finger_list = ", ".join(f"{f} = {links[-1]}" for f, links in fingers.items())
    text = "\n".join([
        f"# Hand spec drafted by `g2g hands init {urdf.name}`: check every guess, then run `g2g hands check` on this file.",
        "# Keys are described in docs/add_a_hand.md.",
        "#",
        f"# Guessed: palm link {palm!r} (where the finger chains start); fingers {finger_list};",
        *[f"# {n}." for n in notes],
        f"# The palm frame puts the thumb on {'+x' if handedness == 'right' else '-x'}: a {handedness} hand.",
        f'name = "{name}"',
        f'description = "{name}, {info.robot_name or urdf.stem}: {hand.dof} DoF (spec drafted by g2g hands init)"',
        f'urdf = "{rel.as_posix()}"',
        f'palm_link = "{palm}"',
        "",
        "# fingertips, thumb first then index..little: the finger's extreme surface point along it, in the leaf link's frame",
        "fingertips = [",
        *ft_lines,
        "]",
        "",
        "# 21 keypoints in MANO order: joint centres (the last three distinct ones of each finger) and tips"
        + (f"; {', '.join(kp_comment)}" if kp_comment else ""),
        "keypoints = [",
        *kp_lines,
        "]",
        "",
        "# contact candidates: surface points whose outward normal faces the way the link moves when the hand closes",
        "contact_candidates = [",
        *cc_lines,
        "]",
        "",
        "# canonical palm frame in palm_link coordinates: +y along the fingers (their mean direction, open hand),",
        "# +z out of the palm (its thinnest extent, toward where the fingers close), origin on the palm surface.",
        "# If `g2g hands check` fails the palm-frame check, fix these three lines first.",
        "[palm_frame]",
        f"origin = {_fmt(origin)}",
        f"y_axis = {_fmt(y)}",
        f"z_axis = {_fmt(z)}",
        "",
        "# the side each actuated joint closes the hand to (+1 / -1), 0: no part in closing (spread, abduction);",
        "# inferred from the geometry (toward the palm's grasp centre and each other); `hands check` closes the hand",
        "# with it. Override one with `g2g hands init --closing JOINT=+|-`.",
        "[closing]",
        *[f"{_toml_key(j)} = {v:+d}" + ("  # --closing" if j in (closing or {}) and closing[j] != inferred[j] else "")
          for j, v in signs.items()],
        "",
        "# joints of the open hand (others: 0 clamped into their limits); add lines like \"joint\" = value",
        "[opened_joints]",
        "",
    ])
    link_frames = {}
    Tinv = np.linalg.inv(frame)
    for k, T in poses.items():
        link_frames[k] = Tinv @ T
    return Draft(text=text, name=name, palm_link=palm, fingers=fingers, handedness=handedness,
                 link_frames=link_frames, notes=notes, closing=signs)


def format_link_frames(draft: Draft) -> str:
    """Link origins and axes in palm coordinates (cm), one line per link."""
    lines = ["link frames in palm coordinates of the drafted spec (open hand; cm; +y fingers, +z out of the palm):"]
    for link, T in draft.link_frames.items():
        o = 100 * T[:3, 3]
        lines.append(f"  {link:<24} origin ({o[0]:+7.2f} {o[1]:+7.2f} {o[2]:+7.2f})  "
                     f"z-axis ({T[0, 2]:+.2f} {T[1, 2]:+.2f} {T[2, 2]:+.2f})")
    return "\n".join(lines)


def write_draft(urdf_path: str | Path, out: str | Path, name: str | None = None, force: bool = False,
                closing: dict[str, int] | None = None, palm_frame: dict[str, np.ndarray] | None = None) -> Draft:
    """Draft the spec and write it to ``out`` (atomically; an existing file only with ``force``)."""
    out = Path(out)
    if out.exists() and not force:
        raise HandSpecError(f"{out} exists; pass --force to overwrite it")
    draft = draft_spec(urdf_path, out, name, closing=closing, palm_frame=palm_frame)
    with tempfile.TemporaryDirectory() as tmp:  # the draft must load before it is written
        probe = Path(tmp) / "draft.toml"
        urdf_abs = Path(urdf_path).resolve().as_posix()
        probe.write_text(re.sub(r'^urdf = ".*"$', f'urdf = "{urdf_abs}"', draft.text, count=1, flags=re.M))
        load_spec(probe)
    atomic_write_text(out, draft.text)
    return draft
