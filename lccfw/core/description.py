"""The robot description: a robot folder (URDF, robot.toml) read and checked, engine-free.

A :class:`RobotDescription` is what every backend builds its world from and what the fall
check's Pinocchio model is built from: joints and limits, feet and soles, the standing pose,
the servo model, contact exclusions, and the robot's defaults for the task keys.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from math import isfinite
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.core.exceptions import InvalidConfig, did_you_mean
from lccfw.core.robot_toml import (
    ROBOT_TOML_KEYS,
    SERVO_DEFAULTS,
    SERVO_REFERENCE_EFFORT,
    Servo,
    _actuator,
    _contact_exclude,
    _link_friction,
    _numbers,
    _soles,
    _task_defaults,
    _with_limits,
)

__all__ = [
    "JointInfo",
    "Servo",
    "SERVO_DEFAULTS",
    "RobotDescription",
    "available_robots",
    "load_description",
    "PLACEHOLDER_LIMIT",
    "robot_files_hash",
    "urdf_problems",
]


@dataclass(frozen=True)
class JointInfo:
    """A revolute joint as the URDF declares it."""

    name: str
    parent: str
    child: str
    axis: tuple[float, float, float]
    lower: float  # [rad]
    upper: float  # [rad]
    effort: float  # [N m]
    velocity: float  # [rad/s]
    damping: float  # [N m s/rad]


@dataclass(frozen=True)
class RobotDescription:
    """A robot folder of ``robots/``: the URDF every engine reads plus ``robot.toml`` metadata."""

    name: str
    folder: Path
    urdf: Path  # the URDF every engine and Pinocchio load: the folder's, or its copy with robot.toml's [limits]
    base_link: str
    feet: tuple[str, ...]
    soles: dict[
        str, tuple[np.ndarray, np.ndarray]
    ]  # foot -> sole centre (in its link frame) and (x, y) half extents [m]
    standing_base_position: np.ndarray  # pelvis origin with soles on z = 0 [m]
    standing_joints: dict[str, float]  # standing pose [rad]; joints not listed are 0
    lateral_friction: float
    joints: tuple[JointInfo, ...] = field(repr=False)
    links: tuple[str, ...] = field(repr=False)
    #: the robot folder's own URDF (``urdf`` is a copy of it when robot.toml has ``[limits]``)
    source_urdf: Path | None = field(default=None, repr=False)
    #: robot.toml's ``[contact] friction``: link -> its own link/floor Coulomb coefficient (others: lateral_friction)
    link_friction: dict[str, float] = field(default_factory=dict, repr=False)
    #: robot.toml's ``[contact] exclude``: pairs of links that never collide with each other, in every engine
    contact_exclude: tuple[tuple[str, str], ...] = field(default=(), repr=False)
    #: robot.toml's ``[task]`` table: this robot's defaults of the task keys (see lccfw.core.robot_toml.ROBOT_TASK_KEYS)
    task_defaults: dict[str, Any] = field(default_factory=dict, repr=False)
    #: robot.toml's ``[actuator]`` table: joint -> the settings it gives (the rest: :data:`SERVO_DEFAULTS`)
    actuator: dict[str, dict[str, float]] = field(default_factory=dict, repr=False)
    #: the URDF's fixed joints: child link -> parent link (a sensor frame, a cover fixed to its link)
    fixed_parents: dict[str, str] = field(default_factory=dict, repr=False)

    def rigid_body(self, link: str) -> str:
        """The link that ``link`` is rigidly fixed to through fixed joints (itself if none): the
        links of one rigid body move as one, as Pinocchio merges them into one joint's body."""
        while link in self.fixed_parents:
            link = self.fixed_parents[link]
        return link

    def joints_above(self, link: str) -> list[JointInfo]:
        """The movable joints from ``link`` up to the base, nearest first, through fixed joints
        (a foot hanging on a force sensor's frame)."""
        by_child = {j.child: j for j in self.joints}
        chain = []
        while link in by_child or link in self.fixed_parents:
            if link in by_child:
                chain.append(by_child[link])
                link = by_child[link].parent
            else:
                link = self.fixed_parents[link]
        return chain

    def adjacent_pairs(self) -> tuple[tuple[str, str], ...]:
        """The pairs of links no engine collides: links of one rigid body (joined by fixed joints),
        and links of a rigid body and of its parent's (the rigid bodies a movable joint joins).

        It is MuJoCo's parent filter on a free base, where a link fixed to the base is welded to it,
        and Pinocchio's collision pairs (a pair on one joint, or on a joint and its parent, is not
        checked). PyBullet (parent and child links only) and MuJoCo with a fixed base (the filter
        is not applied to bodies welded to the world) get these pairs excluded explicitly, so that
        every engine and the check collide the same pairs. Without fixed joints: the joints'
        parent/child pairs."""
        parent_body = {j.child: self.rigid_body(j.parent) for j in self.joints}
        groups: dict[str, list[str]] = {}
        for link in self.links:
            groups.setdefault(self.rigid_body(link), []).append(link)
        pairs = set()
        for root, members in groups.items():
            related = list(members)
            if root in parent_body:
                related += groups.get(parent_body[root], [])
            for a in members:
                for b in related:
                    if a != b:
                        pairs.add(tuple(sorted((a, b))))
        return tuple(sorted(pairs))

    def servo(self, joint: str, **given: float | None) -> Servo:
        """A joint's servo: ``given`` values (kp, kv, armature; a backend option set for every
        joint, None: not set), else robot.toml's ``[actuator.<joint>]``, else ``[actuator]``, else
        :data:`SERVO_DEFAULTS` scaled by ``max(1, E / 10 N m)`` for the joint's URDF effort E
        (after ``[limits]``; unscaled for a placeholder effort, :data:`PLACEHOLDER_LIMIT` or more)."""
        effort = self.joint(joint).effort
        # a placeholder effort (1000 N m and more) is no actuator's: scaled by it, the servo would
        # be a rigid 0.5 kg m^2 rotor per joint (the check names the placeholder; [limits] fixes it)
        scale = max(1.0, effort / SERVO_REFERENCE_EFFORT) if effort < PLACEHOLDER_LIMIT else 1.0
        own = {**self.actuator.get(joint, {}), **{k: float(v) for k, v in given.items() if v is not None}}
        return Servo(**{k: own.get(k, default * scale) for k, default in SERVO_DEFAULTS._asdict().items()})

    @property
    def sole_center(self) -> np.ndarray:
        """The first foot's sole centre in its link frame [m] (every foot's: :attr:`soles`)."""
        return self.soles[self.feet[0]][0]

    @property
    def sole_half_extents(self) -> np.ndarray:
        """The first foot's sole half extents (x, y) [m] (every foot's: :attr:`soles`)."""
        return self.soles[self.feet[0]][1]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint(self, name: str) -> JointInfo:
        for j in self.joints:
            if j.name == name:
                return j
        raise InvalidConfig(
            f"'{name}' is not a joint of robot '{self.name}' (joints: {', '.join(self.joint_names)})."
            f"{did_you_mean(name, self.joint_names)}"
        )

    def standing_q(self) -> np.ndarray:
        """Joint angles of the standing pose, in URDF joint order [rad]."""
        return np.array([self.standing_joints.get(n, 0.0) for n in self.joint_names], dtype=float)


