"""``pdgrav``: per-joint PD on the position error plus a learned gain on the joint's gravity torque.

lccfw's robots are driven through velocity motors (the command is a velocity [rad/s], the motor
torque is limited to 10 N m), so a gravity torque cannot be applied as a torque. Here it acts
through the velocity command as a feed-forward term with a learned gain per joint::

    u_i = kp_i e_i + kd_i (e_i - e_i,prev) + kg_i g_i(x)

- ``e = theta* - theta`` [rad], the derivative per control step as in the paper's eq. 9 (no
  derivative kick at the first step), no integral term: gravity compensation takes the place of
  the integral's usual job, removing the steady error that the load on a joint causes.
- ``g_i(x)`` [N m] is the torque joint i must exert to hold still everything beyond it against
  gravity, with the base held: the joint's entry of Pinocchio's generalized gravity
  (``computeGeneralizedGravity``, RNEA with zero velocity and acceleration) on a free-flyer model
  of the robot, in the observed state (every joint angle and the base orientation). For the
  one-leg task that is exact for the parts that matter: the back carries the upper body, and the
  left hip and knee carry the lifted leg. For a stance-leg joint it ignores the floor's reaction.
- ``kg_i`` [rad/s per N m] turns that torque into a velocity bias. It starts at 0, so the layer
  starts as the PD layer (= the pid family with ki = 0, bit for bit), and learning decides how
  much of the gravity term to use. On MuJoCo's velocity servo (torque = kv (v* - v), kv = 10 N m
  s/rad) ``kg = 1/kv = 0.1`` makes the term the gravity torque itself at standstill; PyBullet's
  velocity motor is a constraint that tracks the velocity up to its torque limit, so there the
  term is a velocity bias proportional to the load.

Parameters per joint ``[kp, kd, kg]``, joint-major; views ``gains`` (n, 3), ``kp``, ``kd``,
``kg``. ``kp`` and ``kd`` are bounded at 0 with ``nonnegative`` (the default); ``kg`` is free.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pinocchio as pin
from pydantic import Field

from lccfw import Layer, LayerContext, LayerOptions, Observation
from lccfw.exceptions import InvalidConfig, LccfwError

__all__ = ["PDGravityLayer", "PDGravityOptions", "gravity_model"]


class PDGravityOptions(LayerOptions):
    initial_gains: tuple[float, float, float] = Field(
        (0.5, 0.0, 0.0), description="[kp, kd, kg] every joint starts from"
    )
    nonnegative: bool = Field(True, description="keep kp and kd >= 0 while learning (kg is free)")


@lru_cache(maxsize=8)
def gravity_model(urdf: str) -> pin.Model:
    """Pinocchio model of a URDF with a free-flyer base (cached: layers are built per episode)."""
    return pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())


class PDGravityLayer(Layer):
    """``u = kp e + kd (e - e_prev) + kg g(x)``, g the RNEA gravity torque [N m] (module docstring)."""

    family = "pdgrav"
    role = "layer1"
    Options = PDGravityOptions
    options: PDGravityOptions

    def __init__(self, n: int, options: PDGravityOptions | None = None) -> None:
        super().__init__(n, options)
        self._prev = np.zeros(self.n)
        self._first = True
        self._tau: np.ndarray | None = None
        self._model: pin.Model | None = None

    def initial_params(self) -> np.ndarray:
        return np.tile(np.asarray(self.options.initial_gains, dtype=float), self.n)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lower = np.full((self.n, 3), -np.inf)
        if self.options.nonnegative:
            lower[:, :2] = 0.0
        return lower.ravel(), np.full(self.params.size, np.inf)

    def views(self) -> dict[str, np.ndarray]:
        gains = self.params.reshape(self.n, 3)
        return {"gains": gains, "kp": gains[:, 0], "kd": gains[:, 1], "kg": gains[:, 2]}

    def bind(self, context: LayerContext) -> None:
        if len(context.joints) != self.n:
            raise InvalidConfig(
                f"pdgrav layer with n={self.n} bound to {len(context.joints)} joints: {list(context.joints)}"
            )
        model = gravity_model(str(context.description.urdf))
        names = context.description.joint_names
        for name in names:
            if not model.existJointName(name):
                raise InvalidConfig(f"joint '{name}' is not in Pinocchio's model of {context.description.urdf.name}")
        self._q_idx = np.array([model.joints[model.getJointId(j)].idx_q for j in names])
        self._v_idx = np.array([model.joints[model.getJointId(j)].idx_v for j in context.joints])
        self._model, self._data = model, model.createData()
        self._cfg = pin.neutral(model)

    def gravity_torque(self, obs: Observation) -> np.ndarray:
        """The gravity torque [N m] on each of the layer's joints in the observed state."""
        if self._model is None:
            raise LccfwError("the pdgrav layer needs bind(LayerContext) before it can compute gravity torques")
        cfg = self._cfg
        cfg[:3] = obs.base_position
        quat = np.asarray(obs.base_quat_xyzw, dtype=float)
        cfg[3:7] = quat / np.linalg.norm(quat)  # Pinocchio's free flyer is (x, y, z, qx, qy, qz, qw), like lccfw
        cfg[self._q_idx] = obs.q
        return pin.computeGeneralizedGravity(self._model, self._data, cfg)[self._v_idx].copy()

    def reset(self) -> None:
        self._prev[:] = 0.0
        self._first = True
        self._tau = None

    def observe(self, obs: Observation) -> None:
        self._tau = self.gravity_torque(obs)

    def __call__(self, e: np.ndarray) -> np.ndarray:
        e = self.check_input(e)
        if self._tau is None:
            raise LccfwError("the pdgrav layer reads the robot state: call observe(obs) before each call")
        if self._first:
            self._prev[:] = e
            self._first = False
        g = self.params.reshape(self.n, 3)
        u = g[:, 0] * e + g[:, 1] * (e - self._prev) + g[:, 2] * self._tau
        self._prev[:] = e
        return u
