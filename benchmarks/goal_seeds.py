"""The headline command over seeds: does ``lccfw run`` reach the goal configuration, and how fast?

For each backend and seed this runs exactly ``lccfw run --backend B --seed S --out OUT/B-sS --quiet``
(the defaults otherwise: stage 2 learns until the first evaluation that reaches the goal, within its
budget), one run after the other, and prints a markdown table from each run's result.json: goal
reached, the first evaluation that reached it (counted from 1, stage 1 included), the stage-2
evaluations, wall time, and the final joint errors of the learned controller.

    python benchmarks/goal_seeds.py --out DIR [--backends pybullet mujoco] [--seeds 0 1 2 3 4]

A run directory that already holds a result.json is read, not run again (so an interrupted
measurement continues).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--backends", nargs="+", default=["pybullet", "mujoco"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--set", dest="overrides", action="append", default=[], help="extra --set for every run")
    args = parser.parse_args()
    rows = []
    for backend in args.backends:
        for seed in args.seeds:
            run = args.out / f"{backend}-s{seed}"
            if not (run / "result.json").exists():
                cmd = ["lccfw", "run", "--backend", backend, "--seed", str(seed), "--out", str(run), "--quiet"]
                for item in args.overrides:
                    cmd += ["--set", item]
                print("$ " + " ".join(cmd), file=sys.stderr, flush=True)
                subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            doc = json.loads((run / "result.json").read_text())
            stage2 = sum(1 for line in (run / "history.csv").read_text().splitlines()[1:] if line.split(",")[1] == "stage2")
            first = doc["first_goal_evaluation"]
            errors = " / ".join(f"{v:+.3f}" for v in doc["final"]["final_errors_rad"].values())
            rows.append(
                f"| {backend} | {seed} | {'yes' if doc['goal_reached'] else 'no'} | {'-' if first is None else first + 1} | "
                f"{stage2} | {doc['stage2']['stop_reason']} | {doc['wall_time_s']:.0f} | {errors} |"
            )
            print(rows[-1], file=sys.stderr, flush=True)
    joints = ", ".join(doc["task_joints"])
    print(f"| backend | seed | goal reached | first goal evaluation | stage-2 evaluations | stage 2 stopped by | wall time [s] | final errors [rad] ({joints}) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
