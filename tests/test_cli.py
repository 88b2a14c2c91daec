import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

SHORT = ["--iterations", "1", "--set", "task.duration=0.64", "--quiet"]


def lccfw(*args, cwd=None):
    env = dict(os.environ, LCCFW_DISABLE_PLUGIN_AUTOLOAD="1")
    env.pop("LCCFW_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "lccfw", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=300
    )


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run1"
    proc = lccfw("run", "--backend", "pybullet", "--learner", "wp", "--seed", "3", "--out", str(out), *SHORT)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_run_writes_the_complete_run_record(short_run):
    out, proc = short_run
    names = {p.name for p in out.iterdir()}
    assert {
        "config.toml",
        "history.csv",
        "result.json",
        "trajectory.npz",
        "cost_per_iteration.png",
        "stage1_joints.png",
        "back_before_after.png",
    } <= names
    assert not [n for n in names if n.endswith(".tmp")]
    result = json.loads((out / "result.json").read_text())
    for key in ("success", "baseline", "final", "W", "pid_gains", "evaluations", "seed", "wall_time_s", "versions"):
        assert key in result, key
    for key in ("fell", "time_on_ground_s"):
        assert key in result["baseline"] and key in result["final"]
    assert result["seed"] == 3
    assert np.array(result["W"]).shape == (3, 3)
    assert set(result["pid_gains"]) == {"back_roll", "left_hip_pitch", "left_knee_pitch"}
    assert {"pybullet", "pin", "numpy", "python"} <= set(result["versions"])
    rows = list(csv.DictReader((out / "history.csv").open()))
    # stage 1: 3 joints x (1 iteration x 2 candidates + 1 selected); stage 2: 2 + 1
    assert len(rows) == result["evaluations"] == 12
    assert list(rows[0]) == [
        "evaluation",
        "stage",
        "joint",
        "iteration",
        "role",
        "cost",
        "fell",
        "time_on_ground_s",
        "one_leg",
        "goal",
        "one_leg_time_s",
        "params",
        "diverged",
        "condition",
    ]
    assert {r["condition"] for r in rows} == {"nominal"}  # the paper's single condition
    assert result["conditions"] is None and result["aggregate"] is None
    assert (
        result["goal_reached"] is result["success"] is result["final"]["goal_reached"] is False
    )  # 1 iteration of 0.64 s episodes
    assert result["goal_tolerance_rad"] == 0.1 and result["first_goal_evaluation"] is None
    assert [r["stage"] for r in rows].count("stage2") == 3
    traj = np.load(out / "trajectory.npz")
    assert traj["baseline/theta"].shape == (21, 3) and traj["final/com"].shape == (21, 3)
    assert "final/contacts" in traj and "baseline/on_ground" in traj
    assert traj["final/q"].shape == (21, 25) and traj["final/base_quat_xyzw"].shape == (21, 4)
    assert (out / "cost_per_iteration.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_prints_a_summary_of_gains_w_and_the_fall_comparison(short_run):
    _, proc = short_run
    for text in (
        "PID gains",
        "coordination W",
        "W = I",
        "learned",
        "fell",
        "time on ground [s]",
        "final error back_roll [rad]",
    ):
        assert text in proc.stdout, text


def test_the_resolved_config_repeats_the_run_bit_for_bit(short_run, tmp_path):
    out, _ = short_run
    again = tmp_path / "again"
    proc = lccfw("run", "--config", str(out / "config.toml"), "--out", str(again), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (again / "history.csv").read_text() == (out / "history.csv").read_text()


def _assert_clean_error(proc, message):
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert lines == [message], proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["--backend", "mujoko"],
            "Error: 'mujoko' is not a registered backend (registered: mujoco, pybullet). Did you mean 'mujoco'?",
        ),
        (["--learner", "wpp"], "Error: 'wpp' is not a registered learner (registered: fd, wp). Did you mean 'wp'?"),
        (
            ["--set", "task.duration=0"],
            "Error: invalid configuration: task.duration input should be greater than 0, got 0 (from --set task.duration=0)",
        ),
        (
            ["--set", "learner.sigma=-0.1"],
            "Error: invalid configuration: learner.sigma input should be greater than 0, got -0.1",
        ),
        (
            ["--set", "protocol.iteratons=3"],
            "Error: invalid configuration: unknown config key 'protocol.iteratons' (from --set protocol.iteratons=3) "
            "(valid keys here: iterations, stage1_iterations, stage2_iterations, stage1, stage2, suspended_joints, suspension_height, select, "
            "max_evaluations, stage1_target_cost, stage2_target_cost, patience, stop_on_one_leg, stop_on_goal, conditions, aggregate). "
            "Did you mean 'iterations'?",
        ),
        (["--set", "task.joints=['back_roll', 'left_hip_pich']", "--set", "task.setpoints=[0.4, 1.5]"], None),
        (
            ["--controller", "mpl"],
            "Error: 'mpl' is not a registered controller (registered: linear, mlp, pid). Did you mean 'mlp'?",
        ),
        (
            ["--layer2", "lineal"],
            "Error: 'lineal' is not a registered controller (registered: linear, mlp, pid). Did you mean 'linear'?",
        ),
        (
            ["--layer1", "mlp"],
            "Error: controller.layer1 is 'mlp', a layer-2 (coordination) family, not a layer-1 (per-joint feedback) one "
            "(layer-1 families: pid; layer-2 families: linear, mlp)",
        ),
        (
            ["--controller", "mlp", "--layer2", "linear"],
            "Error: --controller mlp and --layer2 linear both choose layer 2; give one of them",
        ),
        (
            ["--controller", "mlp", "--set", "controller.layer2_options.width=0"],
            "Error: invalid configuration: controller.layer2_options.width input should be greater than or equal to 1, got 0",
        ),
        (
            ["--workers", "0"],
            "Error: invalid execution options: --workers input should be greater than or equal to 1, got 0",
        ),
        (
            ["--executor", "threads"],
            "Error: invalid execution options: --executor input should be 'serial', 'process' or 'ray', got 'threads'",
        ),
        (
            ["--executor", "serial", "--workers", "2"],
            "Error: invalid execution options: the serial executor runs 1 worker, but workers is 2; use the process or ray executor",
        ),
        (
            ["--executor", "process", "--ray-address", "auto"],
            "Error: invalid execution options: a Ray address ('auto') needs the ray executor, not 'process'",
        ),
        (
            ["--set", "protocol.patience=0"],
            "Error: invalid configuration: protocol.patience input should be greater than or equal to 1, got 0 (from --set protocol.patience=0)",
        ),
        (
            ["--learner", "fd", "--set", "learner.step=[0.1, -1]"],
            "Error: invalid configuration: learner.step must be finite and > 0 (one value, or one per parameter), got [0.1, -1.0]",
        ),
    ],
)
def test_bad_input_exits_non_zero_with_one_line_and_leaves_no_run_directory(tmp_path, args, message):
    out = tmp_path / "never"
    proc = lccfw("run", "--out", str(out), *args)
    if message is None:
        assert proc.returncode != 0 and "Traceback" not in proc.stderr
        assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
        assert (
            "'left_hip_pich' is not a joint of robot 'humanoid25'" in proc.stderr
            and "Did you mean 'left_hip_pitch'" in proc.stderr
        )
    else:
        _assert_clean_error(proc, message)
    assert not out.exists()


