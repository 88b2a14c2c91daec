"""The headline command over seeds: does ``lccfw run`` reach the held goal, and how fast?

For each backend and seed this runs exactly ``lccfw run --backend B --seed S --out OUT/B-sS --quiet``
(the defaults otherwise: stage 2 learns until the first evaluation that reaches the held goal,
within its budget), one run after the other, and prints a markdown table from each run's
result.json: the held goal, the first evaluation that reached it (counted from 1, stage 1
included), the stage-2 evaluations, wall time, how long past T the learned controller's stand
held and its support margin at T and over the hold, and the final joint errors. Then each learned
controller is evaluated, in memory, on every engine of ``--evaluate`` with ``task.duration`` =
``--long`` (30 s; then held 10 s more, as every evaluation is), as ``lccfw evaluate RUN --backend E
--set task.duration=30`` does: "goal" where it still ends in the held goal, else how it ends.

    python benchmarks/goal_seeds.py --out DIR [--backends pybullet mujoco] [--seeds 0 1 2 3 4]
        [--evaluate pybullet mujoco] [--long 30]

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
    parser.add_argument(
        "--evaluate", nargs="*", default=["pybullet", "mujoco"], help="engines to evaluate every learned controller on"
    )
    parser.add_argument("--long", type=float, default=30.0, help="task.duration of those evaluations [s]")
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
            stage2 = sum(
                1 for line in (run / "history.csv").read_text().splitlines()[1:] if line.split(",")[1] == "stage2"
            )
            first = doc["first_goal_evaluation"]
            final = doc["final"]
            errors = " / ".join(f"{v:+.3f}" for v in final["final_errors_rad"].values())
            long = [outcome(run, engine, args.long) for engine in args.evaluate]
            rows.append(
                f"| {backend} | {seed} | {'yes' if doc['goal_reached'] else 'no'} | {'-' if first is None else first + 1} | "
                f"{stage2} | {doc['stage2']['stop_reason']} | {doc['wall_time_s']:.0f} | {held(final)} | {margins(final)} | {errors} | "
                + " | ".join(long)
                + " |"
            )
            print(rows[-1], file=sys.stderr, flush=True)
    joints = ", ".join(doc["task_joints"])
    engines = "".join(f" {args.long:g} s on {engine} |" for engine in args.evaluate)
    print(
        f"| backend | seed | held goal | first held-goal evaluation | stage-2 evaluations | stage 2 stopped by | wall time [s] | "
        f"held past T [s] | margin at T / min over the hold [mm] | final errors [rad] ({joints}) |{engines}"
    )
    print("|" + " --- |" * (10 + len(args.evaluate)))
    print("\n".join(rows))


def held(final: dict) -> str:
    """How long past T the stand held, with what ended it; "-" where no hold was simulated."""
    hold = final.get("hold")
    if hold is None:
        return "-"
    return f"{hold['held_s']:.2f}" + ("" if hold["held"] else f" ({hold['ended_by']})")


def margins(final: dict) -> str:
    at_t = final.get("final_support_margin_m")
    hold = final.get("hold")
    first = "-" if at_t is None else f"{at_t * 1e3:.2f}"
    low = hold.get("min_margin_m") if hold else None
    return f"{first} / {'-' if low is None else f'{low * 1e3:.2f}'}"


def outcome(run: Path, engine: str, duration: float) -> str:
    """The learned controller of ``run`` on ``engine`` over ``duration`` s and the hold after it."""
    from lccfw.analysis.evaluate import evaluate_episodes

    _, _, final = evaluate_episodes(run, backend=engine, overrides=[f"task.duration={duration}"])
    if final.goal_reached:
        return "goal"
    if final.fell:
        return f"falls ({final.ended_at_fall_s:.1f} s)" if final.ended_at_fall_s is not None else "falls"
    if final.hold is not None:
        return f"held {final.hold.held_s:.1f} s ({final.hold.ended_by})"
    return "no goal at T" if not final.goal_at_end else "not at rest"


if __name__ == "__main__":
    main()
