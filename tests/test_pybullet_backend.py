"""PyBullet-specific checks (the shared Robot contract is in test_backend_conformance.py)."""

import numpy as np
import pytest

from lccfw.backends.pybullet_ import PyBulletOptions, PyBulletRobot

TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]


def test_every_link_gets_the_robot_friction_and_the_floor_one(pybullet_robot, description, standing):
    pybullet_robot.reset(standing, velocity_joints=[])
    settings = pybullet_robot.contact_settings()
    assert settings.pop("floor") == 1.0  # Bullet multiplies the two coefficients
    assert set(settings) == set(description.links)
    assert all(mu == pytest.approx(description.lateral_friction) for mu in settings.values())


def _creep(description, standing, iterations, seconds=3.0):
    robot = PyBulletRobot(description, physics_dt=0.004, control_dt=0.032, options=PyBulletOptions(solver_iterations=iterations))
    try:
        robot.reset(standing, velocity_joints=TASK_JOINTS)
        for _ in range(int(seconds / 0.032)):
            robot.apply(np.zeros(3))
            robot.step()
        return np.abs(robot.observe().q[robot.joint_indices(TASK_JOINTS)])
    finally:
        robot.close()


def test_velocity_motors_creep_under_load_less_with_more_solver_iterations(description, standing):
    # documented in the robot README: Bullet's iterative solver does not fully converge on the
    # closed loop of two planted feet, so zero-velocity motors creep; more iterations, less creep
    default, stiff = _creep(description, standing, 50), _creep(description, standing, 400)
    assert default.max() > 0.02
    assert np.all(stiff < default / 2)