def _robots_root() -> Path:
    return Path(str(importlib.resources.files("lccfw.robots")))


def available_robots() -> list[str]:
    root = _robots_root()
    return sorted(p.name for p in root.iterdir() if (p / "robot.toml").is_file())


def robot_files_hash(folder: Path) -> str:
    """SHA-256 over the names and bytes of every file of a robot folder (caches left out)."""
    h = hashlib.sha256()
    for path in sorted(p for p in Path(folder).rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        h.update(path.relative_to(folder).as_posix().encode() + b"\0")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


def load_description(name_or_path: str | Path) -> RobotDescription:
    """Load a robot by name (a folder of the installed ``robots/``) or by the path of its folder."""
    folder = Path(name_or_path)
    if not (folder / "robot.toml").is_file():
        folder = _robots_root() / str(name_or_path)
    if not (folder / "robot.toml").is_file():
        known = available_robots()
        raise InvalidConfig(
            f"robot '{name_or_path}' not found: expected a folder with robot.toml "
            f"(installed robots: {', '.join(known) or 'none'}).{did_you_mean(str(name_or_path), known)}"
        )
    try:
        return _read_description(folder)
    except InvalidConfig:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, OSError) as exc:  # what the checks below did not foresee
        cause = f"missing key {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise InvalidConfig(f"robot folder '{folder}' cannot be read: {cause}") from None


