"""lccfw's speed against the engines' own, in one table (or one JSON object per line).

Every ratio is measured side by side in this process, the raw reference and lccfw alternating,
``--repeats`` times; the median of the per-pair ratios is reported (with the median times). The
raw reference of a ratio steps the same engine model with the same commands and nothing else: the
commands are the ones lccfw's own episode applied (recorded first), written straight into the
engine (MuJoCo: ``d.ctrl`` then ``mj_step(nstep)``; PyBullet: ``setJointMotorControlArray`` then
``stepSimulation`` per physics step), after the same ``reset``.

Benchmarks:
  episode          one task episode through ``run_episode`` (stage 2, W = I: the robot falls)
                   against the raw loop of its commands; ``loop`` says whether the backend's
                   compiled loop ran it (MuJoCo with numba installed) and then a second row
                   measures the plain Python loop (``loop=plain``) on the same episode
  floor            the least a Python loop of the task costs with Pinocchio called between the
                   engine's steps: the raw loop plus, per control step, only what the fall check
                   must read from the engine (``queries_ratio``: MuJoCo's kinematics and the
                   backend's contact query, PyBullet's observation: joint states, base pose and
                   contact points)
                   and ``CenterOfMassModel.com`` and the foot placements of that state (ratio), with
                   no controller, checks or bookkeeping, against the raw loop of the episode's
                   commands (its lccfw_s is the time of the loop with these reads)
  stand            the episode learning runs most: stage 1 of the first task joint, standing to
                   the end, with the protocol's default end at the fall (never reached), against
                   the raw loop of its commands
  fall_check       the same episode with the fall check against without it (share = 1 - raw/lccfw),
                   and the fall check alone on the episode's observations, added and judged as the
                   episode does it (direct_share of the episode)
  reset            one ``robot.reset`` of the standing start (lccfw_s; no raw reference)
  env_step         a Gymnasium env step (lccfw.gym) against the raw engine step of its command;
                   ``loop``: whether the backend's compiled command loop ran it (MuJoCo with numba)
  executor         evaluations per second of each executor and worker count (raw_s: serial's time
                   per episode; efficiency against serial, and vs_process for Ray against the pool)
  to_goal          evaluations and wall time of the protocol run to the goal configuration (serial)

    python benchmarks/suite.py [--backends mujoco pybullet] [--repeats 7] [--json] [--quick] [--plain]
        [--only episode fall_check stand ...] [--executors serial process ray] [--workers 1 2] [--episodes 24]
        [--iterations 40] [--max-evaluations 2000]

``--quick`` runs every benchmark at a tiny size (short episodes, few repeats): for checking that
the suite runs, not for numbers. ``--plain`` runs every episode through the plain Python loop
(``LCCFW_COMPILED=0``), as without numba. Timing is noisy on a shared machine: compare ratios, not times.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from lccfw.core.config_load import load_config
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment
from lccfw.task.episode import run_episode

BENCHMARKS = ("episode", "fall_check", "reset", "floor", "stand", "env_step", "executor", "to_goal")


def experiment(backend: str, duration: float, extra: list[str] | None = None, *, to_the_end: bool = True) -> Experiment:
    # to_the_end: every episode simulated to its end (no end at the fall), so that the raw loop
    # replays the same steps; False keeps the default protocol's end at the fall
    overrides = [f"task.duration={duration}", *(["task.end_on_fall=false"] if to_the_end else []), *(extra or [])]
    return Experiment(load_config(None, overrides, cli={"backend.name": backend}))


def coordination(exp: Experiment) -> tuple[EpisodeSpec, np.ndarray]:
    n = len(exp.task.joints)
    return EpisodeSpec(
        "stage2", exp.task.joints, fixed_base=False, pid_gains=(1.0, 0.0, 0.0) * n, coordination=True
    ), np.eye(n).ravel()


def side_by_side(raw: Callable[[], Any], lccfw: Callable[[], Any], repeats: int) -> tuple[float, float, float]:
    """Median raw time, median lccfw time and median of the per-pair ratios [s, s, -]."""
    raw(), lccfw()  # warm up
    raws, ours, ratios = [], [], []
    for k in range(repeats):
        pair = []
        for fn in (raw, lccfw) if k % 2 == 0 else (lccfw, raw):
            t = time.perf_counter()
            fn()
            pair.append((fn, time.perf_counter() - t))
        r = next(s for f, s in pair if f is raw)
        o = next(s for f, s in pair if f is lccfw)
        raws.append(r)
        ours.append(o)
        ratios.append(o / r)
    return statistics.median(raws), statistics.median(ours), statistics.median(ratios)


class RawLoop:
    """The engine stepping the robot's own model with a recorded command sequence, nothing else."""

    def __init__(
        self,
        robot: Any,
        start: Any,
        joints: tuple[str, ...],
        commands: np.ndarray,
        after_step: Callable[[], Any] | None = None,
    ) -> None:
        # after_step: called after every control step (the floor benchmark's per-sample reads)
        self.robot, self.start, self.joints, self.after_step = robot, start, joints, after_step
        idx = robot.joint_indices(joints)
        self.commands = np.clip(commands, -robot.velocity_limits[idx], robot.velocity_limits[idx])
        self.engine = robot.backend_name
        if self.engine not in ("mujoco", "pybullet"):
            raise SystemExit(f"no raw loop for backend '{self.engine}'")

    def __call__(self) -> np.ndarray:
        """The engine and the servo model of lccfw's backend (the reference integrated from the
        command, with its anti-windup), nothing else."""
        robot = self.robot
        robot.reset(self.start, velocity_joints=self.joints)
        if self.engine == "mujoco":
            import mujoco

            m, d, act, n = robot.model, robot.data, robot._vel_act, robot.substeps
            actadr, qadr, lead = robot._vel_actadr, robot._vel_qadr, robot._windup
            step, after = mujoco.mj_step, self.after_step
            if after is not None:
                after()  # the start's sample, as run_episode reads it after the reset
            for v in self.commands:
                d.act[actadr] = np.clip(d.act[actadr], d.qpos[qadr] - lead, d.qpos[qadr] + lead)
                d.ctrl[act] = v
                step(m, d, nstep=n)
                if after is not None:
                    after()
            return d.qpos[robot._w.qadr].copy()
        import pybullet

        # the engine's functions with the client id, not through BulletClient's attribute lookup
        cid, body, ids, forces, gains, ones = (
            robot._p._client,
            robot._body,
            robot._vel_ids,
            robot._vel_force,
            robot._gains,
            robot._ones,
        )
        ref, lo, hi, lead, dt = robot._ref.copy(), robot._ref_lo, robot._ref_hi, robot._lead, robot.physics_dt
        motors, states, step, n = (
            pybullet.setJointMotorControlArray,
            pybullet.getJointStates,
            pybullet.stepSimulation,
            robot.substeps,
        )
        after = self.after_step
        if after is not None:
            after()
        for v in self.commands:
            q = np.array([s[0] for s in states(body, ids, physicsClientId=cid)])
            ref = np.clip(ref, q - lead, q + lead)
            velocities = v.tolist()
            for _ in range(n):
                motors(
                    body,
                    ids,
                    pybullet.POSITION_CONTROL,
                    targetPositions=ref.tolist(),
                    targetVelocities=velocities,
                    forces=forces,
                    positionGains=gains,
                    velocityGains=ones,
                    physicsClientId=cid,
                )
                ref = np.clip(ref + v * dt, lo, hi)
                step(physicsClientId=cid)
            if after is not None:
                after()
        return np.array([s[0] for s in states(body, robot._idx.tolist(), physicsClientId=cid)])


