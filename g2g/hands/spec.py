"""Hand spec files: the small TOML beside a URDF that says how to read the hand.

A spec names the URDF, the palm link and the canonical palm frame, the fingertips,
the 21 MANO-order keypoints, the contact candidates on the finger pads, and
optionally the dataset joint order and the open-hand joints. Every key is
described in ``docs/add_a_hand.md``. :func:`load_spec` checks every key and
every link/joint name against the URDF, and fails with one :class:`HandSpecError`
naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from g2g import registry
from g2g.frames import rpy_to_matrix

NUM_KEYPOINTS = 21
KEYPOINT_NAMES: tuple[str, ...] = ("wrist",) + tuple(
    f"{finger}_{joint}"
    for finger, joints in (
        ("thumb", ("cmc", "mcp", "ip", "tip")),
        ("index", ("mcp", "pip", "dip", "tip")),
        ("middle", ("mcp", "pip", "dip", "tip")),
        ("ring", ("mcp", "pip", "dip", "tip")),
        ("little", ("mcp", "pip", "dip", "tip")),
    )
    for joint in joints
)
"""MANO keypoint order: wrist, thumb (CMC, MCP, IP, tip), then MCP, PIP, DIP, tip of index..little."""

_TOP_KEYS = {
    "name": "registered hand name",
    "description": "one line shown by `g2g hands list`",
    "urdf": "URDF path, relative to the spec file",
    "palm_link": "link the palm frame is attached to",
    "palm_frame": "table: origin, and rpy or y_axis + z_axis",
    "fingertips": "list of {name, link, offset}",
    "keypoints": "list of 21 {name, link, offset} in MANO order",
    "contact_candidates": "list of {link, offset, normal[, to, count]}",
    "dataset_joint_order": "joint names in the external dataset's dof order",
    "opened_joints": "table joint name -> value of the open hand",
    "closing": "table joint name -> +1 / -1 (the sign that closes the hand) or 0 (no part in closing)",
    "ignored_links": "links with collision geometry that are no finger (hands check skips them)",
}


class HandSpecError(ValueError):
    """A hand spec that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class LinkPoint:
    """A point fixed to a link: ``offset`` in the link frame."""

    name: str
    link: str
    offset: tuple[float, float, float]


@dataclass(frozen=True)
class ContactPoint:
    """A contact candidate: a point and its outward normal, both in the link frame."""

    link: str
    offset: tuple[float, float, float]
    normal: tuple[float, float, float]


@dataclass(frozen=True)
class MimicJoint:
    """A URDF ``<mimic>`` joint: ``q[joint] = multiplier * q[parent] + offset`` (no degree of freedom of its own)."""

    joint: str
    parent: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class UrdfInfo:
    """What the spec checker needs from a URDF: link names, movable joints and their limits."""

    robot_name: str
    links: tuple[str, ...]
    joints: dict[str, tuple[str, float, float]]  # movable joint -> (type, lower, upper)
    mimic: dict[str, MimicJoint] = field(default_factory=dict)  # mimic joint -> its rule

    @property
    def actuated(self) -> list[str]:
        """Movable joints that are no mimic joints (the hand's degrees of freedom), in file order."""
        return [j for j in self.joints if j not in self.mimic]


def mimic_sources(names: list[str], actuated: list[str], mimic: dict[str, MimicJoint]) -> tuple[list[int], list[float], list[float]]:
    """For each joint of ``names``: (index into ``actuated``, multiplier, offset) with
    ``q[name] = multiplier * q_actuated[index] + offset``, following chains of mimic joints."""
    index, mult, off = [], [], []
    for name in names:
        m, o, seen = 1.0, 0.0, set()
        while name in mimic:
            if name in seen:
                raise HandSpecError(f"mimic joints form a cycle through {name!r}")
            seen.add(name)
            rule = mimic[name]
            m, o = m * rule.multiplier, o + m * rule.offset
            name = rule.parent
        if name not in actuated:
            raise HandSpecError(f"joint {name!r} is neither actuated nor a mimic joint")
        index.append(actuated.index(name))
        mult.append(m)
        off.append(o)
    return index, mult, off


@dataclass
class HandSpec:
    """A parsed, checked hand spec."""

    name: str
    path: Path
    urdf_path: Path
    palm_link: str
    palm_frame: np.ndarray  # (4, 4) canonical palm frame in palm_link coordinates
    fingertips: list[LinkPoint]
    keypoints: list[LinkPoint]
    contact_candidates: list[ContactPoint]
    description: str = ""
    dataset_joint_order: list[str] | None = None
    opened_joints: dict[str, float] = field(default_factory=dict)
    closing: dict[str, int] | None = None  # joint -> +1 / -1 / 0; None: inferred from the geometry (g2g.hands.closing)
    ignored_links: list[str] = field(default_factory=list)