def _read_description(folder: Path) -> RobotDescription:
    toml = folder / "robot.toml"
    try:
        meta = tomllib.loads(toml.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InvalidConfig(f"{toml} is not valid TOML: {exc}") from None
    for key, kind in (("name", str), ("urdf", str), ("base_link", str), ("feet", list), ("sole", dict)):
        if key not in meta:
            hint = {
                "sole": " (a [sole] table with center = [x, y, z] and half_extents = [hx, hy] in each foot frame [m])",
                "feet": ' (the links whose floor contact is allowed, e.g. feet = ["left_foot", "right_foot"])',
            }.get(key, "")
            raise InvalidConfig(f"{toml}: missing key '{key}'{hint}")
        if not isinstance(meta[key], kind) or (kind is str and not meta[key]):
            raise InvalidConfig(
                f"{toml}: '{key}' must be a {'non-empty string' if kind is str else kind.__name__}, got {meta[key]!r}"
            )
    for table, keys in ROBOT_TOML_KEYS.items():  # a misspelt key would otherwise be ignored without a word
        section = meta if table is None else meta.get(table, {})
        where = "" if table is None else f"[{table}] has "
        if isinstance(section, dict) and (unknown := sorted(set(section) - set(keys))):
            raise InvalidConfig(
                f"{toml}: {where}unknown key '{unknown[0]}' (valid: {', '.join(keys)}; see robots/README.md)."
                f"{did_you_mean(unknown[0], keys)}"
            )
    source = folder / meta["urdf"]
    if not source.is_file():
        raise InvalidConfig(f"{toml}: urdf = '{meta['urdf']}', but {source} does not exist")
    try:
        urdf = _with_limits(toml, source, meta.get("limits", {}))
        joints, links = _parse_urdf(urdf)
        fixed_parents = _fixed_parents(ET.parse(urdf).getroot())
    except ET.ParseError as exc:
        raise InvalidConfig(f"{source} is not well-formed XML: {exc}") from None
    sole = meta["sole"]
    standing = meta.get("standing", {})
    names = {j.name for j in joints}
    standing_joints = {str(k): float(v) for k, v in standing.get("joints", {}).items()}
    for key in standing_joints:
        if key not in names:
            raise InvalidConfig(f"{toml}: standing.joints has unknown joint '{key}'")
    if not meta["feet"] or not all(isinstance(f, str) for f in meta["feet"]):
        raise InvalidConfig(f"{toml}: feet must be a non-empty list of link names, got {meta['feet']!r}")
    for foot in meta["feet"]:
        if foot not in links:
            raise InvalidConfig(f"{toml}: foot link '{foot}' is not a link of {urdf.name}")
    return RobotDescription(
        name=meta["name"],
        folder=folder,
        urdf=urdf,
        source_urdf=source,
        base_link=meta["base_link"],
        feet=tuple(meta["feet"]),
        soles=_soles(toml, sole, meta["feet"]),
        standing_base_position=_numbers(
            toml, "standing.base_position", standing.get("base_position", [0.0, 0.0, 0.0]), 3
        ),
        standing_joints=standing_joints,
        lateral_friction=float(meta.get("contact", {}).get("lateral_friction", 1.0)),
        link_friction=_link_friction(toml, meta.get("contact", {}).get("friction", {}), links),
        contact_exclude=_contact_exclude(toml, meta.get("contact", {}).get("exclude", []), links),
        joints=tuple(joints),
        links=tuple(links),
        task_defaults=_task_defaults(toml, meta.get("task", {}), {j.name for j in joints}, links),
        actuator=_actuator(toml, meta.get("actuator", {}), [j.name for j in joints]),
        fixed_parents=fixed_parents,
    )


def _parse_urdf(path: Path) -> tuple[list[JointInfo], list[str]]:
    root = ET.parse(path).getroot()
    if root.tag != "robot":
        raise InvalidConfig(f"{path} is not a URDF: its root element is <{root.tag}>, not <robot>")
    links = [link.get("name", "") for link in root.findall("link")]

    def number(element: ET.Element | None, key: str, default: str, what: str) -> float:
        text = element.get(key, default) if element is not None else default
        try:
            return float(text)
        except ValueError:
            raise InvalidConfig(f"{path}: {what} has {key}='{text}', not a number") from None

    fixed = _fixed_links(root)
    for link in root.findall("link"):
        mass = link.find("inertial/mass")
        value = number(mass, "value", "nan", f"link '{link.get('name', '')}'") if mass is not None else None
        if value is not None and not (
            np.isfinite(value) and (value > 0 or (value == 0 and link.get("name", "") in fixed))
        ):
            raise InvalidConfig(
                f"{path}: link '{link.get('name', '')}' has mass {value} kg; a mass must be finite and > 0 "
                "(or 0 on a link fixed to its parent, such as a sensor frame)"
            )
    joints = []
    for j in root.findall("joint"):
        name = j.get("name", "")
        for end in ("parent", "child"):
            element = j.find(end)
            if element is None or element.get("link") not in links:
                given = (
                    "no <" + end + ">"
                    if element is None
                    else f"<{end} link='{element.get('link')}'>, which is not a link"
                )
                raise InvalidConfig(f"{path}: joint '{name}' has {given}")
        if j.get("type") not in ("revolute", "continuous"):
            continue
        axis, limit, dyn, what = j.find("axis"), j.find("limit"), j.find("dynamics"), f"joint '{name}'"
        xyz = (axis.get("xyz", "1 0 0") if axis is not None else "1 0 0").split()
        try:
            direction = tuple(float(v) for v in xyz)
        except ValueError:
            direction = ()
        if len(direction) != 3 or not all(isfinite(v) for v in direction) or not any(direction):
            raise InvalidConfig(
                f"{path}: joint '{name}' has <axis xyz='{' '.join(xyz)}'>, not three numbers of a non-zero vector"
            )
        joints.append(
            JointInfo(
                name=name,
                parent=j.find("parent").get("link", ""),  # type: ignore[union-attr]
                child=j.find("child").get("link", ""),  # type: ignore[union-attr]
                axis=direction,  # type: ignore[arg-type]
                lower=number(limit, "lower", "0", what) if limit is not None else -np.inf,
                upper=number(limit, "upper", "0", what) if limit is not None else np.inf,
                effort=number(limit, "effort", "0", what) if limit is not None else 0.0,
                velocity=number(limit, "velocity", "0", what) if limit is not None else 0.0,
                damping=number(dyn, "damping", "0", what) if dyn is not None else 0.0,
            )
        )
    return joints, links


def _fixed_parents(root: ET.Element) -> dict[str, str]:
    """The URDF's fixed joints: child link -> parent link."""
    out = {}
    for j in root.findall("joint"):
        parent, child = j.find("parent"), j.find("child")
        if j.get("type") == "fixed" and parent is not None and child is not None:
            out[child.get("link", "")] = parent.get("link", "")
    return out


def _fixed_links(root: ET.Element) -> set[str]:
    """The links that hang on a fixed joint: an explicit mass 0 is allowed there (a sensor frame;
    PyBullet gives a link without ``<inertial>`` 1 kg, fixed or not, but keeps an explicit 0)."""
    return {
        j.find("child").get("link", "")
        for j in root.findall("joint")
        if j.get("type") == "fixed" and j.find("child") is not None
    }  # type: ignore[union-attr]


#: effort [N m] or velocity [rad/s] limits at or above this are the placeholders vendor URDFs carry
#: (1000, 10000, 1e6 ...), not a real actuator's
PLACEHOLDER_LIMIT = 1000.0


def urdf_problems(description: RobotDescription) -> list[str]:
    """What in the robot's URDF and robot.toml makes the engines' physics wrong or different,
    one line each (empty when nothing is found): a ``base_link`` that is no link; links without
    mass or inertia (PyBullet silently gives such a link 1 kg, MuJoCo merges or rejects it; an
    explicit mass 0 on a fixed joint, a sensor frame, is none, and a point mass with a zero inertia
    on a fixed joint adds to its parent's inertia like any other);
    joints without ``<limit>``, or with a zero or placeholder effort or velocity limit (the motor
    would have 0 N m, or no limit at all); continuous joints (a ``[limits.<joint>]`` range makes
    one revolute)."""
    path = description.urdf  # the limits the engines get ([limits] applied)
    root = ET.parse(path).getroot()
    path = description.source_urdf or path  # ... named as the user knows the file
    problems = []
    fixed = _fixed_links(root)
    if description.base_link not in description.links:
        problems.append(f"base_link '{description.base_link}' of robot.toml is not a link of {path.name}")
    for link in root.findall("link"):
        name = link.get("name", "")
        inertial = link.find("inertial")
        if inertial is None or inertial.find("mass") is None:
            hint = " (PyBullet would give it 1 kg)"
            if name in fixed:  # a sensor frame: say how to keep it massless in every engine
                hint = ' (PyBullet would give it 1 kg, fixed joint or not; a massless frame takes <mass value="0"/> and a zero <inertia>)'
            problems.append(f"link '{name}' of {path.name} has no <inertial> mass{hint}")
            continue
        if name in fixed and float(inertial.find("mass").get("value", "nan")) == 0:  # type: ignore[union-attr]
            continue  # a massless frame on a fixed joint (a sensor's): every engine and Pinocchio add nothing
        inertia = inertial.find("inertia")
        diagonal = [float(inertia.get(k, "0")) for k in ("ixx", "iyy", "izz")] if inertia is not None else [0.0]
        if name in fixed and all(np.isfinite(v) and v >= 0 for v in diagonal):
            continue  # a point mass welded to its parent (a sensor's tool frame): it adds to the parent's inertia
        if not all(np.isfinite(v) and v > 0 for v in diagonal):
            problems.append(f"link '{name}' of {path.name} has no positive <inertia> diagonal (ixx, iyy, izz)")
    for j in root.findall("joint"):
        if j.get("type") not in ("revolute", "continuous"):
            continue
        name, limit = j.get("name", ""), j.find("limit")
        if j.get("type") == "continuous":
            problems.append(
                f"joint '{name}' of {path.name} is continuous: lccfw drives revolute joints (it would read its range as [0, 0], "
                f"and Pinocchio's CoM from its angle would be wrong); give it a range in robot.toml [limits.{name}] lower, upper"
            )
        if limit is None:
            problems.append(
                f"joint '{name}' of {path.name} has no <limit>: its motor would have 0 N m and no velocity limit"
            )
            continue
        for key, unit in (("effort", "N m"), ("velocity", "rad/s")):
            value = float(limit.get(key, "0"))
            if not value > 0:
                problems.append(
                    f"joint '{name}' of {path.name} has {key} limit {value:g} {unit}: its motor could not move it"
                )
            elif value >= PLACEHOLDER_LIMIT:
                problems.append(
                    f"joint '{name}' of {path.name} has {key} limit {value:g} {unit}, a placeholder: give the actuator's real limit"
                )
    return problems
