"""The Task: which joints move to which set points, for how long, and what it costs."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from lccfw.core.exceptions import InvalidConfig

__all__ = ["Task"]


@dataclass(frozen=True)
class Task:
    """A set-point task on some joints of a robot (the paper's 'dynamical task', section 2).

    Cost of an episode (the paper's eq. 10 with its sign typo fixed: the learner *minimises* the
    squared position errors plus the squared velocities), summed over the control steps
    t = 0 .. T of the episode and over the task joints::

        J = sum_i [ error_weight * sum_t (theta*_i - theta_i^t)^2 + velocity_weight * sum_t (dtheta_i^t)^2 ]
            + fall_penalty_per_s * time_on_ground_s

    Units: errors [rad], velocities [rad/s], so with the default weights 1 and 1 both terms are
    read as plain numbers per 32 ms sample, as in the paper. With exponential convergence
    e(t) = e0 exp(-k t) the two terms are e0^2/(2 k dt) and k e0^2/(2 dt): the unweighted sum is
    lowest at k = 1/s, a moderate speed, which is why the paper's weighting of 1 is kept.

    With ``end_on_fall`` the simulation stops at the control step where the episode has fallen
    (a non-foot link or a low CoM on the floor, or the CoM unsupported for ``max_unsupported_s``):
    the squared errors and velocities are summed over the simulated samples only, and every
    remaining sample counts as time on the ground (its recorded state is the pose of the fall). A
    robot on the floor cannot get up in this task; what its joints would do lying there is not
    simulated, so it is not charged either.

    With ``setpoint_ramp_s`` > 0 the controller's reference is ramped, the task is not: at
    control step t the position errors the controller sees are ``reference(t) - theta``, where
    the reference moves linearly from ``ramp_from`` (the standing angles of the task joints) at
    t = 0 to the set points at ``setpoint_ramp_s`` and stays there (:meth:`references`). The
    cost above, the goal and the hold are measured against the set points themselves. 0 s (the
    default) is the paper's step: the reference is the set points from the first step on.
    """

    joints: tuple[str, ...]
    setpoints: tuple[float, ...]  # [rad]
    duration: float  # [s]
    control_dt: float  # [s]
    error_weight: float = 1.0
    velocity_weight: float = 1.0
    fall_penalty_per_s: float = 100.0
    lifted_foot: str = "left_foot"
    goal_tolerance_rad: float = 0.1  # the goal: every task joint this close to its set point at T [rad]
    end_on_fall: bool = False  # end the simulation at the fall; the rest is charged as time on the ground
    #: the held goal (docs/modelling.md, "The goal is a stand that holds"): at T the robot is at rest
    #: (every task joint at most ``rest_joint_speed_rad_s`` fast, the CoM's horizontal speed at
    #: most ``rest_com_speed_m_s``), and the same controller simulated ``hold_s`` past T keeps the stand
    #: (on the stance foot alone, every task joint within the goal tolerance, the CoM at least
    #: ``goal_margin_m`` inside the stance sole). 0 s: judged at T alone. Never part of the cost.
    hold_s: float = 0.0  # [s]
    goal_margin_m: float = 0.0  # [m]
    rest_joint_speed_rad_s: float = np.inf  # [rad/s]
    rest_com_speed_m_s: float = np.inf  # [m/s]
    #: the set-point ramp: the controller's reference goes linearly from ``ramp_from`` to the set
    #: points over this long (0: the paper's step; see :meth:`references`)
    setpoint_ramp_s: float = 0.0  # [s]
    ramp_from: tuple[float, ...] = ()  # [rad] the ramp's start, one per task joint (() : all 0)

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.setpoints):
            raise InvalidConfig(
                f"task.joints has {len(self.joints)} entries but task.setpoints has {len(self.setpoints)}"
            )
        if len(set(self.joints)) != len(self.joints):
            raise InvalidConfig(f"task.joints lists a joint twice: {list(self.joints)}")
        if not (np.isfinite(self.setpoint_ramp_s) and self.setpoint_ramp_s >= 0):
            raise InvalidConfig(f"task.setpoint_ramp_s must be a finite time >= 0 s, got {self.setpoint_ramp_s}")
        if self.ramp_from and len(self.ramp_from) != len(self.joints):
            raise InvalidConfig(
                f"the set-point ramp starts from {len(self.ramp_from)} angles for {len(self.joints)} task joints"
            )

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.control_dt))

    @property
    def hold_steps(self) -> int:
        """Control steps simulated past T for the hold check (at least ``hold_s``)."""
        return int(np.ceil(self.hold_s / self.control_dt - 1e-9))

    @property
    def targets(self) -> np.ndarray:
        return np.asarray(self.setpoints, dtype=float)

    @property
    def ramp_steps(self) -> int:
        """Control steps whose reference is on the ramp, not yet the set points (0 without a ramp):
        those with t * control_dt < ``setpoint_ramp_s``, at most the episode's."""
        return min(self.n_steps, self._ramp_length())

    def _ramp_length(self) -> int:
        if self.setpoint_ramp_s <= 0:
            return 0
        return int(np.ceil(self.setpoint_ramp_s / self.control_dt - 1e-9))

    def references(self, n_steps: int | None = None) -> np.ndarray:
        """The controller's reference [rad] at control steps 0 .. k-1 on the ramp, shape (k, joints),
        for an episode of ``n_steps`` steps (default: the task's): ``ramp_from + a (set points -
        ramp_from)`` with a = t control_dt / setpoint_ramp_s; every later step's reference is
        :attr:`targets` itself. Empty (k = 0) without a ramp."""
        steps = self.n_steps if n_steps is None else n_steps
        k = min(steps, self._ramp_length())
        start = np.asarray(self.ramp_from, dtype=float) if self.ramp_from else np.zeros(len(self.joints))
        if k == 0:
            return np.empty((0, len(self.joints)))
        a = np.arange(k, dtype=float)[:, None] * (self.control_dt / self.setpoint_ramp_s)
        return start + a * (self.targets - start)

    def subset(self, joints: Sequence[str]) -> Task:
        """The same task restricted to some of its joints (stage 1 learns one joint at a time)."""
        index = [self.joints.index(j) for j in joints]
        ramp_from = tuple(self.ramp_from[i] for i in index) if self.ramp_from else ()
        return replace(
            self, joints=tuple(joints), setpoints=tuple(self.setpoints[i] for i in index), ramp_from=ramp_from
        )

    def joint_costs(self, theta: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
        """Per-joint cost (eq. 10) of angle and velocity samples of shape (T + 1, n_joints)."""
        err = self.targets - theta
        return self.error_weight * np.sum(err * err, axis=0) + self.velocity_weight * np.sum(dtheta * dtheta, axis=0)

    def sample_cost(self, theta: np.ndarray, dtheta: np.ndarray) -> float:
        """The eq. 10 cost of one sample (angles and velocities of the task joints), summed over
        the joints: ``float(joint_costs(theta[None], dtheta[None]).sum())`` bit for bit. On fewer
        than 8 joints (numpy sums those one after the other from 0.0) it is computed in floats, the
        same operations in the same order; a subclass's own ``joint_costs`` is called as it is."""
        if len(self.setpoints) >= 8 or type(self).joint_costs is not Task.joint_costs:
            return float(self.joint_costs(theta[None, :], dtheta[None, :]).sum())
        ew, vw, total = self.error_weight, self.velocity_weight, 0.0
        for target, x, v in zip(self.setpoints, theta.tolist(), dtheta.tolist()):
            e = float(target) - x
            total += ew * (e * e) + vw * (v * v)
        return total

    def fall_penalty(self, time_on_ground_s: float) -> float:
        return self.fall_penalty_per_s * time_on_ground_s
