"""Executors: how the candidates of a learner iteration are evaluated (the learner never knows).

Every executor runs the same jobs, ``(EpisodeSpec, parameters, record)``, through the same
:class:`~lccfw.learning.evaluator.Evaluator` code, so serial, process-pool and Ray execution give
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
:class:`~lccfw.core.exceptions.ExecutionError` naming the episode. An episode that raises is not retried
(it would raise again): its error is reported with the episode's label.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

from lccfw.core.exceptions import InvalidConfig, did_you_mean
from lccfw.core.records import Job
from lccfw.learning.executors.base import DEFAULT_EVALUATOR_FACTORY, EXECUTORS, Executor, NotifyFn, load_factory
from lccfw.learning.executors.process import ProcessPoolExecutor

if TYPE_CHECKING:
    from lccfw.core.records import EpisodeResult
    from lccfw.learning.experiment import Experiment

__all__ = ["Job", "Executor", "SerialExecutor", "make_executor", "EXECUTORS", "DEFAULT_EVALUATOR_FACTORY"]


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
        raise InvalidConfig(
            f"'{kind}' is not an executor (executors: {', '.join(EXECUTORS)}).{did_you_mean(kind, EXECUTORS)}"
        )
    if workers is not None and workers < 1:
        raise InvalidConfig(f"--workers must be >= 1, got {workers}")
    if address is not None and kind != "ray":
        raise InvalidConfig(f"a Ray address ('{address}') needs the ray executor (--executor ray), not '{kind}'")
    if kind == "serial":
        if workers not in (None, 1):
            raise InvalidConfig(f"the serial executor runs 1 worker, got --workers {workers}; use --executor process")
        return SerialExecutor(experiment, notify=notify, factory=factory)
    if kind == "process":
        return ProcessPoolExecutor(
            experiment.config, workers=workers or 1, notify=notify, factory=factory or DEFAULT_EVALUATOR_FACTORY
        )
    from lccfw.learning.executors.ray_ import RayExecutor

    return RayExecutor(
        experiment.config, workers=workers, address=address, notify=notify, factory=factory or DEFAULT_EVALUATOR_FACTORY
    )