def against_raw(
    ev: Evaluator, spec: EpisodeSpec, x: np.ndarray, repeats: int
) -> tuple[Any, bool, tuple[float, float, float]]:
    """The episode recorded once, whether the raw loop of its commands ends in its state
    (``same_physics``), and :func:`side_by_side` of that raw loop against the episode."""
    recorded = ev(spec, x, record=True)
    raw = RawLoop(ev.robot, ev._starts[spec.fixed_base], spec.joints, recorded.trajectory.command[:-1])
    same = bool(np.array_equal(raw(), recorded.trajectory.q[-1]))
    return recorded, same, side_by_side(raw, lambda: ev(spec, x), repeats)


def loop_in_use(ev: Evaluator, spec: EpisodeSpec, x: np.ndarray) -> str:
    """The loop of this episode: "compiled" where the backend runs it through its compiled loop, else "plain"."""
    exp = ev.experiment
    task = exp.task.subset(spec.joints)
    ev.robot.reset(ev._starts[spec.fixed_base], velocity_joints=task.joints)
    command = np.zeros((task.n_steps + 1, len(task.joints)))
    return (
        "plain"
        if ev.robot.block_loop(exp.build_controller(spec, x), task.targets, task.n_steps, command) is None
        else "compiled"
    )


@contextlib.contextmanager
def plain_loop() -> Iterator[None]:
    """Every episode through the plain Python loop inside the block (LCCFW_COMPILED=0)."""
    before = os.environ.get("LCCFW_COMPILED")
    os.environ["LCCFW_COMPILED"] = "0"
    try:
        yield
    finally:
        if before is None:
            del os.environ["LCCFW_COMPILED"]
        else:
            os.environ["LCCFW_COMPILED"] = before


