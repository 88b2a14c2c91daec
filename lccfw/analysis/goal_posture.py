"""Can the task's goal posture stand at all? Its static margin, and a balancing pair when it cannot.

The one-leg task ends in one posture: every task joint at its set point, every other joint held
at its standing angle. Whatever the controller, a stand in that posture needs the centre of mass
over the stance sole. Held rigid with the stance sole flat on the floor, the posture's *static
margin* is the signed distance of the CoM's projection (along the sole's normal) to the edge of
the stance sole rectangle (> 0 inside). Pinocchio computes it from the robot files alone.

On humanoid25 the paper's posture (back roll 0.4 rad, left hip and knee 1.5 rad) has a static
margin of 2.95 mm: the back roll alone brings the CoM over the stance sole. On a robot whose back
roll cannot (or that has none), the posture falls whatever W is, and learning sees every episode
fall alike. :func:`balanced_task` then adds the stance leg's hip roll and ankle roll, turned by
+a and -a (the sole stays parallel to the pelvis; the pelvis shifts sideways over the stance
foot), with ``a`` putting the CoM over the sole's centre line: the task of the paper with the two
joints a biped shifts its weight with, not a tuned set point.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from lccfw.core.config import TaskConfig
from lccfw.core.description import RobotDescription
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.support import convex_hull, signed_distance_to_polygon

__all__ = ["GoalPosture", "goal_posture", "goal_problems", "balanced_task", "BALANCE_SEARCH_RAD"]

#: the hip/ankle roll angles searched for the balancing pair: +-this [rad]
BALANCE_SEARCH_RAD = 0.6


class GoalPosture(NamedTuple):
    """The goal posture held rigid on the stance sole (coordinates in the stance foot's frame)."""

    stance_foot: str
    margin_m: float  # static margin: signed distance of the CoM to the stance sole's edge, > 0 inside
    lateral_m: float  # the CoM's offset from the sole's centre, across the sole (its y) [m]
    forward_m: float  # along the sole (its x) [m]


def _posture(description: RobotDescription, joints: Sequence[str], setpoints: Sequence[float]) -> np.ndarray:
    q = description.standing_q()
    names = description.joint_names
    for name, value in zip(joints, setpoints):
        q[names.index(name)] = float(value)
    return q


def _measure(model: CenterOfMassModel, q: np.ndarray, stance: str) -> GoalPosture:
    d = model.description
    com = model.com(d.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), q)
    frame = pin.updateFramePlacement(model.model, model.data, model.model.getFrameId(stance))
    corners = (model.sole_corners(stance) - frame.translation) @ frame.rotation  # in the foot frame
    local = (com - frame.translation) @ frame.rotation
    centre = corners.mean(axis=0)
    margin = signed_distance_to_polygon(local[:2], convex_hull(corners[:, :2]))
    return GoalPosture(stance, float(margin), float(local[1] - centre[1]), float(local[0] - centre[0]))


def goal_posture(
    description: RobotDescription, joints: Sequence[str], setpoints: Sequence[float], lifted_foot: str
) -> GoalPosture | None:
    """The static margin of the task's goal posture on the foot that is not ``lifted_foot``;
    ``None`` when the robot has no single such foot or lacks a task joint."""
    stance = [f for f in description.feet if f != lifted_foot]
    if len(stance) != 1 or lifted_foot not in description.feet:
        return None
    if not all(j in description.joint_names for j in joints):
        return None
    model = CenterOfMassModel(description)
    return _measure(model, _posture(description, joints, setpoints), stance[0])


def _stance_rolls(description: RobotDescription, model: CenterOfMassModel, stance: str) -> list[str]:
    """The roll joints (axis within 26 degrees of the world x axis at the standing pose) from the stance foot up
    to the base, hip first."""
    by_child = {j.child: j for j in description.joints}
    chain, link = [], stance
    while link in by_child:
        chain.append(by_child[link])
        link = by_child[link].parent
    model.com(description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q())
    m, data = model.model, model.data
    return [
        j.name
        for j in reversed(chain)
        if abs((data.oMi[m.getJointId(j.name)].rotation @ np.asarray(j.axis, dtype=float))[0]) > 0.9
    ]


