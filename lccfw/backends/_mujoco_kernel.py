"""The compiled MuJoCo control loop's kernel: a numba function of one block of control steps (the
layers' W u and PID updates, MuJoCo's own step through its C functions, the contact queries),
built once per process, with the numpy BLAS calls it makes to stay bit for bit."""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np

from lccfw.backends._mujoco_constants import mujoco
from lccfw.sim._fall_compiled import numba_missing, numpy_openblas
from lccfw.sim.robot import DIVERGENCE_BOX_XY, DIVERGENCE_BOX_Z


class _Unavailable(Exception):
    pass


def _mujoco_functions():
    paths = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    if not paths:
        raise _Unavailable(f"no libmujoco shared library next to {mujoco.__file__}")
    lib = ctypes.CDLL(paths[0])
    address = ctypes.c_size_t  # MjModel._address, MjData._address
    for name in ("mj_step", "mj_kinematics"):
        f = getattr(lib, name)
        f.argtypes, f.restype = [address, address], None
    distance = lib.mj_geomDistance
    distance.argtypes = [address, address, ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_size_t]
    distance.restype = ctypes.c_double
    return lib.mj_step, lib.mj_kinematics, distance


def _numpy_openblas() -> ctypes.CDLL:
    """numpy's own OpenBLAS (:func:`lccfw.sim._fall_compiled.numpy_openblas`): what ``W @ u`` and
    ``a.dot(a)`` call, so the compiled loop calls it too to keep numpy's bits."""
    lib = numpy_openblas()
    if lib is None:
        raise _Unavailable(
            "numpy has no bundled scipy-openblas library here (the compiled loop must call numpy's own BLAS to stay bit for bit)"
        )
    return lib


def _numpy_dgemv():
    """numpy's ``cblas_dgemv``."""
    f = _numpy_openblas().scipy_cblas_dgemv64_
    i64 = ctypes.c_int64
    f.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        i64,
        i64,
        ctypes.c_double,
        ctypes.c_size_t,
        i64,
        ctypes.c_size_t,
        i64,
        ctypes.c_double,
        ctypes.c_size_t,
        i64,
    ]
    f.restype = None
    return f


def _numpy_ddot():
    """numpy's ``cblas_ddot``: what ``a.dot(a)`` calls for a contiguous float vector."""
    f = _numpy_openblas().scipy_cblas_ddot64_
    i64 = ctypes.c_int64
    f.argtypes = [i64, ctypes.c_size_t, i64, ctypes.c_size_t, i64]
    f.restype = ctypes.c_double
    return f


