import numpy as np
import pytest

from lccfw.exceptions import InvalidConfig, SimulationError
from lccfw.robot import InitialState

TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]


def _drive(robot, start, joints, commands):
    robot.reset(start, velocity_joints=joints)
    qs = []
    for v in commands:
        robot.apply(np.asarray(v, dtype=float))
        robot.step()
        obs = robot.observe()
        qs.append(np.concatenate([obs.q, obs.dq, obs.base_position, obs.base_quat_xyzw]))
    return np.array(qs)


def test_every_reset_gives_a_bit_identical_episode(pybullet_robot, standing):
    rng = np.random.default_rng(0)
    commands = rng.normal(0, 1.5, size=(40, 3))
    first = _drive(pybullet_robot, standing, TASK_JOINTS, commands)
    _drive(pybullet_robot, standing, TASK_JOINTS, commands[::-1] * 2)  # something else in between
    again = _drive(pybullet_robot, standing, TASK_JOINTS, commands)
    assert np.array_equal(first, again)


def test_reset_puts_the_world_exactly_into_the_initial_state(pybullet_robot, description, standing):
    obs = pybullet_robot.reset(standing, velocity_joints=[])
    np.testing.assert_allclose(obs.q, description.standing_q(), atol=1e-12)
    np.testing.assert_allclose(obs.dq, 0, atol=1e-12)
    np.testing.assert_allclose(obs.base_position, description.standing_base_position, atol=1e-12)
    assert obs.time == 0.0
    assert obs.contacts == {"left_foot", "right_foot"}


@pytest.mark.parametrize("joint", TASK_JOINTS)
def test_positive_velocity_command_increases_the_joint_angle(pybullet_robot, description, joint):
    start = InitialState(description.standing_base_position + [0, 0, 0.1], np.array([0, 0, 0, 1.0]), description.standing_q(), fixed_base=True)
    traj = _drive(pybullet_robot, start, [joint], [[0.5]] * 10)
    k = description.joint_names.index(joint)
    assert traj[-1, k] == pytest.approx(0.5 * 0.32, rel=0.2)
    others = np.delete(traj[-1, :25], k)
    np.testing.assert_allclose(others, np.delete(description.standing_q(), k), atol=0.02)


def test_velocity_commands_are_clipped_to_the_urdf_velocity_limit(pybullet_robot, description):
    start = InitialState(description.standing_base_position + [0, 0, 0.1], np.array([0, 0, 0, 1.0]), description.standing_q(), fixed_base=True)
    traj = _drive(pybullet_robot, start, ["left_knee_pitch"], [[50.0]] * 3)
    k = description.joint_names.index("left_knee_pitch")
    assert 0 < traj[-1, 25 + k] <= 6.0 + 1e-6


def test_fixed_base_stays_put(pybullet_robot, description):
    start = InitialState(description.standing_base_position + [0, 0, 0.1], np.array([0, 0, 0, 1.0]), description.standing_q(), fixed_base=True)
    traj = _drive(pybullet_robot, start, ["left_hip_pitch"], [[2.0]] * 20)
    np.testing.assert_allclose(traj[:, 50:53], np.tile(start.base_position, (20, 1)), atol=1e-12)


def test_apply_rejects_a_command_of_the_wrong_length(pybullet_robot, standing):
    pybullet_robot.reset(standing, velocity_joints=TASK_JOINTS)
    with pytest.raises(SimulationError, match=r"apply\(\) needs 3 velocities, got shape \(2,\)"):
        pybullet_robot.apply(np.zeros(2))
    with pytest.raises(SimulationError, match="non-finite velocity command"):
        pybullet_robot.apply(np.array([0.0, np.nan, 0.0]))


def test_unknown_joint_names_the_valid_ones(pybullet_robot, standing):
    with pytest.raises(InvalidConfig, match="'left_hip_pich' is not a joint of robot 'humanoid25'.*Did you mean 'left_hip_pitch'"):
        pybullet_robot.reset(standing, velocity_joints=["left_hip_pich"])


def test_control_period_must_be_a_multiple_of_the_physics_step(description):
    from lccfw.backends.pybullet_ import PyBulletRobot

    with pytest.raises(InvalidConfig, match="whole multiple"):
        PyBulletRobot(description, physics_dt=0.005, control_dt=0.032)


def test_every_link_gets_the_robot_friction_and_the_floor_one(pybullet_robot, description, standing):
    pybullet_robot.reset(standing, velocity_joints=[])
    settings = pybullet_robot.contact_settings()
    assert settings.pop("floor") == 1.0  # Bullet multiplies the two coefficients
    assert set(settings) == set(description.links)
    assert all(mu == pytest.approx(description.lateral_friction) for mu in settings.values())


def test_free_fall_is_undamped(pybullet_robot, description):
    # PyBullet's default linear damping (0.04) would shorten the drop by about 1 %
    start = InitialState(np.array([0.0, 0.0, 3.0]), np.array([0, 0, 0, 1.0]), description.standing_q())
    z0 = pybullet_robot.reset(start, velocity_joints=[]).base_position[2]
    for _ in range(16):
        pybullet_robot.step()
    drop = z0 - pybullet_robot.observe().base_position[2]
    n, dt = 16 * 8, 0.004  # semi-implicit Euler: v += g dt, then z -= v dt, n times
    assert drop == pytest.approx(9.81 * dt * dt * n * (n + 1) / 2, rel=1e-6)