def balanced_task(
    description: RobotDescription,
    joints: Sequence[str],
    setpoints: Sequence[float],
    lifted_foot: str,
    *,
    margin_m: float,
) -> tuple[list[str], list[float], str] | None:
    """The task with the stance leg's hip roll and ankle roll added as task joints (set points +a
    and -a, ``a`` putting the goal posture's CoM over the stance sole's centre line, within both
    joints' limits), when the goal posture's static margin is below ``margin_m``; with a sentence
    saying what was done and why. ``None`` when the posture stands as it is, or when no such pair
    exists (two roll joints on the stance leg, not task joints already, that can centre the CoM)."""
    found = goal_posture(description, joints, setpoints, lifted_foot)
    if found is None or found.margin_m >= margin_m:
        return None
    model = CenterOfMassModel(description)
    rolls = [j for j in _stance_rolls(description, model, found.stance_foot) if j not in joints]
    if len(rolls) < 2:
        return None
    top, bottom = rolls[0], rolls[-1]
    q = _posture(description, joints, setpoints)
    names = description.joint_names

    def lateral(a: float) -> float:
        trial = q.copy()
        trial[names.index(top)] += a
        trial[names.index(bottom)] -= a
        return _measure(model, trial, found.stance_foot).lateral_m

    lo, hi = -BALANCE_SEARCH_RAD, BALANCE_SEARCH_RAD
    f_lo, f_hi = lateral(lo), lateral(hi)
    if np.sign(f_lo) == np.sign(f_hi):
        return None
    for _ in range(50):  # bisection: the lateral offset is monotonic in a over this range
        mid = 0.5 * (lo + hi)
        f_mid = lateral(mid)
        if np.sign(f_mid) == np.sign(f_lo):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    a = round(0.5 * (lo + hi), 3)
    values = {top: q[names.index(top)] + a, bottom: q[names.index(bottom)] - a}
    for name, value in values.items():
        info = description.joint(name)
        if not info.lower <= value <= info.upper:
            return None
    new_joints = [*joints, top, bottom]
    new_setpoints = [*map(float, setpoints), float(values[top]), float(values[bottom])]
    after = goal_posture(description, new_joints, new_setpoints, lifted_foot)
    assert after is not None
    why = (
        f"the goal posture's CoM is {-found.margin_m * 1000:.1f} mm outside the stance sole"
        if found.margin_m < 0
        else f"the goal posture's CoM is only {found.margin_m * 1000:.1f} mm inside the stance sole"
    )
    note = (
        f"{why} (no controller can hold it): the stance hip roll '{top}' {values[top]:+.3f} rad and ankle roll "
        f"'{bottom}' {values[bottom]:+.3f} rad were added to the task, shifting the pelvis over the stance foot "
        f"(static margin {after.margin_m * 1000:.1f} mm)"
    )
    return new_joints, new_setpoints, note


def goal_problems(description: RobotDescription, task: TaskConfig) -> list[str]:
    """``lccfw robots check``'s line when the task's goal posture cannot stand: its static margin
    below the held goal's ``task.goal_margin_m`` (with the balancing pair that would fix it, when
    one exists)."""
    found = goal_posture(description, task.joints, task.setpoints, task.lifted_foot)
    if found is None or found.margin_m >= task.goal_margin_m:
        return []
    where = (
        f"{-found.margin_m * 1000:.1f} mm outside"
        if found.margin_m < 0
        else f"only {found.margin_m * 1000:.1f} mm inside"
    )
    line = (
        f"the task's goal posture (task joints at their set points, every other joint at its standing angle) has its "
        f"CoM {where} the {found.stance_foot} sole, held rigid on it (the held goal needs "
        f"{task.goal_margin_m * 1000:g} mm inside): no controller of the task joints can hold it on one leg"
    )
    fix = balanced_task(description, task.joints, task.setpoints, task.lifted_foot, margin_m=task.goal_margin_m)
    if fix is not None:
        joints, setpoints, _ = fix
        line += f"; a task that can: task.joints = {joints}, task.setpoints = {setpoints}"
    return [line]
