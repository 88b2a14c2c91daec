"""Ray: one actor per worker, each with its own simulator, a batch of episodes per remote call.

``address`` connects to an existing cluster (``ray.init(address=...)``: ``"auto"``, ``"ray://host:10001"``,
or ``RAY_ADDRESS`` set in the environment); without it a local Ray is started with one CPU per
worker and stopped at the end. If Ray is already initialised in this process (a notebook, a
script of your own), that Ray is used and left running. On a cluster, every node must have lccfw
(and any plugin package the run uses) installed; a local Ray gets this process's ``sys.path``.

Only the config (put in the object store once, read once by each actor), specs, parameters and
results travel. The jobs of an ``imap`` are cut into batches of consecutive jobs, about two per
worker (at most :data:`MAX_BATCH` episodes each), so that a remote call's latency is paid once
per batch, not per episode, while the workers still share the load. An actor that dies is replaced;
the episodes of its batch are then run again one per call, so that an episode that kills its
worker a second time is named, as in the process pool.
"""

from __future__ import annotations

import math
import os
import sys
from collections import Counter, deque
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any

from lccfw.core.exceptions import ExecutionError, PluginImportError
from lccfw.core.records import Job
from lccfw.learning.executors.base import (
    DEFAULT_EVALUATOR_FACTORY,
    Executor,
    NotifyFn,
    describe_exception,
    load_factory,
)

try:
    import ray
    import ray.exceptions
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise PluginImportError(
        f"the ray executor needs Ray, which is not installed ({exc}); install it with: pip install 'lccfw[ray]'"
    ) from None
if TYPE_CHECKING:
    from lccfw.core.config import Config
    from lccfw.core.records import EpisodeResult

__all__ = ["RayExecutor", "MAX_BATCH", "init_ray"]

#: the most episodes one remote call evaluates
MAX_BATCH = 16


class _RemoteEvaluator:
    """Runs in a Ray worker process: one simulator, many episodes."""

    def __init__(self, config: Config, factory: str) -> None:
        # an actor exists to run episodes: MuJoCo's compiled loop (where numba is installed) from
        # its first one, unless the environment says otherwise (lccfw.backends._mujoco_compiled)
        os.environ.setdefault("LCCFW_COMPILED", "1")
        self._evaluator = None
        self._startup_error = None
        try:
            self._evaluator = load_factory(factory)(config)
        except Exception as exc:  # reported by evaluate(): an actor that fails here looks dead to Ray
            self._startup_error = describe_exception(exc)

    def evaluate(self, spec: Any, x: Any, record: bool) -> Any:
        if self._startup_error is not None:
            return ("startup-error", self._startup_error)
        try:
            return ("ok", self._evaluator(spec, x, record=record))
        except Exception as exc:
            return ("error", describe_exception(exc))

    def evaluate_batch(self, jobs: list[tuple[Any, Any, bool]]) -> list[Any]:
        """``evaluate`` of each job in order; stops after the first one that is not ``ok``."""
        out = []
        for spec, x, record in jobs:
            out.append(self.evaluate(spec, x, record))
            if out[-1][0] != "ok":
                break
        return out

    def pid(self) -> int:
        return os.getpid()


def init_ray(address: str | None, *, num_cpus: int | None = None) -> bool:
    """Connect to the Ray cluster at ``address`` (or ``RAY_ADDRESS``), else start a local Ray with
    ``num_cpus`` CPUs (default: this machine's) and this process's ``sys.path``; nothing if Ray is
    initialised already. Returns whether this call started it (its caller then shuts it down).
    :class:`~lccfw.core.exceptions.ExecutionError` when Ray cannot be started or reached."""
    if ray.is_initialized():
        return False
    try:
        if address is not None or os.environ.get("RAY_ADDRESS"):
            ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        else:
            ray.init(
                num_cpus=num_cpus or os.cpu_count() or 1,
                include_dashboard=False,
                logging_level="ERROR",
                log_to_driver=False,
                runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}},
            )
    except Exception as exc:  # ConnectionError, RuntimeError, ValueError from ray.init
        where = (
            f"the Ray cluster at '{address or os.environ.get('RAY_ADDRESS')}'"
            if address or os.environ.get("RAY_ADDRESS")
            else "a local Ray"
        )
        raise ExecutionError(f"cannot start or reach {where}: {exc}") from None
    return True


