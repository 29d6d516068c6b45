"""Checks a hand spec must pass (`g2g hands check SPEC.toml`), each with the number behind it.

* ``fk_vs_sapien``: link poses of our FK against SAPIEN's on random grasps (the physics test's view).
* ``fingers_covered``: every distal link with collision geometry is a finger's tip or listed in the
  spec's ``ignored_links``.
* ``palm_frame``: the convention of docs/add_a_hand.md, judged by the fingers that exist: the open
  fingers point +y, closing them (each joint toward the side the spec's ``[closing]`` table names, or,
  without one, the side inferred from the geometry: g2g.hands.closing) raises their tips in z, and the
  finger pads face +z. On failure it names the spec lines to change. The thumb is reported (its side gives the handedness) but not
  required to close toward +z: real thumbs oppose the fingers at very different angles.
* ``self_collision``: at most 1 % of the surface points lie (over 1 mm deep) inside another link at the
  open pose; links up to two joints apart (knuckles) or fixed together may overlap.
* ``contacts_on_surface``: every contact candidate lies on its link's collision surface, its normal
  pointing outward.
* ``joint_limits``: finite, non-empty ranges; the open joints inside them.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import torch

from g2g.geometry import g_from_pose, make_transform, random_rotations
from g2g.hands import load_hand
from g2g.hands.closing import closing_joints, infer_closing
from g2g.hands.init import draft_spec

FK_TOLERANCE = 1e-5
"""Largest FK position error (m) against SAPIEN (rotations count x 10 cm of lever)."""
SURFACE_TOLERANCE = 0.002
"""Largest distance (m) of a contact candidate from its link's collision surface."""
PENETRATION_MARGIN = 0.001
"""A surface point counts as inside another link when it is deeper than this (m)."""
SELF_COLLISION_SHARE = 0.01
"""Largest share of the hand's surface points inside other links at the open pose (touching neighbours)."""


@dataclasses.dataclass
class CheckResult:
    """One check: passed or not, and the number behind it."""

    name: str
    passed: bool
    value: str
    detail: str = ""
    fix: str = ""
    """Spec lines to change (printed under a failed check)."""


def fk_vs_sapien(hand: Any, n: int = 6, seed: int = 0) -> CheckResult:
    """Largest difference between our link poses and SAPIEN's."""
    try:
        import sapien
    except ImportError:
        return CheckResult("fk_vs_sapien", True, "skipped", "SAPIEN is not installed")

    gen = torch.Generator().manual_seed(seed)
    R = random_rotations(n, gen, dtype=torch.float64)
    t = torch.randn(n, 3, generator=gen, dtype=torch.float64) * 0.1
    g = g_from_pose(make_transform(R, t), hand.random_joints(n, gen).to(torch.float64)).to(hand.dtype)
    scene = sapien.Scene(systems=[sapien.physx.PhysxCpuSystem()])
    loader = scene.create_urdf_loader()
    loader.fix_root_link = True
    art = loader.load(str(hand.urdf_path))
    if art is None:
        return CheckResult("fk_vs_sapien", False, "not loaded", f"SAPIEN could not load {hand.urdf_path}")
    joints = [j.name for j in art.get_active_joints()]
    if sorted(joints) != sorted(hand.chain_joint_names):
        return CheckResult("fk_vs_sapien", False, "joints differ", f"SAPIEN {joints} vs ours {hand.chain_joint_names}")
    links = {link.name: link for link in art.get_links()}
    roots = hand.root_pose(g).detach().cpu().double().numpy()
    poses = hand.link_poses(g)
    q_all = hand.chain_joints(g[:, 9:]).detach().cpu().double().numpy()  # mimic joints follow their parents
    order = [hand.chain_joint_names.index(j) for j in joints]
    err = 0.0
    for b in range(n):
        art.set_root_pose(sapien.Pose(roots[b].astype(np.float32)))
        art.set_qpos(q_all[b, order].astype(np.float32))
        for name, link in links.items():
            if name not in poses:
                continue
            T_s = link.entity_pose.to_transformation_matrix()
            T_o = poses[name][b].detach().cpu().double().numpy()
            err = max(err, float(np.abs(T_s[:3, 3] - T_o[:3, 3]).max()), 0.1 * float(np.abs(T_s[:3, :3] - T_o[:3, :3]).max()))
    # float32 SAPIEN: allow its precision on top of ours
    return CheckResult("fk_vs_sapien", err < FK_TOLERANCE, f"max error {err:.2e} m", f"< {FK_TOLERANCE:g} m over {n} random grasps")


