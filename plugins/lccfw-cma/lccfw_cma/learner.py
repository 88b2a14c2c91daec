"""``cma``: CMA-ES (Hansen's pycma, the ``cma`` package) behind lccfw's ask/tell :class:`Learner`.

One lccfw iteration is one CMA-ES generation::

    ask()  -> [Candidate(mean, "current")]      (with evaluate_mean, the default)
              + [Candidate(x_k, "sample") for the popsize samples of cma's ask()]
    tell() -> cma's tell(samples, their costs); x = the new distribution mean

The mean's cost is not used by CMA-ES; it is evaluated so that every iteration records J(x) of the
current iterate, like weight perturbation's "current" evaluation (the cost-per-iteration plot and
progress lines read it), and it counts in ``best_x``. ``evaluate_mean = false`` saves that
evaluation.

Checkpoints: pycma's state is objects, not data; ``state_dict()`` holds the generator's state
before the first generation and every generation's costs, and ``load_state_dict()`` replays them
through a new ``CMAEvolutionStrategy`` (same samples, same updates), so a resumed run goes on
exactly. The replay costs about a millisecond per generation, and the state grows by one list
of popsize costs per generation (a few kB for a typical run of tens of generations).

Reproducibility: cma draws its samples through the ``randn`` option, which is given the
``numpy.random.Generator`` lccfw passes in, and cma's own seeding (which would reseed the global
``numpy.random``) is turned off; so a seed gives bit-identical runs whatever the global random
state. cma writes no files and prints nothing (``verbose = -9``).

Bounds (PID gains >= 0) use cma's ``BoundTransform``: samples and the mean are mapped into the
box, so every candidate is feasible without clipping; infinite bounds are no bounds.
"""

from __future__ import annotations

import cma
import numpy as np
from pydantic import Field

from lccfw import Candidate, Learner, LearnerOptions

__all__ = ["CMAES", "CMAESOptions"]


class CMAESOptions(LearnerOptions):
    sigma0: float = Field(0.032, gt=0, description="initial step size (the paper's weight-perturbation sigma)")
    popsize: int | None = Field(None, ge=2, description="samples per generation (default: cma's 4 + 3 ln(dimension))")
    evaluate_mean: bool = Field(True, description="also evaluate the mean each generation (J(x) of the iterate)")


class CMAES(Learner):
    name = "cma"
    Options = CMAESOptions
    options: CMAESOptions

    def __init__(
        self,
        x0: np.ndarray,
        *,
        options: CMAESOptions | None = None,
        rng: np.random.Generator,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        super().__init__(x0, options=options, rng=rng, bounds=bounds)
        self._x0 = self.x.copy()
        self._rng0 = self.rng.bit_generator.state  # the generator before cma drew anything
        self._told: list[list[float]] = []  # every generation's sample costs, for state_dict()
        self._asked = False  # an ask() not yet told
        self.es = self._make_es()
        self._solutions: list[np.ndarray] = []

    def _make_es(self) -> cma.CMAEvolutionStrategy:
        opts: dict = {
            "randn": self._randn,  # all randomness from self.rng
            "seed": np.nan,  # no reseeding of numpy's global generator: all randomness is self.rng
            "verbose": -9,
            "verb_disp": 0,
            "verb_log": 0,  # no outcmaes/ files
        }
        if self.options.popsize is not None:
            opts["popsize"] = self.options.popsize
        if np.isfinite(self.lower).any() or np.isfinite(self.upper).any():
            opts["bounds"] = [self.lower.tolist(), self.upper.tolist()]
            if self.x.size == 1:
                # pycma 4.x fails ("not yet initialized (dimension needed)") when it caps the step
                # of a one-dimensional problem to a third of the bound range; do not cap it
                opts["maxstd_boundrange"] = np.inf
        return cma.CMAEvolutionStrategy(self._x0.tolist(), self.options.sigma0, opts)

    # pycma's CMAEvolutionStrategy is a web of objects (its sampler, bound transform, step-size
    # adaptation) with no data export of its own. Its state is rebuilt instead: the learner's
    # state is the generator's state before the first generation and every generation's costs;
    # loading replays them through a new CMAEvolutionStrategy, which draws the same samples and
    # so arrives at the same state (checked against the generator's saved final state).
    def state_dict(self) -> dict:
        return {
            **super().state_dict(),
            "x0": self._x0.copy(),
            "rng0": self._rng0,
            "told": [list(c) for c in self._told],
            "asked": self._asked,
        }

    def load_state_dict(self, state: dict) -> None:
        x0 = np.asarray(state["x0"], dtype=np.float64)
        if not np.array_equal(x0, self._x0):
            raise ValueError(
                f"a cma state started from {x0.tolist()} cannot be loaded into a learner started from {self._x0.tolist()}"
            )
        self.rng.bit_generator.state = state["rng0"]
        self._rng0 = self.rng.bit_generator.state
        self.es = self._make_es()
        self._told = []
        for costs in state["told"]:
            self._solutions = [np.asarray(s, dtype=np.float64) for s in self.es.ask()]
            self.es.tell(self._solutions, [float(c) for c in costs])
            self._told.append([float(c) for c in costs])
        self._asked = bool(state["asked"])
        if self._asked:
            self._solutions = [np.asarray(s, dtype=np.float64) for s in self.es.ask()]
        if self.rng.bit_generator.state != state["rng"]:
            raise ValueError(
                "replaying the saved generations did not reproduce the saved generator state (another pycma?)"
            )
        super().load_state_dict(state)

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    @property
    def popsize(self) -> int:
        return int(self.es.popsize)

    def ask(self) -> list[Candidate]:
        self._solutions = [np.asarray(s, dtype=np.float64) for s in self.es.ask()]
        self._asked = True
        samples = [Candidate(self.project(s), "sample") for s in self._solutions]
        return ([Candidate(self.x.copy(), "current")] if self.options.evaluate_mean else []) + samples

    def _update(self, candidates: list[Candidate], costs: np.ndarray) -> None:
        sample_costs = costs[1:] if self.options.evaluate_mean else costs
        self.es.tell(self._solutions, [float(c) for c in sample_costs])
        self._told.append([float(c) for c in sample_costs])
        self._asked = False
        self.x = self.project(np.asarray(self.es.result.xfavorite, dtype=np.float64))
