"""What the engine's part of MuJoCo's control loop costs compiled, and whether W u can stay bit for bit.

A measurement for the design of issue 12's remaining targets (docs/speed.md, "The floor"), not a
part of lccfw.

It needs numba (``pip install numba``; not a dependency of lccfw). Two measurements:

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
  gemv          ``W u`` from compiled code through numpy's own OpenBLAS (``cblas_dgemv``)
                against numpy's ``W @ u`` on random matrices: how many of them are equal bit for
                bit (``same_bits``), and how many a plain left-to-right sum of the products
                (``naive_same``) and a left-to-right chain of fused multiply-adds
                (``fma_chain_same``, exact rational arithmetic rounded once per step) reproduce:
                a compiled loop must call the same BLAS to keep the learning results.

    python benchmarks/compiled_loop.py [--repeats 9] [--duration 12] [--cases 3000] [--json]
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="side-by-side pairs of the engine loop")
    parser.add_argument("--duration", type=float, default=12.0, help="episode length [s]")
    parser.add_argument("--cases", type=int, default=3000, help="random W, u pairs of the gemv check")
    parser.add_argument("--json", action="store_true", help="one JSON object per line per measurement")
    args = parser.parse_args(argv)
    try:
        import numba
    except ImportError:
        parser.exit(2, "compiled_loop.py needs numba, which lccfw does not depend on: pip install numba\n")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from suite import RawLoop, coordination, experiment, side_by_side

    from lccfw.protocol import Evaluator

    emit = (lambda row: print(json.dumps(row), flush=True)) if args.json else (lambda row: print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()), flush=True))
    emit(engine_loop(numba, args, RawLoop, coordination, experiment, side_by_side, Evaluator))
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


def engine_loop(numba, args, RawLoop, coordination, experiment, side_by_side, Evaluator) -> dict:
    from lccfw.backends.mujoco_ import CONTACT_DISTANCE

    mj_step, mj_kinematics, mj_geom_distance = _mujoco_library()

    @numba.njit(cache=False)
    def loop(m, d, qpos, act, ctrl, geom_z, near_z, floor, commands, act_at, actadr, qadr, lead, nstep, distmax, fromto, touching):
        for t in range(commands.shape[0]):
            for i in range(actadr.size):  # np.clip(act, q - lead, q + lead) of finite numbers
                q = qpos[qadr[i]]
                act[actadr[i]] = min(max(act[actadr[i]], q - lead[i]), q + lead[i])
                ctrl[act_at[i]] = commands[t, i]
            for _ in range(nstep):
                mj_step(m, d)
            mj_kinematics(m, d)
            bits = 0
            for g in range(geom_z.size):
                if g != floor and geom_z[g] < near_z[g] and mj_geom_distance(m, d, g, floor, distmax, fromto) < distmax:
                    bits |= 1 << g
            touching[t] = bits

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
    # the backend's own contact query on the same states, step by step
    import mujoco

    robot.reset(start, velocity_joints=spec.joints)
    m, d, w = robot.model, robot.data, robot._w
    names = {g: w.geom_link[g] for g in range(m.ngeom) if g != w.floor}
    same_contacts = True
    for t, v in enumerate(commands):
        d.act[robot._vel_actadr] = np.clip(d.act[robot._vel_actadr], d.qpos[robot._vel_qadr] - robot._windup, d.qpos[robot._vel_qadr] + robot._windup)
        d.ctrl[robot._vel_act] = v
        mujoco.mj_step(m, d, nstep=robot.substeps)
        mujoco.mj_kinematics(m, d)
        ours = frozenset(names[g] for g in names if bits[t] >> g & 1)
        same_contacts &= ours == robot._contacts()
    r, o, ratio = side_by_side(raw, compiled, args.repeats)
    ev.close()
    return dict(name="engine_loop", backend="mujoco", raw_s=r, lccfw_s=o, ratio=ratio, steps=len(commands),
                same_physics=same, same_contacts=bool(same_contacts), first_call_s=first_call_s, numba=numba.__version__)


def gemv(numba, cases: int) -> dict:
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "libscipy_openblas64_*.so"))
    if not libs:
        return dict(name="gemv", backend=None, raw_s=None, lccfw_s=None, ratio=None, skipped="numpy has no bundled scipy-openblas here")
    f = ctypes.CDLL(libs[0]).scipy_cblas_dgemv64_
    i64 = ctypes.c_int64
    f.argtypes = [ctypes.c_int, ctypes.c_int, i64, i64, ctypes.c_double, ctypes.c_size_t, i64, ctypes.c_size_t, i64, ctypes.c_double, ctypes.c_size_t, i64]
    f.restype = None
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
                naive_same=plain, fma_chain_same=fused, blas=os.path.basename(libs[0]))


if __name__ == "__main__":
    main()
