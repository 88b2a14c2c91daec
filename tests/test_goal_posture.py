"""The task's goal posture held rigid on the stance sole: can any controller hold it? (robots check)"""

import json
import shutil

import pytest
from helpers import ROOT
from typer.testing import CliRunner

from lccfw.analysis.goal_posture import balanced_task, goal_posture
from lccfw.cli import app
from lccfw.core.description import load_description

PAPER = (["back_roll", "left_hip_pitch", "left_knee_pitch"], [0.4, 1.5, 1.5])


def test_the_papers_posture_stands_on_humanoid25_with_the_documented_margin():
    found = goal_posture(load_description("humanoid25"), *PAPER, "left_foot")
    assert found.stance_foot == "right_foot"
    assert found.margin_m == pytest.approx(0.00296, abs=5e-5)  # docs/modelling.md: 2.95 mm
    # the margin is across the sole: the CoM sits near the sole's outer edge, 32 mm off its centre line
    assert found.lateral_m == pytest.approx(0.0320, abs=5e-4)
    assert balanced_task(load_description("humanoid25"), *PAPER, "left_foot", margin_m=0.001) is None


def test_a_back_roll_of_0_leaves_the_com_outside_and_the_legs_rolls_bring_it_over_the_sole():
    d = load_description("humanoid25")
    joints, setpoints = PAPER[0], [0.0, 1.5, 1.5]
    before = goal_posture(d, joints, setpoints, "left_foot")
    assert before.margin_m < 0
    new_joints, new_setpoints, note = balanced_task(d, joints, setpoints, "left_foot", margin_m=0.001)
    assert new_joints == [*joints, "right_hip_roll", "right_ankle_roll", "left_hip_roll", "left_ankle_roll"]
    a = new_setpoints[3]
    assert new_setpoints[:3] == setpoints and new_setpoints[3:] == [a, -a, a, -a] and a > 0
    after = goal_posture(d, new_joints, new_setpoints, "left_foot")
    assert abs(after.lateral_m) < 1e-3 and after.margin_m > before.margin_m + 0.02
    assert f"{-before.margin_m * 1000:.1f} mm outside the stance sole" in note


def test_robots_check_fails_on_a_goal_posture_that_cannot_stand_and_names_a_task_that_can(tmp_path):
    robot = tmp_path / "h25"
    shutil.copytree(ROOT / "robots" / "humanoid25", robot)
    res = CliRunner().invoke(
        app,
        [
            "robots",
            "check",
            "--robot",
            str(robot),
            "--backend",
            "mujoco",
            "--set",
            "task.setpoints=[0.0,1.5,1.5]",
            "--format",
            "json",
        ],
    )
    assert res.exit_code == 1, res.output
    doc = json.loads(res.stdout)
    lines = [p for p in doc["problems"] if "goal posture" in p]
    assert len(lines) == 1, doc["problems"]
    assert "outside the right_foot sole" in lines[0] and "no controller of the task joints can hold it" in lines[0]
    assert (
        "a task that can: task.joints = ['back_roll', 'left_hip_pitch', 'left_knee_pitch', 'right_hip_roll'" in lines[0]
    )
    # the paper's set points pass (no problem line at all)
    ok = CliRunner().invoke(app, ["robots", "check", "--robot", str(robot), "--backend", "mujoco"])
    assert ok.exit_code == 0 and "goal posture" not in ok.output, ok.output


def test_a_stance_foot_on_a_fixed_joint_finds_the_legs_rolls_through_it(tmp_path):
    """THORMANG3's and iCub's feet hang on force-sensor frames: the chain is walked through them."""
    robot = tmp_path / "h25"
    shutil.copytree(ROOT / "robots" / "humanoid25", robot)
    urdf = robot / "humanoid25.urdf"
    text = urdf.read_text().replace('<child link="right_foot"/>', '<child link="right_ft"/>', 1)
    sensor = (
        '<link name="right_ft"><inertial><mass value="1e-6"/>'
        '<inertia ixx="1e-12" iyy="1e-12" izz="1e-12" ixy="0" ixz="0" iyz="0"/></inertial></link>'
        '<joint name="right_ft_fixed" type="fixed"><parent link="right_ft"/><child link="right_foot"/></joint>'
    )
    urdf.write_text(text.replace("</robot>", sensor + "</robot>"))
    d = load_description(robot)
    assert d.fixed_parents == {"right_foot": "right_ft"}
    joints, setpoints = PAPER[0], [0.0, 1.5, 1.5]
    here, there = (goal_posture(x, joints, setpoints, "left_foot") for x in (d, load_description("humanoid25")))
    assert here.stance_foot == "right_foot" and here.margin_m == pytest.approx(there.margin_m, abs=1e-6)
    found = balanced_task(d, joints, setpoints, "left_foot", margin_m=0.001)
    assert found is not None and found[0][3:5] == ["right_hip_roll", "right_ankle_roll"]
