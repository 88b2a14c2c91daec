import shutil

import numpy as np
import pytest
from helpers import tiny_robot

from lccfw.core.config_load import dump_config, load_config, parse_set
from lccfw.core.exceptions import InvalidConfig


def test_defaults_are_the_papers_task():
    cfg = load_config()
    assert cfg.task.joints == ["back_roll", "left_hip_pitch", "left_knee_pitch"]
    assert cfg.task.setpoints == [0.4, 1.5, 1.5]
    assert (cfg.task.duration, cfg.task.control_dt) == (12.0, 0.032)
    assert cfg.backend.name == "pybullet" and cfg.learner.name == "wp"


def test_set_values_are_parsed_as_toml_and_bare_strings_are_allowed():
    assert parse_set("task.duration=2") == (["task", "duration"], 2)
    assert parse_set("task.joints=['a', 'b']") == (["task", "joints"], ["a", "b"])
    assert parse_set("backend.name=mujoco") == (["backend", "name"], "mujoco")
    with pytest.raises(InvalidConfig, match="--set expects key=value"):
        parse_set("task.duration")


def test_precedence_is_cli_over_set_over_file_over_defaults(tmp_path):
    path = tmp_path / "exp.toml"
    path.write_text("seed = 3\n[task]\nduration = 5.0\ncontrol_dt = 0.032\n[protocol]\niterations = 7\n")
    cfg = load_config(path, ["task.duration=2", "seed=4"], cli={"seed": 9, "protocol.iterations": None})
    assert (cfg.seed, cfg.task.duration, cfg.protocol.iterations) == (9, 2.0, 7)


def test_unknown_key_is_an_error_with_its_dotted_path_and_a_suggestion():
    with pytest.raises(InvalidConfig) as err:
        load_config(None, ["task.durration=2"])
    assert str(err.value) == (
        "invalid configuration: unknown config key 'task.durration' (from --set task.durration=2) "
        "(valid keys here: joints, setpoints, duration, control_dt, physics_dt, error_weight, velocity_weight, "
        "fall_penalty_per_s, lifted_foot, goal_tolerance_rad, end_on_fall, hold_s, goal_margin_m, rest_joint_speed_rad_s, "
        "rest_com_speed_m_s, setpoint_ramp_s). Did you mean 'duration'?"
    )


