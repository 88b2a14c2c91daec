"""robot.toml read table by table: joint limits over the URDF's, soles, link friction, contact
exclusions, actuators and the robot's defaults of the task keys, each checked with an error
that names the file, the key and what would be valid (robots/README.md lists the keys)."""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from math import isfinite
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from lccfw.core.exceptions import InvalidConfig, did_you_mean

__all__ = ["Servo", "SERVO_DEFAULTS", "SERVO_REFERENCE_EFFORT", "ROBOT_TOML_KEYS", "ROBOT_TASK_KEYS", "LIMIT_KEYS"]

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


def _numbers(where: Path, key: str, value: object, n: int, *, positive: bool = False) -> np.ndarray:
    """``value`` as ``n`` finite floats (> 0 with ``positive``), else an InvalidConfig naming the key."""
    ok = (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) and isfinite(v) for v in value)
    )
    if ok and positive:
        ok = all(v > 0 for v in value)  # type: ignore[union-attr]
    if not ok:
        what = f"a list of {n} finite numbers" + (" > 0" if positive else "")
        raise InvalidConfig(f"{where}: {key} must be {what}, got {value!r}")
    return np.asarray(value, dtype=float)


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
                raise InvalidConfig(
                    f"{toml}: [limits.{key}]: '{key}' is not a revolute joint of {source.name}.{did_you_mean(key, list(joints))}"
                )
            bad = sorted(set(value) - set(LIMIT_KEYS["joint"]))
            if bad:
                raise InvalidConfig(
                    f"{toml}: [limits.{key}] has unknown key '{bad[0]}' (valid: {', '.join(LIMIT_KEYS['joint'])})"
                )
            per_joint[key] = {
                k: _limit_value(toml, f"limits.{key}.{k}", v, positive=k in ("effort", "velocity"))
                for k, v in value.items()
            }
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
            if (
                joint.get("type") == "continuous"
            ):  # a range makes it revolute: the joint every engine and lccfw handle alike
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
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not isfinite(value)
        or (positive and value <= 0)
    ):
        raise InvalidConfig(f"{toml}: {key} must be a finite number{' > 0' if positive else ''}, got {value!r}")
    return float(value)


def _soles(toml: Path, table: dict, feet: list[str]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each foot's sole: ``[sole]``'s center and half_extents, overridden per foot by a
    ``[sole.<foot>]`` table (real soles are mirrored, or differ)."""
    unknown = sorted(k for k in table if k not in ("center", "half_extents") and k not in feet)
    if unknown:
        raise InvalidConfig(
            f"{toml}: [sole] has unknown key '{unknown[0]}' (valid: center, half_extents, or a table per foot: {', '.join(feet)})"
        )
    soles = {}
    for foot in feet:
        own = table.get(foot, {})
        if not isinstance(own, dict) or set(own) - {"center", "half_extents"}:
            raise InvalidConfig(f"{toml}: sole.{foot} must be a table with center and/or half_extents, got {own!r}")
        values = []
        for key, n in (("center", 3), ("half_extents", 2)):
            value = own.get(key, table.get(key))
            if value is None:
                raise InvalidConfig(
                    f"{toml}: no sole {key} for foot '{foot}': give [sole] {key} or [sole.{foot}] {key}"
                )
            values.append(
                _numbers(
                    toml,
                    f"sole.{foot}.{key}" if key in own else f"sole.{key}",
                    value,
                    n,
                    positive=key == "half_extents",
                )
            )
        soles[foot] = (values[0], values[1])
    return soles


def _link_friction(toml: Path, table: object, links: list[str]) -> dict[str, float]:
    """``[contact] friction = { link = mu, ... }``, checked: links of the robot, finite mu > 0."""
    if not isinstance(table, dict):
        raise InvalidConfig(f"{toml}: contact.friction must be a table of link = coefficient, got {table!r}")
    for link, _mu in table.items():
        if link not in links:
            raise InvalidConfig(
                f"{toml}: contact.friction names '{link}', which is not a link of the robot.{did_you_mean(link, links)}"
            )
    return {str(k): _limit_value(toml, f"contact.friction.{k}", v, positive=True) for k, v in table.items()}


def _contact_exclude(toml: Path, pairs: object, links: list[str]) -> tuple[tuple[str, str], ...]:
    """``[contact] exclude = [["a", "b"], ...]``, checked: pairs of two different links."""
    if not isinstance(pairs, list):
        raise InvalidConfig(f"{toml}: contact.exclude must be a list of [link, link] pairs, got {pairs!r}")
    out = []
    for pair in pairs:
        if not (
            isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) for n in pair) and pair[0] != pair[1]
        ):
            raise InvalidConfig(
                f"{toml}: contact.exclude has {pair!r}; each entry is a pair of two different link names"
            )
        for n in pair:
            if n not in links:
                raise InvalidConfig(
                    f"{toml}: contact.exclude names '{n}', which is not a link of the robot.{did_you_mean(n, links)}"
                )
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
                raise InvalidConfig(
                    f"{toml}: [{where}] has unknown key '{key}' (valid: {', '.join(keys)}).{did_you_mean(key, keys)}"
                )
            out[key] = _limit_value(toml, f"{where}.{key}", value, positive=key == "kp")
            if out[key] < 0:
                raise InvalidConfig(f"{toml}: {where}.{key} must be a finite number >= 0, got {value!r}")
        return out

    every = values("actuator", {k: v for k, v in table.items() if not isinstance(v, dict)})
    out = {}
    for name, own in ((k, v) for k, v in table.items() if isinstance(v, dict)):
        if name not in joints:
            raise InvalidConfig(
                f"{toml}: [actuator.{name}]: '{name}' is not a joint of the robot.{did_you_mean(name, joints)}"
            )
        out[name] = {**every, **values(f"actuator.{name}", own)}
    return {j: out.get(j, every) for j in joints if out.get(j, every)}


def _task_defaults(toml: Path, table: object, joints: set[str], links: list[str]) -> dict[str, Any]:
    """robot.toml's ``[task]`` table, checked: known keys, names of this robot's joints and links."""
    if not isinstance(table, dict):
        raise InvalidConfig(f"{toml}: task must be a table, got {table!r}")
    unknown = sorted(set(table) - set(ROBOT_TASK_KEYS))
    if unknown:
        raise InvalidConfig(
            f"{toml}: [task] has unknown key '{unknown[0]}' (valid: {', '.join(ROBOT_TASK_KEYS)}).{did_you_mean(unknown[0], list(ROBOT_TASK_KEYS))}"
        )
    for key in ("joints", "suspended_joints"):
        names = table.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise InvalidConfig(f"{toml}: task.{key} must be a list of joint names, got {names!r}")
        for n in names:
            if n not in joints:
                raise InvalidConfig(
                    f"{toml}: task.{key} has '{n}', which is not a joint of the robot.{did_you_mean(n, sorted(joints))}"
                )
    if "setpoints" in table:
        _numbers(toml, "task.setpoints", table["setpoints"], len(table.get("joints", table["setpoints"])))
    if "lifted_foot" in table and table["lifted_foot"] not in links:
        raise InvalidConfig(f"{toml}: task.lifted_foot '{table['lifted_foot']}' is not a link of the robot")
    return dict(table)


#: robot.toml ``[task]`` key -> the config key it gives a default to
ROBOT_TASK_KEYS = {
    "joints": "task.joints",
    "setpoints": "task.setpoints",
    "lifted_foot": "task.lifted_foot",
    "suspended_joints": "protocol.suspended_joints",
}
