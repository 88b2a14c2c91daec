"""The task's goal posture held rigid on its stance sole: the static margin of the CoM (Pinocchio).

Every task joint at its set point, every other joint at its standing angle, the stance sole flat on
the floor: the signed distance of the CoM's projection to the edge of the stance sole (> 0 inside).
No controller of the task joints holds a posture whose margin is negative. ``lccfw robots check``,
the import's draft (:mod:`lccfw.analysis.goal_posture`) and the no-signal warning
(:mod:`lccfw.learning.no_signal`) all measure it here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from lccfw.core.description import RobotDescription
from lccfw.sim.kinematics import CenterOfMassModel

__all__ = ["GoalPosture", "goal_posture", "goal_q", "measure_posture"]


class GoalPosture(NamedTuple):
    """The goal posture held rigid on the stance sole (coordinates in the stance foot's frame)."""

    stance_foot: str
    margin_m: float  # static margin: signed distance of the CoM to the stance sole's edge, > 0 inside
    lateral_m: float  # the CoM's offset from the sole's centre, across the sole (its y) [m]
    forward_m: float  # along the sole (its x) [m]


def goal_q(description: RobotDescription, joints: Sequence[str], setpoints: Sequence[float]) -> np.ndarray:
    """Every joint angle [rad] of the goal posture: the ``joints`` at their ``setpoints``, the rest standing."""
    q = description.standing_q()
    names = description.joint_names
    for name, value in zip(joints, setpoints):
        q[names.index(name)] = float(value)
    return q


def measure_posture(model: CenterOfMassModel, q: np.ndarray, stance: str) -> GoalPosture:
    """The posture ``q`` held rigid on the ``stance`` foot's sole (:class:`GoalPosture`)."""
    margin = model.static_margin(q, stance)  # runs the kinematics of q: the CoM and frames below are q's
    com = model.data.com[0].copy()
    frame = pin.updateFramePlacement(model.model, model.data, model.model.getFrameId(stance))
    corners = (model.sole_corners(stance) - frame.translation) @ frame.rotation  # in the foot frame
    local = (com - frame.translation) @ frame.rotation
    centre = corners.mean(axis=0)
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
    return measure_posture(model, goal_q(description, joints, setpoints), stance[0])