def _thumb_links(hand: Any) -> set[str]:
    return {hand.link_names[i] for i in hand.keypoint_link[1:5].tolist()} | {hand.fingertip_links[0]}


def palm_frame(hand: Any) -> CheckResult:
    """The palm-frame convention, judged by the non-thumb fingers."""
    g0 = hand.canonical_g()
    tips = hand.fingertips(g0).detach().double()
    fingers = tips[1:] if len(tips) > 1 else tips
    problems = []
    mean = fingers.mean(0)
    if not (fingers[:, 1] > 0).all() or not mean[1] > 0.03 or not mean[1] > 2 * abs(float(mean[0])):
        problems.append(f"open fingertips must point +y: mean tip ({100 * mean[0]:+.1f}, {100 * mean[1]:+.1f}) cm in (x, y)")
    closed = hand.fingertips(hand.canonical_g(closing_joints(hand))).detach().double()
    dz = (closed[:, 2] - tips[:, 2])
    dz_f = dz[1:] if len(dz) > 1 else dz
    if not (dz_f > 0).all() or not float(dz_f.median()) > 0.005:
        problems.append(f"closing must raise the fingertips in z: dz = {', '.join(f'{100 * float(v):+.1f}' for v in dz_f)} cm")
    cn = hand.contact_candidate_normals(g0).detach().double()
    thumb = _thumb_links(hand)
    pads = torch.tensor([c.link not in thumb and c.link != hand.palm_link for c in hand.spec.contact_candidates])
    facing = float((cn[pads, 2] > 0.5).double().mean()) if pads.any() else 1.0
    if facing < 0.75:
        problems.append(f"finger-pad normals must face +z: {100 * facing:.0f} % do")
    side = "right" if float(tips[0, 0]) > 0 else "left"
    value = (f"closing dz min {100 * float(dz_f.min()):+.1f} cm over {len(dz_f)} fingers, "
             f"pads facing +z {100 * facing:.0f} %, thumb dz {100 * float(dz[0]):+.1f} cm ({side} hand)")
    fix = suggest_palm_frame(hand) if problems else ""
    return CheckResult("palm_frame", not problems, value, "; ".join(problems), fix)


def _section(text: str, header: str) -> list[str]:
    """The key lines of one [table] of a drafted spec."""
    lines = text.splitlines()
    if header not in lines:
        return []
    out = []
    for line in lines[lines.index(header) + 1:]:
        if not line.strip() or line.startswith("["):
            break
        if not line.startswith("#"):
            out.append(line)
    return out


def suggest_palm_frame(hand: Any) -> str:
    """The spec lines that would pass: [closing] lines where the spec disagrees with the closing sides the
    geometry gives (g2g.hands.closing), and the palm frame `hands init` infers with the resulting sides."""
    closing = dict(hand.spec.closing) if hand.spec.closing is not None else None
    lines = [f"change these lines of {hand.spec.path}:"]
    if closing is not None:
        inferred = infer_closing(hand)
        wrong = [j for j, v in closing.items() if v != inferred[j]]
        if wrong:
            lines += ["[closing]  (the geometry closes these joints the other way)", *[f"{j} = {inferred[j]:+d}" for j in wrong]]
            closing.update({j: inferred[j] for j in wrong})
    try:
        draft = draft_spec(hand.source_urdf_path, hand.spec.path, hand.spec.name, closing=closing)
    except Exception as err:  # noqa: BLE001 - a suggestion must never hide the check's result
        return f"(no suggestion: drafting a spec from {hand.source_urdf_path.name} failed: {err})"
    lines += ["[palm_frame]", *_section(draft.text, "[palm_frame]")]
    return "\n".join(lines)


