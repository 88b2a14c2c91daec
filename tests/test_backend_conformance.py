"""The Robot contract, checked the same way on every registered backend (real engines, short runs).

A new backend plugin is tested by these checks as soon as it is registered; engine-specific
checks live in tests/test_<engine>_backend.py.
"""

import numpy as np
import pytest
from helpers import drive, suspended

from lccfw.core.exceptions import InvalidConfig, SimulationError
from lccfw.core.plugins import get_registry
from lccfw.sim.falls import FallChecker
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.robot import InitialState

TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]
BACKENDS = get_registry().names("backend")


@pytest.fixture(params=BACKENDS)
def robot(request, description):
    cls = get_registry().load("backend", request.param)
    r = cls(description, physics_dt=0.004, control_dt=0.032)
    yield r
    r.close()


def test_every_reset_gives_a_bit_identical_episode(robot, description, standing):
    commands = np.random.default_rng(0).normal(0, 1.5, size=(40, 3))
    first = drive(robot, standing, TASK_JOINTS, commands)
    drive(robot, standing, TASK_JOINTS, commands[::-1] * 2)  # something else in between
    drive(robot, suspended(description), ["left_knee_pitch"], [[3.0]] * 5)  # and a fixed-base episode
    again = drive(robot, standing, TASK_JOINTS, commands)
    assert np.array_equal(first, again)


def test_reset_puts_the_world_exactly_into_the_initial_state(robot, description, standing):
    drive(robot, standing, TASK_JOINTS, [[2.0, 2.0, 2.0]] * 5)
    obs = robot.reset(standing, velocity_joints=[])
    np.testing.assert_allclose(obs.q, description.standing_q(), atol=1e-12)
    np.testing.assert_allclose(obs.dq, 0, atol=1e-12)
    np.testing.assert_allclose(obs.base_position, description.standing_base_position, atol=1e-12)
    np.testing.assert_allclose(obs.base_quat_xyzw, [0, 0, 0, 1.0], atol=1e-12)
    assert obs.time == 0.0
    assert obs.contacts == {"left_foot", "right_foot"}


def test_pinocchio_com_from_the_observation_equals_the_engine_link_coms(robot, description):
    rng = np.random.default_rng(1)
    lower = np.array([j.lower for j in description.joints])
    upper = np.array([j.upper for j in description.joints])
    q = lower + (upper - lower) * rng.uniform(0.2, 0.8, size=lower.size)
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    quat = np.r_[axis * np.sin(0.35), np.cos(0.35)]  # (x, y, z, w)
    obs = robot.reset(InitialState(np.array([0.1, -0.2, 0.6]), quat, q), velocity_joints=[])
    names, masses, coms = robot.link_world_coms()
    model = CenterOfMassModel(description, robot.joint_names)
    np.testing.assert_allclose(
        model.com(obs.base_position, obs.base_quat_xyzw, obs.q), masses @ coms / masses.sum(), atol=1e-7
    )
    assert masses.sum() == pytest.approx(model.total_mass, abs=1e-9)


@pytest.mark.parametrize("joint", TASK_JOINTS)
def test_positive_velocity_command_increases_the_joint_angle_at_about_the_commanded_rate(robot, description, joint):
    traj = drive(robot, suspended(description), [joint], [[0.5]] * 10)
    k = description.joint_names.index(joint)
    assert traj[-1, k] - description.standing_q()[k] == pytest.approx(0.5 * 0.32, rel=0.1)
    others = np.delete(traj[-1, :25], k)
    np.testing.assert_allclose(others, np.delete(description.standing_q(), k), atol=0.02)


def test_velocity_commands_are_clipped_to_the_urdf_velocity_limit(robot, description):
    traj = drive(robot, suspended(description), ["left_knee_pitch"], [[50.0]] * 3)
    k = description.joint_names.index("left_knee_pitch")
    # the command is clipped to 6 rad/s; the servo's position term on top of it corrects the
    # reference error, which converged PyBullet turns into 7e-6 rad/s more (measured). MuJoCo's
    # servo is a spring (kp 1000 N m/rad) on the reference ramp: the joint's speed rings about the
    # clipped 6 rad/s by its own transient, 6.034 at this sample (0.6 %; kp 500 gave 5.977)
    tolerance = 1e-5 if robot.backend_name == "pybullet" else 1e-2
    assert 0 < traj[-1, 25 + k] <= 6.0 * (1 + tolerance)