def bench_episode(backend: str, args: argparse.Namespace) -> Iterator[dict]:
    exp = experiment(backend, args.duration)
    ev = Evaluator(exp)
    spec, x = coordination(exp)
    task = exp.task.subset(spec.joints)
    start = ev._starts[False]
    loop = loop_in_use(ev, spec, x)
    recorded, same, (r, o, ratio) = against_raw(ev, spec, x, args.repeats)
    yield dict(
        name="episode",
        backend=backend,
        raw_s=r,
        lccfw_s=o,
        ratio=ratio,
        steps=task.n_steps,
        fell=recorded.fell,
        same_physics=same,
        loop=loop,
    )
    if loop == "compiled":  # the same episode through the plain loop, for the comparison
        with plain_loop():
            plain, same, (r, o, ratio) = against_raw(ev, spec, x, args.repeats)
        yield dict(
            name="episode",
            backend=backend,
            raw_s=r,
            lccfw_s=o,
            ratio=ratio,
            steps=task.n_steps,
            fell=plain.fell,
            same_physics=same,
            loop="plain",
        )
    if "fall_check" in args.only:
        nofall = lambda: run_episode(ev.robot, task, exp.build_controller(spec, x), start)  # noqa: E731
        r, o, ratio = side_by_side(nofall, lambda: ev(spec, x), args.repeats)
        # and the fall check alone: the episode's own observations through a fresh EpisodeFallCheck,
        # added as the episode adds them (all at once from the compiled loop, else one by one) and
        # judged as it judges them (the margins of the samples not surely decided, and the last's)
        observations = list(_observations(recorded.trajectory))
        block = [
            np.array([getattr(o, name) for o in observations]) for name in ("base_position", "base_quat_xyzw", "q")
        ]
        contacts = [o.contacts for o in observations]
        norms = np.array([np.sqrt(o.base_quat_xyzw.dot(o.base_quat_xyzw)) for o in observations])  # the compiled loop's

        def fall_check() -> None:
            checker = ev.fall_checker
            if not hasattr(checker, "episode"):  # lccfw before the batched check: one call per sample
                for obs in observations:
                    checker(obs)
                return
            falls = checker.episode(len(observations))
            if loop == "compiled":
                falls.add_block(*block, contacts, norms)
            else:
                for obs in observations:
                    falls.add(obs)
            try:
                from lccfw.task.episode import _fill_margins, _judge_support
            except ImportError:  # lccfw before the judgement of margins that are needed only
                falls.margins()
                return
            margin, unsupported = np.full(falls.count, np.nan), np.zeros(falls.count, dtype=bool)
            _judge_support(falls, margin, unsupported)
            _fill_margins(falls, margin, np.array([falls.count - 1]))

        _, alone, _ = side_by_side(fall_check, fall_check, args.repeats)
        yield dict(
            name="fall_check",
            backend=backend,
            raw_s=r,
            lccfw_s=o,
            ratio=ratio,
            share=1.0 - 1.0 / ratio,
            fall_check_s=alone,
            direct_share=alone / o,
            loop=loop,
        )
    if "reset" in args.only:
        times = []
        for _ in range(max(3, args.repeats)):
            t = time.perf_counter()
            ev.robot.reset(start, velocity_joints=spec.joints)
            times.append(time.perf_counter() - t)
        yield dict(
            name="reset",
            backend=backend,
            raw_s=None,
            lccfw_s=statistics.median(times),
            ratio=None,
            resets_per_s=1.0 / statistics.median(times),
        )
    ev.close()


