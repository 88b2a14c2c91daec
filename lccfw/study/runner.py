"""``lccfw study``: a study's cells run serially, in worker processes or on Ray, with progress,
and its summary written at the end.

Every cell runs alone in its task (one process, or one Ray task) with its episodes evaluated
serially, so that a study fills every core (or a cluster) without pools inside pools, and a cell's
files are those of ``lccfw run --workers 1`` with the cell's config. A cell holds its run
directory's lock (:mod:`lccfw.core.lock`) while it works: a second study process on the same DIR skips
cells that another one is running. Re-running a study skips finished cells, continues interrupted
ones from their checkpoint (as ``lccfw run --resume``) and starts the others afresh.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from lccfw.core.exceptions import InvalidConfig, did_you_mean
from lccfw.core.io import atomic_write_json
from lccfw.study.cell import CellOutcome, CellTask, cell_complete, config_mismatch, run_cell
from lccfw.study.spec import ERROR_FILE, RUNS_DIR, Study, _check_out, prepare_study_dir
from lccfw.study.summary import write_summary

__all__ = ["CellProgress", "StudyStatus", "StudyOutcome", "run_study"]


# -- running a study ----------------------------------------------------------------------------
class CellProgress(NamedTuple):
    """A running cell: its learning stage so far (None before its first iteration)."""

    stage: Any  # lccfw.learning.runner.StageProgress | None
    stop_on_goal: bool  # its stage 2 stops at the goal (its budget is then an upper bound)


class StudyStatus(NamedTuple):
    """The study so far, after every change (for live displays)."""

    total: int
    finished: int  # done now or before
    failed: int
    busy: int  # run by another process
    running: dict[str, CellProgress]  # cell name -> how far it is
    pending: int
    elapsed_s: float
    eta_s: float | None  # None until a cell has finished in this process


@dataclass
class StudyOutcome:
    out: Path
    outcomes: dict[str, CellOutcome] = field(default_factory=dict)
    interrupted: bool = False

    def count(self, *statuses: str) -> int:
        return sum(o.status in statuses for o in self.outcomes.values())

    @property
    def ok(self) -> bool:
        return not self.interrupted and self.count("failed", "busy", "interrupted") == 0


def run_study(
    study: Study,
    out: Path,
    *,
    executor: str = "serial",
    workers: int = 1,
    ray_address: str | None = None,
    progress: Callable[[str], None] = lambda msg: None,
    on_status: Callable[[StudyStatus], None] | None = None,
    check: bool = True,
) -> StudyOutcome:
    """Run every cell of ``study`` into ``out`` (see the module docstring), then write the
    summary. ``executor``: ``serial`` (cells one after the other in this process), ``process``
    (``workers`` processes, one per cell) or ``ray`` (one Ray task per cell, at most ``workers``
    at a time; None: every CPU of the cluster). Everything is validated before ``out`` is made
    (``check=False``: the caller did it). Ctrl-C stops the cells (their checkpoints are kept);
    the outcome is then ``interrupted``."""
    out = Path(out)
    configs = study.check() if check else {c.name: study.cell_config(c) for c in study.cells()}
    _check_out(out, study)
    if executor not in ("serial", "process", "ray"):
        raise InvalidConfig(
            f"'{executor}' is not an executor (executors: serial, process, ray).{did_you_mean(executor, ('serial', 'process', 'ray'))}"
        )
    runner = None
    if executor == "ray":
        runner = _RayCells(ray_address, workers)  # a cluster that cannot be reached: no directory
    try:
        prepare_study_dir(out, study)
    except BaseException:
        if runner is not None:
            runner.close()
        raise
    outcome = StudyOutcome(out)
    tracker = _Tracker(len(configs), on_status, progress)
    tasks = []
    for cell in study.cells():
        run_dir = out / RUNS_DIR / cell.name
        if cell_complete(run_dir, study) and config_mismatch(run_dir, configs[cell.name]) is None:
            outcome.outcomes[cell.name] = CellOutcome(cell.name, "skipped")
            tracker.finish(outcome.outcomes[cell.name], measured=False)
            continue
        tasks.append(
            CellTask(
                cell.name, run_dir, configs[cell.name], study.evaluate_backends, study.robustness, study.evaluate_set
            )
        )
    if tasks:
        progress(
            f"lccfw study: {len(configs)} cells, {len(configs) - len(tasks)} finished before, {len(tasks)} to run -> {out}"
        )
    tracker.parallel = 1 if executor == "serial" else max(1, min(workers or len(tasks), len(tasks) or 1))
    try:
        if executor == "serial":
            cells = _serial_cells(tasks, tracker)
        elif executor == "process":
            cells = _process_cells(tasks, workers, tracker)
        else:
            assert runner is not None
            cells = runner.run(tasks, tracker)
        for result in cells:
            outcome.outcomes[result.name] = result
            tracker.finish(result)
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        if runner is not None:
            runner.close()
    for task in tasks:
        outcome.outcomes.setdefault(task.name, CellOutcome(task.name, "interrupted"))
    write_summary(out)
    return outcome


class _Tracker:
    def __init__(
        self, total: int, on_status: Callable[[StudyStatus], None] | None, progress: Callable[[str], None]
    ) -> None:
        self.total = total
        self.on_status = on_status
        self.progress = progress
        self.started = time.perf_counter()
        self.finished = self.failed = self.busy = 0
        self.running: dict[str, CellProgress] = {}
        self.times: list[float] = []
        self.parallel = 1

    def status(self) -> StudyStatus:
        left = self.total - self.finished - self.failed - self.busy
        pending = left - len(self.running)
        eta = None
        if self.times:
            mean = sum(self.times) / len(self.times)
            eta = mean * left / self.parallel
        return StudyStatus(
            self.total,
            self.finished,
            self.failed,
            self.busy,
            dict(self.running),
            pending,
            time.perf_counter() - self.started,
            eta,
        )

    def update(self) -> None:
        if self.on_status is not None:
            self.on_status(self.status())

    def start(self, task: CellTask) -> None:
        self.running[task.name] = CellProgress(None, task.config.protocol.stop_on_goal)
        self.update()

    def stage(self, name: str, stage: Any) -> None:
        if name in self.running:
            self.running[name] = self.running[name]._replace(stage=stage)
            self.update()

    def finish(self, result: CellOutcome, *, measured: bool = True) -> None:
        self.running.pop(result.name, None)
        if result.status in ("done", "skipped"):
            self.finished += 1
            if measured and result.status == "done":
                self.times.append(result.wall_time_s)
        elif result.status == "failed":
            self.failed += 1
        elif result.status == "busy":
            self.busy += 1
        if measured:
            s = self.status()
            counts = f"[{s.finished}/{s.total} finished, {s.failed} failed, {len(s.running)} running]"
            if result.status == "done":
                goal = "goal reached" if result.goal else "goal not reached"
                self.progress(
                    f"{result.name}: done in {result.wall_time_s:.1f} s ({goal}, {result.evaluations} evaluations) {counts}"
                )
            elif result.status == "skipped":
                self.progress(f"{result.name}: finished before {counts}")
            elif result.status == "busy":
                self.progress(f"{result.name}: skipped, {result.error} {counts}")
            else:
                self.progress(f"{result.name}: FAILED ({result.error}) {counts}")
        self.update()


def _serial_cells(tasks: list[CellTask], tracker: _Tracker) -> Iterator[CellOutcome]:
    for task in tasks:
        tracker.start(task)
        yield run_cell(task, on_iteration=lambda p, name=task.name: tracker.stage(name, p))


def _cell_process(conn: Any, task: CellTask) -> None:
    """A worker process: one cell, its progress and its outcome sent up the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the study, which stops the cells

    def on_sigterm(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        result = run_cell(task, on_iteration=lambda p: conn.send(("stage", p)))
    except KeyboardInterrupt:
        result = CellOutcome(task.name, "interrupted")
    conn.send(("outcome", result))
    conn.close()


def _process_cells(tasks: list[CellTask], workers: int, tracker: _Tracker) -> Iterator[CellOutcome]:
    """At most ``workers`` cells at a time, each in its own fresh (spawned) process. A process
    that dies takes only its own cell with it."""
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    queue = deque(tasks)
    running: dict[Any, tuple[Any, Any, CellTask]] = {}  # conn -> (process, conn, task)
    results: dict[str, CellOutcome] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                task = queue.popleft()
                parent, child = ctx.Pipe(duplex=False)
                proc = ctx.Process(
                    target=_cell_process, args=(child, task), name=f"lccfw-cell-{task.name}", daemon=False
                )
                proc.start()
                child.close()
                running[parent] = (proc, parent, task)
                tracker.start(task)
            watched = {}
            for conn, (proc, _, _) in running.items():
                watched[conn] = conn
                watched[proc.sentinel] = conn
            tracker.update()  # at least every second: the display's elapsed time and ETA move on
            for ready in wait(list(watched), timeout=1.0):
                conn = watched[ready]
                if conn not in running:
                    continue
                proc, _, task = running[conn]
                try:
                    while conn.poll():
                        kind, payload = conn.recv()
                        if kind == "stage":
                            tracker.stage(task.name, payload)
                        else:
                            results[task.name] = payload
                except (EOFError, OSError):
                    pass
                if task.name in results or not proc.is_alive():
                    proc.join()
                    del running[conn]
                    conn.close()
                    result = results.get(task.name) or CellOutcome(
                        task.name, "failed", f"its process exited with code {proc.exitcode} before the cell ended"
                    )
                    if result.status == "failed" and task.name not in results:
                        _write_error(task, result.error)
                    yield result
    finally:
        for proc, _conn, _ in running.values():  # stopped early (Ctrl-C): the cells save their state
            if proc.is_alive():
                proc.terminate()
        for proc, conn, _ in running.values():
            proc.join(30)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()


def _write_error(task: CellTask, message: str | None) -> None:
    try:
        atomic_write_json(
            task.run_dir / ERROR_FILE,
            {"kind": "error", "cell": task.name, "during": "the cell's process", "message": message},
        )
    except OSError:
        pass


def _ray_cell(task: CellTask) -> CellOutcome:
    try:
        return run_cell(task)
    except KeyboardInterrupt:  # ray.cancel
        return CellOutcome(task.name, "interrupted")


class _RayCells:
    """One Ray task per cell (``num_cpus=1``), at most ``workers`` in flight (None: every CPU of
    the cluster). Every node must see the study directory (a shared file system)."""

    def __init__(self, address: str | None, workers: int | None) -> None:
        from lccfw.learning.executors.ray_ import init_ray, ray

        self._ray = ray
        self._started = init_ray(address, num_cpus=workers)
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_cell)

    def run(self, tasks: list[CellTask], tracker: _Tracker) -> Iterator[CellOutcome]:
        ray = self._ray
        tracker.parallel = max(1, min(self.workers, len(tasks) or 1))
        queue = deque(tasks)
        busy: dict[Any, CellTask] = {}
        try:
            while queue or busy:
                while queue and len(busy) < self.workers:
                    task = queue.popleft()
                    busy[self._remote.remote(task)] = task
                    tracker.start(task)
                [ref], _ = ray.wait(list(busy), num_returns=1)
                task = busy.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    message = (
                        f"its Ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                    )
                    _write_error(task, message)
                    yield CellOutcome(task.name, "failed", message)
        finally:
            for ref in busy:
                ray.cancel(ref)
            if busy:
                ray.wait(list(busy), num_returns=len(busy), timeout=30)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False
