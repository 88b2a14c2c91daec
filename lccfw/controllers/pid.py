"""Layer 1: one discrete PID per joint on its position error (the paper's eq. 9)."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from lccfw.controllers.base import Layer, LayerOptions

__all__ = ["PIDLayer"]


class PIDOptions(LayerOptions):
    initial_gains: tuple[float, float, float] = Field(
        (0.5, 0.0, 0.0),
        description="[kp, kd, ki] every joint's PID starts from before learning",
    )
    nonnegative: bool = Field(True, description="keep every gain >= 0 while learning")


class PIDLayer(Layer):
    """``u_t = kp e_t + kd (e_t - e_{t-1}) + ki sum_{j<=t} e_j`` with ``e = theta* - theta``.

    The input is the position error e [rad]; the output u is read as a velocity command [rad/s]
    (it is what layer 2 mixes into motor velocities). As in eq. 9 the derivative and integral are
    per control step, not divided or multiplied by the step length, so gains depend on the control
    period (32 ms in the paper). At the first step of an episode ``e_{t-1} = e_t`` (no derivative
    kick). Parameters are joint-major: ``[kp_0, kd_0, ki_0, kp_1, ...]``; views ``gains`` (n, 3),
    ``kp``, ``kd``, ``ki``.

    With ``nonnegative`` (the default) the gains are bounded below by 0. A negative integral gain
    is positive feedback: the command winds up to the velocity limit and the joint is thrown to its
    end stop, a cost cliff right next to the usual starting point ki = 0. The paper reports
    ``PID_2 = [0.765, 0.030, 0]``, an exact zero that unbounded Gaussian search would not produce,
    which suggests its gains were bounded at zero too.
    """

    family = "pid"
    role = "layer1"
    Options = PIDOptions

    def __init__(self, n: int, options: PIDOptions | None = None) -> None:
        super().__init__(n, options)
        # the previous error and the error sum, per joint, as Python floats: on a few joints the
        # arithmetic of a step costs less in floats than in numpy calls, and it is the same IEEE
        # arithmetic element by element (tested against the array formula)
        self._prev = [0.0] * self.n
        self._sum = [0.0] * self.n
        self._first = True

    def initial_params(self) -> np.ndarray:
        return np.tile(np.asarray(self.options.initial_gains, dtype=float), self.n)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lower = np.zeros(self.params.size) if self.options.nonnegative else np.full(self.params.size, -np.inf)
        return lower, np.full(self.params.size, np.inf)

    def views(self) -> dict[str, np.ndarray]:
        gains = self.params.reshape(self.n, 3)
        return {"gains": gains, "kp": gains[:, 0], "kd": gains[:, 1], "ki": gains[:, 2]}

    def reset(self) -> None:
        self._prev = [0.0] * self.n
        self._sum = [0.0] * self.n
        self._first = True

    def __call__(self, e: np.ndarray) -> np.ndarray:
        # u = kp e + kd (e - prev) + ki sum, evaluated in this order for each joint
        errors = self.check_input(e).tolist()
        if self._first:
            self._prev = errors
            self._first = False
        prev, total, g = self._prev, self._sum, self.params.tolist()
        u = []
        for i, x in enumerate(errors):
            s = total[i] + x
            total[i] = s
            k = 3 * i
            u.append(g[k] * x + g[k + 1] * (x - prev[i]) + g[k + 2] * s)
        self._prev = errors
        return np.array(u)
