"""What MuJoCo's control loop costs compiled, and whether its results can stay bit for bit.

A measurement for the design of issue 12's remaining targets (docs/speed.md, "The floor"), not a
part of lccfw.

It needs numba (``pip install numba``; not a dependency of lccfw). Three measurements:

  engine_loop   the engine's part of a control step compiled with numba, calling MuJoCo's C
                functions (``mj_step``, ``mj_kinematics``, ``mj_geomDistance``) through ctypes
                on the model and data lccfw's backend built: the servo reference's anti-windup,
                the command, the physics steps, the kinematics of the state reached and the
                floor-contact query of every geom near the floor, per control step. Against the
                suite's raw Python loop of the same commands (``benchmarks/suite.py``, which does
                no kinematics and no contact query); ``same_physics``: the final state is the
                raw loop's bit for bit, ``same_contacts``: every step's links in contact are those
                the backend's own query finds on the same states; ``first_call_s``: the first
                episode with numba's compilation.
  episode       a prototype of the whole stage-2 episode (PID + linear W, simulated to its end as
                the suite's ``episode`` benchmark does): one compiled call runs the control loop
                (the PID in floats in lccfw's order, ``W u`` through numpy's OpenBLAS, the
                command's clip, the engine's part as above, the divergence counters and
                ``check_state``'s tests) and records every sample's state; Python then runs lccfw's
                own fall check (``EpisodeFallCheck``: Pinocchio's CoM, the feet, the support
                margins) on the recorded samples. Against the raw loop; ``same_trajectory``: the
                angles, commands, CoM and support margins of ``run_episode``'s recorded episode bit
                for bit, for the suite's W = I and for random PID gains and W; ``first_call_s``:
                the first episode with numba's compilation. A prototype: it stops at a diverged
                step instead of wording the error, and knows neither blocks nor pushes.
  gemv          ``W u`` from compiled code through numpy's own OpenBLAS (``cblas_dgemv``)
                against numpy's ``W @ u`` on random matrices: how many of them are equal bit for
                bit (``same_bits``), and how many a plain left-to-right sum of the products
                (``naive_same``) and a left-to-right chain of fused multiply-adds
                (``fma_chain_same``, exact rational arithmetic rounded once per step) reproduce:
                a compiled loop must call the same BLAS to keep the learning results.

    python benchmarks/compiled_loop.py [--repeats 9] [--duration 12] [--cases 3000] [--controllers 3] [--run DIR ...] [--json]
"""

from __future__ import annotations

import argparse
import ctypes
import glob
import json
import os
import sys
import time
from fractions import Fraction

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from suite import RawLoop, coordination, experiment, side_by_side  # noqa: E402

from lccfw.protocol import Evaluator  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="side-by-side pairs of each compiled loop and the raw loop")
    parser.add_argument("--duration", type=float, default=12.0, help="episode length [s]")
    parser.add_argument("--cases", type=int, default=3000, help="random W, u pairs of the gemv check")
    parser.add_argument("--controllers", type=int, default=3, help="random PID gains and W the episode prototype is checked on, besides W = I")
    parser.add_argument("--run", nargs="*", default=[], metavar="DIR", help="run directories whose learned PID gains and W it is checked on too")
    parser.add_argument("--json", action="store_true", help="one JSON object per line per measurement")
    args = parser.parse_args(argv)
    try:
        import numba
    except ImportError:
        parser.exit(2, "compiled_loop.py needs numba, which lccfw does not depend on: pip install numba\n")
    emit = (lambda row: print(json.dumps(row), flush=True)) if args.json else (lambda row: print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True))
    kernels = _kernels(numba)
    emit(engine_loop(numba, kernels, args))
    emit(episode(numba, kernels, args))
    emit(gemv(numba, args.cases))


