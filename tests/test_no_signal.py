"""Stage 2 without a signal (lccfw.learning.no_signal): the judgement on history rows, the goal
posture's static margin, and real runs that say so (or do not) on the console and in result.json."""

import json
import shutil

import numpy as np
import pytest
from helpers import ROOT
from typer.testing import CliRunner

from lccfw.cli import app
from lccfw.core.config_load import load_config
from lccfw.core.records import Evaluation
from lccfw.learning.experiment import Experiment
from lccfw.learning.no_signal import NO_SIGNAL_ITERATIONS, NO_SIGNAL_SPREAD, goal_static_margin, stage_signal

runner = CliRunner()
DT = 0.032


def rows(costs, *, fell=True, ground=None, per_iteration=2, duration=12.0):
    """Stage-2 history rows of these costs, ``per_iteration`` per learner iteration; each fell
    (or not) with ``ground`` seconds on the ground (default: a fall at 0.8 s)."""
    ground = [duration - 0.8] * len(costs) if ground is None else ground
    fell = [fell] * len(costs) if isinstance(fell, bool) else fell
    return [
        Evaluation(k, "stage2", "all", k // per_iteration, "current", c, f, g, False, (1.0,))
        for k, (c, f, g) in enumerate(zip(costs, fell, ground))
    ]


def judge(history, duration=12.0):
    return stage_signal(history, duration=duration, control_dt=DT)


def test_costs_that_hardly_differ_when_every_evaluation_falls_are_no_signal():
    costs = 1228.0 * (1 + np.linspace(0, 0.9 * NO_SIGNAL_SPREAD, 20))
    ground = list(np.linspace(11.2, 10.9, 20))  # falls spread over 0.3 s: not one moment
    signal = judge(rows(costs, ground=ground))
    assert signal.flat and signal.all_fell and not signal.same_moment
    assert signal.relative_spread == pytest.approx(0.9 * NO_SIGNAL_SPREAD)
    assert signal.iterations == NO_SIGNAL_ITERATIONS and signal.evaluations == 20
    assert signal.fell_from_s == pytest.approx(0.8) and signal.fell_to_s == pytest.approx(1.1)
    # the same costs a little more spread: a signal
    assert not judge(rows(1228.0 * (1 + np.linspace(0, 1.1 * NO_SIGNAL_SPREAD, 20)), ground=ground)).flat


def test_falls_at_one_moment_are_no_signal_however_the_costs_differ():
    costs = np.linspace(200.0, 260.0, 20)  # 30 %: the errors before the fall differ, the fall does not
    ground = [1.408] * 10 + [1.408 - DT] * 10  # within one control step
    signal = judge(rows(costs, ground=ground), duration=2.0)
    assert signal.flat and signal.same_moment and signal.relative_spread > 0.2
    ground[-1] -= DT  # two steps apart
    assert not judge(rows(costs, ground=ground), duration=2.0).flat


def test_one_evaluation_that_does_not_fall_is_a_signal():
    fell = [True] * 19 + [False]
    assert not judge(rows([1228.0] * 20, fell=fell, ground=[11.2] * 19 + [0.0])).flat


def test_only_the_first_iterations_are_judged_and_selected_rows_never():
    first = rows([1228.0] * 2 * NO_SIGNAL_ITERATIONS)  # the first 10 iterations fell alike
    later = [  # then costs that differ, without falls
        Evaluation(k, "stage2", "all", k // 2, "current", 600.0 + k, False, 0.0, False, (1.0,))
        for k in range(len(first), 40)
    ]
    history = first + later
    history.append(Evaluation(len(history), "stage2", "all", 20, "selected", 1.0, False, 0.0, False, (1.0,)))
    signal = judge(history)
    assert signal.flat and signal.evaluations == 2 * NO_SIGNAL_ITERATIONS  # the first 10 iterations fell alike
    # the stage's own spread, the selected row (cost 1) left out
    assert signal.stage_evaluations == 40 and signal.stage_relative_spread == pytest.approx((1228.0 - 620.0) / 620.0)
    assert judge([history[-1]]) is None  # no learning evaluation: nothing to judge


def test_the_goal_posture_of_humanoid25_holds_on_its_stance_foot_and_a_leaning_copy_does_not(tmp_path):
    # humanoid25's goal posture has its CoM 2.95 mm inside the stance sole (docs/modelling.md)
    assert goal_static_margin(Experiment(load_config(None))) == pytest.approx(0.00296, abs=5e-5)
    lean = leaning_humanoid25(tmp_path)
    assert goal_static_margin(Experiment(load_config(None, [f"robot={lean}"]))) < -0.02


def test_the_goal_posture_margin_is_the_one_robots_check_reports(tmp_path):
    from lccfw.analysis.goal_posture import goal_posture

    for config in (load_config(None), load_config(None, [f"robot={leaning_humanoid25(tmp_path)}"])):
        exp = Experiment(config)
        t = exp.task
        checked = goal_posture(exp.description, t.joints, t.setpoints, t.lifted_foot)
        assert goal_static_margin(exp) == pytest.approx(checked.margin_m, abs=1e-12)


def leaning_humanoid25(tmp_path):
    """humanoid25 standing with both ankles pitched 0.4 rad: it falls at once, whatever the task joints do."""
    lean = tmp_path / "lean"
    shutil.copytree(ROOT / "robots" / "humanoid25", lean)
    toml = lean / "robot.toml"
    text = toml.read_text()
    standing = "joints = { left_shoulder_roll = 0.3, right_shoulder_roll = -0.3 }"
    assert standing in text
    toml.write_text(
        text.replace(standing, standing[:-2] + ", left_ankle_pitch = 0.4, right_ankle_pitch = 0.4 }"),
    )
    return lean


SHORT = ["--set", "protocol.stage1=false", "--set", f"protocol.stage2_iterations={NO_SIGNAL_ITERATIONS}"]


def test_a_run_whose_every_evaluation_falls_at_once_says_so_and_what_to_try(tmp_path):
    lean = leaning_humanoid25(tmp_path)
    out = tmp_path / "run"
    args = ["run", "--backend", "mujoco", "--set", f"robot={lean}", "--set", "task.duration=2", *SHORT]
    res = runner.invoke(app, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    text = res.output
    # once after the first iterations (a progress line) and again in the summary
    assert (
        text.count("Warning: stage 2 gets no signal: every one of its first 20 evaluations (10 iterations) fell at")
        == 2
    )
    assert "--set task.setpoint_ramp_s=" in text
    assert text.count("wider perturbations: --set learner.sigma=0.15 (now 0.032)") == 2  # wp's default sigma
    assert f"lccfw robots check --robot {lean} --behaviour --backend mujoco" in text
    assert "the goal posture cannot be held" in text
    found = json.loads((out / "result.json").read_text())["stage2_signal"]
    assert found["flat"] and found["same_moment"] and found["all_fell"]
    assert found["threshold"] == NO_SIGNAL_SPREAD and found["evaluations"] == 20
    assert found["goal_static_margin_m"] < 0


def test_a_run_whose_evaluations_fall_at_different_moments_gets_no_warning(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", "--backend", "mujoco", "--set", "task.duration=3", *SHORT, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "no signal" not in res.output
    found = json.loads((out / "result.json").read_text())["stage2_signal"]
    assert not found["flat"] and found["relative_spread"] > NO_SIGNAL_SPREAD and not found["same_moment"]
    assert found["goal_static_margin_m"] == pytest.approx(0.00296, abs=5e-5)


def test_a_run_without_stage_2_records_no_signal_finding(tmp_path):
    out = tmp_path / "run"
    args = ["run", "--set", "protocol.stage2=false", "--set", "task.duration=0.32", "--iterations", "1", "-q"]
    res = runner.invoke(app, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert json.loads((out / "result.json").read_text())["stage2_signal"] is None


def test_wider_perturbations_are_advised_only_to_a_learner_with_a_smaller_sigma():
    from lccfw.learning.no_signal import advice

    common = dict(robot="r", joints=["a"], setpoints=[1.0], suspended=[], ramp_s=0.0, backend="mujoco")
    assert any("--set learner.sigma=0.15 (now 0.032)" in tip for tip in advice(**common, sigma=0.032))
    assert not any("learner.sigma" in tip for tip in advice(**common, sigma=0.15))
    assert not any("learner.sigma" in tip for tip in advice(**common))  # a learner without sigma (fd)
