"""Stage 2 alone, for many iterations, from the PIDs a finished run learned.

How many coordination iterations does the one-leg stand need? A full ``lccfw run --iterations N``
also spends N iterations on every stage-1 joint; this measurement keeps the run's stage-1 PIDs
and runs only stage 2 (same learner, options, seed derivation and backend as the run unless
overridden), printing progress and, at the end, when the first evaluation that did not fall
happened and what the selected W does.

    python benchmarks/stage2_from_run.py RUN_DIR --iterations 400 [--seed 0] [--set key=value ...]
        [--json OUT.json] [--evaluate-on pybullet] [--workers 2]

``--evaluate-on BACKEND`` (repeatable) also runs the selected W, with the same PIDs, on another
engine: does what was learned on one engine hold on the other?
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from lccfw.analysis.evaluate import layer1_params, load_run
from lccfw.core.config_load import load_config
from lccfw.core.io import atomic_write_json
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import ProtocolRunner, StagePlan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--iterations", type=int, required=True)
    parser.add_argument("--seed", type=int, default=None, help="default: the run's seed")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--json", type=Path, default=None, help="write the history and summary here")
    parser.add_argument(
        "--evaluate-on", action="append", default=[], help="also evaluate the selected W on this backend"
    )
    parser.add_argument("--workers", type=int, default=1, help="episodes in parallel (process pool)")
    args = parser.parse_args()

    source = load_run(args.run_dir)
    cli = {"protocol.iterations": args.iterations, "seed": args.seed}
    exp = Experiment(load_config(args.run_dir / "config.toml", args.overrides, cli=cli))
    joints = exp.task.joints
    pid = tuple(layer1_params(source, joints).tolist())
    spec = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=pid, coordination=True)
    # the same seed child the protocol gives stage 2
    seed = np.random.SeedSequence(exp.config.seed).spawn(len(joints) + 1)[-1]
    started = time.perf_counter()
    with make_executor(exp, kind="process" if args.workers > 1 else "serial", workers=args.workers) as executor:
        runner = ProtocolRunner(
            exp,
            executor=executor,
            progress=lambda msg: print(f"[{time.perf_counter() - started:7.1f} s] {msg}", flush=True),
        )
        result = runner.learn_stage(StagePlan(spec, "stage 2", seed))
    history = runner.history
    first_standing = next((h.iteration for h in history if not h.fell), None)
    ep = result.episode
    elsewhere = {}
    for backend in args.evaluate_on:
        other = Experiment(
            load_config(args.run_dir / "config.toml", args.overrides, cli={**cli, "backend.name": backend})
        )
        ev = Evaluator(other)
        try:
            res = ev(EpisodeSpec("final", joints, False, pid, True), result.params)
        finally:
            ev.close()
        elsewhere[backend] = {
            "fell": res.fell,
            "time_on_ground_s": res.time_on_ground_s,
            "one_leg_time_s": res.one_leg_time_s,
            "one_leg_stand": res.one_leg_stand,
            "cost": res.cost,
        }
    summary = {
        "run": str(args.run_dir),
        "backend": exp.config.backend.name,
        "seed": exp.config.seed,
        "iterations": args.iterations,
        "evaluations": len(history),
        "wall_time_s": time.perf_counter() - started,
        "first_iteration_with_an_evaluation_that_did_not_fall": first_standing,
        "initial_cost": result.initial_cost,
        "selected_cost": ep.cost,
        "selected_W": result.params.reshape(len(joints), len(joints)).tolist(),
        "selected_fell": ep.fell,
        "selected_time_on_ground_s": ep.time_on_ground_s,
        "selected_one_leg_stand": ep.one_leg_stand,
        "selected_one_leg_time_s": ep.one_leg_time_s,
        "selected_on_other_backends": elsewhere,
        "selected_final_errors_rad": dict(zip(joints, ep.final_errors.tolist())),
    }
    print(json.dumps(summary, indent=2))
    if args.json is not None:
        atomic_write_json(args.json, {"summary": summary, "history": [asdict(h) for h in history]})


if __name__ == "__main__":
    main()
