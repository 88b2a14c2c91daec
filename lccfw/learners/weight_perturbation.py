"""Weight perturbation (Jabri and Flower 1992), exactly as the paper's Table 1.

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
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from lccfw.learner import Candidate, Learner, LearnerOptions

__all__ = ["WeightPerturbation", "WeightPerturbationOptions"]


class WeightPerturbationOptions(LearnerOptions):
    sigma: float = Field(0.032, gt=0, description="standard deviation of the perturbation z")
    eta: float = Field(0.05, gt=0, le=1, description="step size")
    delta_max: float = Field(0.02, gt=0, le=1, description="each step component is clipped to [-delta_max, delta_max]")


class WeightPerturbation(Learner):
    name = "wp"
    Options = WeightPerturbationOptions
    options: WeightPerturbationOptions

    def ask(self) -> list[Candidate]:
        z = self.rng.normal(0.0, self.options.sigma, size=self.x.shape)
        perturbed = self.project(self.x + z)
        self._z = perturbed - self.x
        return [Candidate(self.x.copy(), "current"), Candidate(perturbed, "perturbed")]

    def _update(self, candidates: list[Candidate], costs: np.ndarray) -> None:
        j, jz = costs
        alpha = (jz - j) * self._z
        step = np.clip(-self.options.eta * alpha, -self.options.delta_max, self.options.delta_max)
        self.x = self.project(self.x + step)
