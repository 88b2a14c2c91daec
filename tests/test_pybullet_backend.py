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


def _episode_bytes(result):
    tr = result.trajectory
    return (result.cost, result.fell, result.time_on_ground_s, tr.q.tobytes(), tr.dtheta.tobytes(), tr.base_position.tobytes(), tr.contacts.tobytes())


def test_kept_worlds_give_the_episodes_of_a_freshly_built_world_in_any_order():
    from lccfw.config import load_config
    from lccfw.protocol import EpisodeSpec, Evaluator, Experiment

    exp = Experiment(load_config(None, ["task.duration=1.5"], cli={"backend.name": "pybullet"}))
    joints = exp.task.joints
    n = len(joints)
    standing = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(0.2, 0.0, 0.0) * n, coordination=True)
    falling = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(1.0, 0.0, 0.0) * n, coordination=True)
    one_joint = EpisodeSpec("stage1", (joints[0],), fixed_base=False)
    suspended = EpisodeSpec("stage1", ("left_hip_pitch",), fixed_base=True)
    w = np.eye(n).ravel()
    episodes = [(standing, np.zeros(n * n)), (one_joint, np.array([2.0, 0.1, 0.0])), (standing, np.zeros(n * n)),
                (suspended, np.array([1.0, 0.0, 0.0])), (falling, w * 3), (standing, np.zeros(n * n)), (one_joint, np.array([2.0, 0.1, 0.0]))]
    kept = Evaluator(exp)
    try:
        in_sequence = [_episode_bytes(kept(spec, x, record=True)) for spec, x in episodes]
        assert len(kept.robot._worlds) == 2  # one world per base mode, kept
    finally:
        kept.close()
    fresh = []
    for spec, x in episodes:
        ev = Evaluator(exp)
        try:
            fresh.append(_episode_bytes(ev(spec, x, record=True)))
        finally:
            ev.close()
    assert [f == s for f, s in zip(fresh, in_sequence)] == [True] * len(episodes)