def read_urdf_info(urdf_path: Path) -> UrdfInfo:
    """Link names and movable joints (with limits) of a URDF file."""
    try:
        root = ET.parse(urdf_path).getroot()
    except FileNotFoundError:
        raise HandSpecError(f"URDF not found: {urdf_path}") from None
    except ET.ParseError as err:
        raise HandSpecError(f"cannot parse URDF {urdf_path}: {err}") from None
    links = tuple(el.get("name", "") for el in root.findall("link"))
    joints: dict[str, tuple[str, float, float]] = {}
    mimic: dict[str, MimicJoint] = {}
    for el in root.findall("joint"):
        jtype = el.get("type", "")
        if jtype == "fixed":
            continue
        if jtype not in ("revolute", "continuous", "prismatic"):
            raise HandSpecError(f"URDF {urdf_path}: joint {el.get('name')!r} has unsupported type {jtype!r}")
        lim = el.find("limit")
        if jtype == "continuous" or lim is None or lim.get("lower") is None:
            lo, hi = (-math.pi, math.pi)
        else:
            lo, hi = float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0))
        joints[el.get("name", "")] = (jtype, lo, hi)
        mim = el.find("mimic")
        if mim is not None:
            try:
                mimic[el.get("name", "")] = MimicJoint(el.get("name", ""), mim.get("joint", ""),
                                                       float(mim.get("multiplier", 1.0)), float(mim.get("offset", 0.0)))
            except ValueError:
                raise HandSpecError(f"URDF {urdf_path}: joint {el.get('name')!r}: <mimic> multiplier/offset must be numbers") from None
    for m in mimic.values():
        if m.parent not in joints:
            raise HandSpecError(f"URDF {urdf_path}: joint {m.joint!r} mimics {m.parent!r}, which is not a movable joint")
    info = UrdfInfo(root.get("name", ""), links, joints, mimic)
    try:
        mimic_sources(list(mimic), info.actuated, mimic)
    except HandSpecError as err:
        raise HandSpecError(f"URDF {urdf_path}: {err}") from None
    return info


def _vec3(value: Any, where: str) -> tuple[float, float, float]:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise HandSpecError(f"{where}: expected 3 numbers, got {value!r}")
    if not all(math.isfinite(v) for v in value):  # TOML has nan and inf: FK would carry them into every grasp
        raise HandSpecError(f"{where}: expected 3 finite numbers, got {value!r}")
    return (float(value[0]), float(value[1]), float(value[2]))




def _palm_frame(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, dict):
        raise HandSpecError(f"{where}: expected a table with origin and rpy or y_axis + z_axis")
    allowed = {"origin", "rpy", "y_axis", "z_axis"}
    for k in value:
        if k not in allowed:
            raise HandSpecError(f"{where}: unknown key {k!r}{registry.suggest(k, allowed)}; allowed: {', '.join(sorted(allowed))}")
    T = np.eye(4)
    T[:3, 3] = _vec3(value.get("origin", [0.0, 0.0, 0.0]), f"{where}.origin")
    if "rpy" in value:
        if "y_axis" in value or "z_axis" in value:
            raise HandSpecError(f"{where}: give either rpy or y_axis + z_axis, not both")
        T[:3, :3] = rpy_to_matrix(_vec3(value["rpy"], f"{where}.rpy"))
    elif "y_axis" in value and "z_axis" in value:
        y = np.array(_vec3(value["y_axis"], f"{where}.y_axis"))
        z = np.array(_vec3(value["z_axis"], f"{where}.z_axis"))
        nz = np.linalg.norm(z)
        if nz < 1e-9:
            raise HandSpecError(f"{where}.z_axis: zero vector")
        z = z / nz
        y = y - y.dot(z) * z  # keep z exact, make y orthogonal to it
        ny = np.linalg.norm(y)
        if ny < 1e-6:
            raise HandSpecError(f"{where}: y_axis is parallel to z_axis")
        y = y / ny
        T[:3, :3] = np.stack([np.cross(y, z), y, z], axis=1)
    else:
        raise HandSpecError(f"{where}: missing rotation: give rpy or both y_axis and z_axis")
    return T


def _table_list(value: Any, where: str) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise HandSpecError(f"{where}: expected a list of tables")
    return value


def _check_keys(entry: dict, allowed: set[str], required: set[str], where: str) -> None:
    for k in entry:
        if k not in allowed:
            raise HandSpecError(f"{where}: unknown key {k!r}{registry.suggest(k, allowed)}; allowed: {', '.join(sorted(allowed))}")
    for k in sorted(required):
        if k not in entry:
            raise HandSpecError(f"{where}: missing key {k!r}")