def test_duration_must_be_positive_and_the_error_names_the_value(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[task]\nduration = -1.0\n")
    with pytest.raises(InvalidConfig) as err:
        load_config(path)
    assert (
        str(err.value) == f"invalid configuration: task.duration input should be greater than 0, got -1.0 (in {path})"
    )


def test_control_period_must_be_a_multiple_of_the_physics_step():
    with pytest.raises(
        InvalidConfig, match=r"task.control_dt \(0.032 s\) must be a whole multiple of task.physics_dt \(0.005 s\)"
    ):
        load_config(None, ["task.physics_dt=0.005"])


def test_missing_config_file_and_bad_toml_are_clear_errors(tmp_path):
    with pytest.raises(InvalidConfig, match="config file '.*nope.toml' does not exist"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[task\n")
    with pytest.raises(InvalidConfig, match="is not valid TOML"):
        load_config(bad)


def test_resolved_config_round_trips_through_toml(tmp_path):
    cfg = load_config(None, ["task.duration=2", "learner.sigma=0.05"])
    text = dump_config(cfg, {"learner": {"sigma": 0.05, "eta": 0.05, "delta_max": 0.02}})
    path = tmp_path / "config.toml"
    path.write_text(text)
    again = load_config(path)
    expected = load_config(
        None, ["task.duration=2", "learner.sigma=0.05", "learner.eta=0.05", "learner.delta_max=0.02"]
    )
    assert again.model_dump() == expected.model_dump()
    assert again.task.duration == 2.0
    assert again.learner.model_extra == {"sigma": 0.05, "eta": 0.05, "delta_max": 0.02}


def test_choosing_another_plugin_drops_the_files_options_for_the_one_it_named(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text(
        '[backend]\nname = "pybullet"\nsolver_iterations = 50\n'
        '[learner]\nname = "wp"\nsigma = 0.05\n'
        '[controller]\nlayer2 = "linear"\n[controller.layer1_options]\ninitial_gains = [0.4, 0.0, 0.0]\n'
    )
    same = load_config(path)
    assert same.backend.model_extra == {"solver_iterations": 50}
    other = load_config(path, ["backend.integrator=implicit"], cli={"backend.name": "mujoco"})
    assert other.backend.name == "mujoco"
    assert other.backend.model_extra == {"integrator": "implicit"}  # --set options are kept
    assert other.learner.model_extra == {"sigma": 0.05}  # the learner did not change
    assert other.controller.layer1_options == {"initial_gains": [0.4, 0.0, 0.0]}
    relayered = load_config(path, ["controller.layer1=other"])
    assert relayered.controller.layer1_options == {}


TINY_TASK = 'joints = ["hip"]\nsetpoints = [0.5]\nlifted_foot = "foot"\nsuspended_joints = []'


def test_a_robots_task_table_gives_the_task_defaults(tmp_path):
    robot = tiny_robot(tmp_path / "tiny", task=TINY_TASK)
    c = load_config(None, [f"robot='{robot}'"])
    assert (c.task.joints, c.task.setpoints, c.task.lifted_foot, c.protocol.suspended_joints) == (
        ["hip"],
        [0.5],
        "foot",
        [],
    )
    # what the user gives wins; joints and set points (and with them the suspended joints) go together
    c = load_config(None, [f"robot='{robot}'", "task.joints=['knee']", "task.setpoints=[0.2]", "task.lifted_foot=base"])
    assert (c.task.joints, c.task.setpoints, c.task.lifted_foot) == (["knee"], [0.2], "base")
    assert c.protocol.suspended_joints == ["left_hip_pitch", "left_knee_pitch"]  # the defaults, not the robot's
    # a robot without the table, and the default robot, keep the config defaults
    assert load_config(None, [f"robot='{tiny_robot(tmp_path / 'plain')}'"]).task.joints == load_config().task.joints


@pytest.mark.parametrize(
    "task, message",
    [
        (
            'joint = ["hip"]',
            "[task] has unknown key 'joint' (valid: joints, setpoints, lifted_foot, suspended_joints). Did you mean 'joints'?",
        ),
        (
            'joints = ["hips"]\nsetpoints = [0.5]',
            "task.joints has 'hips', which is not a joint of the robot. Did you mean 'hip'?",
        ),
        (
            'joints = ["hip"]\nsetpoints = [0.5, 1.0]',
            "task.setpoints must be a list of 1 finite numbers, got [0.5, 1.0]",
        ),
        ('lifted_foot = "hand"', "task.lifted_foot 'hand' is not a link of the robot"),
    ],
)
def test_a_bad_robot_task_table_is_one_error_naming_robot_toml(tmp_path, task, message):
    robot = tiny_robot(tmp_path / "tiny", task=task)
    with pytest.raises(InvalidConfig) as err:
        load_config(None, [f"robot='{robot}'"])
    assert str(err.value) == f"{robot / 'robot.toml'}: {message}"


def test_per_foot_soles_override_the_common_one(tmp_path):
    from lccfw.core.description import load_description
    from lccfw.sim.kinematics import CenterOfMassModel

    robot = tmp_path / "two"
    shutil.copytree(load_description("humanoid25").folder, robot, ignore=shutil.ignore_patterns("__pycache__"))
    toml = robot / "robot.toml"
    toml.write_text(
        toml.read_text().replace("[standing]", "[sole.left_foot]\nhalf_extents = [0.05, 0.03]\n\n[standing]", 1)
    )
    d = load_description(robot)
    np.testing.assert_array_equal(d.soles["left_foot"][1], [0.05, 0.03])
    np.testing.assert_array_equal(d.soles["right_foot"][1], [0.06, 0.035])
    np.testing.assert_array_equal(d.soles["left_foot"][0], d.soles["right_foot"][0])  # the common centre
    m = CenterOfMassModel(d)
    m.com(d.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), d.standing_q())
    left, right = m.sole_corners("left_foot"), m.sole_corners("right_foot")
    assert np.ptp(left[:, 0]) == pytest.approx(0.10) and np.ptp(right[:, 0]) == pytest.approx(0.12)
    toml.write_text(toml.read_text().replace("[sole.left_foot]", "[sole.left_fot]"))
    with pytest.raises(
        InvalidConfig,
        match=r"\[sole\] has unknown key 'left_fot' \(valid: center, half_extents, or a table per foot: left_foot, right_foot\)",
    ):
        load_description(robot)
