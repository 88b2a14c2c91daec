"""A local pool of worker processes, each with its own simulator, fed one episode at a time.

Not :class:`concurrent.futures.ProcessPoolExecutor`: when one of its workers dies the whole pool
is broken and every pending future fails, so the episode that killed the worker cannot be told
apart from the others. Here each worker has its own pipe and the master watches the pipes and the
process sentinels, so it knows which episode a dead worker held, replaces that worker and runs the
episode again.

Workers are started with ``spawn`` (a fresh interpreter, no simulator state inherited from the
master) and ignore SIGINT: Ctrl-C reaches the master, which stops them.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from multiprocessing.connection import Connection, wait
from typing import TYPE_CHECKING, Any

from lccfw.core.exceptions import ExecutionError
from lccfw.core.records import Job
from lccfw.learning.executors.base import (
    DEFAULT_EVALUATOR_FACTORY,
    Executor,
    NotifyFn,
    describe_exception,
    load_factory,
)

if TYPE_CHECKING:
    from lccfw.core.config import Config
    from lccfw.core.records import EpisodeResult

__all__ = ["ProcessPoolExecutor"]


def _worker_main(conn: Connection, config: Config, factory: str) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a worker exists to run episodes: MuJoCo's compiled loop (where numba is installed) from its
    # first one, unless the user's environment says otherwise (lccfw.backends._mujoco_compiled)
    os.environ.setdefault("LCCFW_COMPILED", "1")
    try:
        evaluator = load_factory(factory)(config)
    except BaseException as exc:  # reported to the master, which raises it
        conn.send(("startup-error", -1, describe_exception(exc)))
        return
    conn.send(("ready", -1, None))
    try:
        while True:
            message = conn.recv()
            if message is None:
                return
            index, spec, x, record = message
            try:
                result = evaluator(spec, x, record=record)
            except Exception as exc:
                conn.send(("error", index, describe_exception(exc)))
            else:
                conn.send(("ok", index, result))
    except (EOFError, KeyboardInterrupt):
        return
    finally:
        evaluator.close()


class _Worker:
    def __init__(self, ctx: Any, config: Config, factory: str, slot: int) -> None:
        self.conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_worker_main, args=(child, config, factory), name=f"lccfw-worker-{slot}", daemon=True
        )
        self.process.start()
        child.close()
        self.ready = False  # it has built its simulator

    def stop(self, *, timeout: float = 5.0) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()

    def kill(self) -> None:
        self.process.kill()
        self.process.join()
        self.conn.close()


class ProcessPoolExecutor(Executor):
    """``workers`` local processes; see the module docstring."""

    kind = "process"

    def __init__(
        self,
        config: Config,
        *,
        workers: int,
        notify: NotifyFn | None = None,
        factory: str = DEFAULT_EVALUATOR_FACTORY,
        start_method: str = "spawn",
    ) -> None:
        super().__init__(workers=workers, notify=notify)
        self._config = config
        self._factory = factory
        self._ctx = mp.get_context(start_method)
        self._slots: list[_Worker | None] = [None] * workers

    def _worker(self, slot: int) -> _Worker:
        worker = self._slots[slot]
        if worker is None:
            worker = self._slots[slot] = _Worker(self._ctx, self._config, self._factory, slot)
        return worker

    @property
    def pids(self) -> list[int | None]:
        """Process ids of the running workers (None: not started)."""
        return [None if w is None else w.process.pid for w in self._slots]

    def imap(self, jobs: Sequence[Job]) -> Iterator[tuple[int, EpisodeResult]]:
        queue = deque(range(len(jobs)))
        deaths: Counter[int] = Counter()
        busy: dict[int, int] = {}  # slot -> job index
        try:
            while queue or busy:
                for slot in range(self.workers):
                    if slot not in busy and queue:
                        index = queue.popleft()
                        job = jobs[index]
                        worker = self._worker(slot)
                        busy[slot] = index
                        try:
                            worker.conn.send((index, job.spec, job.x, job.record))
                        except OSError:
                            pass  # it died: seen below through its sentinel
                watched = {}
                for slot in busy:
                    worker = self._slots[slot]
                    watched[worker.conn] = slot
                    watched[worker.process.sentinel] = slot
                ready = wait(list(watched))
                for slot in sorted({watched[r] for r in ready}):
                    worker = self._slots[slot]
                    index = busy[slot]
                    message = None
                    try:
                        if worker.conn.poll():
                            message = worker.conn.recv()
                    except (EOFError, OSError):
                        message = None
                    if message is not None:
                        kind, got, payload = message
                        if kind == "startup-error":
                            raise ExecutionError(f"worker {slot} could not build its simulator: {payload}")
                        if kind == "error":
                            raise ExecutionError(f"{jobs[index].label} failed in worker {slot}: {payload}")
                        if kind == "ready":
                            worker.ready = True
                            continue
                        assert got == index, (got, index)
                        del busy[slot]
                        yield index, payload
                        continue
                    if worker.process.is_alive():
                        continue  # woken by the pipe, but nothing complete yet
                    worker.process.join()
                    code = worker.process.exitcode
                    worker.conn.close()
                    self._slots[slot] = None
                    del busy[slot]
                    if not worker.ready:
                        raise ExecutionError(
                            f"worker {slot} exited with code {code} while starting, before it built its simulator "
                            "(a script that starts workers needs an `if __name__ == '__main__':` guard; LCCFW_DEBUG=1 shows more)"
                        )
                    self._worker_died(deaths, index, jobs[index], "worker", f"last exit code {code}")
                    self.notify(
                        f"worker {slot} died (exit code {code}) during {jobs[index].label}; restarted it, running the episode again"
                    )
                    queue.appendleft(index)
        finally:
            # a caller that stops early (error, Ctrl-C) leaves episodes in flight: their workers
            # would answer a later call with a stale result, so they are stopped
            for slot in busy:
                worker = self._slots[slot]
                if worker is not None:
                    worker.kill()
                    self._slots[slot] = None

    def close(self) -> None:
        for slot, worker in enumerate(self._slots):
            if worker is not None:
                worker.stop()
                self._slots[slot] = None