def _mujoco_library():
    import mujoco

    paths = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    if not paths:
        raise SystemExit(f"no libmujoco shared library next to {mujoco.__file__}")
    lib = ctypes.CDLL(paths[0])
    address = ctypes.c_size_t  # MjModel._address, MjData._address
    for name in ("mj_step", "mj_kinematics"):
        f = getattr(lib, name)
        f.argtypes, f.restype = [address, address], None
    distance = lib.mj_geomDistance
    distance.argtypes = [address, address, ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_size_t]
    distance.restype = ctypes.c_double
    return lib.mj_step, lib.mj_kinematics, distance


def _kernels(numba):
    """The compiled pieces both loops share: MuJoCo's C functions, the servo references'
    anti-windup with the command, and the floor-contact query as a bit mask of geoms."""
    mj_step, mj_kinematics, mj_geom_distance = _mujoco_library()

    @numba.njit(cache=False)
    def servo(qpos, act, ctrl, command, act_at, actadr, qadr, lead):
        for i in range(actadr.size):  # np.clip(act, q - lead, q + lead) of finite numbers
            q = qpos[qadr[i]]
            act[actadr[i]] = min(max(act[actadr[i]], q - lead[i]), q + lead[i])
            ctrl[act_at[i]] = command[i]

    @numba.njit(cache=False)
    def contact_bits(m, d, geom_z, near_z, floor, distmax, fromto):  # the backend's _contacts()
        bits = 0
        for g in range(geom_z.size):
            if g != floor and geom_z[g] < near_z[g] and mj_geom_distance(m, d, g, floor, distmax, fromto) < distmax:
                bits |= 1 << g
        return bits

    return mj_step, mj_kinematics, servo, contact_bits


def _links(bits: int, geom_link: list[str]) -> frozenset[str]:
    """The links of the geoms in a contact bit mask."""
    return frozenset(link for g, link in enumerate(geom_link) if bits >> g & 1)


def engine_loop(numba, kernels, args) -> dict:
    from lccfw.backends.mujoco_ import CONTACT_DISTANCE

    mj_step, mj_kinematics, servo, contact_bits = kernels

    @numba.njit(cache=False)
    def loop(m, d, qpos, act, ctrl, geom_z, near_z, floor, commands, act_at, actadr, qadr, lead, nstep, distmax, fromto, touching):
        for t in range(commands.shape[0]):
            servo(qpos, act, ctrl, commands[t], act_at, actadr, qadr, lead)
            for _ in range(nstep):
                mj_step(m, d)
            mj_kinematics(m, d)
            touching[t] = contact_bits(m, d, geom_z, near_z, floor, distmax, fromto)

    exp = experiment("mujoco", args.duration)
    ev = Evaluator(exp)
    spec, x = coordination(exp)
    recorded = ev(spec, x, record=True)
    robot, start = ev.robot, ev._starts[spec.fixed_base]
    if robot.model.ngeom > 63:
        raise SystemExit(f"the contact bit mask holds 63 geoms; {robot.model.ngeom} here")
    raw = RawLoop(robot, start, spec.joints, recorded.trajectory.command[:-1])
    commands = raw.commands
    touching = np.zeros(len(commands), dtype=np.int64)
    fromto = np.zeros(6)

    def compiled() -> np.ndarray:
        robot.reset(start, velocity_joints=spec.joints)
        m, d, w = robot.model, robot.data, robot._w
        loop(m._address, d._address, d.qpos, d.act, d.ctrl, w.geom_z, w.near_z, w.floor, commands,
             robot._vel_act.astype(np.int64), robot._vel_actadr.astype(np.int64), robot._vel_qadr.astype(np.int64),
             robot._windup, robot.substeps, CONTACT_DISTANCE, fromto.ctypes.data, touching)
        return d.qpos[w.qadr].copy()

    t = time.perf_counter()
    final = compiled()
    first_call_s = time.perf_counter() - t
    bits = touching.copy()
    same = bool(np.array_equal(final, raw()) and np.array_equal(final, recorded.trajectory.q[-1]))
    # the backend's own contact query on the same states, step by step (after the reset's sample)
    import mujoco

    theirs: list[frozenset[str]] = []
    RawLoop(robot, start, spec.joints, recorded.trajectory.command[:-1],
            lambda: (mujoco.mj_kinematics(robot.model, robot.data), theirs.append(robot._contacts())))()
    same_contacts = [_links(int(b), robot._w.geom_link) for b in bits] == theirs[1:]
    r, o, ratio = side_by_side(raw, compiled, args.repeats)
    ev.close()
    return dict(name="engine_loop", backend="mujoco", raw_s=r, lccfw_s=o, ratio=ratio, steps=len(commands),
                same_physics=same, same_contacts=bool(same_contacts), first_call_s=first_call_s, numba=numba.__version__)


