"""PyBullet-specific checks (the shared Robot contract is in test_backend_conformance.py)."""

import numpy as np
import pytest


TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]


def test_every_link_gets_the_robot_friction_and_the_floor_one(pybullet_robot, description, standing):
    pybullet_robot.reset(standing, velocity_joints=[])
    settings = pybullet_robot.contact_settings()
    assert settings.pop("floor") == 1.0  # Bullet multiplies the two coefficients
    assert set(settings) == set(description.links)
    assert all(mu == pytest.approx(description.lateral_friction) for mu in settings.values())
