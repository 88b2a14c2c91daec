"""Controller layers and their stack.

A :class:`Layer` maps a vector to a vector and owns a flat float64 parameter vector with named
views (``kp``, ``W`` ...) for people. A :class:`Controller` is a stack of layers applied in order:
in the paper's LCC, layer 1 is one PID per joint on the position error (eq. 9) and layer 2 mixes
the PID outputs into motor velocity commands (eq. 11, ``v = W u``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict

from lccfw.exceptions import ShapeError

__all__ = ["Layer", "LayerOptions", "Controller"]


class LayerOptions(BaseModel):
    """Options of a layer family, from the ``[controller.layer1_options]`` (or layer2) table."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Layer(ABC):
    """One layer of a controller.

    Call order: ``Layer(n, **options)`` -> ``reset()`` at the start of every episode ->
    ``__call__(x)`` once per control step. ``params`` is a flat float64 vector;
    ``set_params`` copies into it, so views returned by :meth:`views` stay valid.
    """

    #: registered family name (set by subclasses)
    family: ClassVar[str] = ""
    Options: ClassVar[type[LayerOptions]] = LayerOptions

    def __init__(self, n: int, options: LayerOptions | None = None) -> None:
        if n < 1:
            raise ShapeError(f"a layer needs at least one joint, got n={n}")
        self.n = int(n)
        self.options = options if options is not None else self.Options()
        self.params = np.array(self.initial_params(), dtype=np.float64)

    @abstractmethod
    def initial_params(self) -> np.ndarray:
        """The parameters a layer starts from (for the linear layer: W = I)."""

    @abstractmethod
    def views(self) -> dict[str, np.ndarray]:
        """Named views into :attr:`params` (writing a view writes the parameters)."""

    @abstractmethod
    def reset(self) -> None:
        """Clear any per-episode state (integrators, previous errors)."""

    @abstractmethod
    def __call__(self, x: np.ndarray) -> np.ndarray:
        """One control step: input vector of length n -> output vector of length n."""

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of the parameters (learners keep candidates inside them)."""
        return np.full(self.params.size, -np.inf), np.full(self.params.size, np.inf)

    @property
    def n_params(self) -> int:
        return self.params.size

    def set_params(self, flat: np.ndarray | Sequence[float]) -> None:
        flat = np.asarray(flat, dtype=np.float64)
        if flat.shape != self.params.shape:
            raise ShapeError(
                f"{self.family} layer with n={self.n} takes {self.params.size} parameters, got shape {flat.shape}"
            )
        self.params[...] = flat

    def describe(self) -> dict[str, Any]:
        """Parameters by name as nested lists, for records and summaries."""
        return {name: view.tolist() for name, view in self.views().items()}


class Controller:
    """A stack of layers, applied in order: ``y = layer_k(... layer_1(x))``.

    :attr:`params` concatenates the layers' parameters (a copy); :meth:`set_params` splits a
    flat vector back into the layers; :meth:`views` names them ``layer<i>.<view>``.
    """

    def __init__(self, layers: Sequence[Layer]) -> None:
        if not layers:
            raise ShapeError("a controller needs at least one layer")
        for a, b in zip(layers, layers[1:]):
            if a.n != b.n:
                raise ShapeError(f"layer sizes do not chain: {a.family} has n={a.n}, {b.family} has n={b.n}")
        self.layers = list(layers)
        self.n = layers[0].n

    def reset(self) -> None:
        for layer in self.layers:
            layer.reset()

    @property
    def params(self) -> np.ndarray:
        return np.concatenate([layer.params for layer in self.layers])

    def set_params(self, flat: np.ndarray | Sequence[float]) -> None:
        flat = np.asarray(flat, dtype=np.float64)
        sizes = [layer.n_params for layer in self.layers]
        if flat.shape != (sum(sizes),):
            raise ShapeError(f"controller takes {sum(sizes)} parameters ({' + '.join(map(str, sizes))}), got shape {flat.shape}")
        for layer, part in zip(self.layers, np.split(flat, np.cumsum(sizes)[:-1])):
            layer.set_params(part)

    def views(self) -> dict[str, np.ndarray]:
        return {f"layer{i + 1}.{name}": v for i, layer in enumerate(self.layers) for name, v in layer.views().items()}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        for layer in self.layers:
            x = layer(x)
        return x

    def describe(self) -> dict[str, Any]:
        return {f"layer{i + 1}": {"family": l.family, **l.describe()} for i, l in enumerate(self.layers)}
