"""The robot description: a robot folder (URDF, robot.toml) read and checked, engine-free.

A :class:`RobotDescription` is what every backend builds its world from and what the fall
check's Pinocchio model is built from: joints and limits, feet and soles, the standing pose,
the servo model, contact exclusions, and the robot's defaults for the task keys.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import os
import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from math import isfinite
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lccfw.core.exceptions import InvalidConfig, did_you_mean

if TYPE_CHECKING:
    pass


__all__ = ["JointInfo", "Servo", "SERVO_DEFAULTS", "RobotDescription", "available_robots", "load_description"]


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


#: humanoid25's servo and the effort it was chosen for [N m]: the servo of every joint that
#: robot.toml gives none, scaled by E / 10 N m for a joint of effort E above 10 N m (see SERVO_DEFAULTS)
SERVO_REFERENCE_EFFORT = 10.0


class Servo(NamedTuple):
    """One joint's servo on an integrated velocity reference: torque = kp (r - q) - kv v, clipped to
    the URDF effort, on a joint with ``armature`` of rotor inertia (MuJoCo; PyBullet's constraint
    servo uses effort / kp as its anti-windup lead and has no armature)."""

    kp: float  # [N m/rad]
    kv: float  # [N m s/rad]
    armature: float  # [kg m^2]


#: humanoid25's servo (kp, kv, armature at 10 N m): as stiff as MuJoCo integrates it stably at the
#: 4 ms step on the armature alone, without counting on the damping (dt^2 kp / armature = 3.2 < 4;
#: kp 2000 relied on the damping and made the planted ankles chatter), so that the stance leg's held
#: joints give 2.3 mrad under the one-leg load instead of 4.7 at kp 500 (robots/humanoid25/README.md,
#: "The stance on one leg"). A joint stronger than 10 N m gets it scaled by E / 10 N m: the same
#: error saturates it (0.01 rad), and the same rotor time constants
#: (armature / kv, kp / armature) keep it as stable at the physics step. A weaker joint keeps it
#: unscaled: softening it with the effort would let the held joints of a weaker robot give more
#: under the same share of their torque (mini13, 4 N m: 0.016 rad of base tilt standing on one leg
#: at kp 200, 0.006 at 500; robots/README.md)
SERVO_DEFAULTS = Servo(kp=1000.0, kv=2.0, armature=0.005)


@dataclass(frozen=True)
class RobotDescription:
    """A robot folder of ``robots/``: the URDF every engine reads plus ``robot.toml`` metadata."""

    name: str
    folder: Path
    urdf: Path  # the URDF every engine and Pinocchio load: the folder's, or its copy with robot.toml's [limits]
    base_link: str
    feet: tuple[str, ...]
    soles: dict[str, tuple[np.ndarray, np.ndarray]]  # foot -> sole centre (in its link frame) and (x, y) half extents [m]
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
    #: robot.toml's ``[task]`` table: this robot's defaults of the task keys (see lccfw.core.description.ROBOT_TASK_KEYS)
    task_defaults: dict[str, Any] = field(default_factory=dict, repr=False)
    #: robot.toml's ``[actuator]`` table: joint -> the settings it gives (the rest: :data:`SERVO_DEFAULTS`)
    actuator: dict[str, dict[str, float]] = field(default_factory=dict, repr=False)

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


def _numbers(where: Path, key: str, value: object, n: int, *, positive: bool = False) -> np.ndarray:
    """``value`` as ``n`` finite floats (> 0 with ``positive``), else an InvalidConfig naming the key."""
    ok = isinstance(value, list) and len(value) == n and all(isinstance(v, (int, float)) and not isinstance(v, bool) and isfinite(v) for v in value)
    if ok and positive:
        ok = all(v > 0 for v in value)  # type: ignore[union-attr]
    if not ok:
        what = f"a list of {n} finite numbers" + (" > 0" if positive else "")
        raise InvalidConfig(f"{where}: {key} must be {what}, got {value!r}")
    return np.asarray(value, dtype=float)


def _read_description(folder: Path) -> RobotDescription:
    toml = folder / "robot.toml"
    try:
        meta = tomllib.loads(toml.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InvalidConfig(f"{toml} is not valid TOML: {exc}") from None
    for key, kind in (("name", str), ("urdf", str), ("base_link", str), ("feet", list), ("sole", dict)):
        if key not in meta:
            hint = {"sole": " (a [sole] table with center = [x, y, z] and half_extents = [hx, hy] in each foot frame [m])",
                    "feet": " (the links whose floor contact is allowed, e.g. feet = [\"left_foot\", \"right_foot\"])"}.get(key, "")
            raise InvalidConfig(f"{toml}: missing key '{key}'{hint}")
        if not isinstance(meta[key], kind) or (kind is str and not meta[key]):
            raise InvalidConfig(f"{toml}: '{key}' must be a {'non-empty string' if kind is str else kind.__name__}, got {meta[key]!r}")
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
        standing_base_position=_numbers(toml, "standing.base_position", standing.get("base_position", [0.0, 0.0, 0.0]), 3),
        standing_joints=standing_joints,
        lateral_friction=float(meta.get("contact", {}).get("lateral_friction", 1.0)),
        link_friction=_link_friction(toml, meta.get("contact", {}).get("friction", {}), links),
        contact_exclude=_contact_exclude(toml, meta.get("contact", {}).get("exclude", []), links),
        joints=tuple(joints),
        links=tuple(links),
        task_defaults=_task_defaults(toml, meta.get("task", {}), {j.name for j in joints}, links),
        actuator=_actuator(toml, meta.get("actuator", {}), [j.name for j in joints]),
    )


#: the keys of robot.toml (None: its top level) and of its tables whose keys are fixed
ROBOT_TOML_KEYS = {
    None: ("name", "urdf", "base_link", "feet", "sole", "standing", "contact", "limits", "task", "actuator"),
    "standing": ("base_position", "joints"),
    "contact": ("lateral_friction", "friction", "exclude"),
}
#: the keys of robot.toml's ``[limits]`` (all joints) and ``[limits.<joint>]`` (one joint)
LIMIT_KEYS = {"all": ("effort", "velocity"), "joint": ("lower", "upper", "effort", "velocity")}


def _with_limits(toml: Path, source: Path, table: object) -> Path:
    """The URDF the engines load: ``source`` itself, or, when robot.toml has a ``[limits]`` table
    (vendor URDFs carry placeholder limits), a copy of it with those ``<limit>`` attributes
    replaced and its relative mesh paths made absolute. The copy lives in the system's temporary
    directory (``lccfw-robots-<uid>/``), named by its content, and is written once; every engine and
    Pinocchio read the same file, so ``lccfw robots check`` still compares them on one model."""
    if not isinstance(table, dict):
        raise InvalidConfig(f"{toml}: limits must be a table, got {table!r}")
    if not table:
        return source
    root = ET.parse(source).getroot()
    joints = {j.get("name", ""): j for j in root.findall("joint") if j.get("type") in ("revolute", "continuous")}
    every = {}
    per_joint: dict[str, dict[str, float]] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            if key not in joints:
                raise InvalidConfig(f"{toml}: [limits.{key}]: '{key}' is not a revolute joint of {source.name}.{did_you_mean(key, list(joints))}")
            bad = sorted(set(value) - set(LIMIT_KEYS["joint"]))
            if bad:
                raise InvalidConfig(f"{toml}: [limits.{key}] has unknown key '{bad[0]}' (valid: {', '.join(LIMIT_KEYS['joint'])})")
            per_joint[key] = {k: _limit_value(toml, f"limits.{key}.{k}", v, positive=k in ("effort", "velocity")) for k, v in value.items()}
        elif key in LIMIT_KEYS["all"]:
            every[key] = _limit_value(toml, f"limits.{key}", value, positive=True)
        else:
            raise InvalidConfig(
                f"{toml}: [limits] has unknown key '{key}' (valid: {', '.join(LIMIT_KEYS['all'])} for every joint, or a [limits.<joint>] table)"
            )
    for name, joint in joints.items():
        values = {**every, **per_joint.get(name, {})}
        if not values:
            continue
        limit = joint.find("limit")
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        for k, v in values.items():
            limit.set(k, repr(v))
        if "lower" in values or "upper" in values:
            lo, hi = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
            if not lo < hi:
                raise InvalidConfig(f"{toml}: joint '{name}' would have lower limit {lo:g} >= upper limit {hi:g} rad")
            if joint.get("type") == "continuous":  # a range makes it revolute: the joint every engine and lccfw handle alike
                joint.set("type", "revolute")
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename", "")
        if filename and "://" not in filename and not Path(filename).is_absolute():
            mesh.set("filename", str((source.parent / filename).resolve()))
    text = ET.tostring(root, encoding="unicode")
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    import tempfile

    folder = Path(tempfile.gettempdir()) / f"lccfw-robots-{os.getuid()}"
    folder.mkdir(exist_ok=True)
    path = folder / f"{source.stem}-{digest}.urdf"
    if not path.is_file():
        scratch = folder / f".{path.name}.{os.getpid()}"
        scratch.write_text(text)
        os.replace(scratch, path)  # atomic: a concurrent process finds the whole file or none
    return path


def _limit_value(toml: Path, key: str, value: object, *, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not isfinite(value) or (positive and value <= 0):
        raise InvalidConfig(f"{toml}: {key} must be a finite number{' > 0' if positive else ''}, got {value!r}")
    return float(value)


def _soles(toml: Path, table: dict, feet: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each foot's sole: ``[sole]``'s center and half_extents, overridden per foot by a
    ``[sole.<foot>]`` table (real soles are mirrored, or differ)."""
    unknown = sorted(k for k in table if k not in ("center", "half_extents") and k not in feet)
    if unknown:
        raise InvalidConfig(f"{toml}: [sole] has unknown key '{unknown[0]}' (valid: center, half_extents, or a table per foot: {', '.join(feet)})")
    soles = {}
    for foot in feet:
        own = table.get(foot, {})
        if not isinstance(own, dict) or set(own) - {"center", "half_extents"}:
            raise InvalidConfig(f"{toml}: sole.{foot} must be a table with center and/or half_extents, got {own!r}")
        values = []
        for key, n in (("center", 3), ("half_extents", 2)):
            value = own.get(key, table.get(key))
            if value is None:
                raise InvalidConfig(f"{toml}: no sole {key} for foot '{foot}': give [sole] {key} or [sole.{foot}] {key}")
            values.append(_numbers(toml, f"sole.{foot}.{key}" if key in own else f"sole.{key}", value, n, positive=key == "half_extents"))
        soles[foot] = (values[0], values[1])
    return soles


