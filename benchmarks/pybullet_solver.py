"""PyBullet's constraint solver and its iterations: how well the held joints hold, what it costs,
and whether learned one-leg stands survive.

For each iteration count (of ``--solver``: ``si``, the iterative solver, or ``dantzig``, the
default, for which the count is only its fallback's) this measures, on humanoid25 with every joint commanded 0 for
``--hold-s`` seconds (the load cases of ``lccfw robots check --behaviour``):

- ``one_leg_tilt_rad`` / ``one_leg_held_rad``: standing on the right foot in the goal posture, the
  largest tilt of the base from its start and the largest drift of a held joint;
- ``standing_tilt_rad``: the same tilt standing on both feet;
- ``cpu_s`` and ``ratio``: the CPU time of the one-leg hold, and its ratio to the first count given;
- with ``--runs``: each run's learned controller (its PIDs and W) evaluated on PyBullet at that
  count: goal reached, fell, cost (``goal`` counts the runs that reach the goal).

    python benchmarks/pybullet_solver.py [--solver si|dantzig] [--iterations 30 60 100 150 300] [--runs RUN_DIR ...] [--hold-s 12] [--json]

The robot README's solver tables were measured with it. Timings depend on the machine's load:
read the ratios.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from lccfw.analysis.behaviour import BASE_TILT, HELD_JOINTS, hold_and_track, load_cases
from lccfw.analysis.evaluate import layer1_params, load_run
from lccfw.backends.pybullet_ import PyBulletRobot
from lccfw.core.config_load import load_config
from lccfw.core.description import load_description
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment

TASK = ("back_roll", "left_hip_pitch", "left_knee_pitch")
SETPOINTS = (0.4, 1.5, 1.5)


def hold(iterations: int, hold_s: float, solver: str = "si") -> dict:
    description = load_description("humanoid25")
    cases = load_cases(description, TASK, SETPOINTS, TASK[1:], lifted_foot="left_foot")
    options = PyBulletRobot.Options(solver_iterations=iterations, solver=solver)
    with PyBulletRobot(description, physics_dt=0.004, control_dt=0.032, options=options) as robot:
        started = time.process_time()
        one_leg, _ = hold_and_track(robot, description, TASK, {"one_leg": cases["one_leg"]}, hold_s=hold_s, track=False)
        cpu = time.process_time() - started
        standing, _ = hold_and_track(
            robot, description, TASK, {"standing": cases["standing"]}, hold_s=hold_s, track=False
        )
    return {
        "one_leg_tilt_rad": one_leg["one_leg"][BASE_TILT],
        "one_leg_held_rad": one_leg["one_leg"][HELD_JOINTS],
        "standing_tilt_rad": standing["standing"][BASE_TILT],
        "cpu_s": cpu,
    }


def transfer(run: Path, iterations: int, solver: str = "si") -> dict:
    """The run's learned controller on PyBullet at ``iterations`` of ``solver`` (simulated to the end)."""
    source = load_run(run)
    config = load_config(
        run / "config.toml",
        [f"backend.solver={solver}", f"backend.solver_iterations={iterations}", "task.end_on_fall=false"],
        cli={"backend.name": "pybullet"},
    )
    experiment = Experiment(config)
    joints = experiment.task.joints
    pid = layer1_params(source, joints)
    evaluator = Evaluator(experiment)
    try:
        result = evaluator(
            EpisodeSpec("final", joints, False, tuple(pid.tolist()), True),
            np.asarray(source["layer2_params"], dtype=float),
        )
    finally:
        evaluator.close()
    return {"run": str(run), "goal": bool(result.goal_reached), "fell": bool(result.fell), "cost": float(result.cost)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", choices=["si", "dantzig"], default="si", help="the constraint solver (default: si)")
    parser.add_argument("--iterations", nargs="+", type=int, default=[30, 60, 100, 150, 300])
    parser.add_argument(
        "--runs", nargs="*", type=Path, default=[], help="run directories whose learned controller is evaluated"
    )
    parser.add_argument("--hold-s", type=float, default=12.0, help="seconds of zero command per hold")
    parser.add_argument("--json", action="store_true", help="one JSON object per iteration count")
    args = parser.parse_args()
    rows = []
    for iterations in args.iterations:
        row = {"solver": args.solver, "iterations": iterations, **hold(iterations, args.hold_s, args.solver)}
        row["ratio"] = row["cpu_s"] / rows[0]["cpu_s"] if rows else 1.0
        row["runs"] = [transfer(run, iterations, args.solver) for run in args.runs]
        row["goal"] = sum(r["goal"] for r in row["runs"])
        rows.append(row)
        if args.json:
            print(json.dumps(row), flush=True)
    if args.json:
        return
    print(
        "| solver | iterations | one leg: base tilt [mrad] | one leg: held joints [mrad] | standing: base tilt [mrad] | hold CPU [s] | ratio |"
        + (" goal |" if args.runs else "")
    )
    print("| --- | --- | --- | --- | --- | --- | --- |" + (" --- |" if args.runs else ""))
    for row in rows:
        goal = f" {row['goal']} of {len(row['runs'])} |" if args.runs else ""
        print(
            f"| {row['solver']} | {row['iterations']} | {row['one_leg_tilt_rad'] * 1000:.3f} | {row['one_leg_held_rad'] * 1000:.3f} | "
            f"{row['standing_tilt_rad'] * 1000:.3f} | {row['cpu_s']:.2f} | {row['ratio']:.2f} |{goal}"
        )


if __name__ == "__main__":
    main()
