"""The joint limits of a vendor's URDF judged for ``lccfw robots import``: missing, zero and
placeholder limits, and efforts that no actuator of the robot's size has. Each finding is a
warning, and a commented ``[limits]`` line of the drafted robot.toml to fill in.

The effort rules (docs/importing.md states them with the values measured on published robots),
with m the robot's mass, g = 9.81 m/s^2 and h its centre of mass's height above the soles at the
zero pose:

- one rating for very different loads: on a robot of :data:`UNIFORM_EFFORT_MASS` kg or more, the
  same effort on a hip or knee (a joint on a leg carrying :data:`HEAVY_SHARE` of the mass or more)
  and on a joint carrying :data:`LIGHT_SHARE` or less (a wrist, a finger, the head) is a placeholder;
- too weak: the strongest leg joint below :data:`WEAK_EFFORT` m g h cannot hold the robot on one leg;
- too strong: an effort above :data:`STRONG_EFFORT` m g h (and below the placeholder limit, which
  is its own warning) is no actuator of a robot that size.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lccfw.analysis.urdf_source import _floats, _mass, _Tree
from lccfw.core.description import PLACEHOLDER_LIMIT

__all__ = ["UNIFORM_EFFORT_MASS", "HEAVY_SHARE", "LIGHT_SHARE", "WEAK_EFFORT", "STRONG_EFFORT"]

G = 9.81  # [m/s^2]
#: from this mass on [kg] a robot's hips and wrists never share an actuator rating (hobby robots
#: below it often have one servo model everywhere: humanoid25 10 N m, mini13 4 N m)
UNIFORM_EFFORT_MASS = 10.0
#: a leg joint carrying at least this share of the robot's mass is a hip or a knee
HEAVY_SHARE = 0.05
#: a joint carrying at most this share of the robot's mass is a wrist, a finger or the head
LIGHT_SHARE = 0.01
#: the strongest leg joint's effort below this times m g h cannot hold the robot on one leg
WEAK_EFFORT = 0.1
#: an effort above this times m g h is no actuator of a robot that size
STRONG_EFFORT = 2.0


def _limit_warnings(
    tree: _Tree, frames: dict[str, np.ndarray], feet: Sequence[str], floor: float, warnings: list[str]
) -> dict[str, list[str]]:
    """Joints whose ``<limit>`` is missing, zero, a placeholder or implausible (the module doc):
    joint -> the keys to give (``"*"`` -> the keys every revolute joint lacks, for one ``[limits]``
    line each). ``floor`` is the soles' height at the zero pose [m]."""
    todo: dict[str, list[str]] = {}
    bad: dict[tuple[str, str], list[str]] = {}  # (key, value) -> joints
    joints = [j for j in tree.joints if j.get("type") in ("revolute", "continuous")]
    efforts: dict[str, float] = {}
    for j in joints:
        name, limit = j.get("name", ""), j.find("limit")
        if limit is None:
            todo[name] = (
                ["lower", "upper", "effort", "velocity"] if j.get("type") == "revolute" else ["effort", "velocity"]
            )
            warnings.append(
                f"joint '{name}' has no <limit>: its motor would have 0 N m; give [limits.{name}] {', '.join(todo[name])}"
            )
            continue
        for key in ("effort", "velocity"):
            try:
                value = float(limit.get(key, "0"))
            except ValueError:
                value = 0.0
            if not 0 < value < PLACEHOLDER_LIMIT:
                todo.setdefault(name, []).append(key)
                bad.setdefault((key, limit.get(key, "missing")), []).append(name)
            elif key == "effort":
                efforts[name] = value
    for (key, value), names in bad.items():
        unit = "N m" if key == "effort" else "rad/s"
        which = f"every joint ({len(names)})" if len(names) == len(joints) else ", ".join(f"'{n}'" for n in names)
        warnings.append(
            f"{which} has {key} limit {value} {unit}, a placeholder or zero: give the actuators' real {key} in [limits]"
        )
    for name in _implausible_efforts(tree, frames, feet, floor, efforts, warnings):
        todo.setdefault(name, []).append("effort")
    every = [k for k in ("effort", "velocity") if all(k in todo.get(j.get("name", ""), []) for j in joints)]
    if every:
        todo = {n: [k for k in keys if k not in every] for n, keys in todo.items()}
        todo = {"*": every, **{n: keys for n, keys in todo.items() if keys}}
    return todo


