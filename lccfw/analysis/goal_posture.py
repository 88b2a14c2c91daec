"""Can the task's goal posture stand at all? Its static margin, and a balancing pair when it cannot.

The one-leg task ends in one posture: every task joint at its set point, every other joint held
at its standing angle. Whatever the controller, a stand in that posture needs the centre of mass
over the stance sole. Held rigid with the stance sole flat on the floor, the posture's *static
margin* is the signed distance of the CoM's projection (along the sole's normal) to the edge of
the stance sole rectangle (> 0 inside). Pinocchio computes it from the robot files alone.

On humanoid25 the paper's posture (back roll 0.4 rad, left hip and knee 1.5 rad) has a static
margin of 2.96 mm: the back roll alone brings the CoM over the stance sole. On a robot whose back
roll cannot (or that has none), the posture falls whatever W is, and learning sees every episode
fall alike. :func:`balanced_task` then adds the legs' hip roll and ankle roll joints, the hips
turned by +a and the ankles by -a (the legs stay parallel and the soles flat; the pelvis shifts
sideways over the stance foot, both feet still down), with ``a`` putting the CoM over the stance
sole's centre line: the task of the paper with the joints a biped shifts its weight with, not a
tuned set point. ``lccfw robots check`` fails on a posture that cannot stand (:func:`goal_problems`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from lccfw.core.config import TaskConfig
from lccfw.core.description import RobotDescription
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.posture import GoalPosture, goal_posture, goal_q, measure_posture

__all__ = ["GoalPosture", "goal_posture", "goal_problems", "balanced_task", "BALANCE_SEARCH_RAD"]

#: the hip/ankle roll angles searched for the balancing pair: +-this [rad]
BALANCE_SEARCH_RAD = 0.6


def sign_change(f: Callable[[float], float], lo: float, hi: float, steps: int = 50) -> float | None:
    """Where the continuous ``f`` changes sign between ``lo`` and ``hi``, by ``steps`` bisections
    (the midpoint of the last interval); None when ``f(lo)`` and ``f(hi)`` have one sign."""
    f_lo, f_hi = f(lo), f(hi)
    if np.sign(f_lo) == np.sign(f_hi):
        return None
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        f_mid = f(mid)
        if np.sign(f_mid) == np.sign(f_lo):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _leg_rolls(description: RobotDescription, model: CenterOfMassModel, foot: str) -> list[tuple[str, float]]:
    """The roll joints (axis within 26 degrees of the world x axis at the standing pose) from
    ``foot`` up to the base, hip first, each with the sign of its axis along world x."""
    chain = description.joints_above(foot)
    model.com(description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q())
    m, data = model.model, model.data
    out = []
    for j in reversed(chain):
        x = float((data.oMi[m.getJointId(j.name)].rotation @ np.asarray(j.axis, dtype=float))[0])
        if abs(x) > 0.9:
            out.append((j.name, float(np.sign(x))))
    return out


def balanced_task(
    description: RobotDescription,
    joints: Sequence[str],
    setpoints: Sequence[float],
    lifted_foot: str,
    *,
    margin_m: float,
) -> tuple[list[str], list[float], str] | None:
    """The task with the legs' hip roll and ankle roll joints added as task joints, when the goal
    posture's static margin is below ``margin_m``; with a sentence saying what was done and why.

    Both hips turn by +a about the world x axis and both ankles by -a: the legs stay parallel
    and the soles flat, and the pelvis shifts sideways over the stance foot while both feet are
    still on the floor (the stance leg's pair alone would be blocked by the other leg, held by
    its servos, until that foot lifts). ``a`` puts the goal posture's CoM over the stance sole's
    centre line, within every joint's limits. A leg without two roll joints is left out (the
    stance leg's are needed). ``None`` when the posture stands as it is, or when no such pair
    exists (two roll joints on the stance leg, not task joints already, that can centre the CoM)."""
    found = goal_posture(description, joints, setpoints, lifted_foot)
    if found is None or found.margin_m >= margin_m:
        return None
    model = CenterOfMassModel(description)
    pairs = []
    for foot in (found.stance_foot, lifted_foot):
        rolls = [r for r in _leg_rolls(description, model, foot) if r[0] not in joints]
        if len(rolls) >= 2:
            pairs.append((rolls[0], rolls[-1]))
        elif foot == found.stance_foot:
            return None
    q = goal_q(description, joints, setpoints)
    names = description.joint_names

    def turned(a: float) -> dict[str, float]:
        out = {}
        for (hip, hip_sign), (ankle, ankle_sign) in pairs:
            out[hip] = float(q[names.index(hip)] + hip_sign * a)
            out[ankle] = float(q[names.index(ankle)] - ankle_sign * a)
        return out

    def lateral(a: float) -> float:
        trial = q.copy()
        for name, value in turned(a).items():
            trial[names.index(name)] = value
        return measure_posture(model, trial, found.stance_foot).lateral_m

    a = sign_change(lateral, -BALANCE_SEARCH_RAD, BALANCE_SEARCH_RAD)  # the offset is monotonic in a here
    if a is None:
        return None
    values = {k: round(v, 3) for k, v in turned(a).items()}
    for name, value in values.items():
        info = description.joint(name)
        if not info.lower <= value <= info.upper:
            return None
    new_joints = [*joints, *values]
    new_setpoints = [*map(float, setpoints), *values.values()]
    after = goal_posture(description, new_joints, new_setpoints, lifted_foot)
    assert after is not None
    why = (
        f"the goal posture's CoM is {-found.margin_m * 1000:.1f} mm outside the stance sole"
        if found.margin_m < 0
        else f"the goal posture's CoM is only {found.margin_m * 1000:.1f} mm inside the stance sole"
    )
    added = ", ".join(f"'{k}' {v:+.3f}" for k, v in values.items())
    note = (
        f"{why} (no controller can hold it): the legs' hip and ankle rolls were added to the task ({added} rad: "
        f"the pelvis shifts over the stance foot with the legs parallel; static margin {after.margin_m * 1000:.1f} mm)"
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
