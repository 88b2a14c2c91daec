"""Weight perturbation (Jabri and Flower 1992), exactly as the paper's Table 1 by default.

Each iteration k evaluates the current parameters and one Gaussian perturbation of them::

    z      ~ N(0, sigma^2 I)
    alpha  = (J(w + z) - J(w)) z          (eq. 5)
    dW     = clip(-eta alpha, -delta_max, delta_max)
    w     <- w + dW

J(w) is re-evaluated at every iteration (Table 1, step 8). Table 1 evaluates J(W) after the update
and J(W + z) at the start of the next iteration; here both evaluations of one iteration are asked
for together (same values, same count, and they can run in parallel).
Table 1 clips only from above (``min(dW, delta_max)``); we clip symmetrically, as the issue asks,
so that a large cost rise cannot throw the parameters arbitrarily far in the other direction.

With bounds (PID gains are >= 0), the perturbed candidate is projected into them and the
perturbation actually evaluated, ``z' = proj(w + z) - w``, is the one used in alpha; the updated
parameters are projected too. Without bounds this is exactly Table 1.

Options from the random-search literature, each off by default (the defaults are Table 1):

``antithetic``
    Mirrored sampling: evaluate ``w + z`` and ``w - z`` instead of ``w`` and ``w + z``, and use
    ``alpha = (J(w + z) - J(w - z)) z / 2``. The halving keeps ``E[alpha] = sigma^2 grad J`` as in
    the one-sided form, so ``eta`` means the same; the estimate has no error from the curvature of
    J along z (Brockhoff et al. 2010, "Mirrored sampling and sequential selection for evolution
    strategies"; Salimans et al. 2017, "Evolution strategies as a scalable alternative to
    reinforcement learning"; Mania et al. 2018, ARS). J(w) itself is then not evaluated.
``directions``
    b perturbations per iteration, alpha averaged over them: the variance of the step falls as
    1/b for b times the evaluations (Spall 1992's averaged SPSA gradient; ARS's b directions).
``scale_by_cost_std``
    Divide alpha by the standard deviation of the costs evaluated in the iteration, as Augmented
    Random Search (Mania, Guy and Recht 2018, "Simple random search provides a competitive
    approach to reinforcement learning", V1 step with sigma_R) does. The step no longer depends on
    the scale of J: ``eta * alpha / std`` is of the order of ``eta * z``, so a useful eta is then
    larger than Table 1's. An iteration whose costs are all equal makes no step.

With bounds, the antithetic pair is projected too, and ``d = (proj(w + z) - proj(w - z)) / 2``
replaces z (it equals z when nothing is clipped).
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from lccfw.learners.base import Candidate, Learner, LearnerOptions

__all__ = ["WeightPerturbation", "WeightPerturbationOptions"]


class WeightPerturbationOptions(LearnerOptions):
    sigma: float = Field(0.032, gt=0, description="standard deviation of the perturbation z")
    eta: float = Field(0.05, gt=0, le=1, description="step size")
    delta_max: float = Field(0.02, gt=0, le=1, description="each step component is clipped to [-delta_max, delta_max]")
    antithetic: bool = Field(False, description="evaluate w + z and w - z (mirrored sampling) instead of w and w + z")
    directions: int = Field(1, ge=1, le=1000, description="perturbation directions per iteration (alpha is their mean)")
    scale_by_cost_std: bool = Field(False, description="divide alpha by the std of the iteration's costs (ARS)")


class WeightPerturbation(Learner):
    name = "wp"
    Options = WeightPerturbationOptions
    options: WeightPerturbationOptions

    def ask(self) -> list[Candidate]:
        o = self.options
        # one draw per direction, in order: with one direction this is exactly Table 1's draw
        zs = [self.rng.normal(0.0, o.sigma, size=self.x.shape) for _ in range(o.directions)]
        if o.antithetic:
            candidates = []
            for z in zs:
                candidates += [
                    Candidate(self.project(self.x + z), "plus"),
                    Candidate(self.project(self.x - z), "minus"),
                ]
        else:
            candidates = [Candidate(self.x.copy(), "current")]
            candidates += [Candidate(self.project(self.x + z), "perturbed") for z in zs]
        return candidates

    def _update(self, candidates: list[Candidate], costs: np.ndarray) -> None:
        o = self.options
        if o.antithetic:
            plus, minus = candidates[0::2], candidates[1::2]
            terms = [
                0.5 * (jp - jm) * (0.5 * (p.x - m.x)) for p, m, jp, jm in zip(plus, minus, costs[0::2], costs[1::2])
            ]
        else:
            j = costs[0]
            # the perturbation actually evaluated (after projection into the bounds)
            terms = [(jz - j) * (c.x - self.x) for c, jz in zip(candidates[1:], costs[1:])]
        alpha = terms[0] if len(terms) == 1 else np.mean(terms, axis=0)
        if o.scale_by_cost_std:
            spread = float(np.std(costs))
            alpha = alpha / spread if spread > 0 else np.zeros_like(alpha)
        step = np.clip(-o.eta * alpha, -o.delta_max, o.delta_max)
        self.x = self.project(self.x + step)
