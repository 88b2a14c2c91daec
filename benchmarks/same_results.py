"""Does a change move any result? The same learning runs with the code of a git revision and with
this working tree, compared file by file.

    python benchmarks/same_results.py --against REV [--backends mujoco,pybullet] [--seeds 0] [--quick] [--resume]

For each backend and seed, ``lccfw run`` (its defaults; ``--quick``: 3 iterations per stage and
2 s episodes) runs once with the revision's ``lccfw`` package (a ``git worktree`` of REV, put first
on ``PYTHONPATH``) and once with this tree's. ``history.csv`` and ``trajectory.npz`` must be equal
byte for byte, ``result.json`` equal but for ``wall_time_s`` and ``versions`` (the time taken and
the library versions, which a run records and which change nothing it computes); keys that only
this tree's result.json has are new records, listed and not counted as differences. With
``--resume``, a third run is started with the revision's code, interrupted (SIGINT, as Ctrl-C) once
its checkpoint holds two finished learning stages, and resumed with this tree's code (``lccfw run
--resume``): a checkpoint written before the change must continue to the same files. Everything is written to a temporary directory, removed at
the end. Exit status 1 if any file differs.

A refactoring (issue 30's layering, for one) is checked with it: docs/layout.md.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: result.json's keys that record how the run went, not what it computed
VOLATILE = ("wall_time_s", "versions")
QUICK = ["--iterations", "3", "--set", "task.duration=2"]


def run(
    tree: Path, out: Path, backend: str, seed: int, quick: bool, *, interrupt: bool = False, resume: bool = False
) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, "-c", "import sys, lccfw.cli; sys.exit(lccfw.cli.main())", "run"]
    if resume:
        cmd += ["--resume", str(out), "-q"]
    else:
        cmd += ["--backend", backend, "--seed", str(seed), "--out", str(out), "-q", *(QUICK if quick else [])]
    where = subprocess.run(
        [sys.executable, "-c", "import lccfw; print(lccfw.__file__)"],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not where.startswith(str(tree)):
        sys.exit(f"the code of {tree} is not the one imported ({where}): is lccfw installed non-editable?")
    t0 = time.perf_counter()
    if interrupt:
        with open(out.parent / f"{out.name}.stderr", "w+") as err:
            # SIGINT as the default action in the run, so that Python turns it into KeyboardInterrupt: a
            # command started in the background (`... &` from a script) inherits it ignored
            child = subprocess.Popen(
                cmd,
                env=env,
                cwd=tree,
                stdout=subprocess.DEVNULL,
                stderr=err,
                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
            )
            while child.poll() is None and not (out / "checkpoint" / "stage-1.json").exists():
                time.sleep(0.05)
            if child.poll() is None:
                child.send_signal(signal.SIGINT)  # Ctrl-C: the run saves its state and stops
            if child.wait() != 130:  # 130: interrupted, its state saved
                err.seek(0)
                print(f"the run to interrupt ended with exit status {child.returncode}: {err.read()[-500:]!r}")
        return time.perf_counter() - t0
    proc = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    if proc.returncode not in (0, 1):  # 1: the run ended without the goal, which is a result too
        sys.exit(f"lccfw run failed in {tree} (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    return time.perf_counter() - t0


def compare(a: Path, b: Path) -> tuple[list[str], list[str]]:
    """The files of run ``b`` that differ from run ``a``'s (empty: the same results), and the keys
    that only ``b``'s result.json has (a new record, which changes none of the old ones)."""
    out = []
    for name in ("history.csv", "trajectory.npz"):
        if (a / name).read_bytes() != (b / name).read_bytes():
            out.append(name)
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (a, b))
    for r in (ra, rb):
        for key in VOLATILE:
            r.pop(key, None)
    new = sorted(set(rb) - set(ra))
    keys = sorted(k for k in set(ra) | set(rb) if k not in new and ra.get(k) != rb.get(k))
    if keys:
        out.append(f"result.json ({', '.join(keys)})")
    return out, new


def verdict(diff: list[str], new: list[str]) -> str:
    added = f" (new in result.json: {', '.join(new)})" if new else ""
    return ("same" if not diff else "DIFFERENT: " + ", ".join(diff)) + added


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--against", required=True, help="the git revision to compare with (e.g. a commit before the change)"
    )
    p.add_argument("--backends", default="mujoco,pybullet", help="comma-separated backends (default: mujoco,pybullet)")
    p.add_argument("--seeds", default="0", help="comma-separated seeds (default: 0)")
    p.add_argument("--quick", action="store_true", help="3 iterations per stage, 2 s episodes (seconds, not minutes)")
    p.add_argument(
        "--resume", action="store_true", help="also resume with this tree a run the revision's code was interrupted in"
    )
    args = p.parse_args()
    rev = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--verify", f"{args.against}^{{commit}}"], capture_output=True, text=True
    )
    if rev.returncode:
        p.error(f"--against {args.against!r} is not a commit of {ROOT}")
    commit = rev.stdout.strip()
    backends = [b for b in args.backends.split(",") if b]
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s]
    except ValueError:
        p.error(f"--seeds must be comma-separated integers, got {args.seeds!r}")
    differ = 0
    with tempfile.TemporaryDirectory(prefix="lccfw-same-") as tmp:
        old = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old), commit], check=True)
        try:
            print(f"{'backend':<10} {'seed':>4}  {'before [s]':>10} {'after [s]':>10}  result")
            for backend in backends:
                for seed in seeds:
                    a, b = Path(tmp) / f"{backend}-{seed}-before", Path(tmp) / f"{backend}-{seed}-after"
                    ta = run(old, a, backend, seed, args.quick)
                    tb = run(ROOT, b, backend, seed, args.quick)
                    diff, new = compare(a, b)
                    differ += bool(diff)
                    print(f"{backend:<10} {seed:>4}  {ta:>10.1f} {tb:>10.1f}  {verdict(diff, new)}")
                    if args.resume:
                        c = Path(tmp) / f"{backend}-{seed}-resumed"
                        ti = run(old, c, backend, seed, args.quick, interrupt=True)
                        if (c / "result.json").exists():
                            print(
                                f"{'':<10} {'':>4}  the run to interrupt had finished before its second stage was saved: nothing resumed"
                            )
                            continue
                        tc = run(ROOT, c, backend, seed, args.quick, resume=True)
                        diff, new = compare(a, c)
                        differ += bool(diff)
                        print(f"{'  resumed':<10} {seed:>4}  {ti:>10.1f} {tc:>10.1f}  {verdict(diff, new)}")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False)
    print(f"{commit[:10]} against this tree: {'the same results' if not differ else f'{differ} run(s) differ'}")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