def sample_reads(robot: Any, com_model: Any, *, pinocchio: bool, log: list | None = None) -> Callable[[], None]:
    """The floor benchmark's work per control step: what the fall check must read from the engine
    for one sample (MuJoCo: the kinematics of the state reached, the joints, the base and the
    backend's own contact query; PyBullet: the backend's own observation) and, with ``pinocchio``,
    ``CenterOfMassModel.com`` of that state and the placements of the feet in contact; nothing
    else. With ``log``, each sample's (CoM, links in contact) is appended to it (to check the reads
    against the episode's own)."""
    import pinocchio as pin

    frames = {foot: com_model._feet[foot] for foot in com_model.description.feet}
    pmodel, pdata = com_model.model, com_model.data

    def fall_check_calls(position: np.ndarray, xyzw: np.ndarray, q: np.ndarray, down: frozenset[str]) -> None:
        com = com_model.com(position, xyzw, q)
        for foot in down & frames.keys():
            pin.updateFramePlacement(pmodel, pdata, frames[foot])
        if log is not None:
            log.append((com, down))

    if robot.backend_name == "mujoco":
        import mujoco

        from lccfw.backends._mujoco_constants import _QPOS_XYZW

        m, d, world = robot.model, robot.data, robot._w
        kinematics, contacts, qpos = mujoco.mj_kinematics, robot._contacts, world.qpos

        def reads() -> None:
            kinematics(m, d)  # mj_step leaves the kinematics of the state before its last step
            down = contacts()
            if pinocchio:
                fall_check_calls(qpos[0:3], qpos[_QPOS_XYZW], qpos[world.q_at], down)

        return reads
    observe = robot.observe  # joint states, base pose and contact points, as run_episode reads them

    def reads() -> None:
        obs = observe()
        if pinocchio:
            fall_check_calls(obs.base_position, obs.base_quat_xyzw, obs.q, obs.contacts)

    return reads


def bench_floor(backend: str, args: argparse.Namespace) -> Iterator[dict]:
    """The raw loop with only the fall check's reads per sample (``queries_ratio``) and with
    Pinocchio's CoM and foot placements too (``ratio``), against the plain raw loop, the three
    timed in turn (``pinocchio_ratio``: the median of each turn's (floor - reads) / raw): the
    least an episode with lccfw's fall check costs from Python when Pinocchio is called between
    the engine's steps, as ``run_episode`` calls it. ``same_reads``: the CoM and contacts read
    are the episode's own, sample by sample."""
    exp = experiment(backend, args.duration)
    ev = Evaluator(exp)
    spec, x = coordination(exp)
    recorded = ev(spec, x, record=True)
    tr = recorded.trajectory
    robot, start, commands = ev.robot, ev._starts[spec.fixed_base], tr.command[:-1]
    com_model = ev.fall_checker.com_model
    log: list = []
    checked = RawLoop(robot, start, spec.joints, commands, sample_reads(robot, com_model, pinocchio=True, log=log))
    same = bool(np.array_equal(checked(), tr.q[-1]))  # the reads change nothing
    episode_reads = [(tr.com[t], obs.contacts) for t, obs in enumerate(_observations(tr))]
    same_reads = len(log) == len(episode_reads) and all(
        np.array_equal(c, ec) and down == edown for (c, down), (ec, edown) in zip(log, episode_reads)
    )
    loops = {
        "raw": RawLoop(robot, start, spec.joints, commands),
        "queries": RawLoop(robot, start, spec.joints, commands, sample_reads(robot, com_model, pinocchio=False)),
        "floor": RawLoop(robot, start, spec.joints, commands, sample_reads(robot, com_model, pinocchio=True)),
    }
    for loop in loops.values():
        loop()  # warm up
    times: dict[str, list[float]] = {name: [] for name in loops}
    names = list(loops)
    for k in range(args.repeats):
        for name in names[k % 3 :] + names[: k % 3]:  # each loop first in turn
            t = time.perf_counter()
            loops[name]()
            times[name].append(time.perf_counter() - t)
    raw, queries, floor = (np.array(times[name]) for name in names)
    ev.close()
    yield dict(
        name="floor",
        backend=backend,
        raw_s=float(np.median(raw)),
        lccfw_s=float(np.median(floor)),
        ratio=float(np.median(floor / raw)),
        queries_ratio=float(np.median(queries / raw)),
        pinocchio_ratio=float(np.median((floor - queries) / raw)),
        steps=len(commands),
        same_physics=same,
        same_reads=bool(same_reads),
    )