def test_standing_robot_with_every_joint_held_stays_standing(robot, description, standing):
    checker = FallChecker(description, robot.joint_names)
    obs = robot.reset(standing, velocity_joints=[])
    for _ in range(63):  # 2 s
        status = checker(obs)
        assert not status.on_ground and not status.unsupported
        robot.step()
        obs = robot.observe()
    np.testing.assert_allclose(obs.q, description.standing_q(), atol=0.005)
    assert np.linalg.norm(obs.base_position - description.standing_base_position) < 0.003


def test_fixed_base_stays_put(robot, description):
    start = suspended(description)
    traj = drive(robot, start, ["left_hip_pitch"], [[2.0]] * 20)
    np.testing.assert_allclose(traj[:, 50:53], np.tile(start.base_position, (20, 1)), atol=1e-12)
    assert traj[-1, description.joint_names.index("left_hip_pitch")] > 1.0  # it did move the leg


def test_free_fall_is_exact_and_undamped(robot, description):
    start = InitialState(np.array([0.0, 0.0, 3.0]), np.array([0, 0, 0, 1.0]), description.standing_q())
    z0 = robot.reset(start, velocity_joints=[]).base_position[2]
    for _ in range(16):
        robot.step()
    drop = z0 - robot.observe().base_position[2]
    n, dt = 16 * 8, 0.004  # semi-implicit Euler: v += g dt, then z -= v dt, n times
    assert drop == pytest.approx(9.81 * dt * dt * n * (n + 1) / 2, rel=1e-6)


def test_apply_rejects_a_command_of_the_wrong_length_or_not_finite(robot, standing):
    robot.reset(standing, velocity_joints=TASK_JOINTS)
    with pytest.raises(SimulationError, match=r"apply\(\) needs 3 velocities, got shape \(2,\)"):
        robot.apply(np.zeros(2))
    with pytest.raises(SimulationError, match="non-finite velocity command"):
        robot.apply(np.array([0.0, np.nan, 0.0]))


def test_unknown_joint_names_the_valid_ones(robot, standing):
    with pytest.raises(
        InvalidConfig, match="'left_hip_pich' is not a joint of robot 'humanoid25'.*Did you mean 'left_hip_pitch'"
    ):
        robot.reset(standing, velocity_joints=["left_hip_pich"])


def test_control_period_must_be_a_multiple_of_the_physics_step(robot, description):
    with pytest.raises(InvalidConfig, match="whole multiple"):
        type(robot)(description, physics_dt=0.005, control_dt=0.032)


def test_versions_name_the_engine(robot):
    assert robot.backend_name in robot.versions()


def test_self_contacts_are_the_overlaps_pinocchio_measures_on_primitive_shapes(robot, description):
    """humanoid25's shapes are primitives, which every engine collides as they are: legs crossed
    by their hip rolls, an engine's pairs and depths are Pinocchio's; standing, there are none."""
    from lccfw.sim.kinematics import mesh_contacts

    level = np.array([0.0, 0.0, 0.0, 1.0])
    q = description.standing_q()
    q[description.joint_names.index("left_hip_roll")] = -0.6
    q[description.joint_names.index("right_hip_roll")] = 0.6
    try:
        found = robot.self_contacts(description.standing_base_position, level, q)
    except NotImplementedError:
        pytest.skip(f"backend '{robot.backend_name}' does not report its self-contacts (optional)")
    expected = sorted((*sorted((a, b)), -d) for a, b, d, _ in mesh_contacts(CenterOfMassModel(description), {"": q}))
    assert len(expected) == 4 and [f[:2] for f in found] == [e[:2] for e in expected]
    np.testing.assert_allclose([f[2] for f in found], [e[2] for e in expected], atol=1e-6)
    assert robot.self_contacts(description.standing_base_position, level, description.standing_q()) == []
