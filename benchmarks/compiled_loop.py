"""Whether ``W u`` computed in compiled code can stay bit for bit numpy's ``W @ u``.

The measurement behind the choice of BLAS in lccfw's compiled MuJoCo loop
(:mod:`lccfw.backends._mujoco_compiled`, docs/speed.md): ``W u`` from numba-compiled code through
numpy's own OpenBLAS (``cblas_dgemv``, as the loop calls it) against numpy's ``W @ u`` on random
matrices: how many are equal bit for bit (``same_bits``), and how many a plain left-to-right sum of
the products (``naive_same``) and a left-to-right chain of fused multiply-adds (``fma_chain_same``,
exact rational arithmetic rounded once per step) reproduce. (Until 22 Dec 2026 this script also
held the prototypes of the compiled loop, ``engine_loop`` and ``episode``; the loop is lccfw's now,
and ``benchmarks/suite.py``'s episode rows measure it.)

It needs numba (``pip install 'lccfw[fast]'``).

    python benchmarks/compiled_loop.py [--cases 3000] [--json]
"""

from __future__ import annotations

import argparse
import json
from fractions import Fraction

import numpy as np


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=3000, help="random W, u pairs")
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    args = parser.parse_args(argv)
    try:
        import numba
    except ImportError:
        parser.exit(2, "compiled_loop.py needs numba: pip install 'lccfw[fast]'\n")
    from lccfw.backends._mujoco_kernel import _Unavailable

    try:
        row = gemv(numba, args.cases)
    except _Unavailable as exc:
        parser.exit(2, f"compiled_loop.py: {exc}\n")
    print(json.dumps(row) if args.json else ", ".join(f"{k}={v}" for k, v in row.items()), flush=True)


def gemv(numba, cases: int) -> dict:
    from lccfw.backends._mujoco_kernel import _numpy_dgemv

    f = _numpy_dgemv()  # what lccfw's compiled loop calls
    row_major, no_trans = 101, 111

    @numba.njit(cache=False)
    def product(w, u, y):
        f(
            row_major,
            no_trans,
            w.shape[0],
            w.shape[1],
            1.0,
            w.ctypes.data,
            w.shape[1],
            u.ctypes.data,
            1,
            0.0,
            y.ctypes.data,
            1,
        )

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
    return dict(
        name="gemv",
        backend=None,
        raw_s=None,
        lccfw_s=None,
        ratio=None,
        cases=cases,
        same_bits=same,
        naive_same=plain,
        fma_chain_same=fused,
    )


if __name__ == "__main__":
    main()
