import numpy as np
import pytest

from lccfw.sim.falls import FallChecker
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.robot import InitialState
from lccfw.sim.support import convex_hull, signed_distance_to_polygon


def _quat_xyzw(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([axis * np.sin(angle / 2), [np.cos(angle / 2)]])


def test_pinocchio_com_matches_pybullet_mass_weighted_links_on_the_same_state(description, pybullet_robot):
    rng = np.random.default_rng(1)
    lower = np.array([j.lower for j in description.joints])
    upper = np.array([j.upper for j in description.joints])
    q = lower + (upper - lower) * rng.uniform(0.2, 0.8, size=lower.size)
    state = InitialState(np.array([0.1, -0.2, 0.6]), _quat_xyzw([0.3, -0.5, 0.8], 0.7), q, fixed_base=False)
    obs = pybullet_robot.reset(state, velocity_joints=[])
    names, masses, coms = pybullet_robot.link_world_coms()
    pybullet_com = masses @ coms / masses.sum()
    model = CenterOfMassModel(description, pybullet_robot.joint_names)
    # the observation's quaternion is (x, y, z, w), Pinocchio's free-flyer order
    np.testing.assert_allclose(model.com(obs.base_position, obs.base_quat_xyzw, obs.q), pybullet_com, atol=1e-9)
    assert masses.sum() == pytest.approx(model.total_mass, abs=1e-9)
    per_link = model.link_coms(obs.base_position, obs.base_quat_xyzw, obs.q)
    for name, mass, com in zip(names, masses, coms):
        assert per_link[name][0] == pytest.approx(mass, abs=1e-12)
        np.testing.assert_allclose(per_link[name][1], com, atol=1e-9, err_msg=name)


def _rotation(xyzw):
    x, y, z, w = xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_base_quaternion_is_read_in_xyzw_order(description):
    model = CenterOfMassModel(description)
    q = description.standing_q()
    names = description.joint_names
    q[names.index("left_shoulder_pitch")] = q[names.index("right_shoulder_pitch")] = 2.5  # CoM off the pelvis origin
    q[names.index("back_roll")] = 0.5
    upright = model.com(np.zeros(3), np.array([0, 0, 0, 1.0]), q)
    xyzw = _quat_xyzw([0.2, 1.0, -0.4], 0.9)
    np.testing.assert_allclose(model.com(np.zeros(3), xyzw, q), _rotation(xyzw) @ upright, atol=1e-12)
    misread = model.com(np.zeros(3), np.roll(xyzw, 1), q)  # (w, x, y, z) passed as if (x, y, z, w)
    assert np.linalg.norm(misread - _rotation(xyzw) @ upright) > 1e-3


def test_standing_robot_is_not_fallen_and_a_pushed_one_is(description, pybullet_robot, standing):
    checker = FallChecker(description, pybullet_robot.joint_names)
    pybullet_robot.reset(standing, velocity_joints=[])
    statuses = []
    for _ in range(int(1.0 / 0.032)):
        pybullet_robot.step()
        statuses.append(checker(pybullet_robot.observe()))
    assert not any(s.on_ground for s in statuses)
    assert not any(s.unsupported for s in statuses)
    assert statuses[-1].support_margin > 0.02  # CoM well inside both feet
    assert statuses[-1].com[2] == pytest.approx(checker.standing_com_height, abs=0.005)

    pybullet_robot.reset(standing, velocity_joints=[])
    for k in range(int(3.0 / 0.032)):
        if k < 3:
            pybullet_robot.push([40.0, 0.0, 0.0], link="torso")
        pybullet_robot.step()
        statuses.append(checker(pybullet_robot.observe()))
    pushed = statuses[-int(1.0 / 0.032) :]
    assert all(s.on_ground for s in pushed)
    assert all(s.unsupported for s in pushed)
    assert pushed[-1].com[2] < checker.min_com_height


def test_convex_hull_and_signed_distance_to_polygon():
    square = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [1, 0]]))
    assert len(square) == 4
    assert signed_distance_to_polygon(np.array([0.5, 0.5]), square) == pytest.approx(0.5)
    assert signed_distance_to_polygon(np.array([0.9, 0.5]), square) == pytest.approx(0.1)
    assert signed_distance_to_polygon(np.array([2.0, 0.5]), square) == pytest.approx(-1.0)
    assert signed_distance_to_polygon(np.array([2.0, 2.0]), square) == pytest.approx(-np.sqrt(2))
    assert signed_distance_to_polygon(np.array([0.0, 0.0]), np.zeros((0, 2))) == -np.inf
    segment = convex_hull(np.array([[0, 0], [1, 0]]))
    assert signed_distance_to_polygon(np.array([0.5, 0.2]), segment) == pytest.approx(-0.2)


def test_support_polygon_shrinks_to_one_foot_when_one_foot_is_lifted(description):
    model = CenterOfMassModel(description)
    q = description.standing_q()
    com = model.com(description.standing_base_position, np.array([0, 0, 0, 1.0]), q)
    both = model.support_polygon(["left_foot", "right_foot"])
    right = model.support_polygon(["right_foot"])
    assert signed_distance_to_polygon(com[:2], both) > 0
    # standing symmetric, the CoM is between the feet: outside the right foot alone
    assert signed_distance_to_polygon(com[:2], right) < 0
    width = both[:, 1].max() - both[:, 1].min()
    assert width == pytest.approx(0.045 * 2 + 0.07, abs=1e-9)


def test_signed_distance_matches_a_brute_force_computation_on_random_polygons():
    from matplotlib.path import Path

    rng = np.random.default_rng(0)
    for _ in range(20):
        poly = convex_hull(rng.normal(size=(8, 2)))
        for p in rng.normal(size=(50, 2)) * 2:
            edges = [(poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]
            dist = min(
                np.linalg.norm(p - (a + np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1) * (b - a)))
                for a, b in edges
            )
            expected = dist if Path(poly).contains_point(p) else -dist
            assert signed_distance_to_polygon(p, poly) == pytest.approx(expected, abs=1e-12)