def _numpy_dgemv():
    """numpy's own OpenBLAS ``cblas_dgemv`` (64-bit integers), or None."""
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "libscipy_openblas64_*.so"))
    if not libs:
        return None, None
    f = ctypes.CDLL(libs[0]).scipy_cblas_dgemv64_
    i64 = ctypes.c_int64
    f.argtypes = [ctypes.c_int, ctypes.c_int, i64, i64, ctypes.c_double, ctypes.c_size_t, i64, ctypes.c_size_t, i64, ctypes.c_double, ctypes.c_size_t, i64]
    f.restype = None
    return f, os.path.basename(libs[0])


def episode(numba, kernels, args) -> dict:
    from lccfw.backends.mujoco_ import _DIVERGENCE_SLICE, _QPOS_XYZW, CONTACT_DISTANCE
    from lccfw.episode import _fill_margins, _judge_support
    from lccfw.protocol import EpisodeSpec
    from lccfw.robot import DIVERGENCE_BOX_XY, DIVERGENCE_BOX_Z, Observation, divergence_speeds

    dgemv, _ = _numpy_dgemv()
    if dgemv is None:
        return dict(name="episode", backend="mujoco", raw_s=None, lccfw_s=None, ratio=None, skipped="numpy has no bundled scipy-openblas here")
    mj_step, mj_kinematics, servo, contact_bits = kernels
    lo_z, hi_z = DIVERGENCE_BOX_Z

    @numba.njit(cache=False)
    def loop(m, d, qpos, qvel, act, ctrl, warnings, geom_z, near_z, floor, targets, gains, w, limits, task_q, joint_v, act_at,
             actadr, lead, max_speed, nstep, distmax, fromto, prev, total, u, v, c, out_q, out_v, out_bits, out_cmd):
        n = targets.size
        steps = out_cmd.shape[0]
        for t in range(steps + 1):
            out_q[t] = qpos
            out_v[t] = qvel
            if t > 0:  # the contacts of the reset's state are the backend's own (read by reset())
                out_bits[t] = contact_bits(m, d, geom_z, near_z, floor, distmax, fromto)
            if t == steps:
                return -1
            # the PID layer: u = kp e + kd (e - prev) + ki sum, in this order per joint (PIDLayer)
            for i in range(n):
                x = targets[i] - qpos[task_q[i]]
                if t == 0:
                    prev[i] = x
                s = total[i] + x
                total[i] = s
                u[i] = gains[3 * i] * x + gains[3 * i + 1] * (x - prev[i]) + gains[3 * i + 2] * s
                prev[i] = x
            dgemv(101, 111, n, n, 1.0, w.ctypes.data, n, u.ctypes.data, 1, 0.0, v.ctypes.data, 1)  # W @ u
            for i in range(n):
                out_cmd[t, i] = v[i]
                c[i] = min(max(v[i], -limits[i]), limits[i])  # checked_command's clip
            servo(qpos, act, ctrl, c, act_at, actadr, task_q, lead)
            before = 0
            for k in range(warnings.size):
                before += warnings[k]
            for _ in range(nstep):
                mj_step(m, d)
            after = 0
            for k in range(warnings.size):
                after += warnings[k]
            finite = 0.0
            for k in range(qpos.size):
                finite += qpos[k]
            for k in range(qvel.size):
                finite += qvel[k]
            if after != before or not np.isfinite(finite):
                return t  # diverged in the step after sample t: Python words the error
            mj_kinematics(m, d)
            for i in range(joint_v.size):  # check_state: every joint's speed, the base's box
                if abs(qvel[joint_v[i]]) > max_speed[i]:
                    return t
            if not (abs(qpos[0]) <= DIVERGENCE_BOX_XY and abs(qpos[1]) <= DIVERGENCE_BOX_XY and lo_z <= qpos[2] <= hi_z):
                return t
        return -1

    exp = experiment("mujoco", args.duration)
    ev = Evaluator(exp)
    robot, start = ev.robot, ev._starts[False]
    if robot.model.ngeom > 63:
        raise SystemExit(f"the contact bit mask holds 63 geoms; {robot.model.ngeom} here")
    n_joints = len(exp.task.joints)
    rng = np.random.default_rng(1)
    cases = [coordination(exp)]  # the suite's W = I with a P controller, then random PIDs and W
    for _ in range(args.controllers):
        gains = tuple(float(g) for g in np.abs(rng.normal([1.0, 0.1, 0.01], [0.3, 0.1, 0.01], size=(n_joints, 3))).ravel())
        cases.append((EpisodeSpec("stage2", exp.task.joints, fixed_base=False, pid_gains=gains, coordination=True),
                      np.eye(n_joints).ravel() + rng.normal(0.0, 0.3, n_joints * n_joints)))
    from lccfw.api import load_run

    for run_dir in args.run:  # learned controllers, most of which stand on one leg to the end
        learned = load_run(run_dir).controller
        if learned.joints != tuple(exp.task.joints) or (learned.layer1, learned.layer2) != ("pid", "linear"):
            raise SystemExit(f"{run_dir}: not a pid + linear controller of the task joints {exp.task.joints}")
        gains = tuple(float(g) for j in learned.joints for g in learned.layer1_params[j])
        cases.append((EpisodeSpec("stage2", exp.task.joints, fixed_base=False, pid_gains=gains, coordination=True), learned.layer2_params))
    task = exp.task
    steps = task.n_steps
    max_speed = divergence_speeds(robot.description)

    def compiled(spec, x):
        """The episode's samples as run_episode records them: angles, commands, CoM, margins."""
        first = robot.reset(start, velocity_joints=spec.joints)
        m, d, world = robot.model, robot.data, robot._w
        idx = robot.joint_indices(spec.joints)
        nq, nv = d.qpos.size, d.qvel.size
        out_q, out_v = np.empty((steps + 1, nq)), np.empty((steps + 1, nv))
        out_bits, out_cmd = np.zeros(steps + 1, dtype=np.int64), np.zeros((steps, idx.size))
        k = idx.size
        status = loop(m._address, d._address, d.qpos, d.qvel, d.act, d.ctrl, world.warnings[_DIVERGENCE_SLICE], world.geom_z, world.near_z,
                      world.floor, np.asarray(task.subset(spec.joints).targets, dtype=float), np.asarray(spec.pid_gains, dtype=float),
                      np.ascontiguousarray(np.asarray(x, dtype=float).reshape(k, k)), robot.velocity_limits[idx], world.qadr[idx].astype(np.int64),
                      world.vadr.astype(np.int64), robot._vel_act.astype(np.int64), robot._vel_actadr.astype(np.int64), robot._windup,
                      max_speed, robot.substeps, CONTACT_DISTANCE, fromto.ctypes.data, np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k), np.zeros(k),
                      out_q, out_v, out_bits, out_cmd)
        if status >= 0:
            raise SystemExit(f"the prototype stops at a diverged or failed step ({status}); lccfw's own loop words it")
        # lccfw's own fall check on the recorded samples, in a tight loop
        falls = ev.fall_checker.episode(steps + 1)
        com = np.empty((steps + 1, 3))
        q_at, dq_at = world.q_at, world.dq_at
        for t in range(steps + 1):
            qp = out_q[t]
            contacts = first.contacts if t == 0 else _links(int(out_bits[t]), world.geom_link)
            obs = Observation(t * robot.control_dt, qp[q_at], out_v[t][dq_at], qp[0:3], qp[_QPOS_XYZW], contacts)
            com[t] = falls.add(obs)[0]
        margin = np.full(steps + 1, np.nan)
        unsupported = np.zeros(steps + 1, dtype=bool)
        _judge_support(falls, margin, unsupported)
        _fill_margins(falls, margin, np.arange(steps + 1))
        return out_q[:, world.qadr[idx]], out_cmd, com, margin

    fromto = np.zeros(6)
    same = True
    t0 = time.perf_counter()
    compiled(*cases[0])
    first_call_s = time.perf_counter() - t0
    fell = 0
    for spec, x in cases:
        result = ev(spec, x, record=True)
        recorded, fell = result.trajectory, fell + result.fell
        theta, cmd, com, margin = compiled(spec, x)
        same &= (np.array_equal(theta, recorded.theta) and np.array_equal(cmd, recorded.command[:-1])
                 and np.array_equal(com, recorded.com) and np.array_equal(margin, recorded.support_margin, equal_nan=True))
    spec, x = cases[0]
    recorded = ev(spec, x, record=True)
    raw = RawLoop(robot, start, spec.joints, recorded.trajectory.command[:-1])
    r, o, ratio = side_by_side(raw, lambda: compiled(spec, x), args.repeats)
    ev.close()
    return dict(name="episode", backend="mujoco", raw_s=r, lccfw_s=o, ratio=ratio, steps=steps, fell=recorded.fell,
                same_trajectory=bool(same), controllers=len(cases), controllers_fell=int(fell), first_call_s=first_call_s)