def self_collision(hand: Any) -> CheckResult:
    """Surface points of each link inside the primitives of links it is not jointed to, at the open pose."""
    g0 = hand.canonical_g()
    poses = {k: v.detach().double().numpy() for k, v in hand.link_poses(g0).items()}
    pts = hand.surface_points(g0).detach().double().numpy()
    owner = np.array([hand.link_names[i] for i in hand.surface_point_link.tolist()])
    neighbours = _jointed_pairs(hand)
    worst, total, pairs = ("", ""), 0, 0
    worst_n = 0
    for b, geo in hand.link_geometry.items():
        if not geo.primitives:
            continue
        T = poses[b]
        for a in set(owner.tolist()):
            if a == b or frozenset((a, b)) in neighbours:
                continue
            pairs += 1
            p = pts[owner == a]
            local = (p - T[:3, 3]) @ T[:3, :3]
            inside = np.zeros(len(p), bool)
            for prim in geo.primitives:
                inside |= prim.contains(local, margin=PENETRATION_MARGIN)
            n = int(inside.sum())
            total += n
            if n > worst_n:
                worst, worst_n = (a, b), n
    share = total / max(1, len(pts))
    value = f"{total} of {len(pts)} surface points ({100 * share:.2f} %) inside other links over {pairs} link pairs"
    detail = (f"worst: {worst_n} points of {worst[0]!r} inside {worst[1]!r}; " if total else "") + \
        f"pass <= {100 * SELF_COLLISION_SHARE:g} %"
    return CheckResult("self_collision", share <= SELF_COLLISION_SHARE, value, detail)


def _jointed_pairs(hand: Any) -> set[frozenset]:
    """Link pairs that may touch: joined by one joint, or by a chain whose links in between have no
    geometry (a two-axis knuckle through a massless link), or fixed to each other."""
    root = ET.parse(hand.urdf_path).getroot()
    parent = {j.find("child").get("link"): (j.find("parent").get("link"), j.get("type")) for j in root.findall("joint")}
    has_geo = {n for n, geo in hand.link_geometry.items() if geo.primitives}

    def body(link: str) -> str:  # links fixed together are one body
        while link in parent and parent[link][1] == "fixed":
            link = parent[link][0]
        return link

    def geometric_parent(link: str) -> str | None:
        """The nearest ancestor with geometry, skipping links without any."""
        link = parent[link][0] if link in parent else None
        while link is not None and link not in has_geo and link in parent:
            link = parent[link][0]
        return link

    links = hand.link_names
    near = {frozenset((a, geometric_parent(a))) for a in links if geometric_parent(a) is not None}
    near |= {frozenset((a, parent[a][0])) for a in links if a in parent}
    # a knuckle hub between two links (two joints apart) lets them overlap at the joint
    near |= {frozenset((a, parent[parent[a][0]][0])) for a in links if a in parent and parent[a][0] in parent}
    bodies = {frozenset((body(a), body(b))) for a, b in (tuple(p) for p in near if len(p) == 2)}
    return {frozenset((a, b)) for a in links for b in links
            if a != b and (body(a) == body(b) or frozenset((body(a), body(b))) in bodies)}


def distal_links(hand: Any) -> list[str]:
    """Links with collision geometry at the end of a movable chain: for every leaf of the URDF tree,
    itself or its nearest ancestor that has geometry, where a movable joint lies above it."""
    root = ET.parse(hand.urdf_path).getroot()
    parent = {j.find("child").get("link"): (j.find("parent").get("link"), j.get("type")) for j in root.findall("joint")}
    has_geo = {n for n, geo in hand.link_geometry.items() if geo.primitives}
    parents = {p for p, _ in parent.values()}
    out: list[str] = []
    for leaf in hand.link_names:
        if leaf in parents:
            continue
        link = leaf
        while link not in has_geo and link in parent:
            link = parent[link][0]
        up, movable = link, False
        while up in parent and not movable:
            movable, up = parent[up][1] != "fixed", parent[up][0]
        if link in has_geo and movable and link not in out:
            out.append(link)
    return out


def rigid_body(hand: Any, link: str) -> set[str]:
    """``link`` and every link fixed to it (directly or through other fixed joints)."""
    root = ET.parse(hand.urdf_path).getroot()
    fixed = [(j.find("parent").get("link"), j.find("child").get("link")) for j in root.findall("joint") if j.get("type") == "fixed"]
    body, grew = {link}, True
    while grew:
        grew = False
        for a, b in fixed:
            if (a in body) != (b in body):
                body |= {a, b}
                grew = True
    return body


