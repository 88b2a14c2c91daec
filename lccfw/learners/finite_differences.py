"""Finite-difference gradient descent: each parameter perturbed on its own by its own step.

Each iteration estimates the gradient of J at the current parameters w, coordinate by coordinate,
and takes the same clipped step as weight perturbation::

    forward:  g_i = (J(w + h_i e_i) - J(w)) / h_i                 n + 1 evaluations
    central:  g_i = (J(w + h_i e_i) - J(w - h_i e_i)) / (2 h_i)   2 n + 1 evaluations
    dW        = clip(-eta g, -delta_max, delta_max)
    w        <- w + dW

J(w) is evaluated at every iteration in both variants, as weight perturbation's Table 1 does: it
is the learning curve of the iterate, and the forward difference needs it. The paper's section 3
calls the numerical gradient "not evident" and picks weight perturbation instead; finite
differences is that numerical gradient, the classical baseline of policy-gradient methods (Peters
and Schaal 2008, "Reinforcement learning of motor skills with policy gradients", section 3.1;
Spall 2003, "Introduction to Stochastic Search and Optimization", chapter 6).

``eta`` has other units than in weight perturbation, whose ``alpha = (J(w + z) - J(w)) z`` has
expectation ``sigma^2 grad J``. The default ``eta = 0.05 * 0.032**2 = 5.12e-5`` is Table 1's eta
times sigma^2, so that, on average, both learners take the same step from the same point; the
default step ``h = 0.032`` is Table 1's sigma. ``step`` is one value for every parameter or one
per parameter (a list as long as the parameter vector).

With bounds (PID gains are >= 0), the probes are projected into them and the difference is taken
over the distance actually probed; a coordinate that cannot move either way gets g_i = 0. At a
lower bound of 0 the central variant therefore becomes a forward difference for that coordinate.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from lccfw.core.exceptions import ShapeError
from lccfw.learners.base import Candidate, Learner, LearnerOptions

__all__ = ["FiniteDifferences", "FiniteDifferencesOptions"]


class FiniteDifferencesOptions(LearnerOptions):
    variant: Literal["forward", "central"] = Field(
        "forward", description="forward (n + 1) or central (2 n + 1) differences"
    )
    step: float | list[float] = Field(
        0.032, description="probe step h [parameter units], one value or one per parameter"
    )
    eta: float = Field(
        0.05 * 0.032**2, gt=0, description="step size on the gradient (default: Table 1's eta * sigma^2)"
    )
    delta_max: float = Field(0.02, gt=0, le=1, description="each step component is clipped to [-delta_max, delta_max]")

    @field_validator("step")
    @classmethod
    def _positive(cls, v: float | list[float]) -> float | list[float]:
        values = [v] if isinstance(v, float | int) else v
        if not values or any(not np.isfinite(h) or h <= 0 for h in values):
            raise ValueError(f"learner.step must be finite and > 0 (one value, or one per parameter), got {v}")
        return v


class FiniteDifferences(Learner):
    name = "fd"
    deterministic = True
    Options = FiniteDifferencesOptions
    options: FiniteDifferencesOptions

    def __init__(self, x0: np.ndarray, **kwargs) -> None:
        super().__init__(x0, **kwargs)
        step = np.asarray(self.options.step, dtype=np.float64)
        if step.ndim == 1 and step.size != self.x.size:
            raise ShapeError(
                f"learner.step has {step.size} values, but the parameters being learned have {self.x.size}: "
                "give one step, or one per parameter"
            )
        self.h = np.broadcast_to(step, self.x.shape).copy()

    def _probe(self, i: int, sign: float) -> np.ndarray:
        x = self.x.copy()
        x[i] += sign * self.h[i]
        return self.project(x)

    def ask(self) -> list[Candidate]:
        candidates = [Candidate(self.x.copy(), "current")]
        for i in range(self.x.size):
            candidates.append(Candidate(self._probe(i, +1.0), f"plus{i}"))
            if self.options.variant == "central":
                candidates.append(Candidate(self._probe(i, -1.0), f"minus{i}"))
        return candidates

    def _update(self, candidates: list[Candidate], costs: np.ndarray) -> None:
        n = self.x.size
        g = np.zeros(n)
        if self.options.variant == "forward":
            for i in range(n):
                dx = candidates[1 + i].x[i] - self.x[i]
                g[i] = (costs[1 + i] - costs[0]) / dx if dx != 0 else 0.0
        else:
            for i in range(n):
                p, m = 1 + 2 * i, 2 + 2 * i
                dx = candidates[p].x[i] - candidates[m].x[i]
                g[i] = (costs[p] - costs[m]) / dx if dx != 0 else 0.0
        self.gradient = g
        step = np.clip(-self.options.eta * g, -self.options.delta_max, self.options.delta_max)
        self.x = self.project(self.x + step)
