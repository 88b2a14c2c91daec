"""Helpers shared by the backend tests (pytest puts this folder on sys.path)."""

import numpy as np

from lccfw.robot import InitialState


def suspended(description, height=0.1):
    """The standing pose with the base welded ``height`` [m] above standing (stage-1 hip/knee)."""
    return InitialState(description.standing_base_position + [0, 0, height], np.array([0, 0, 0, 1.0]), description.standing_q(), fixed_base=True)


def drive(robot, start, joints, commands):
    """Reset to ``start``, apply each command for one control period; rows of q, dq, base pos, quat."""
    robot.reset(start, velocity_joints=joints)
    rows = []
    for v in commands:
        robot.apply(np.asarray(v, dtype=float))
        robot.step()
        obs = robot.observe()
        rows.append(np.concatenate([obs.q, obs.dq, obs.base_position, obs.base_quat_xyzw]))
    return np.array(rows)
