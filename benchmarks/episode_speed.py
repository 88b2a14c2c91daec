"""How much the lccfw harness costs on top of the raw simulator, per episode.

Prints, for the one-leg task on each requested backend:
- raw: the physics steps of one episode alone (stepSimulation in a loop, motors set once),
- harness: a full ``run_episode`` (reset, observe, Pinocchio fall check, PID + W, apply, step),
- their ratio (harness / raw), the reset cost, and episodes per second.

    python benchmarks/episode_speed.py [--repeats 5] [--duration 12]

Run it on a quiet machine; times are the median of the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from lccfw.core.config_load import load_config
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="pybullet")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=12.0)
    args = parser.parse_args()

    # every episode simulated to its end (no end at the fall), like the raw loop it is compared with
    exp = Experiment(
        load_config(
            None, [f"task.duration={args.duration}", "task.end_on_fall=false"], cli={"backend.name": args.backend}
        )
    )
    ev = Evaluator(exp)
    robot = ev.robot
    task = exp.task
    n_steps = task.n_steps
    standing = exp.start_state(fixed_base=False)
    suspended = exp.start_state(fixed_base=True)
    pid = (1.0, 0.0, 0.0) * len(task.joints)
    coord = EpisodeSpec("stage2", task.joints, fixed_base=False, pid_gains=pid, coordination=True)
    hip = EpisodeSpec("stage1", ("left_hip_pitch",), fixed_base=True)
    w = np.eye(len(task.joints)).ravel()

    def raw(start):
        robot.reset(start, velocity_joints=task.joints)
        robot.apply(np.full(len(task.joints), 0.3))
        for _ in range(n_steps):
            robot.step()

    reset = median_time(lambda: robot.reset(standing, velocity_joints=task.joints), args.repeats)
    rows = []
    for label, start, spec, x in (
        ("standing, W = I (falls)", standing, coord, w),
        ("suspended, hip PID alone", suspended, hip, np.array([1.0, 0.0, 0.0])),
    ):
        t_raw = median_time(lambda start=start: raw(start), args.repeats)
        t_full = median_time(lambda spec=spec, x=x: ev(spec, x), args.repeats)
        rows.append((label, t_raw, t_full))
    ev.close()

    print(
        f"backend {args.backend}: episode {args.duration} s = {n_steps} control steps x {robot.substeps} physics steps"
    )
    print(f"reset: {reset * 1e3:.1f} ms")
    print(f"{'episode':<28} {'raw [s]':>8} {'harness [s]':>12} {'harness/raw':>12} {'episodes/s':>11}")
    for label, t_raw, t_full in rows:
        print(f"{label:<28} {t_raw:8.3f} {t_full:12.3f} {t_full / t_raw:12.2f} {1 / t_full:11.2f}")


if __name__ == "__main__":
    main()
