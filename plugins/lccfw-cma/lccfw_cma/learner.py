"""``cma``: CMA-ES (Hansen's pycma, the ``cma`` package) behind lccfw's ask/tell :class:`Learner`.

One lccfw iteration is one CMA-ES generation::

    ask()  -> [Candidate(mean, "current")]      (with evaluate_mean, the default)
              + [Candidate(x_k, "sample") for the popsize samples of cma's ask()]
    tell() -> cma's tell(samples, their costs); x = the new distribution mean

The mean's cost is not used by CMA-ES; it is evaluated so that every iteration records J(x) of the
current iterate, like weight perturbation's "current" evaluation (the cost-per-iteration plot and
progress lines read it), and it counts in ``best_x``. ``evaluate_mean = false`` saves that
evaluation.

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
        opts: dict = {
            "randn": self._randn,  # a bound method, not a lambda: the learner stays picklable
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
        self.es = cma.CMAEvolutionStrategy(self.x.tolist(), self.options.sigma0, opts)
        self._solutions: list[np.ndarray] = []

    def _randn(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)

    @property
    def popsize(self) -> int:
        return int(self.es.popsize)

    def ask(self) -> list[Candidate]:
        self._solutions = [np.asarray(s, dtype=np.float64) for s in self.es.ask()]
        samples = [Candidate(self.project(s), "sample") for s in self._solutions]
        return ([Candidate(self.x.copy(), "current")] if self.options.evaluate_mean else []) + samples

    def _update(self, candidates: list[Candidate], costs: np.ndarray) -> None:
        sample_costs = costs[1:] if self.options.evaluate_mean else costs
        self.es.tell(self._solutions, [float(c) for c in sample_costs])
        self.x = self.project(np.asarray(self.es.result.xfavorite, dtype=np.float64))
