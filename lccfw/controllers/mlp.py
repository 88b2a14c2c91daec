"""Layer 2: a nonlinear coordination ``v = u + W2 tanh(W1 u / s + b1) + b2`` (a small tanh network).

The paper's architecture admits any parameterised coordination function ``v_i = f_i(u_1..u_n)``
(section 2); this is the nonlinear one. It is residual around the direct solution: with ``W2`` and
``b2`` zero (their initial value) the layer is exactly ``v = u``, so learning starts where the
paper's linear layer starts (``W0 = I``) and the baseline episode is bit for bit the same.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from lccfw.controllers.base import Layer, LayerOptions

__all__ = ["MLPLayer", "MLPOptions"]


class MLPOptions(LayerOptions):
    width: int = Field(8, ge=1, description="number of tanh hidden units")
    input_scale: float = Field(
        1.0,
        gt=0,
        description="[rad/s] the PID outputs u are divided by it before W1: tanh is nearly linear for "
        "|W1 u / input_scale| < 1 and saturates beyond 2",
    )
    init_seed: int = Field(0, ge=0, description="seed of the deterministic initial W1 (not the run's seed)")
    init_scale: float = Field(1.0, ge=0, description="initial W1 entries are normal with std init_scale / sqrt(n)")


class MLPLayer(Layer):
    """``v = u + W2 tanh(W1 u / s + b1) + b2`` with ``s = input_scale`` [rad/s].

    Shapes, for n joints and ``width`` = h hidden units: ``W1`` (h, n), ``b1`` (h,), ``W2`` (n, h),
    ``b2`` (n,). Parameters are ``[W1 row-major, b1, W2 row-major, b2]``, ``h n + h + n h + n`` of
    them (59 for n = 3, h = 8); views ``W1``, ``b1``, ``W2``, ``b2``.

    Initial parameters: ``W1`` normal with standard deviation ``init_scale / sqrt(n)`` drawn from
    ``numpy.random.default_rng(init_seed)`` (the same for every run, whatever the run's seed), and
    ``b1 = W2 = b2 = 0``. So ``v = u`` exactly at the start, and the hidden units already respond to
    u: a perturbation of ``W2`` changes the command at once (with ``W1 = 0`` too, the first
    perturbations of ``W1`` would change nothing, and search would start on a flat plateau).

    Input scale: u is a PID output read as a velocity [rad/s]. With the default gains it is about
    ``0.5 * 1.5 = 0.75`` rad/s at the first step and shrinks as the joints converge; motors are
    limited to 6 rad/s. ``input_scale = 1`` keeps ``W1 u / s`` of order one over that range, in the
    region where tanh bends but does not saturate. Near u = 0 the layer acts as the linear layer
    with ``W = I + W2 diag(1 - tanh(b1)^2) W1 / s`` (see :meth:`jacobian`).
    """

    family = "mlp"
    role = "layer2"
    Options = MLPOptions
    options: MLPOptions

    def _sizes(self) -> tuple[int, int]:
        return self.options.width, self.n

    def initial_params(self) -> np.ndarray:
        h, n = self._sizes()
        rng = np.random.default_rng(self.options.init_seed)
        w1 = rng.normal(0.0, self.options.init_scale / np.sqrt(n), size=(h, n))
        return np.concatenate([w1.ravel(), np.zeros(h), np.zeros(n * h), np.zeros(n)])

    def views(self) -> dict[str, np.ndarray]:
        h, n = self._sizes()
        p = self.params
        a, b, c = h * n, h * n + h, 2 * h * n + h
        return {"W1": p[:a].reshape(h, n), "b1": p[a:b], "W2": p[b:c].reshape(n, h), "b2": p[c:]}

    def reset(self) -> None:
        pass

    def __call__(self, u: np.ndarray) -> np.ndarray:
        u = self.check_input(u)
        v = self.views()
        hidden = np.tanh(v["W1"] @ (u / self.options.input_scale) + v["b1"])
        return u + (v["W2"] @ hidden + v["b2"])

    def jacobian(self, u: np.ndarray | None = None) -> np.ndarray:
        """``dv/du`` (n, n) at ``u`` (default 0): the linear coordination the layer acts as there."""
        u = np.zeros(self.n) if u is None else self.check_input(u)
        v = self.views()
        slope = 1.0 - np.tanh(v["W1"] @ (u / self.options.input_scale) + v["b1"]) ** 2
        return np.eye(self.n) + (v["W2"] * slope) @ v["W1"] / self.options.input_scale