def fingers_covered(hand: Any) -> CheckResult:
    """Every distal link with collision geometry is a finger's tip (its rigid body holds a fingertip link)
    or listed in the spec's ``ignored_links``: a finger the spec misses (Schunk SVH's little finger was
    dropped when ring and little share a chain) fails here instead of silently never touching anything."""
    tips, ignored = set(hand.fingertip_links), set(hand.spec.ignored_links)
    distal = distal_links(hand)
    missed = [d for d in distal if not rigid_body(hand, d) & (tips | ignored)]
    value = f"{len(distal) - len(missed)} of {len(distal)} distal links are fingertips or ignored"
    detail = ""
    if missed:
        detail = (f"not covered: {missed}; add each finger to fingertips (and keypoints, contact_candidates), "
                  f"or list it in the spec: ignored_links = [{', '.join(repr(m).replace(chr(39), chr(34)) for m in missed)}]")
    return CheckResult("fingers_covered", not missed, value, detail)


def contacts_on_surface(hand: Any) -> CheckResult:
    """Distance of each contact candidate to its link's collision mesh, and its normal against the face's."""
    import trimesh

    meshes = hand.link_meshes(sections=32)
    worst, worst_link, bad_normals = 0.0, "", 0
    for c in hand.spec.contact_candidates:
        mesh = meshes.get(c.link)
        if mesh is None:
            return CheckResult("contacts_on_surface", False, "no geometry", f"contact link {c.link!r} has no collision geometry")
        closest, dist, face = trimesh.proximity.closest_point(mesh, np.asarray([c.offset]))
        if float(dist[0]) > worst:
            worst, worst_link = float(dist[0]), c.link
        if float(np.dot(mesh.face_normals[face[0]], c.normal)) < 0.5:
            bad_normals += 1
    n = len(hand.spec.contact_candidates)
    ok = worst <= SURFACE_TOLERANCE and bad_normals <= 0.1 * n
    detail = f"farthest on {worst_link!r}" if worst > 0 else ""
    return CheckResult("contacts_on_surface", ok,
                       f"max distance {1000 * worst:.2f} mm, {bad_normals}/{n} normals off the surface normal",
                       f"<= {1000 * SURFACE_TOLERANCE:g} mm, normals within 60 deg; {detail}".rstrip("; "))


def joint_limits(hand: Any) -> CheckResult:
    """Every range finite and non-empty, the open joints inside."""
    lim = hand.joint_limits.detach().double()
    width = lim[:, 1] - lim[:, 0]
    bad = [hand.joint_names[i] for i in range(hand.dof) if not (math.isfinite(float(width[i])) and width[i] > 0)]
    q0 = hand.open_joints().double()
    outside = [hand.joint_names[i] for i in range(hand.dof) if not lim[i, 0] - 1e-9 <= q0[i] <= lim[i, 1] + 1e-9]
    i = int(torch.argmin(width))
    value = f"{hand.dof} joints, smallest range {float(width[i]):.3f} ({hand.joint_names[i]})"
    detail = "; ".join(x for x in (f"empty or infinite ranges: {bad}" if bad else "",
                                   f"open joints outside limits: {outside}" if outside else "") if x)
    return CheckResult("joint_limits", not bad and not outside, value, detail)


def check_hand(name_or_spec: str | Path) -> list[CheckResult]:
    """Load a hand (name or spec path; HandSpecError if it cannot be loaded) and run every check."""
    hand = load_hand(name_or_spec, dtype=torch.float64)
    return [fk_vs_sapien(hand), fingers_covered(hand), palm_frame(hand), self_collision(hand), contacts_on_surface(hand),
            joint_limits(hand)]


def format_results(results: list[CheckResult]) -> str:
    """One line per check: PASS/FAIL, name, the number, and what was expected or went wrong."""
    width = max(len(r.name) for r in results)
    lines = []
    for r in results:
        lines.append(f"{'PASS' if r.passed else 'FAIL'}  {r.name:<{width}}  {r.value}" + (f"  ({r.detail})" if r.detail else ""))
        if not r.passed and r.fix:
            lines += [f"      {line}" for line in r.fix.splitlines()]
    return "\n".join(lines)
