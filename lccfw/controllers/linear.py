"""Layer 2: linear coordination ``v_t = W u_t`` (the paper's eq. 11), starting from ``W0 = I``."""

from __future__ import annotations

import numpy as np

from lccfw.controllers.base import Layer

__all__ = ["LinearLayer"]


class LinearLayer(Layer):
    """``v = W u``; ``W[i, j]`` is the weight of joint j's PID in the velocity of motor i.

    Parameters are ``W`` flattened row-major; view ``W`` (n, n). Initial parameters: the identity,
    so the first coordination tried is the PIDs acting alone (the paper's direct solution).
    """

    family = "linear"
    role = "layer2"

    def initial_params(self) -> np.ndarray:
        return np.eye(self.n).ravel()

    def views(self) -> dict[str, np.ndarray]:
        return {"W": self.params.reshape(self.n, self.n)}

    def reset(self) -> None:
        pass

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return self.params.reshape(self.n, self.n) @ self.check_input(u)