def _link(name: Any, info: UrdfInfo, where: str) -> str:
    if not isinstance(name, str) or name not in info.links:
        raise HandSpecError(f"{where}: unknown link {name!r}{registry.suggest(name, info.links)}")
    return name


def load_spec(path: str | Path) -> HandSpec:
    """Parse and check a hand spec TOML file (and the link/joint names against its URDF)."""
    path = Path(path).resolve()
    src = str(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise HandSpecError(f"hand spec not found: {path}") from None
    except tomllib.TOMLDecodeError as err:
        raise HandSpecError(f"cannot parse hand spec {path}: {err}") from None
    except UnicodeDecodeError:
        raise HandSpecError(f"cannot parse hand spec {path}: not UTF-8 text (a TOML file is UTF-8)") from None
    except OSError as err:  # a folder, unreadable
        raise HandSpecError(f"cannot read hand spec {path}: {err.strerror or type(err).__name__}") from None

    for k in data:
        if k not in _TOP_KEYS:
            raise HandSpecError(f"{src}: unknown key {k!r}{registry.suggest(k, _TOP_KEYS)}; allowed: {', '.join(_TOP_KEYS)}")
    for k in ("name", "urdf", "palm_link", "palm_frame", "fingertips", "keypoints", "contact_candidates"):
        if k not in data:
            raise HandSpecError(f"{src}: missing key {k!r} ({_TOP_KEYS[k]})")
    name = data["name"]
    if not isinstance(name, str) or not name or any(c.isspace() for c in name):
        raise HandSpecError(f"{src} [name]: expected a non-empty name without spaces, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise HandSpecError(f"{src} [description]: expected a string")
    if not isinstance(data["urdf"], str):
        raise HandSpecError(f"{src} [urdf]: expected a path string")
    urdf_path = (path.parent / data["urdf"]).resolve()
    if not urdf_path.is_file():
        raise HandSpecError(f"{src} [urdf]: URDF not found: {urdf_path}")
    info = read_urdf_info(urdf_path)

    palm_link = _link(data["palm_link"], info, f"{src} [palm_link]")
    palm_frame = _palm_frame(data["palm_frame"], f"{src} [palm_frame]")

    fingertips = []
    for i, e in enumerate(data["fingertips"] if isinstance(data["fingertips"], list) else [None]):
        where = f"{src} [fingertips[{i}]]"
        if isinstance(e, str):
            e = {"name": e, "link": e}
        if not isinstance(e, dict):
            raise HandSpecError(f"{where}: expected a link name or a table {{name, link, offset}}")
        _check_keys(e, {"name", "link", "offset"}, {"link"}, where)
        link = _link(e["link"], info, where)
        fingertips.append(LinkPoint(str(e.get("name", link)), link, _vec3(e.get("offset", [0, 0, 0]), f"{where}.offset")))
    if not fingertips:
        raise HandSpecError(f"{src} [fingertips]: at least one fingertip is needed")

    keypoints = []
    for i, e in enumerate(_table_list(data["keypoints"], f"{src} [keypoints]")):
        where = f"{src} [keypoints[{i}]]"
        _check_keys(e, {"name", "link", "offset"}, {"link"}, where)
        link = _link(e["link"], info, where)
        keypoints.append(LinkPoint(str(e.get("name", KEYPOINT_NAMES[i] if i < NUM_KEYPOINTS else "")), link, _vec3(e.get("offset", [0, 0, 0]), f"{where}.offset")))
    if len(keypoints) != NUM_KEYPOINTS:
        raise HandSpecError(
            f"{src} [keypoints]: expected {NUM_KEYPOINTS} keypoints in MANO order ({', '.join(KEYPOINT_NAMES)}), got {len(keypoints)}; "
            "a hand with fewer fingers repeats (or extrapolates) keypoints"
        )

    contacts = []
    for i, e in enumerate(_table_list(data["contact_candidates"], f"{src} [contact_candidates]")):
        where = f"{src} [contact_candidates[{i}]]"
        _check_keys(e, {"link", "offset", "normal", "to", "count"}, {"link", "offset", "normal"}, where)
        link = _link(e["link"], info, where)
        a = np.array(_vec3(e["offset"], f"{where}.offset"))
        n = np.array(_vec3(e["normal"], f"{where}.normal"))
        if np.linalg.norm(n) < 1e-9:
            raise HandSpecError(f"{where}.normal: zero vector")
        n = n / np.linalg.norm(n)
        if ("to" in e) != ("count" in e):
            raise HandSpecError(f"{where}: give both 'to' and 'count', or neither")
        if "to" in e:
            b = np.array(_vec3(e["to"], f"{where}.to"))
            count = e["count"]
            if not isinstance(count, int) or isinstance(count, bool) or count < 1:
                raise HandSpecError(f"{where}.count: expected a positive integer, got {count!r}")
            pts = [a] if count == 1 else [a + (b - a) * k / (count - 1) for k in range(count)]
        else:
            pts = [a]
        for p in pts:
            contacts.append(ContactPoint(link, tuple(float(x) for x in p), tuple(float(x) for x in n)))
    if not contacts:
        raise HandSpecError(f"{src} [contact_candidates]: at least one contact candidate is needed")

    order = data.get("dataset_joint_order")
    if order is not None:
        if not isinstance(order, list) or not all(isinstance(j, str) for j in order):
            raise HandSpecError(f"{src} [dataset_joint_order]: expected a list of joint names")
        for j in order:
            if j in info.mimic:
                raise HandSpecError(f"{src} [dataset_joint_order]: {j!r} is a mimic joint (it follows {info.mimic[j].parent!r}); list the actuated joints only")
            if j not in info.joints:
                raise HandSpecError(f"{src} [dataset_joint_order]: unknown joint {j!r}{registry.suggest(j, info.joints)}")
        if sorted(order) != sorted(info.actuated):
            missing = sorted(set(info.actuated) - set(order))
            raise HandSpecError(
                f"{src} [dataset_joint_order]: must list every actuated joint exactly once; missing {missing}, "
                f"got {len(order)} names for {len(info.actuated)} joints"
            )

    opened = data.get("opened_joints", {})
    if not isinstance(opened, dict):
        raise HandSpecError(f"{src} [opened_joints]: expected a table joint name -> value")
    opened_joints: dict[str, float] = {}
    for j, v in opened.items():
        if j in info.mimic:
            raise HandSpecError(f"{src} [opened_joints]: {j!r} is a mimic joint (it follows {info.mimic[j].parent!r}); open its parent")
        if j not in info.joints:
            raise HandSpecError(f"{src} [opened_joints]: unknown joint {j!r}{registry.suggest(j, info.joints)}")
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise HandSpecError(f"{src} [opened_joints.{j}]: expected a number, got {v!r}")
        _, lo, hi = info.joints[j]
        if not lo - 1e-9 <= v <= hi + 1e-9:
            raise HandSpecError(f"{src} [opened_joints.{j}]: {v} is outside the joint limits [{lo}, {hi}]")
        opened_joints[j] = float(v)

    closing = data.get("closing")
    if closing is not None:
        if not isinstance(closing, dict):
            raise HandSpecError(f"{src} [closing]: expected a table joint name -> +1, -1 or 0")
        for j, v in closing.items():
            if j not in info.actuated:
                what = f"a mimic joint (it follows {info.mimic[j].parent!r})" if j in info.mimic else "not an actuated joint"
                raise HandSpecError(f"{src} [closing]: {j!r} is {what}{registry.suggest(j, info.actuated)}")
            if v not in (-1, 0, 1) or isinstance(v, bool):
                raise HandSpecError(f"{src} [closing.{j}]: expected +1, -1 or 0, got {v!r}")
        closing = {j: int(closing.get(j, 0)) for j in info.actuated}

    ignored = data.get("ignored_links", [])
    if not isinstance(ignored, list):
        raise HandSpecError(f"{src} [ignored_links]: expected a list of link names")
    ignored_links = [_link(n, info, f"{src} [ignored_links]") for n in ignored]

    return HandSpec(
        name=name,
        path=path,
        urdf_path=urdf_path,
        palm_link=palm_link,
        palm_frame=palm_frame,
        fingertips=fingertips,
        keypoints=keypoints,
        contact_candidates=contacts,
        description=description,
        dataset_joint_order=list(order) if order is not None else None,
        opened_joints=opened_joints,
        closing=closing,
        ignored_links=ignored_links,
    )


# ----------------------------------------------------------------------------- name -> spec path

_spec_paths: dict[str, Path] = {}


def register_spec_path(name: str, path: Path) -> None:
    """Remember which spec file a registered hand name stands for (one file per name)."""
    old = _spec_paths.get(name)
    if old is not None and old != path:
        raise HandSpecError(f"hand {name!r} is already registered from {old}; cannot register it again from {path}")
    _spec_paths[name] = path


def spec_path_for(name: str) -> Path:
    """The spec file of a registered hand name."""
    try:
        return _spec_paths[name]
    except KeyError:
        known = sorted(_spec_paths)
        raise HandSpecError(f"unknown hand {name!r}{registry.suggest(name, known)}; known: {', '.join(known) or '(none)'}") from None


def registered_spec_paths() -> dict[str, Path]:
    """name -> spec path of every registered hand."""
    return dict(_spec_paths)