def _link_friction(toml: Path, table: object, links: list[str]) -> dict[str, float]:
    """``[contact] friction = { link = mu, ... }``, checked: links of the robot, finite mu > 0."""
    if not isinstance(table, dict):
        raise InvalidConfig(f"{toml}: contact.friction must be a table of link = coefficient, got {table!r}")
    for link, _mu in table.items():
        if link not in links:
            raise InvalidConfig(f"{toml}: contact.friction names '{link}', which is not a link of the robot.{did_you_mean(link, links)}")
    return {str(k): _limit_value(toml, f"contact.friction.{k}", v, positive=True) for k, v in table.items()}


def _contact_exclude(toml: Path, pairs: object, links: list[str]) -> tuple[tuple[str, str], ...]:
    """``[contact] exclude = [["a", "b"], ...]``, checked: pairs of two different links."""
    if not isinstance(pairs, list):
        raise InvalidConfig(f"{toml}: contact.exclude must be a list of [link, link] pairs, got {pairs!r}")
    out = []
    for pair in pairs:
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) for n in pair) and pair[0] != pair[1]):
            raise InvalidConfig(f"{toml}: contact.exclude has {pair!r}; each entry is a pair of two different link names")
        for n in pair:
            if n not in links:
                raise InvalidConfig(f"{toml}: contact.exclude names '{n}', which is not a link of the robot.{did_you_mean(n, links)}")
        out.append((pair[0], pair[1]))
    return tuple(out)


