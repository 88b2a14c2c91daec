"""Episodes per second for each executor and worker count, and what a checkpoint costs.

For each backend, one batch of full task episodes (stage-2 coordination, W = I plus a small random
perturbation each, as a learner would ask) is evaluated by the serial executor and by the process
pool (and Ray, with --ray) with 1 and 2 workers. Workers are started and warmed up first, so the
numbers are the steady state of a long run. Printed: episodes/s, speed-up over serial, parallel
efficiency (speed-up / workers), and the ratio of a short protocol run's time with a checkpoint
after every iteration to the same run without.

    python benchmarks/parallel_speed.py [--backends pybullet mujoco] [--episodes 24] [--workers 1 2] [--ray]

Run it on a quiet machine: the efficiency of 2 workers can only be measured with 2 free cores.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from lccfw.core.config_load import load_config
from lccfw.core.records import EpisodeSpec, Job
from lccfw.learning.checkpoint import Checkpoint
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol


def batch(experiment: Experiment, n: int) -> list[Job]:
    joints = experiment.task.joints
    spec = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(0.5, 0.0, 0.0) * len(joints), coordination=True)
    rng = np.random.default_rng(0)
    return [Job(spec, np.eye(len(joints)).ravel() + rng.normal(0.0, 0.032, len(joints) ** 2)) for _ in range(n)]


def episodes_per_second(
    experiment: Experiment, kind: str, workers: int | None, jobs: list[Job]
) -> tuple[float, list[float]]:
    with make_executor(experiment, kind=kind, workers=workers) as ex:
        ex.run(jobs[: max(2, workers or 1)])  # start and warm up every worker
        t = time.perf_counter()
        results = ex.run(jobs)
        return len(jobs) / (time.perf_counter() - t), [r.cost for r in results]


def checkpoint_ratio(backend: str, duration: float) -> tuple[float, float]:
    overrides = [f"backend.name={backend}", f"task.duration={duration}", "protocol.iterations=5"]
    experiment = Experiment(load_config(None, overrides))
    run_protocol(experiment)  # warm caches
    t = time.perf_counter()
    run_protocol(experiment)
    plain = time.perf_counter() - t
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        run_protocol(experiment, checkpoint=Checkpoint(Path(tmp)))
        saved = time.perf_counter() - t
    return saved / plain, plain


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["pybullet", "mujoco"])
    parser.add_argument("--episodes", type=int, default=24, help="episodes per measurement")
    parser.add_argument("--duration", type=float, default=12.0, help="episode length [s]")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--ray", action="store_true", help="also measure the Ray executor (local)")
    args = parser.parse_args()

    print(f"{os.cpu_count()} CPUs; {args.episodes} episodes of {args.duration} s per measurement")
    print(f"{'backend':<9} {'executor':<8} {'workers':>7} {'episodes/s':>11} {'speed-up':>9} {'efficiency':>11}")
    for backend in args.backends:
        experiment = Experiment(load_config(None, [f"backend.name={backend}", f"task.duration={args.duration}"]))
        jobs = batch(experiment, args.episodes)
        serial, reference = episodes_per_second(experiment, "serial", None, jobs)
        print(f"{backend:<9} {'serial':<8} {1:>7} {serial:11.2f} {1.0:9.2f} {1.0:11.2f}")
        kinds = ["process"] + (["ray"] if args.ray else [])
        for kind in kinds:
            for workers in args.workers:
                rate, costs = episodes_per_second(experiment, kind, workers, jobs)
                if costs != reference:
                    raise SystemExit(f"{kind} with {workers} workers gave other costs than serial: not bit-identical")
                print(
                    f"{backend:<9} {kind:<8} {workers:>7} {rate:11.2f} {rate / serial:9.2f} {rate / serial / workers:11.2f}"
                )
    print()
    print(f"{'backend':<9} {'checkpoint every iteration / none':>34}   (protocol run, 5 iterations per stage)")
    for backend in args.backends:
        ratio, plain = checkpoint_ratio(backend, args.duration)
        print(f"{backend:<9} {ratio:34.3f}   ({plain:.1f} s without)")


if __name__ == "__main__":
    main()
