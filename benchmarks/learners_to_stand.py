"""How many evaluations does each learner need to reach the one-leg stand, per backend and seed?

Each run is the whole protocol (stage 1 at ``--stage1-iterations`` per joint, then stage 2) with
``protocol.stop_on_one_leg``: stage 2 stops after the first iteration in which an evaluation ends
standing on one leg without having fallen (the task's success), or when it has used
``--max-evaluations``. Counted: every evaluation from the first of stage 1 to that first success.

Learners (presets; every option is documented in lccfw/learners/):
  wp           the paper's Table 1 (sigma 0.032, eta 0.05, one direction, J(w) every iteration)
  wp-mirrored  antithetic pairs, 4 directions per iteration, Table 1's sigma and eta
  ars          antithetic, 4 directions, step divided by the cost spread (ARS V1); eta 0.5, fixed
               beforehand so that eta * sigma = 0.016 is of the order of delta_max = 0.02
  fd           forward finite differences, defaults (h = sigma, eta = Table 1's eta * sigma^2)

    python benchmarks/learners_to_stand.py [--backends mujoco] [--learners wp ars] [--seeds 0 1]
        [--max-evaluations 2000] [--stage1-iterations 40] [--workers 2] [--out DIR]

Each finished run is written to DIR/<backend>-<learner>-seed<k>.json at once (and skipped when
the script is run again), so a long measurement can be stopped and continued; the table printed
at the end is made from every file in DIR.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from lccfw.core.config_load import load_config
from lccfw.core.io import atomic_write_json
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol

PRESETS: dict[str, list[str]] = {
    "wp": ["learner.name=wp"],
    "wp-mirrored": ["learner.name=wp", "learner.antithetic=true", "learner.directions=4"],
    "ars": [
        "learner.name=wp",
        "learner.antithetic=true",
        "learner.directions=4",
        "learner.scale_by_cost_std=true",
        "learner.eta=0.5",
    ],
    "fd": ["learner.name=fd"],
}


def measure(backend: str, learner: str, seed: int, args: argparse.Namespace, executor_cache: dict) -> dict:
    overrides = [
        f"backend.name={backend}",
        f"seed={seed}",
        f"protocol.stage1_iterations={args.stage1_iterations}",
        "protocol.stage2_iterations=1000000",
        f"protocol.max_evaluations={args.max_evaluations}",
        "protocol.stop_on_one_leg=true",
        *PRESETS[learner],
    ]
    experiment = Experiment(load_config(None, overrides))
    if backend not in executor_cache:  # the workers' simulators do not depend on learner or seed
        kind = "process" if args.workers > 1 else "serial"
        executor_cache[backend] = make_executor(experiment, kind=kind, workers=args.workers)
    started = time.perf_counter()
    result = run_protocol(experiment, executor=executor_cache[backend])
    first = next((e.evaluation for e in result.history if e.one_leg), None)
    stage1 = sum(1 for e in result.history if e.stage == "stage1")
    stage2 = sum(1 for e in result.history if e.stage == "stage2")
    return {
        "backend": backend,
        "learner": learner,
        "seed": seed,
        "overrides": overrides,
        "stage1_evaluations": stage1,
        "stage2_evaluations": stage2,
        "evaluations_to_first_one_leg_stand": None if first is None else first + 1,
        "stage2_stop_reason": result.stage2.stop_reason,
        "best_stage2_cost": min((e.cost for e in result.history if e.stage == "stage2"), default=None),
        "final_one_leg_stand": bool(result.final.one_leg_stand and not result.final.fell),
        "final_fell": result.final.fell,
        "final_one_leg_time_s": result.final.one_leg_time_s,
        "final_time_on_ground_s": result.final.time_on_ground_s,
        "wall_time_s": time.perf_counter() - started,
        "workers": args.workers,
    }


def table(out: Path) -> str:
    docs = sorted(
        (json.loads(p.read_text()) for p in out.glob("*.json")), key=lambda d: (d["backend"], d["learner"], d["seed"])
    )
    lines = [
        "| backend | learner | seed | evaluations to the first one-leg stand | stage-2 evaluations | best stage-2 J | selected W: on one leg [s] / on ground [s] | wall time [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d in docs:
        reached = d["evaluations_to_first_one_leg_stand"]
        reached = (
            str(reached) if reached is not None else f"not within {d['stage1_evaluations'] + d['stage2_evaluations']}"
        )
        lines.append(
            f"| {d['backend']} | {d['learner']} | {d['seed']} | {reached} | {d['stage2_evaluations']} | {d['best_stage2_cost']:.1f} | "
            f"{d['final_one_leg_time_s']:.2f} / {d['final_time_on_ground_s']:.2f} | {d['wall_time_s']:.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["mujoco"])
    parser.add_argument("--learners", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    parser.add_argument("--max-evaluations", type=int, default=2000, help="stage-2 budget per run")
    parser.add_argument("--stage1-iterations", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/learners_to_stand"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    executors: dict = {}
    try:
        for backend in args.backends:
            for learner in args.learners:
                for seed in args.seeds:
                    path = args.out / f"{backend}-{learner}-seed{seed}.json"
                    if path.exists():
                        continue
                    doc = measure(backend, learner, seed, args, executors)
                    atomic_write_json(path, doc)
                    print(
                        f"{backend} {learner} seed {seed}: {doc['evaluations_to_first_one_leg_stand']} ({doc['wall_time_s']:.0f} s)",
                        flush=True,
                    )
    finally:
        for ex in executors.values():
            ex.close()
    print(table(args.out))


if __name__ == "__main__":
    main()
