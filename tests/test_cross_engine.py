"""Behavioural parity: the same commands in PyBullet and MuJoCo, and how far they disagree; the
actuator targets (hold a zero command under load, track a velocity command) on both engines."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lccfw.analysis.parity import BEHAVIOUR_LIMITS, RESPONSE_SPEED, behaviour, open_loop, open_loop_commands
from lccfw.backends.mujoco_ import MuJoCoRobot
from lccfw.backends.pybullet_ import PyBulletRobot
from lccfw.cli import app
from lccfw.sim.falls import FallChecker
from lccfw.sim.robot import InitialState

TASK = ["back_roll", "left_hip_pitch", "left_knee_pitch"]
SETPOINTS = [0.4, 1.5, 1.5]
SUSPENDED = ["left_hip_pitch", "left_knee_pitch"]
ENGINES = ("pybullet", "mujoco")


@pytest.fixture(scope="module")
def report(description):
    return behaviour(
        description, list(ENGINES), TASK, setpoints=SETPOINTS, suspended=SUSPENDED, lifted_foot="left_foot"
    )


def test_every_joint_commanded_positive_moves_positive_in_both_engines(report):
    ideal = RESPONSE_SPEED * 0.32
    for joint, values in report.joint_response.items():
        assert values["pybullet"] > 0 and values["mujoco"] > 0, (joint, values)
    for joint in TASK:
        for engine in ENGINES:
            assert report.joint_response[joint][engine] == pytest.approx(ideal, rel=0.1), (joint, engine)


def test_the_standing_robot_stays_standing_in_both_engines(report):
    assert report.standing == {"pybullet": True, "mujoco": True}


@pytest.mark.parametrize("engine", ENGINES)
def test_a_zero_command_holds_the_task_joints_under_load(report, engine):
    # standing on both feet (PyBullet's plain velocity motors crept 0.08 / 0.31 / 0.41 rad here), the
    # base held with the leg at 1.5 / 1.5 rad (MuJoCo's damper servo sagged 0.65 rad at the hip), and
    # standing on the right foot in the goal posture (PyBullet's solver at 30 iterations let the base
    # tilt 51 mrad and the held joints give 13 mrad)
    assert set(report.hold_drift[engine]) == {"standing", "suspended_setpoints", "one_leg"}
    for case, drift in report.hold_drift[engine].items():
        free = case != "suspended_setpoints"
        assert set(drift) == set(TASK) | {"held joints"} | ({"base tilt"} if free else set())
        assert max(drift.values()) <= BEHAVIOUR_LIMITS["hold_drift_rad"] == 0.01, (case, drift)


def test_the_one_leg_case_stands_on_the_stance_sole_with_the_task_joints_at_their_set_points(description):
    from lccfw.analysis.parity import one_leg_state
    from lccfw.sim.kinematics import CenterOfMassModel

    state = one_leg_state(description, TASK, SETPOINTS, "left_foot")
    q = state.q
    for name, target in zip(TASK, SETPOINTS):
        assert q[description.joint_names.index(name)] == target
    hip, ankle = (
        q[description.joint_names.index("right_hip_roll")],
        q[description.joint_names.index("right_ankle_roll")],
    )
    assert (
        hip == pytest.approx(-ankle) and 0.05 < abs(hip) < 0.5
    )  # the pelvis shifted over the right foot, the sole level
    model = CenterOfMassModel(description)
    com = model.com(state.base_position, state.base_quat_xyzw, q)
    sole = model.sole_corners("right_foot")
    assert np.ptp(sole[:, 2]) < 1e-9 and abs(sole[:, 2].min()) < 1e-9  # flat on the floor
    assert com[1] == pytest.approx(sole[:, 1].mean(), abs=1e-6)
    assert model.sole_corners("left_foot")[:, 2].min() > 0.05  # the lifted foot is in the air
    assert one_leg_state(description, TASK, SETPOINTS, "head") is None  # not a foot: no one-leg case


@pytest.mark.parametrize("engine", ENGINES)
def test_a_velocity_command_is_tracked_within_5_percent_under_load(report, engine):
    from lccfw.analysis.parity import TRACKED_CASES

    assert (
        set(report.step_tracking[engine]) == set(TRACKED_CASES) == {"standing", "suspended_setpoints"}
    )  # measured, not skipped
    for case, errors in report.step_tracking[engine].items():
        assert set(errors) == set(TASK)
        assert max(errors.values()) <= BEHAVIOUR_LIMITS["step_tracking_error"] == 0.05, (case, errors)


def test_open_loop_joint_angles_agree_between_engines(report):
    assert report.open_loop_rms_angle["pybullet"] == 0.0  # the reference engine
    rms = report.open_loop_rms_angle["mujoco"]
    assert 0 < rms <= BEHAVIOUR_LIMITS["open_loop_rms_rad"] == 0.03
    # the robot follows too: both tip back onto their heels and fall (until 25 Dec 2026 MuJoCo's
    # softer contact and servo kept it up; the robot README)
    assert report.open_loop_fell == {"pybullet": True, "mujoco": True}


def test_mujocos_default_contact_and_servo_fall_back_on_the_open_loop_sequence_as_pybullet_does(description):
    # The open-loop sequence drags the planted left heel and turns the robot about its stance foot.
    # With MuJoCo's contact and servo as stiff as its step allows (25 Dec 2026), its default
    # pyramidal cone follows the CoM of PyBullet's iterative solver (Coulomb's circular cone) within
    # 6.4 mm until the fall and falls back too; its elliptic cone now drifts away and stays up (the
    # robot README's figures; with the soft contact and servo of before it was the other way round).
    # PyBullet's default dantzig solver bounds each friction direction separately: it falls back as
    # well, nearer the iterative solver's pyramid than its circular cone.
    checker = FallChecker(description, description.joint_names)
    start = InitialState(
        description.standing_base_position.copy(), np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q()
    )
    commands = open_loop_commands(len(TASK), 0.032)
    traces = {}
    for label, cls, options in (
        ("pybullet", PyBulletRobot, {"solver": "si"}),
        ("pyramidal", MuJoCoRobot, {}),
        ("elliptic", MuJoCoRobot, {"cone": "elliptic"}),
        ("bullet pyramid", PyBulletRobot, {"solver": "si", "cone_friction": False}),
        ("dantzig", PyBulletRobot, {}),
    ):
        with cls(description, physics_dt=0.004, control_dt=0.032, options=cls.Options(**options)) as robot:
            traces[label] = open_loop(robot, checker, start, TASK, commands)
    before_fall = slice(0, int(2.3 / 0.032) + 1)  # PyBullet's CoM leaves the soles after 2.3 s
    gap = {
        k: np.linalg.norm(traces[k][1][before_fall] - traces["pybullet"][1][before_fall], axis=1).max()
        for k in ("pyramidal", "elliptic")
    }
    assert gap["pyramidal"] < 0.01 < 0.03 < gap["elliptic"], gap  # 6.4 and 41 mm
    assert {k: tr[2] for k, tr in traces.items()} == {
        "pybullet": True,
        "pyramidal": True,
        "elliptic": False,
        "bullet pyramid": True,
        "dantzig": True,
    }
    assert not np.array_equal(traces["bullet pyramid"][1], traces["pybullet"][1])  # the option reaches PyBullet
    # both fall backwards: the CoM ends far behind the feet (x < -0.2 m; the standing one is near 0)
    assert traces["pybullet"][1][-1, 0] < -0.2 and traces["pyramidal"][1][-1, 0] < -0.2 < traces["elliptic"][1][-1, 0]
    assert traces["dantzig"][1][-1, 0] < -0.2
    rms = {
        k: np.sqrt(np.mean(np.sum((traces["dantzig"][1] - traces[k][1]) ** 2, axis=1)))
        for k in ("pybullet", "bullet pyramid")
    }
    assert rms["bullet pyramid"] < 0.02 < 0.03 < rms["pybullet"], rms  # 11 and 42 mm


def test_open_loop_com_difference_is_measured_and_reported_as_a_failure_above_its_limit(report):
    # the sequence tips the standing robot back onto its heels with the feet slipping, where the
    # engines' contact models part (see the robot README): measured, finite, and reported when above 3 mm
    com = report.open_loop_rms_com["mujoco"]
    assert np.isfinite(com) and com > 0
    assert any(f.startswith("open_loop_com_rms_m mujoco") for f in report.failures()) == (
        com > BEHAVIOUR_LIMITS["open_loop_com_rms_m"]
    )


def test_behaviour_json_has_every_target_per_engine(description):
    res = CliRunner().invoke(app, ["robots", "check", "--behaviour", "--backend", "mujoco", "--format", "json"])
    doc = json.loads(res.stdout)
    b = doc["behaviour"]
    assert set(b["hold_drift_rad"]) == set(b["step_tracking_error"]) == {"mujoco"}
    assert set(b["hold_drift_rad"]["mujoco"]) == {"standing", "suspended_setpoints", "one_leg"}
    assert b["open_loop_rms_rad"] == {} and b["open_loop_com_rms_m"] == {}  # one engine: nothing to compare
    assert b["limits"] == BEHAVIOUR_LIMITS
    assert res.exit_code == (1 if doc["failed"] else 0), res.output