def _actuator(toml: Path, table: object, joints: list[str]) -> dict[str, dict[str, float]]:
    """robot.toml's ``[actuator]`` (kp, kv, armature for every joint) and ``[actuator.<joint>]``
    tables, checked, as joint -> its settings (a joint's own table over the robot's)."""
    if not isinstance(table, dict):
        raise InvalidConfig(f"{toml}: actuator must be a table, got {table!r}")
    keys = list(Servo._fields)

    def values(where: str, items: dict) -> dict[str, float]:
        out = {}
        for key, value in items.items():
            if key not in keys:
                raise InvalidConfig(f"{toml}: [{where}] has unknown key '{key}' (valid: {', '.join(keys)}).{did_you_mean(key, keys)}")
            out[key] = _limit_value(toml, f"{where}.{key}", value, positive=key == "kp")
            if out[key] < 0:
                raise InvalidConfig(f"{toml}: {where}.{key} must be a finite number >= 0, got {value!r}")
        return out

    every = values("actuator", {k: v for k, v in table.items() if not isinstance(v, dict)})
    out = {}
    for name, own in ((k, v) for k, v in table.items() if isinstance(v, dict)):
        if name not in joints:
            raise InvalidConfig(f"{toml}: [actuator.{name}]: '{name}' is not a joint of the robot.{did_you_mean(name, joints)}")
        out[name] = {**every, **values(f"actuator.{name}", own)}
    return {j: out.get(j, every) for j in joints if out.get(j, every)}