class RayExecutor(Executor):
    kind = "ray"

    def __init__(
        self,
        config: Config,
        *,
        workers: int | None = None,
        address: str | None = None,
        notify: NotifyFn | None = None,
        factory: str = DEFAULT_EVALUATOR_FACTORY,
    ) -> None:
        self._started_ray = init_ray(address, num_cpus=workers)
        if workers is None:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        super().__init__(workers=workers, notify=notify)
        self.address = address
        self._config_ref = ray.put(config)
        self._factory = factory
        self._actor_cls = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_RemoteEvaluator)
        self._slots: list[Any] = [None] * workers
        self.remote_calls = 0  # evaluate_batch calls made (for tests and benchmarks)

    def _actor(self, slot: int) -> Any:
        if self._slots[slot] is None:
            self._slots[slot] = self._actor_cls.remote(self._config_ref, self._factory)
        return self._slots[slot]

    def pids(self) -> list[int | None]:
        """Process ids of the actors (starts them)."""
        return [ray.get(self._actor(slot).pid.remote()) for slot in range(self.workers)]

    def imap(self, jobs: Sequence[Job]) -> Iterator[tuple[int, EpisodeResult]]:
        queue = deque(range(len(jobs)))
        size = max(1, min(MAX_BATCH, math.ceil(len(jobs) / (2 * self.workers))))
        alone: set[int] = set()  # episodes of a batch whose actor died: run one per call
        deaths: Counter[int] = Counter()
        busy: dict[Any, tuple[int, list[int]]] = {}  # object ref -> (slot, job indices)
        try:
            while queue or busy:
                used = {slot for slot, _ in busy.values()}
                for slot in range(self.workers):
                    if slot not in used and queue:
                        batch = [queue.popleft()]
                        while queue and len(batch) < size and batch[0] not in alone and queue[0] not in alone:
                            batch.append(queue.popleft())
                        items = [(jobs[i].spec, jobs[i].x, jobs[i].record) for i in batch]
                        busy[self._actor(slot).evaluate_batch.remote(items)] = (slot, batch)
                        self.remote_calls += 1
                [ref], _ = ray.wait(list(busy), num_returns=1)
                slot, batch = busy.pop(ref)
                try:
                    answers = ray.get(ref)
                except ray.exceptions.RayActorError as exc:
                    self._slots[slot] = None
                    for index in batch:
                        self._worker_died(deaths, index, jobs[index], "Ray worker", type(exc).__name__)
                    what = (
                        jobs[batch[0]].label
                        if len(batch) == 1
                        else f"a batch of {len(batch)} episodes from {jobs[batch[0]].label}"
                    )
                    again = "the episode" if len(batch) == 1 else "each episode on its own"
                    self.notify(f"Ray worker {slot} died during {what}; restarted it, running {again} again")
                    alone.update(batch)
                    queue.extendleft(reversed(batch))
                    continue
                for index, (kind, payload) in zip(batch, answers):
                    if kind == "startup-error":
                        raise ExecutionError(f"Ray worker {slot} could not build its simulator: {payload}")
                    if kind == "error":
                        raise ExecutionError(f"{jobs[index].label} failed in Ray worker {slot}: {payload}")
                    yield index, payload
        finally:
            for slot, _ in busy.values():  # in flight after an early stop: discard those actors
                if self._slots[slot] is not None:
                    ray.kill(self._slots[slot])
                    self._slots[slot] = None

    def describe(self) -> str:
        where = f"cluster {self.address}" if self.address else "local"
        return f"ray ({where}), {self.workers} worker{'s' if self.workers != 1 else ''}"

    def close(self) -> None:
        for slot, actor in enumerate(self._slots):
            if actor is not None:
                ray.kill(actor)
                self._slots[slot] = None
        if self._started_ray:
            ray.shutdown()
            self._started_ray = False
