"""The fall check's support margin of one sample compiled with numba (the ``fast`` extra).

:func:`margin` returns a function that computes, from the placements of the feet in contact, what
:class:`lccfw.sim.falls.FallChecker` computes in Python for one sample: each sole's corners as
:meth:`~lccfw.sim.kinematics.CenterOfMassModel.sole_corners` does (``corners @ R.T + t``: the product through
numpy's own OpenBLAS ``cblas_dgemm``, which is what numpy's ``@`` calls and whose fused
multiply-adds a plain sum would not reproduce), then :func:`lccfw.sim.support.support_margin` of the CoM's
projection: the rounding to 1e-12 m, the sorted distinct points, the monotone chain, the distance
inside (libm's ``hypot``, as numpy's) or outside. Every operation is the same IEEE operation in
the same order, so the margin is the same bit for bit (``tests/test_fast_harness.py`` compares
them on random and real states). Where :func:`~lccfw.sim.support.support_margin` hands a case to
:func:`~lccfw.sim.support.signed_distance_to_polygon` (fewer than three distinct points or hull vertices,
non-finite numbers) the compiled function returns NaN and the caller computes the margin in
Python.

It is compiled on its first call in a process (about a second here); like the compiled MuJoCo loop
it calls a C function by address, so numba cannot cache it on disk.
"""

from __future__ import annotations

import ctypes
import glob
import os
import threading
import warnings

import numpy as np

__all__ = ["buffers", "margin", "numba_missing", "numpy_openblas"]

_lock = threading.Lock()
_function = None
_reason: str | None = None


def numpy_openblas() -> ctypes.CDLL | None:
    """numpy's own OpenBLAS (the 64-bit-integer build numpy's wheels bundle), or None: what
    numpy's ``@`` and ``dot`` call, so compiled code calls it too to keep numpy's bits."""
    libs = sorted(
        glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "libscipy_openblas64_*.so"))
    )
    return ctypes.CDLL(libs[0]) if libs else None


def margin():
    """The compiled support margin ``f(com, feet, buffer, stack)`` (its arguments: see ``support``
    in :func:`_build` and :func:`buffers`; :meth:`lccfw.sim.falls.FallChecker.judge` calls it), or None
    where it cannot run (:func:`unavailable`)."""
    return _function if unavailable() is None else None


