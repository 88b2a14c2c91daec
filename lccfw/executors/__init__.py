"""Executors: how the candidates of a learner iteration are evaluated (the learner never knows).

Every executor runs the same jobs, ``(EpisodeSpec, parameters, record)``, through the same
:class:`~lccfw.protocol.Evaluator` code, so serial, process-pool and Ray execution give
bit-identical episodes: an episode depends only on its spec and parameters, never on which worker
ran it or what that worker ran before (PyBullet resets a kept world exactly as a fresh one, MuJoCo resets
its data).

Lifecycle::

    with make_executor(experiment, kind="process", workers=2) as ex:
        for index, result in ex.imap(jobs):   # completion order
            ...
        results = ex.run(jobs)                # job order

Workers are started at the first job and kept for the whole run: each builds its simulator once
(from the config; only specs, parameters and results travel). A worker that dies while running an
episode is replaced and the episode is run once more; a second death is an
:class:`~lccfw.exceptions.ExecutionError` naming the episode. An episode that raises is not retried
(it would raise again): its error is reported with the episode's label.
"""

from __future__ import annotations

import importlib
import os
import traceback
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

from lccfw.exceptions import ExecutionError, InvalidConfig, LccfwError
from lccfw.records import Job

if TYPE_CHECKING:
    from lccfw.config import Config
    from lccfw.episode import EpisodeResult
    from lccfw.protocol import Experiment

__all__ = ["Job", "Executor", "SerialExecutor", "make_executor", "EXECUTORS", "DEFAULT_EVALUATOR_FACTORY"]

#: what each worker calls, with the run's Config, to build its evaluator (``"module:callable"``)
DEFAULT_EVALUATOR_FACTORY = "lccfw.protocol:evaluator_from_config"

EXECUTORS = ("serial", "process", "ray")

NotifyFn = Callable[[str], None]


def load_factory(reference: str) -> Callable[[Config], Any]:
    module, _, attr = reference.partition(":")
    return getattr(importlib.import_module(module), attr)


def describe_exception(exc: BaseException) -> str:
    """One line for an lccfw error, the type and message otherwise (a traceback with LCCFW_DEBUG)."""
    if isinstance(exc, LccfwError):
        return str(exc)
    text = f"{type(exc).__name__}: {exc}"
    if os.environ.get("LCCFW_DEBUG"):
        text += "\n" + "".join(traceback.format_exception(exc))
    return text


class Executor(ABC):
    """Evaluates jobs; see the module docstring for the lifecycle and the failure rules."""

    kind: ClassVar[str] = ""

    def __init__(self, *, workers: int, notify: NotifyFn | None = None) -> None:
        if workers < 1:
            raise InvalidConfig(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.notify: NotifyFn = notify or (lambda message: None)

    @abstractmethod
    def imap(self, jobs: Sequence[Job]) -> Iterator[tuple[int, EpisodeResult]]:
        """Evaluate ``jobs``; yield ``(index into jobs, result)`` as each finishes."""

    def run(self, jobs: Sequence[Job]) -> list[EpisodeResult]:
        """Evaluate ``jobs``; return their results in job order."""
        results: dict[int, EpisodeResult] = dict(self.imap(jobs))
        return [results[i] for i in range(len(jobs))]

    def describe(self) -> str:
        return f"{self.kind}, {self.workers} worker{'s' if self.workers != 1 else ''}"

    def _worker_died(self, deaths: Counter[int], index: int, job: Job, worker: str, detail: str) -> None:
        """The retry rule every executor follows: the first death of ``job``'s worker is told
        (the caller then replaces the worker and queues the job again), the second is an error."""
        deaths[index] += 1
        if deaths[index] >= 2:
            raise ExecutionError(f"{job.label} killed its {worker} twice ({detail}); the finished episodes are kept")

    def close(self) -> None:
        """Stop the workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs every job in this process, on one evaluator built at the first job."""

    kind = "serial"

    def __init__(self, experiment: Experiment, *, notify: NotifyFn | None = None, factory: str | None = None) -> None:
        super().__init__(workers=1, notify=notify)
        self._experiment = experiment
        self._factory = factory
        self._evaluator: Any = None

    def imap(self, jobs: Sequence[Job]) -> Iterator[tuple[int, EpisodeResult]]:
        if self._evaluator is None:
            if self._factory is None:
                self._evaluator = self._experiment.make_evaluator()
            else:
                self._evaluator = load_factory(self._factory)(self._experiment.config)
        for i, job in enumerate(jobs):
            yield i, self._evaluator(job.spec, job.x, record=job.record)

    def describe(self) -> str:
        return "serial"

    def close(self) -> None:
        if self._evaluator is not None:
            self._evaluator.close()
            self._evaluator = None


def make_executor(
    experiment: Experiment,
    *,
    kind: str = "serial",
    workers: int | None = None,
    address: str | None = None,
    notify: NotifyFn | None = None,
    factory: str | None = None,
) -> Executor:
    """The executor ``kind`` (one of :data:`EXECUTORS`).

    ``workers``: processes (or Ray actors); default 1 for ``process``, every CPU of the cluster for
    ``ray``. ``address``: an existing Ray cluster (``ray://host:10001`` or ``auto``); without it a
    local Ray is started. ``factory`` replaces :data:`DEFAULT_EVALUATOR_FACTORY` (tests use it to
    inject faults).
    """
    if kind not in EXECUTORS:
        from lccfw.exceptions import did_you_mean

        raise InvalidConfig(f"'{kind}' is not an executor (executors: {', '.join(EXECUTORS)}).{did_you_mean(kind, EXECUTORS)}")
    if workers is not None and workers < 1:
        raise InvalidConfig(f"--workers must be >= 1, got {workers}")
    if address is not None and kind != "ray":
        raise InvalidConfig(f"a Ray address ('{address}') needs the ray executor (--executor ray), not '{kind}'")
    if kind == "serial":
        if workers not in (None, 1):
            raise InvalidConfig(f"the serial executor runs 1 worker, got --workers {workers}; use --executor process")
        return SerialExecutor(experiment, notify=notify, factory=factory)
    if kind == "process":
        from lccfw.executors.process import ProcessPoolExecutor

        return ProcessPoolExecutor(experiment.config, workers=workers or 1, notify=notify, factory=factory or DEFAULT_EVALUATOR_FACTORY)
    from lccfw.executors.ray_ import RayExecutor

    return RayExecutor(experiment.config, workers=workers, address=address, notify=notify, factory=factory or DEFAULT_EVALUATOR_FACTORY)
