"""Behavioural parity: the same commands in PyBullet and MuJoCo, and how far they disagree; the
actuator targets (hold a zero command under load, track a velocity command) on both engines."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lccfw.analysis import behaviour as behaviour_module
from lccfw.analysis.behaviour import BEHAVIOUR_LIMITS, RESPONSE_SPEED, behaviour, response_commands
from lccfw.analysis.open_loop import open_loop, open_loop_commands
from lccfw.backends.mujoco_ import MuJoCoRobot
from lccfw.backends.pybullet_ import PyBulletRobot
from lccfw.cli import app
from lccfw.sim.falls import FallChecker
from lccfw.sim.robot import InitialState

TASK = ["back_roll", "left_hip_pitch", "left_knee_pitch"]
SETPOINTS = [0.4, 1.5, 1.5]
SUSPENDED = ["left_hip_pitch", "left_knee_pitch"]
ENGINES = ("mujoco", "pybullet")  # the check's order: MuJoCo is the reference of the open-loop differences


@pytest.fixture(scope="module")
def checked():
    """One real ``lccfw robots check --behaviour --format json`` of humanoid25 on both engines, and
    the report :func:`behaviour` made for it (with the arguments the check passed)."""
    made = []

    def spy(*args, **kwargs):
        made.append((args, kwargs, behaviour(*args, **kwargs)))
        return made[-1][2]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(behaviour_module, "behaviour", spy)
        res = CliRunner().invoke(app, ["robots", "check", "--behaviour", "--format", "json"])
    ((args, kwargs, report),) = made
    assert args[1:] == (list(ENGINES), TASK) and kwargs["setpoints"] == SETPOINTS
    assert kwargs["suspended"] == SUSPENDED and kwargs["lifted_foot"] == "left_foot"
    return res, report


@pytest.fixture(scope="module")
def report(checked):
    return checked[1]


def test_every_joint_commanded_towards_its_farther_limit_moves_that_way_in_both_engines(report, description):
    ideal = RESPONSE_SPEED * 0.32
    assert report.response_command == response_commands(description)
    # the left shoulder stands at +0.3 rad of [-1.6, 1.6]: its farther limit is the lower one
    assert report.response_command["left_shoulder_roll"] == -RESPONSE_SPEED
    assert report.response_command["right_shoulder_roll"] == report.response_command["back_roll"] == RESPONSE_SPEED
    for joint, values in report.joint_response.items():
        command = report.response_command[joint]
        assert values["pybullet"] * command > 0 and values["mujoco"] * command > 0, (joint, values)
    for joint in TASK:
        for engine in ENGINES:
            assert report.joint_response[joint][engine] == pytest.approx(ideal, rel=0.1), (joint, engine)
    assert report.failures() == []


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
    from lccfw.analysis.behaviour import one_leg_state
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
    from lccfw.analysis.behaviour import TRACKED_CASES

    assert (
        set(report.step_tracking[engine]) == set(TRACKED_CASES) == {"standing", "suspended_setpoints"}
    )  # measured, not skipped
    for case, errors in report.step_tracking[engine].items():
        assert set(errors) == set(TASK)
        assert max(errors.values()) <= BEHAVIOUR_LIMITS["step_tracking_error"] == 0.05, (case, errors)


def test_the_judged_open_loop_sequence_stays_up_and_agrees_between_engines(report):
    # the task joints out and back along motions that drag no foot: back 0.38 rad, the hip 0.26
    # and the knee 0.45 rad (1.7 times the hip, the foot under the hip); the CoM 17 mm back
    ol = report.open_loop
    assert ol.judged and ol.fall_s == {"mujoco": None, "pybullet": None} and ol.compared_s == ol.duration == 4.0
    assert ol.reach == pytest.approx({"back_roll": 0.382, "left_hip_pitch": 0.262, "left_knee_pitch": 0.451}, abs=1e-3)
    assert set(ol.rms_angle) == {"pybullet"}  # against the first engine, MuJoCo
    assert 0 < ol.rms_angle["pybullet"] <= BEHAVIOUR_LIMITS["open_loop_rms_rad"] == 0.03  # 0.0012
    assert 0 < ol.rms_com["pybullet"] <= BEHAVIOUR_LIMITS["open_loop_com_rms_m"] == 0.003  # 0.51 mm


def test_the_falling_sequence_is_compared_up_to_the_first_fall_and_not_judged(report):
    # each task joint alone drags the planted left foot: PyBullet tips at 1.63 s, MuJoCo at 2.34 s
    fa = report.falling
    assert not fa.judged and fa.fell == {"mujoco": True, "pybullet": True}
    first = min(fa.fall_s.values())
    assert 1.0 < first < 3.0 and fa.compared_s == pytest.approx(first - 0.032)
    assert 0 < fa.rms_com["pybullet"] < 0.05  # 11.4 mm before the first fall (29 mm over the 4 s), above 3 mm
    assert fa.rms_com["pybullet"] > BEHAVIOUR_LIMITS["open_loop_com_rms_m"]
    assert not any(f.startswith("open_loop") for f in report.failures())  # reported, not judged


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


def test_failures_name_every_missed_target_with_its_engine_and_joints_or_case(report):
    from dataclasses import replace

    response = {j: dict(v) for j, v in report.joint_response.items()}
    response["neck_yaw"]["mujoco"] = -0.001  # moved against its command on one engine
    worse = replace(
        report,
        joint_response=response,
        standing={"pybullet": True, "mujoco": False},
        hold_drift={**report.hold_drift, "pybullet": {"one_leg": {"back_roll": 0.0, "held joints": 0.02}}},
        step_tracking={**report.step_tracking, "mujoco": {"standing": {"left_hip_pitch": 0.13}}},
        open_loop=replace(report.open_loop, rms_com={"pybullet": 0.004}),
    )
    assert worse.failures() == [
        "joint response sign on mujoco: neck_yaw -0.0010 rad for +0.5 rad/s",
        "standing on mujoco: falls within 2 s, every joint held",
        "step_tracking_error on mujoco, standing: left_hip_pitch 0.1300 > 0.05",
        "hold_drift_rad on pybullet, one_leg: held joints 0.0200 > 0.01",
        "open_loop_com_rms_m on pybullet against mujoco: 0.0040 > 0.003",
    ]
    assert worse.to_json()["failures"] == worse.failures()


def test_behaviour_json_has_every_target_per_engine(description):
    res = CliRunner().invoke(app, ["robots", "check", "--behaviour", "--backend", "mujoco", "--format", "json"])
    doc = json.loads(res.stdout)
    b = doc["behaviour"]
    assert set(b["hold_drift_rad"]) == set(b["step_tracking_error"]) == {"mujoco"}
    assert set(b["hold_drift_rad"]["mujoco"]) == {"standing", "suspended_setpoints", "one_leg"}
    assert b["open_loop_rms_rad"] == {} and b["open_loop_com_rms_m"] == {}  # one engine: nothing to compare
    assert b["open_loop"]["fall_s"] == {"mujoco": None} and b["open_loop_falling"]["fell"] == {"mujoco": True}
    assert b["limits"] == BEHAVIOUR_LIMITS
    assert res.exit_code == 0 and doc["failed"] == b["failures"] == [], res.output


def test_check_behaviour_passes_on_humanoid25_in_both_engines(checked):
    res, report = checked
    doc = json.loads(res.stdout)
    assert doc["behaviour"] == json.loads(json.dumps(report.to_json()))
    assert doc["behaviour"]["engines"] == ["mujoco", "pybullet"]
    assert res.exit_code == 0 and doc["failed"] == doc["behaviour"]["failures"] == [], res.output


def test_one_engine_missing_its_targets_is_worded_for_one_engine_and_its_json_lists_every_failure():
    # a servo of kp 30 N m/rad instead of 1000 lets the loaded joints sag and the velocity lag
    args = ["robots", "check", "--behaviour", "--backend", "mujoco", "--set", "backend.servo_kp=30"]
    res = CliRunner().invoke(app, [*args, "--format", "json"])
    doc = json.loads(res.stdout)
    failures = doc["behaviour"]["failures"]
    assert res.exit_code == 1 and doc["failed"] == failures and len(failures) >= 2
    assert any(f.startswith("hold_drift_rad on mujoco, one_leg: base tilt ") for f in failures), failures
    assert any(f.startswith("step_tracking_error on mujoco, standing: ") for f in failures), failures
    assert res.stderr == f"Error: mujoco misses its behaviour targets: {'; '.join(failures)}\n"
    assert "disagree" not in res.stderr


def test_a_joint_standing_at_a_limit_is_commanded_away_from_it(tmp_path):
    import shutil

    from lccfw.core.description import load_description

    folder = tmp_path / "h25"
    shutil.copytree(load_description("humanoid25").folder, folder, ignore=shutil.ignore_patterns("*.py"))
    toml = (folder / "robot.toml").read_text()
    (folder / "robot.toml").write_text(
        toml.replace("joints = { left_shoulder_roll = 0.3,", "joints = { neck_yaw = 1.5, left_shoulder_roll = 0.3,")
    )
    description = load_description(str(folder))
    assert description.standing_q()[description.joint_names.index("neck_yaw")] == description.joint("neck_yaw").upper
    assert response_commands(description)["neck_yaw"] == -RESPONSE_SPEED  # not into its upper limit
    res = CliRunner().invoke(
        app, ["robots", "check", "--robot", str(folder), "--behaviour", "--backend", "mujoco", "--format", "json"]
    )
    doc = json.loads(res.stdout)
    b = doc["behaviour"]
    assert b["joint_response_command_rad_s"]["neck_yaw"] == -RESPONSE_SPEED
    assert b["joint_response_rad"]["neck_yaw"]["mujoco"] == pytest.approx(-0.16, abs=0.005)
    assert res.exit_code == 0 and b["failures"] == doc["failed"] == [], res.output