def test_run_refuses_to_overwrite_an_earlier_run(short_run):
    out, _ = short_run
    before = (out / "result.json").read_text()
    proc = lccfw("run", "--out", str(out), *SHORT)
    _assert_clean_error(proc, f"Error: --out '{out}' is a finished run; choose a new directory or remove it first")
    assert (out / "result.json").read_text() == before


def test_plugins_lists_every_name_with_kind_and_package():
    proc = lccfw("plugins")
    assert proc.returncode == 0, proc.stderr
    rows = [line.split() for line in proc.stdout.splitlines()]
    assert rows[0] == ["KIND", "NAME", "PACKAGE", "OBJECT"]
    assert ["backend", "mujoco", "lccfw"] == rows[1][:3] and ["backend", "pybullet", "lccfw"] == rows[2][:3]
    assert {(r[0], r[1]) for r in rows[1:]} == {
        ("backend", "mujoco"),
        ("backend", "pybullet"),
        ("controller", "linear"),
        ("controller", "mlp"),
        ("controller", "pid"),
        ("learner", "fd"),
        ("learner", "wp"),
    }


def test_mujoco_run_writes_the_same_run_record(short_run, tmp_path):
    out, _ = short_run
    mj = tmp_path / "mj"
    proc = lccfw("run", "--backend", "mujoco", "--seed", "3", "--out", str(mj), *SHORT)
    assert proc.returncode == 0, proc.stderr
    assert {p.name for p in mj.iterdir()} == {p.name for p in out.iterdir() if p.name != "evaluations"}
    a, b = json.loads((out / "result.json").read_text()), json.loads((mj / "result.json").read_text())
    assert set(a) == set(b) and b["backend"] == "mujoco" and "mujoco" in b["versions"]
    assert b["evaluations"] == a["evaluations"]
    assert '[backend]\nname = "mujoco"\nintegrator = "implicitfast"' in (mj / "config.toml").read_text()


