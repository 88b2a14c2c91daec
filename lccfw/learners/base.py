"""The Learner interface: ask/tell black-box minimisation over a flat parameter vector.

The loop that evaluates candidates lives outside the learner (see :mod:`lccfw.learning.runner`), so
that serial and parallel execution run the same algorithm and give the same numbers.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict

from lccfw.core.exceptions import ShapeError

__all__ = ["Learner", "LearnerOptions", "Candidate"]


class LearnerOptions(BaseModel):
    """Options of a learner, from the ``[learner]`` table of the config (``name`` excluded)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Candidate(NamedTuple):
    """A parameter vector to evaluate, and what it is for the learner (for history records)."""

    x: np.ndarray
    role: str  # e.g. "current" (J(w)) or "perturbed" (J(w + z))


class Learner(ABC):
    """Ask/tell minimiser.

    Call order::

        learner = Cls(x0, options=..., rng=np.random.Generator, bounds=(lower, upper))
        while not done:
            candidates = learner.ask()          # list[Candidate]
            costs = [evaluate(c.x) for c in candidates]
            learner.tell(candidates, costs)     # one tell is one iteration

    Attributes a learner may read and (``x``) write; the base class keeps the others:

    - ``x`` (float64 array): the current iterate; the learner moves it in :meth:`_update`.
    - ``iteration`` (int): ``tell()`` calls so far (the base class counts them).
    - ``best_x`` / ``best_cost``: the lowest-cost candidate told so far and its cost (kept by
      ``tell``; ``inf`` before the first).
    - ``options``: the validated :attr:`Options` instance (``self.options.sigma``).
    - ``rng`` (``numpy.random.Generator``): the only source of randomness, derived from the run's
      seed, so a seed gives bit-identical runs.
    - ``lower`` / ``upper`` (float64 arrays, ``-inf`` / ``inf`` when unbounded): the box
      (``bounds``) the learner keeps every candidate and iterate inside; :meth:`project` clips to it.
    - class attributes ``name`` (its registered name), ``Options`` (a :class:`LearnerOptions`
      subclass) and ``deterministic`` (True for a learner that draws no random numbers).

    What it reports: :meth:`recommend` (its current solution and that solution's cost, for the
    progress lines and ``cost_per_iteration.png``).

    State: :meth:`state_dict` returns everything that the next ``ask()`` and ``tell()`` depend
    on as plain data (numbers, strings, bools, None, lists, str-keyed dicts and numpy arrays of
    numbers), the generator's ``bit_generator.state`` included; :meth:`load_state_dict` puts it
    into a learner constructed with the same ``x0``, options and bounds (any generator), which
    then goes on exactly like the original. lccfw checkpoints it after every iteration, as JSON.
    A learner with more state extends both methods (``super()`` first).
    """

    name: ClassVar[str] = ""
    Options: ClassVar[type[LearnerOptions]] = LearnerOptions
    #: True for a learner that draws no random numbers (its candidates do not depend on the seed)
    deterministic: ClassVar[bool] = False

    def __init__(
        self,
        x0: np.ndarray,
        *,
        options: LearnerOptions | None = None,
        rng: np.random.Generator,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        x0 = np.array(x0, dtype=np.float64)
        if x0.ndim != 1 or x0.size == 0:
            raise ShapeError(f"x0 must be a non-empty flat vector, got shape {x0.shape}")
        if bounds is None:
            bounds = (np.full(x0.size, -np.inf), np.full(x0.size, np.inf))
        self.lower, self.upper = (np.broadcast_to(np.asarray(b, dtype=np.float64), x0.shape).copy() for b in bounds)
        if np.any(self.lower > self.upper) or np.any(x0 < self.lower) or np.any(x0 > self.upper):
            raise ShapeError(
                f"x0 {x0.tolist()} is not inside the bounds [{self.lower.tolist()}, {self.upper.tolist()}]"
            )
        self.options = options if options is not None else self.Options()
        self.rng = rng
        self.x = x0
        self.iteration = 0
        self.best_x = x0.copy()
        self.best_cost = np.inf
        self._current: tuple[np.ndarray, float] | None = None  # the last "current" candidate told

    def state_dict(self) -> dict[str, Any]:
        """The learner's state as plain data (copies: changing them does not change the learner)."""
        return {
            "x": self.x.copy(),
            "iteration": int(self.iteration),
            "best_x": self.best_x.copy(),
            "best_cost": float(self.best_cost),
            "rng": _copy_data(self.rng.bit_generator.state),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (into a learner made with the same x0, options and bounds)."""
        x = np.array(state["x"], dtype=np.float64)
        best_x = np.array(state["best_x"], dtype=np.float64)
        if x.shape != self.x.shape or best_x.shape != self.x.shape:
            raise ShapeError(
                f"a learner state for {x.size} parameters cannot be loaded into a learner of {self.x.size}"
            )
        self.x, self.best_x = x, best_x
        self.iteration = int(state["iteration"])
        self.best_cost = float(state["best_cost"])
        self.rng.bit_generator.state = _copy_data(state["rng"])

    def recommend(self) -> tuple[np.ndarray, float]:
        """The learner's current solution and its cost after the last ``tell()``, as nevergrad's
        ``recommend`` or ray.tune's best result: what the progress lines print as ``J`` and
        ``cost_per_iteration.png`` plots per iteration.

        Default: the candidate of role ``"current"`` of the last ``tell()`` (the paper's
        J(w)) when there was one, else ``best_x`` / ``best_cost`` (the best told so far). A
        learner that never evaluates its iterate (an evolution strategy) may override it, e.g.
        to report the best offspring of its last generation; the cost must be one it was told
        (lccfw evaluates nothing extra for it)."""
        if self._current is not None:
            x, cost = self._current
            return x.copy(), cost
        return self.best_x.copy(), float(self.best_cost)

    def project(self, x: np.ndarray) -> np.ndarray:
        """``x`` clipped into the bounds."""
        return np.clip(x, self.lower, self.upper)

    @abstractmethod
    def ask(self) -> list[Candidate]:
        """The candidates of the next iteration."""

    @abstractmethod
    def _update(self, candidates: list[Candidate], costs: np.ndarray) -> None:
        """Move :attr:`x` given the costs of the candidates of :meth:`ask`."""

    def tell(self, candidates: list[Candidate], costs: list[float] | np.ndarray) -> None:
        """Give the costs of the candidates of the last :meth:`ask` (one per candidate, same
        order); one ``tell`` is one iteration. Keeps ``best_x`` / ``best_cost``, calls
        :meth:`_update` and counts :attr:`iteration`."""
        costs = np.asarray(costs, dtype=np.float64)
        if costs.shape != (len(candidates),):
            raise ShapeError(f"tell() needs one cost per candidate ({len(candidates)}), got shape {costs.shape}")
        self._current = None
        for c, cost in zip(candidates, costs):
            if cost < self.best_cost:
                self.best_cost = float(cost)
                self.best_x = c.x.copy()
            if c.role == "current":
                self._current = (c.x.copy(), float(cost))
        self._update(candidates, costs)
        self.iteration += 1


def _copy_data(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy_data(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_copy_data(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.copy()
    return value