def _build():
    missing = numba_missing()
    if missing is not None:
        raise _Unavailable(missing)
    import numba

    if not hasattr(mujoco.MjModel, "_address") or not hasattr(mujoco.MjData, "_address"):
        raise _Unavailable(f"mujoco {mujoco.__version__} does not expose MjModel._address / MjData._address")
    mj_step, mj_kinematics, mj_geom_distance = _mujoco_functions()
    dgemv, ddot = _numpy_dgemv(), _numpy_ddot()

    lo_z, hi_z = DIVERGENCE_BOX_Z
    box_xy = DIVERGENCE_BOX_XY

    from numba.core import cgutils, types

    @numba.extending.intrinsic
    def pointer(typingctx, address):
        """An int64 address as a void pointer (for numba.carray)."""

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)

        return types.voidptr(types.int64), codegen

    # (one element of an address array each, not its index: numba would compile a copy per literal index)
    @numba.njit(cache=False)
    def floats(address, size):
        return numba.carray(pointer(address), size, np.float64)

    @numba.njit(cache=False)
    def indices(address, size):
        return numba.carray(pointer(address), size, np.int64)

    @numba.njit(cache=False)
    def table(address, rows, columns):
        return numba.carray(pointer(address), (rows, columns), np.float64)

    @numba.njit(cache=False)
    def block(
        m,
        d,
        qpos,
        qvel,
        act,
        ctrl,
        warnings,
        geom_z,
        near_z,
        floor,
        distmax,
        fromto,
        targets,
        gains,
        w,
        mix,
        limits,
        task_q,
        joint_v,
        act_at,
        actadr,
        lead,
        max_speed,
        free,
        nstep,
        pid,
        u,
        v,
        c,
        xyzw_at,
        quat,
        given,
        cfg,
        cfg_at,
        rows,
        rows_at,
        t0,
        t1,
        out_q,
        out_v,
        touching,
        norms,
        command,
    ):
        """Control steps t0 .. t1-1: the commands of samples t0 .. t1-1 (computed by the PID
        layer and W, or with ``given`` read from ``command``) and the samples t0+1 .. t1 (with the
        norm of the base's quaternion as the fall check's configuration() computes it: numpy's dot
        of the (x, y, z, w) vector). Where ``cfg`` is not empty, the last sample's Pinocchio
        configuration goes into it (``cfg_at``: the qpos address of each joint slot, -1 to keep
        it); where ``rows`` has columns, each sample's observation vector goes into its row
        (``rows_at``: addresses into qpos followed by qvel). Returns -1, or the step at which the
        plain loop raises (or might raise) an error."""
        n = v.size
        prev, total = pid[0], pid[1]
        for t in range(t0, t1):
            if given:
                for i in range(n):
                    v[i] = command[t, i]
            else:
                # the PID layer: u = kp e + kd (e - prev) + ki sum, in this order per joint (PIDLayer)
                for i in range(n):
                    x = targets[i] - qpos[task_q[i]]
                    if t == 0:
                        prev[i] = x  # no derivative kick at the first step
                    s = total[i] + x
                    total[i] = s
                    u[i] = gains[3 * i] * x + gains[3 * i + 1] * (x - prev[i]) + gains[3 * i + 2] * s
                    prev[i] = x
                if mix:
                    dgemv(101, 111, n, n, 1.0, w.ctypes.data, n, u.ctypes.data, 1, 0.0, v.ctypes.data, 1)  # W @ u
                else:
                    v[:] = u
            finite = 0.0
            for i in range(n):
                command[t, i] = v[i]
                finite += v[i]
                c[i] = min(max(v[i], -limits[i]), limits[i])  # checked_command's clip
            if not np.isfinite(finite):
                return t  # the plain loop words the non-finite command
            for i in range(n):  # the anti-windup of the servo references, then the command
                q = qpos[task_q[i]]
                act[actadr[i]] = min(max(act[actadr[i]], q - lead[i]), q + lead[i])
                ctrl[act_at[i]] = c[i]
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
                return t  # diverged: the plain loop words MuJoCo's warnings
            mj_kinematics(m, d)
            out_q[t + 1] = qpos
            out_v[t + 1] = qvel
            for g in range(geom_z.size):  # the backend's _contacts(): geoms near the floor, then their distance
                touching[t + 1, g] = (
                    geom_z[g] < near_z[g] and mj_geom_distance(m, d, g, floor, distmax, fromto) < distmax
                )  # near_z[floor] = -inf
            for i in range(joint_v.size):  # check_state: every joint's speed, the floating base's box
                if not abs(qvel[joint_v[i]]) <= max_speed[i]:
                    return t
            if free:
                if not (abs(qpos[0]) <= box_xy and abs(qpos[1]) <= box_xy and lo_z <= qpos[2] <= hi_z):
                    return t
                for k in range(4):
                    quat[k] = qpos[xyzw_at[k]]
                norms[t + 1] = np.sqrt(ddot(4, quat.ctypes.data, 1, quat.ctypes.data, 1))
            if rows.shape[1]:
                for k in range(rows_at.size):
                    at = rows_at[k]
                    rows[t + 1, k] = qpos[at] if at < qpos.size else qvel[at - qpos.size]
        if cfg.size and t1 > t0:  # CenterOfMassModel.configuration(): the position, quat / norm, joints
            for k in range(3):
                cfg[k] = qpos[k]
            for k in range(4):
                cfg[3 + k] = qpos[xyzw_at[k]] / norms[t1]
            for k in range(cfg_at.size):
                if cfg_at[k] >= 0:
                    cfg[7 + k] = qpos[cfg_at[k]]
        return -1

    @numba.njit(cache=False)
    def packed(address, size, step, ints, distmax, t0, t1):
        """``block`` with its arrays given by ``address`` (with each one's length or rows in
        ``size``, and its columns, or the step between the elements of a strided vector, in
        ``step``) in CompiledLoop.__init__'s order, its integers in ``ints``: numba unboxes four
        arrays per call instead of thirty-two, a few microseconds less per call (a step of the
        Gymnasium env; an episode's blocks call ``block`` itself, whose compilation is a second
        shorter)."""
        a, n, k = address, size, step
        m, d, floor, fromto, mix, free, nstep, given = (
            ints[0],
            ints[1],
            ints[2],
            ints[3],
            ints[4] != 0,
            ints[5] != 0,
            ints[6],
            ints[7] != 0,
        )
        qpos, qvel, act, ctrl = floats(a[0], n[0]), floats(a[1], n[1]), floats(a[2], n[2]), floats(a[3], n[3])
        warnings = numba.carray(pointer(a[4]), (n[4] - 1) * k[4] + 1 if n[4] else 0, np.int32)[:: k[4]]
        geom_z = numba.carray(pointer(a[5]), (n[5] - 1) * k[5] + 1 if n[5] else 0, np.float64)[:: k[5]]
        near_z, targets, gains, w = floats(a[6], n[6]), floats(a[7], n[7]), floats(a[8], n[8]), table(a[9], n[9], k[9])
        limits, task_q, joint_v, act_at = (
            floats(a[10], n[10]),
            indices(a[11], n[11]),
            indices(a[12], n[12]),
            indices(a[13], n[13]),
        )
        actadr, lead, max_speed, pid = (
            indices(a[14], n[14]),
            floats(a[15], n[15]),
            floats(a[16], n[16]),
            table(a[17], n[17], k[17]),
        )
        u, v, c, xyzw_at, quat = (
            floats(a[18], n[18]),
            floats(a[19], n[19]),
            floats(a[20], n[20]),
            indices(a[21], n[21]),
            floats(a[22], n[22]),
        )
        cfg, cfg_at, rows, rows_at = (
            floats(a[23], n[23]),
            indices(a[24], n[24]),
            table(a[25], n[25], k[25]),
            indices(a[26], n[26]),
        )
        out_q, out_v, norms, command = (
            table(a[27], n[27], k[27]),
            table(a[28], n[28], k[28]),
            floats(a[30], n[30]),
            table(a[31], n[31], k[31]),
        )
        touching = numba.carray(pointer(a[29]), (n[29], k[29]), np.bool_)
        return block(
            m,
            d,
            qpos,
            qvel,
            act,
            ctrl,
            warnings,
            geom_z,
            near_z,
            floor,
            distmax,
            fromto,
            targets,
            gains,
            w,
            mix,
            limits,
            task_q,
            joint_v,
            act_at,
            actadr,
            lead,
            max_speed,
            free,
            nstep,
            pid,
            u,
            v,
            c,
            xyzw_at,
            quat,
            given,
            cfg,
            cfg_at,
            rows,
            rows_at,
            t0,
            t1,
            out_q,
            out_v,
            touching,
            norms,
            command,
        )

    return block, packed