def buffers(soles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compiled margin's ``buffer`` and ``stack`` for a robot whose F feet have the sole
    corners ``soles`` (F, 4, 3) in their frames, and the view of ``buffer`` that takes the
    placements of the feet's frames (F, 4, 4)."""
    n_feet = len(soles)
    buffer = np.zeros(48 * n_feet)
    buffer[: 12 * n_feet] = np.asarray(soles, dtype=float).ravel()
    return (
        buffer,
        np.zeros((2, 4 * n_feet + 1), dtype=np.int64),
        buffer[12 * n_feet : 28 * n_feet].reshape(n_feet, 4, 4),
    )


def unavailable() -> str | None:
    """Why the compiled margin cannot run here (None: it can)."""
    global _function, _reason
    with _lock:
        if _function is None and _reason is None:
            try:
                _function = _build()
            except RuntimeError as exc:
                _reason = str(exc)
    return _reason


def give_up(exc: Exception) -> None:
    """No compiled margin in this process from now on (numba could not compile it), with one
    warning saying why."""
    global _function, _reason
    reason = f"numba could not compile it ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
    with _lock:
        _function, _reason = None, reason
    warnings.warn(f"lccfw computes support margins in Python: {reason}", RuntimeWarning, stacklevel=3)


def numba_missing() -> str | None:
    """Why no numba-compiled code can run here (numba not installed, or its JIT disabled), or
    None: lccfw's compiled parts (this module, the compiled MuJoCo loop) check this first."""
    try:
        import numba
    except ImportError:
        return "numba is not installed (pip install 'lccfw[fast]')"
    if numba.config.DISABLE_JIT:
        return "NUMBA_DISABLE_JIT is set (compiled code would run as Python, slower than the plain code)"
    return None


def _build():
    missing = numba_missing()
    if missing is not None:
        raise RuntimeError(missing)
    import numba

    blas = numpy_openblas()
    if blas is None:
        raise RuntimeError("numpy has no bundled scipy-openblas library here")
    dgemm = blas.scipy_cblas_dgemm64_
    i64, address = ctypes.c_int64, ctypes.c_size_t
    dgemm.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_int,
        i64,
        i64,
        i64,
        ctypes.c_double,
        address,
        i64,
        address,
        i64,
        ctypes.c_double,
        address,
        i64,
    ]
    dgemm.restype = None

    @numba.njit(cache=False)
    def chain(points, count, forward, out):
        """One half of convex_hull's monotone chain over the sorted points: the stack of point
        indices in ``out``; returns its height."""
        height = 0
        for s in range(count):
            i = s if forward else count - 1 - s
            bx, by = points[i, 0], points[i, 1]
            while height >= 2:
                ox, oy = points[out[height - 2], 0], points[out[height - 2], 1]
                ax, ay = points[out[height - 1], 0], points[out[height - 1], 1]
                if not (ax - ox) * (by - oy) - (ay - oy) * (bx - ox) <= 0:
                    break
                height -= 1
            out[height] = i
            height += 1
        return height

    @numba.njit(cache=False)
    def support(com, feet, buffer, stack):
        """``support_margin(com[:2], corners of the feet)`` (``feet``: their indices, in the fall
        check's order), or NaN where it hands the case to signed_distance_to_polygon. ``buffer``
        holds, for the F feet of the robot, the soles' corners in their frames (F, 4, 3), the
        placements of the feet's frames (F, 4, 4), and scratch (the corners in the world (4F, 3),
        the points (4F, 2)); ``stack`` (2, 4F + 1) is scratch too. (Two arrays instead of six: a
        call costs a few tenths of a microsecond less.)"""
        n_feet = buffer.size // 48
        soles = buffer[: 12 * n_feet].reshape(n_feet, 4, 3)
        placements = buffer[12 * n_feet : 28 * n_feet].reshape(n_feet, 4, 4)
        corners = buffer[28 * n_feet : 40 * n_feet].reshape(4 * n_feet, 3)
        points = buffer[40 * n_feet : 48 * n_feet].reshape(4 * n_feet, 2)
        px, py = com[0], com[1]
        k = 4 * feet.size
        for a in range(feet.size):
            j = feet[a]
            rows = corners[4 * a : 4 * a + 4]
            # soles[j] @ R.T with R the placement's rotation (row-major, leading dimension 4)
            dgemm(
                101,
                111,
                112,
                4,
                3,
                3,
                1.0,
                soles[j].ctypes.data,
                3,
                placements[j].ctypes.data,
                4,
                0.0,
                rows.ctypes.data,
                3,
            )
            for r in range(4):
                for c in range(3):
                    rows[r, c] = rows[r, c] + placements[j, c, 3]
        if not (np.isfinite(px) and np.isfinite(py)):
            return np.nan
        # np.round(., 12) (x * 1e12, rint, / 1e12), then the distinct points (the first of equal
        # ones, as a set keeps it) sorted as tuples
        count = 0
        for i in range(k):
            x = np.rint(corners[i, 0] * 1e12) / 1e12
            y = np.rint(corners[i, 1] * 1e12) / 1e12
            if not (np.isfinite(x) and np.isfinite(y)):
                return np.nan
            seen = False
            for e in range(count):
                if points[e, 0] == x and points[e, 1] == y:
                    seen = True
                    break
            if seen:
                continue
            at = count  # insertion into the sorted points
            while at > 0 and (x < points[at - 1, 0] or (x == points[at - 1, 0] and y < points[at - 1, 1])):
                points[at, 0], points[at, 1] = points[at - 1, 0], points[at - 1, 1]
                at -= 1
            points[at, 0], points[at, 1] = x, y
            count += 1
        if count < 3:
            return np.nan
        lower, upper = stack[0], stack[1]
        n_lower = chain(points, count, True, lower)
        n_upper = chain(points, count, False, upper)
        size = n_lower - 1 + n_upper - 1
        if size < 3:
            return np.nan
        for i in range(n_upper - 1):  # hull = lower[:-1] + upper[:-1]
            lower[n_lower - 1 + i] = upper[i]
        hull = lower
        best = 0.0
        for e in range(size):
            a, b = hull[e], hull[(e + 1) % size]
            ax, ay = points[a, 0], points[a, 1]
            dx, dy = points[b, 0] - ax, points[b, 1] - ay
            inside = (dx * (py - ay) - dy * (px - ax)) / np.hypot(dx, dy)
            if e == 0 or inside < best:  # min(): the first of the smallest
                best = inside
        if best >= 0:
            return best
        total = 0.0
        nearest = 0.0
        for e in range(size):
            a, b = hull[e], hull[(e + 1) % size]
            ax, ay = points[a, 0], points[a, 1]
            dx, dy = points[b, 0] - ax, points[b, 1] - ay
            apx, apy = px - ax, py - ay
            length = dx * dx + dy * dy
            if 1e-300 > length:  # max(length, 1e-300)
                length = 1e-300
            t = (apx * dx + apy * dy) / length
            if 0.0 > t:  # min(max(t, 0.0), 1.0)
                t = 0.0
            if 1.0 < t:
                t = 1.0
            gx, gy = apx - t * dx, apy - t * dy
            square = gx * gx + gy * gy
            total += square
            if e == 0 or square < nearest:
                nearest = square
        if not np.isfinite(total):
            return np.nan
        return -np.sqrt(nearest)

    return support