def test_controller_option_puts_mlp_in_layer_2_and_the_run_records_its_parameters(tmp_path):
    out = tmp_path / "mlp"
    proc = lccfw("run", "--backend", "mujoco", "--controller", "mlp", "--seed", "1", "--out", str(out), *SHORT)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["controller"] == {"layer1": "pid", "layer2": "mlp"} and "W" not in result
    views = result["layer2_views"]
    assert [np.shape(views[k]) for k in ("W1", "b1", "W2", "b2")] == [(8, 3), (8,), (3, 8), (3,)]
    flat = np.concatenate([np.ravel(views[k]) for k in ("W1", "b1", "W2", "b2")])
    np.testing.assert_array_equal(flat, result["layer2_params"])
    assert result["layer1_params"]["back_roll"] == [result["pid_gains"]["back_roll"][k] for k in ("kp", "kd", "ki")]
    assert "Stage 2, mlp coordination: 59 parameters (W1 8x3, b1 8, W2 3x8, b2 3)" in proc.stdout
    assert "acts near u = 0 as the linear W = dv/du" in proc.stdout
    config = (out / "config.toml").read_text()
    assert 'layer2 = "mlp"' in config and "[controller.layer2_options]\nwidth = 8\ninput_scale = 1.0" in config
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert {len(r["params"].split()) for r in rows if r["stage"] == "stage2"} == {59}
    again = tmp_path / "again"
    assert lccfw("run", "--config", str(out / "config.toml"), "--out", str(again), "--quiet").returncode == 0
    assert (again / "history.csv").read_text() == (out / "history.csv").read_text()
    # evaluating it on its training backend reproduces its episodes (layer-1 and mlp parameters read back)
    assert lccfw("evaluate", str(out), "--backend", "mujoco", "--quiet").returncode == 0
    evaluation = json.loads((out / "evaluations" / "mujoco" / "result.json").read_text())
    assert evaluation["final"] == result["final"] and evaluation["layer2_views"] == views


def test_run_learns_with_finite_differences_end_to_end(tmp_path):
    out = tmp_path / "fd"
    proc = lccfw(
        "run",
        "--backend",
        "mujoco",
        "--learner",
        "fd",
        "--set",
        "learner.variant=central",
        "--set",
        "task.duration=0.32",
        "--iterations",
        "1",
        "--out",
        str(out),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["learner"] == "fd" and result["evaluations"] == 3 * (7 + 1) + (19 + 1)
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert [r["role"] for r in rows[:8]] == [
        "current",
        "plus0",
        "minus0",
        "plus1",
        "minus1",
        "plus2",
        "minus2",
        "selected",
    ]
    assert 'variant = "central"' in (out / "config.toml").read_text()