def bench_stand(backend: str, args: argparse.Namespace) -> Iterator[dict]:
    exp = experiment(backend, args.duration, to_the_end=False)
    ev = Evaluator(exp)
    spec, x = EpisodeSpec("stage1", exp.task.joints[:1], fixed_base=False), np.array([1.0, 0.0, 0.0])
    loop = loop_in_use(ev, spec, x)
    recorded, same, (r, o, ratio) = against_raw(ev, spec, x, args.repeats)
    ev.close()
    yield dict(
        name="stand", backend=backend, raw_s=r, lccfw_s=o, ratio=ratio, fell=recorded.fell, same_physics=same, loop=loop
    )


def bench_env_step(backend: str, args: argparse.Namespace) -> Iterator[dict]:
    from lccfw.gym import OneLegEquilibriumEnv

    # every step simulated (no end at the fall): the raw loop replays every action
    env = OneLegEquilibriumEnv(
        backend=backend, overrides=[f"task.duration={args.duration}", "task.end_on_fall=false"], terminate_on_fall=False
    )
    n = env.task.n_steps
    lim = env.action_space.high
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, size=(n, lim.size)) * lim

    def ours() -> None:
        env.reset(seed=0)
        for a in actions:
            env.step(a)

    raw = RawLoop(env.robot, env._start, env.action_joints, actions)
    r, o, ratio = side_by_side(raw, ours, args.repeats)
    loop = "compiled" if env._loop is not None else "plain"  # the backend's command loop ran the last episode
    yield dict(name="env_step", backend=backend, raw_s=r / n, lccfw_s=o / n, ratio=ratio, steps=n, loop=loop)
    env.close()


def bench_executors(backend: str, args: argparse.Namespace) -> Iterator[dict]:
    """Evaluations per second: raw_s is serial's time per episode, lccfw_s the executor's."""
    from lccfw.core.records import Job
    from lccfw.learning.executors import make_executor

    exp = experiment(backend, args.duration)
    spec, w = coordination(exp)
    rng = np.random.default_rng(0)
    jobs = [Job(spec, w + rng.normal(0.0, 0.032, w.size)) for _ in range(args.episodes)]

    def rate(kind: str, workers: int | None) -> tuple[float, list[float]]:
        with make_executor(exp, kind=kind, workers=workers) as ex:
            ex.run(jobs[: max(2, workers or 1)])  # start and warm up every worker
            t = time.perf_counter()
            results = ex.run(jobs)
            return (time.perf_counter() - t) / len(jobs), [r.cost for r in results]

    serial, reference = rate("serial", None)
    yield dict(
        name="executor",
        backend=backend,
        raw_s=serial,
        lccfw_s=serial,
        ratio=1.0,
        executor="serial",
        workers=1,
        evaluations_per_s=1.0 / serial,
        efficiency=1.0,
        same_costs=True,
    )
    pool: dict[int, float] = {}
    for kind in args.executors:
        if kind == "serial":
            continue
        for workers in args.workers:
            per, costs = rate(kind, workers)
            row = dict(
                name="executor",
                backend=backend,
                raw_s=serial,
                lccfw_s=per,
                ratio=per / serial,
                executor=kind,
                workers=workers,
                evaluations_per_s=1.0 / per,
                efficiency=serial / per / workers,
                overhead_ms=(per * workers - serial) * 1e3,
                same_costs=costs == reference,
            )
            if kind == "process":
                pool[workers] = per
            elif workers in pool:
                row["vs_process"] = pool[workers] / per  # efficiency against the process pool
            yield row


