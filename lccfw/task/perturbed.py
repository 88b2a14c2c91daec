"""An episode under a perturbed condition: the spec that carries it and the controller seen
through noisy sensors and a delayed actuator link."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lccfw.controllers.base import Controller
from lccfw.core.records import EpisodeSpec
from lccfw.sim.perturbations import Condition

__all__ = ["PerturbedSpec", "PerturbedController"]


@dataclass(frozen=True)
class PerturbedSpec(EpisodeSpec):
    """An :class:`EpisodeSpec` with the condition it runs under (what a robustness job sends)."""

    condition: Condition | None = None


class PerturbedController(Controller):
    """A controller seen through imperfect sensors and a slow actuator link: the errors it gets
    carry Gaussian noise of ``noise_std`` [rad] (a fresh, seeded stream at each :meth:`reset`),
    and its commands are applied ``delay`` calls late (zeros until the first arrives). The
    wrapped controller is otherwise unchanged (parameters, views and ``observe`` are its own)."""

    def __init__(self, inner: Controller, *, delay: int = 0, noise_std: float = 0.0, seed: int = 0) -> None:
        super().__init__(inner.layers)
        self.inner = inner
        self.delay = int(delay)
        self.noise_std = float(noise_std)
        self.seed = int(seed)
        self.observes = inner.observes
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._rng = np.random.default_rng(self.seed)
        self._queue = [np.zeros(self.n) for _ in range(self.delay)]

    def observe(self, obs: Any) -> None:
        self.inner.observe(obs)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.noise_std:
            # noise on the measured angle: the error theta* - (theta + n) = e - n
            x = x - self._rng.normal(0.0, self.noise_std, x.shape)
        v = self.inner(x)
        if not self.delay:
            return v
        self._queue.append(np.array(v, dtype=float))
        return self._queue.pop(0)
