"""What every executor shares: the interface, the evaluator factory and how a worker's
exception is described."""

from __future__ import annotations

import importlib
import os
import traceback
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

from lccfw.core.exceptions import ExecutionError, InvalidConfig, LccfwError
from lccfw.core.records import Job

if TYPE_CHECKING:
    from lccfw.core.config import Config
    from lccfw.core.records import EpisodeResult

__all__ = ["Executor", "EXECUTORS", "DEFAULT_EVALUATOR_FACTORY", "NotifyFn", "load_factory", "describe_exception"]

#: what each worker calls, with the run's Config, to build its evaluator (``"module:callable"``)
DEFAULT_EVALUATOR_FACTORY = "lccfw.learning.experiment:evaluator_from_config"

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

    def close(self) -> None:  # noqa: B027 (a serial executor has no workers to stop)
        """Stop the workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
