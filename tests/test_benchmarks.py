"""benchmarks/suite.py runs at its tiny size and prints what it promises (never a timing check)."""

import json
import subprocess
import sys
from pathlib import Path

SUITE = Path(__file__).resolve().parents[1] / "benchmarks" / "suite.py"


def test_the_benchmark_suite_runs_quick_and_prints_one_json_object_per_benchmark():
    proc = subprocess.run(
        [
            sys.executable,
            str(SUITE),
            "--quick",
            "--json",
            "--backends",
            "mujoco",
            "pybullet",
            "--executors",
            "serial",
            "process",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    for row in rows:
        assert {"name", "backend", "raw_s", "lccfw_s", "ratio"} <= set(row)
        assert row["lccfw_s"] > 0
    names = {(row["name"], row["backend"]) for row in rows}
    expected = {"episode", "fall_check", "reset", "floor", "stand", "env_step", "executor", "to_goal"}
    assert names == {(name, backend) for name in expected for backend in ("mujoco", "pybullet")}
    # the raw reference replays lccfw's own commands on the same model: it ends in the same state
    assert all(row["same_physics"] for row in rows if row["name"] in ("episode", "stand", "floor"))
    # the floor reads what the episode read: the same CoM and contacts at every sample
    assert all(row["same_reads"] and row["queries_ratio"] > 0 for row in rows if row["name"] == "floor")
    assert not any(row["fell"] for row in rows if row["name"] == "stand")
    assert {(row["executor"], row["workers"]) for row in rows if row["name"] == "executor"} == {
        ("serial", 1),
        ("process", 1),
    }
    assert all(row["same_costs"] for row in rows if row["name"] == "executor")
    assert all(row["evaluations"] > 0 for row in rows if row["name"] == "to_goal")
    # MuJoCo's episode through its compiled loop (numba is a test dependency), then through the
    # plain one; PyBullet has only the plain loop
    loops = [(row["backend"], row["loop"]) for row in rows if row["name"] == "episode"]
    assert loops == [("mujoco", "compiled"), ("mujoco", "plain"), ("pybullet", "plain")]


def test_the_benchmark_suite_table_has_a_line_per_benchmark():
    proc = subprocess.run(
        [sys.executable, str(SUITE), "--quick", "--backends", "mujoco", "--only", "episode", "reset"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [line.split()[0] for line in lines] == ["episode", "episode", "reset"]  # compiled, then plain
    assert (
        "ratio" in lines[0]
        and "same_physics=True" in lines[0]
        and "loop=compiled" in lines[0]
        and "loop=plain" in lines[1]
    )
    plain = subprocess.run(
        [sys.executable, str(SUITE), "--quick", "--plain", "--backends", "mujoco", "--only", "episode"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert plain.returncode == 0, plain.stderr
    assert [line.split()[0] for line in plain.stdout.splitlines()] == ["episode"] and "loop=plain" in plain.stdout


def test_the_pybullet_solver_benchmark_prints_the_hold_and_the_transfer_per_iteration_count(tmp_path):
    script = SUITE.parent / "pybullet_solver.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--iterations", "30", "150", "--hold-s", "1", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    rows = [json.loads(line) for line in proc.stdout.splitlines()]
    assert [row["iterations"] for row in rows] == [30, 150]
    for row in rows:
        assert {"one_leg_tilt_rad", "one_leg_held_rad", "standing_tilt_rad", "cpu_s", "ratio", "runs", "goal"} <= set(
            row
        )
    # on one leg the unconverged solver lets the base rock: the reason si needs 150 iterations
    assert rows[0]["one_leg_tilt_rad"] > 0.01 > rows[1]["one_leg_tilt_rad"]
    assert {row["solver"] for row in rows} == {"si"}
    # the default dantzig solver, exact where si converges slowly: a tenth of si's tilt at 150
    proc = subprocess.run(
        [sys.executable, str(script), "--solver", "dantzig", "--iterations", "150", "--hold-s", "1", "--json"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    (exact,) = [json.loads(line) for line in proc.stdout.splitlines()]
    assert exact["solver"] == "dantzig" and exact["one_leg_held_rad"] < 1e-6
    assert exact["one_leg_tilt_rad"] < 0.1 * rows[1]["one_leg_tilt_rad"], (exact, rows[1])


def test_margin_under_mass_reads_a_runs_final_posture_and_refuses_bad_options(tmp_path):
    from typer.testing import CliRunner

    from lccfw.cli import app

    run = tmp_path / "run"
    res = CliRunner().invoke(
        app,
        [
            "run",
            "--backend",
            "mujoco",
            "--iterations",
            "1",
            "--set",
            "task.duration=0.32",
            "--workers",
            "1",
            "--out",
            str(run),
            "--quiet",
        ],
    )
    assert res.exit_code == 0, res.output
    script = SUITE.parent / "margin_under_mass.py"
    proc = subprocess.run(
        [sys.executable, str(script), str(run), "--draws", "200", "--sweep", "back_roll=0.4"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    first, second = proc.stdout.splitlines()
    # 0.32 s from standing: both soles down, the CoM tens of millimetres inside, every draw too
    margin = float(first.split("CoM ")[1].split(" mm")[0])
    assert "inside left_foot+right_foot at T" in first and margin > 10 and "in 100% of 200 draws" in first
    assert second == "  --sweep skipped: at T the feet down are left_foot+right_foot, not the stance foot alone"
    for bad, message in (
        (["--sweep", "elbow=1"], "'elbow' is not a joint of humanoid25"),
        (["--mass", "1.5"], "--mass must be in [0, 1), got 1.5"),
    ):
        proc = subprocess.run(
            [sys.executable, str(script), str(run), *bad], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr


def test_the_goal_posture_benchmark_lifts_mujocos_robot_and_holds_the_posture_with_the_margin_the_docs_state():
    script = SUITE.parent / "goal_posture_hold.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--backend", "mujoco", "--hold", "1"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    lift, standing = proc.stdout.splitlines()
    # the robot README's row of today's MuJoCo: 1.61 mm of the posture's 2.95, and standing still
    assert lift.startswith("mujoco   dt 4 ms (defaults)") and "stands; margin at 12 s  1.61 mm" in lift
    assert standing.strip().startswith("standing: fastest joint after 1 s 0.0000 rad/s")