def _implausible_efforts(
    tree: _Tree,
    frames: dict[str, np.ndarray],
    feet: Sequence[str],
    floor: float,
    efforts: dict[str, float],
    warnings: list[str],
) -> list[str]:
    """The joints whose (numeric, non-placeholder) effort breaks a rule of the module doc, each rule
    said once in ``warnings``."""
    masses = {n: _mass(link) for n, link in tree.links.items()}
    total = sum(masses.values())
    if not total > 0 or not efforts:
        return []
    com = (
        sum(masses[n] * (frames[n] @ np.append(_floats(_inertial_xyz(tree, n), 3, "0 0 0"), 1.0))[:3] for n in masses)
        / total
    )
    height = float(com[2]) - floor
    if not np.all(np.isfinite(com)) or not height > 0:
        return []
    reference = total * G * height  # [N m]
    by_name = {j.get("name", ""): j for j in tree.joints}
    share = {
        n: sum(masses[k] for k in tree.subtree(by_name[n].find("child").get("link"))) / total  # type: ignore[union-attr]
        for n in efforts
    }
    on_legs = {j.get("name", "") for f in feet for j in tree.chain(f)}
    legs = [n for n in efforts if n in on_legs]  # in the URDF's order
    flagged: list[str] = []
    robot = f"{total:.3g} kg, CoM {height:.3g} m above the soles: m g h = {reference:.3g} N m"
    if total >= UNIFORM_EFFORT_MASS:
        for value in sorted(set(efforts.values())):
            same = [n for n, e in efforts.items() if e == value]
            heavy = [n for n in same if n in legs and share[n] >= HEAVY_SHARE]
            light = [n for n in same if share[n] <= LIGHT_SHARE]
            if heavy and light:
                flagged += same
                warnings.append(
                    f"{len(same)} joints have effort limit {value:g} N m, from the legs' '{heavy[0]}' (carrying "
                    f"{share[heavy[0]]:.0%} of the mass) to '{light[0]}' (carrying {share[light[0]]:.1%}): a {total:.3g} kg "
                    "robot has no actuator for both, so it is a placeholder: give the actuators' real effort in [limits]"
                )
    if legs and max(efforts[n] for n in legs) < WEAK_EFFORT * reference:
        strongest = max(legs, key=lambda n: efforts[n])
        flagged += legs
        warnings.append(
            f"the strongest leg joint '{strongest}' has effort limit {efforts[strongest]:g} N m, under {WEAK_EFFORT:g} m g h "
            f"({robot}): too weak to hold the robot on one leg; check the unit and give the real effort in [limits]"
        )
    strong = [n for n, e in efforts.items() if e > STRONG_EFFORT * reference]
    if strong:
        flagged += strong
        names = ", ".join(repr(n) for n in strong[:3]) + (f" and {len(strong) - 3} more" if len(strong) > 3 else "")
        value = max(efforts[n] for n in strong)
        has = f"has effort limit {value:g} N m" if len(strong) == 1 else f"have effort limits up to {value:g} N m"
        warnings.append(
            f"{names} {has}, over {STRONG_EFFORT:g} m g h ({robot}): no actuator of a robot that size is that strong "
            "(a placeholder?); give the real effort in [limits]"
        )
    return list(dict.fromkeys(flagged))


def _inertial_xyz(tree: _Tree, link: str) -> str | None:
    origin = tree.links[link].find("inertial/origin")
    return origin.get("xyz") if origin is not None else None