def bench_to_goal(backend: str, args: argparse.Namespace) -> Iterator[dict]:
    """The protocol run to the goal (stage 1, then stage 2 until an evaluation reaches the goal
    configuration on one leg, as ``lccfw run`` does, or ``--max-evaluations``): evaluations used,
    the first goal-reaching one, success, wall time (serial, every episode to its end or its fall
    as in the default protocol)."""
    from lccfw.learning.runner import run_protocol

    exp = experiment(
        backend,
        args.duration,
        [
            f"protocol.stage1_iterations={args.iterations}",
            "protocol.stage2_iterations=1000000",
            f"protocol.max_evaluations={args.max_evaluations}",
            "protocol.stop_on_goal=true",
        ],
        to_the_end=False,
    )
    t = time.perf_counter()
    result = run_protocol(exp)
    wall = time.perf_counter() - t
    yield dict(
        name="to_goal",
        backend=backend,
        raw_s=None,
        lccfw_s=wall,
        ratio=None,
        evaluations=result.evaluations,
        first_goal_evaluation=result.first_goal_evaluation,
        success=bool(result.success),
        stage1_iterations=args.iterations,
        s_per_evaluation=wall / max(1, result.evaluations),
    )


def _observations(tr: Any) -> Iterator[Any]:
    from lccfw.sim.robot import Observation

    for t in range(len(tr.time)):
        contacts = frozenset(name for name, c in zip(tr.contact_links, tr.contacts[t]) if c)
        yield Observation(
            float(tr.time[t]), tr.q[t], np.zeros_like(tr.q[t]), tr.base_position[t], tr.base_quat_xyzw[t], contacts
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["mujoco", "pybullet"])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--duration", type=float, default=12.0, help="episode length [s]")
    parser.add_argument("--only", nargs="+", choices=BENCHMARKS, default=list(BENCHMARKS))
    parser.add_argument(
        "--executors", nargs="+", default=["serial", "process", "ray"], choices=["serial", "process", "ray"]
    )
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--episodes", type=int, default=24, help="episodes per executor measurement")
    parser.add_argument("--iterations", type=int, default=40, help="stage-1 iterations per joint of the to_goal run")
    parser.add_argument("--max-evaluations", type=int, default=2000, help="evaluation budget of the to_goal run")
    parser.add_argument("--json", action="store_true", help="one JSON object per line per benchmark")
    parser.add_argument("--quick", action="store_true", help="every benchmark at a tiny size (checks the suite runs)")
    parser.add_argument(
        "--plain", action="store_true", help="every episode through the plain Python loop (LCCFW_COMPILED=0)"
    )
    args = parser.parse_args(argv)
    # MuJoCo's compiled loop (where numba is installed) from the first episode, or never
    os.environ["LCCFW_COMPILED"] = "0" if args.plain else "1"
    if args.quick:
        args.repeats, args.duration, args.episodes, args.iterations, args.workers, args.max_evaluations = (
            1,
            0.32,
            2,
            1,
            [1],
            20,
        )
    if not args.json:
        print(
            f"{os.cpu_count()} CPUs, episodes of {args.duration} s, median of {args.repeats} side-by-side pairs",
            file=sys.stderr,
        )
    for backend in args.backends:
        parts = []
        if {"episode", "fall_check", "reset"} & set(args.only):
            parts.append(bench_episode)
        if "floor" in args.only:
            parts.append(bench_floor)
        if "stand" in args.only:
            parts.append(bench_stand)
        if "env_step" in args.only:
            parts.append(bench_env_step)
        if "executor" in args.only:
            parts.append(bench_executors)
        if "to_goal" in args.only:
            parts.append(bench_to_goal)
        for part in parts:
            for row in part(backend, args):
                emit(row, args.json)


def emit(row: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(row), flush=True)
        return
    ratio = f"{row['ratio']:.3f}" if row.get("ratio") is not None else "-"
    raw = f"{row['raw_s']:.3g}" if row.get("raw_s") is not None else "-"
    extra = ", ".join(
        f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
        for k, v in row.items()
        if k not in ("name", "backend", "raw_s", "lccfw_s", "ratio")
    )
    print(
        f"{row['name']:<10} {row['backend']:<9} raw_s {raw:>8}  lccfw_s {row['lccfw_s']:<8.3g}  ratio {ratio:>6}  {extra}",
        flush=True,
    )


if __name__ == "__main__":
    main()
