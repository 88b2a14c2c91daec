"""Controller layers and their stack.

A :class:`Layer` maps a vector to a vector and owns a flat float64 parameter vector with named
views (``kp``, ``W`` ...) for people. A :class:`Controller` is a stack of layers applied in order:
in the paper's LCC, layer 1 is one PID per joint on the position error (eq. 9) and layer 2 mixes
the PID outputs into motor velocity commands (eq. 11, ``v = W u``). Each layer family declares
which of the two slots it fills (:attr:`Layer.role`); the two are chosen independently
(``controller.layer1`` / ``controller.layer2``).

A layer that needs more than its input vector (a gravity term needs every joint angle and the base
orientation) overrides :meth:`Layer.bind` and :meth:`Layer.observe`; layers that do not are never
called with the robot state, so their arithmetic is exactly that of ``layer(x)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from lccfw.core.exceptions import ShapeError

if TYPE_CHECKING:
    from lccfw.core.description import RobotDescription
    from lccfw.sim.robot import Observation

__all__ = ["Layer", "LayerContext", "LayerOptions", "Controller", "ROLES"]

#: the controller slots a layer family can fill (:attr:`Layer.role`)
ROLES = ("layer1", "layer2")
_FLOAT64 = np.dtype(np.float64)


class LayerOptions(BaseModel):
    """Options of a layer family, from the ``[controller.layer1_options]`` (or layer2) table."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


@dataclass(frozen=True)
class LayerContext:
    """What a layer may know about the robot it drives (given to :meth:`Layer.bind`)."""

    description: RobotDescription  # the robot: URDF path, joints, feet (see lccfw.sim.robot)
    joints: tuple[str, ...]  # the joints of the layer's n inputs and outputs, in order


class Layer(ABC):
    """One layer of a controller.

    Call order::

        layer = Family(n, options)      # params = initial_params()
        layer.bind(context)             # once, before the first episode (no-op unless overridden)
        for each episode:
            layer.reset()
            for each control step:
                layer.observe(obs)      # only for families that override observe()
                y = layer(x)            # x, y: float vectors of length n

    ``params`` is a flat float64 vector; ``set_params`` copies into it, so views returned by
    :meth:`views` stay valid.

    ``role`` says which slot of the controller the family fills:

    - ``"layer1"``: one feedback law per joint on its position error ``e = theta* - theta``
      [rad]; the output u is a velocity-like command [rad/s] that layer 2 mixes. Stage 1 learns
      it joint by joint (n = 1) and stage 2 runs it on all task joints, so its parameters must be
      joint-major and separable: the parameters (and bounds) of an n-joint layer are those of n
      one-joint layers, concatenated in joint order.
    - ``"layer2"``: a coordination layer mapping the n layer-1 outputs u to the n motor velocity
      commands v [rad/s], learned in stage 2. Its initial parameters should give ``v = u``
      exactly (the paper's direct solution ``W0 = I``), which is what the baseline measures.

    State-aware layers: a family that needs the robot state overrides :meth:`bind` (to learn
    which robot and which joints it drives) and :meth:`observe` (called with the control step's
    :class:`~lccfw.sim.robot.Observation` right before ``__call__``). Families that do not override
    :meth:`observe` are never passed the observation.
    """

    #: registered family name (set by subclasses)
    family: ClassVar[str] = ""
    #: the controller slot the family fills: "layer1" or "layer2" (see the class docstring)
    role: ClassVar[Literal["layer1", "layer2"] | str] = ""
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

    def bind(self, context: LayerContext) -> None:  # noqa: B027 (a default that does nothing, by design)
        """Learn which robot and joints the layer drives (once, before the first episode).

        lccfw's experiment calls it for every layer it builds; the default does nothing.
        """

    def observe(self, obs: Observation) -> None:  # noqa: B027 (a default that does nothing, by design)
        """The robot state of this control step, right before ``__call__`` (override to use it).

        Only called for families that override it; ``obs.q`` is in the order of
        ``context.description.joint_names``.
        """

    @classmethod
    def observes(cls) -> bool:
        """Whether the family overrides :meth:`observe` (the episode then passes the state)."""
        return cls.observe is not Layer.observe

    def check_input(self, x: np.ndarray) -> np.ndarray:
        """``x`` as a float array, or a :class:`~lccfw.core.exceptions.ShapeError` if it is not (n,)."""
        if type(x) is np.ndarray and x.dtype == _FLOAT64 and x.shape == (self.n,):
            return x  # what np.asarray returns for it, without the call (once per layer and step)
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ShapeError(
                f"{self.family} layer with n={self.n} takes an input of shape ({self.n},), got shape {x.shape}"
            )
        return x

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
    :meth:`bind`, :meth:`reset` and :meth:`observe` forward to the layers (``observe`` only to
    those that read the state; :attr:`observes` says whether any does).
    """

    def __init__(self, layers: Sequence[Layer]) -> None:
        if not layers:
            raise ShapeError("a controller needs at least one layer")
        for a, b in zip(layers, layers[1:]):
            if a.n != b.n:
                raise ShapeError(f"layer sizes do not chain: {a.family} has n={a.n}, {b.family} has n={b.n}")
        self.layers = list(layers)
        self.n = layers[0].n
        self._observers = [layer for layer in self.layers if layer.observes()]
        #: True when a layer reads the robot state: the episode then calls :meth:`observe`
        self.observes = bool(self._observers)

    def bind(self, context: LayerContext) -> None:  # noqa: B027 (a default that does nothing, by design)
        for layer in self.layers:
            layer.bind(context)

    def reset(self) -> None:
        for layer in self.layers:
            layer.reset()

    def observe(self, obs: Observation) -> None:  # noqa: B027 (a default that does nothing, by design)
        for layer in self._observers:
            layer.observe(obs)

    @property
    def params(self) -> np.ndarray:
        return np.concatenate([layer.params for layer in self.layers])

    def set_params(self, flat: np.ndarray | Sequence[float]) -> None:
        flat = np.asarray(flat, dtype=np.float64)
        sizes = [layer.n_params for layer in self.layers]
        if flat.shape != (sum(sizes),):
            raise ShapeError(
                f"controller takes {sum(sizes)} parameters ({' + '.join(map(str, sizes))}), got shape {flat.shape}"
            )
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