def _task_defaults(toml: Path, table: object, joints: set[str], links: list[str]) -> dict[str, Any]:
    """robot.toml's ``[task]`` table, checked: known keys, names of this robot's joints and links."""

    if not isinstance(table, dict):
        raise InvalidConfig(f"{toml}: task must be a table, got {table!r}")
    unknown = sorted(set(table) - set(ROBOT_TASK_KEYS))
    if unknown:
        raise InvalidConfig(f"{toml}: [task] has unknown key '{unknown[0]}' (valid: {', '.join(ROBOT_TASK_KEYS)}).{did_you_mean(unknown[0], list(ROBOT_TASK_KEYS))}")
    for key in ("joints", "suspended_joints"):
        names = table.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise InvalidConfig(f"{toml}: task.{key} must be a list of joint names, got {names!r}")
        for n in names:
            if n not in joints:
                raise InvalidConfig(f"{toml}: task.{key} has '{n}', which is not a joint of the robot.{did_you_mean(n, sorted(joints))}")
    if "setpoints" in table:
        _numbers(toml, "task.setpoints", table["setpoints"], len(table.get("joints", table["setpoints"])))
    if "lifted_foot" in table and table["lifted_foot"] not in links:
        raise InvalidConfig(f"{toml}: task.lifted_foot '{table['lifted_foot']}' is not a link of the robot")
    return dict(table)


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
        if value is not None and not (np.isfinite(value) and (value > 0 or (value == 0 and link.get("name", "") in fixed))):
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
                given = "no <" + end + ">" if element is None else f"<{end} link='{element.get('link')}'>, which is not a link"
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
            raise InvalidConfig(f"{path}: joint '{name}' has <axis xyz='{' '.join(xyz)}'>, not three numbers of a non-zero vector")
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


def _fixed_links(root: ET.Element) -> set[str]:
    """The links that hang on a fixed joint: an explicit mass 0 is allowed there (a sensor frame;
    PyBullet gives a link without ``<inertial>`` 1 kg, fixed or not, but keeps an explicit 0)."""
    return {j.find("child").get("link", "") for j in root.findall("joint") if j.get("type") == "fixed" and j.find("child") is not None}  # type: ignore[union-attr]


#: effort [N m] or velocity [rad/s] limits at or above this are the placeholders vendor URDFs carry
#: (1000, 10000, 1e6 ...), not a real actuator's
PLACEHOLDER_LIMIT = 1000.0


def urdf_problems(description: RobotDescription) -> list[str]:
    """What in the robot's URDF and robot.toml makes the engines' physics wrong or different,
    one line each (empty when nothing is found): a ``base_link`` that is no link; links without
    mass or inertia (PyBullet silently gives such a link 1 kg, MuJoCo merges or rejects it; an
    explicit mass 0 on a fixed joint, a sensor frame, is none);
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
                hint = " (PyBullet would give it 1 kg, fixed joint or not; a massless frame takes <mass value=\"0\"/> and a zero <inertia>)"
            problems.append(f"link '{name}' of {path.name} has no <inertial> mass{hint}")
            continue
        if name in fixed and float(inertial.find("mass").get("value", "nan")) == 0:  # type: ignore[union-attr]
            continue  # a massless frame on a fixed joint (a sensor's): every engine and Pinocchio add nothing
        inertia = inertial.find("inertia")
        diagonal = [float(inertia.get(k, "0")) for k in ("ixx", "iyy", "izz")] if inertia is not None else [0.0]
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
            problems.append(f"joint '{name}' of {path.name} has no <limit>: its motor would have 0 N m and no velocity limit")
            continue
        for key, unit in (("effort", "N m"), ("velocity", "rad/s")):
            value = float(limit.get(key, "0"))
            if not value > 0:
                problems.append(f"joint '{name}' of {path.name} has {key} limit {value:g} {unit}: its motor could not move it")
            elif value >= PLACEHOLDER_LIMIT:
                problems.append(f"joint '{name}' of {path.name} has {key} limit {value:g} {unit}, a placeholder: give the actuator's real limit")
    return problems


#: robot.toml ``[task]`` key -> the config key it gives a default to
ROBOT_TASK_KEYS = {
    "joints": "task.joints",
    "setpoints": "task.setpoints",
    "lifted_foot": "task.lifted_foot",
    "suspended_joints": "protocol.suspended_joints",
}
