"""Behavioural parity: the same commands in PyBullet and MuJoCo, and how far they disagree."""

import numpy as np
import pytest

from lccfw.parity import RESPONSE_SPEED, behaviour

TASK = ["back_roll", "left_hip_pitch", "left_knee_pitch"]


@pytest.fixture(scope="module")
def report(description):
    return behaviour(description, ["pybullet", "mujoco"], TASK)


def test_every_joint_commanded_positive_moves_positive_in_both_engines(report):
    ideal = RESPONSE_SPEED * 0.32
    for joint, values in report.joint_response.items():
        assert values["pybullet"] > 0 and values["mujoco"] > 0, (joint, values)
    for joint in TASK:
        for engine in ("pybullet", "mujoco"):
            assert report.joint_response[joint][engine] == pytest.approx(ideal, rel=0.1), (joint, engine)


def test_the_standing_robot_stays_standing_in_both_engines(report):
    assert report.standing == {"pybullet": True, "mujoco": True}


def test_open_loop_divergence_between_engines_is_measured_and_bounded(report):
    # not zero: the engines' servos differ (see the robot README); the number is the point
    assert report.open_loop_rms_angle["pybullet"] == 0.0
    rms = report.open_loop_rms_angle["mujoco"]
    assert np.isfinite(rms) and 1e-4 < rms < 0.2
    assert report.open_loop_rms_com["mujoco"] < 0.03
    assert report.open_loop_fell == {"pybullet": False, "mujoco": False}