def gemv(numba, cases: int) -> dict:
    f, blas = _numpy_dgemv()
    if f is None:
        return dict(name="gemv", backend=None, raw_s=None, lccfw_s=None, ratio=None, skipped="numpy has no bundled scipy-openblas here")
    row_major, no_trans = 101, 111

    @numba.njit(cache=False)
    def product(w, u, y):
        f(row_major, no_trans, w.shape[0], w.shape[1], 1.0, w.ctypes.data, w.shape[1], u.ctypes.data, 1, 0.0, y.ctypes.data, 1)

    def naive(row: list[float], x: list[float]) -> float:
        total = row[0] * x[0]
        for a, b in zip(row[1:], x[1:]):
            total = total + a * b
        return total

    def fma_chain(row: list[float], x: list[float]) -> float:
        total = row[0] * x[0]
        for a, b in zip(row[1:], x[1:]):
            total = float(Fraction(a) * Fraction(b) + Fraction(total))  # fma(a, b, total), rounded once
        return total

    rng = np.random.default_rng(0)
    same = plain = fused = 0
    for k in range(cases):
        n = 3 if k % 2 else int(rng.integers(2, 9))
        w, u = rng.normal(size=(n, n)), rng.normal(size=n) * 10.0 ** rng.uniform(-3, 1, n)
        y = np.empty(n)
        product(w, u, y)
        expected = w @ u
        same += bool(np.array_equal(y, expected))
        rows, x = w.tolist(), u.tolist()
        plain += all(naive(r, x) == e for r, e in zip(rows, expected.tolist()))
        fused += all(fma_chain(r, x) == e for r, e in zip(rows, expected.tolist()))
    return dict(name="gemv", backend=None, raw_s=None, lccfw_s=None, ratio=None, cases=cases, same_bits=same,
                naive_same=plain, fma_chain_same=fused, blas=blas)


if __name__ == "__main__":
    main()
