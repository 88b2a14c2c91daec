"""The open-loop sequences of ``lccfw robots check --behaviour``: the same velocity commands on the
task joints from standing in every engine, and how far the engines' robots part.

A task joint whose motion drags a planted foot over the floor (a hip or knee alone, both feet
down, every other joint held) leaves the outcome to each engine's friction and contact
compliance: the engines part by millimetres even on gentle sines, and on larger ones the robot
tips over, in each engine at its own moment. The *judged* sequence (:func:`judged_commands`)
therefore moves the task joints only along motions that drag no foot (:func:`no_slip_projection`);
the *falling* sequence (:func:`open_loop_commands`) is the check's sequence of before 26 Dec 2026,
compared up to the first fall of any engine for information.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lccfw.core.description import RobotDescription
from lccfw.sim.falls import FallChecker
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.robot import InitialState, Robot

__all__ = [
    "OpenLoopComparison",
    "OpenLoopTrace",
    "compare",
    "farther_limit_signs",
    "judged_commands",
    "judged_open_loop",
    "no_slip_projection",
    "open_loop",
    "open_loop_commands",
]

OPEN_LOOP_S = 4.0  # [s] of each open-loop sequence
OPEN_LOOP_SPEED = 0.3  # [rad/s] peak command of a task joint in the open-loop sequences (before the projection)
OPEN_LOOP_PERIOD = 4.0  # [s] of their sines
LIMIT_MARGIN = 0.05  # [rad] the judged sequence keeps each task joint this far inside its limits
#: the sizes the judged sequence is tried at, largest first, until no engine's robot falls on it
JUDGED_SCALES = (1.0, 0.5, 0.25)


def farther_limit_signs(description: RobotDescription, joints: Sequence[str]) -> np.ndarray:
    """Per joint, +1 where its upper limit is at least as far from the standing pose as its lower
    limit, else -1: the direction a test command moves it (never into a limit it stands at)."""
    q0 = description.standing_q()
    names = description.joint_names
    signs = []
    for name in joints:
        info, q = description.joint(name), q0[names.index(name)]
        signs.append(1.0 if info.upper - q >= q - info.lower else -1.0)
    return np.array(signs)


def no_slip_projection(description: RobotDescription, joints: Sequence[str]) -> np.ndarray:
    """The orthogonal projector (n, n) onto the task-joint velocities that move no planted foot
    over the floor relative to the others, to first order at the standing pose: the velocities
    for which some motion of the base keeps every sole corner of every foot from moving
    horizontally (a foot may roll onto an edge or lift; the robot then tilts as one body). For
    humanoid25 and mini13 it keeps ``back_roll`` and moves the left hip and knee together, the
    knee 1.7 times as fast, so that the foot stays under the hip; alone, either drags the foot.
    With one foot, nothing is dragged: every velocity is kept."""
    model = CenterOfMassModel(description)
    q0, names = description.standing_q(), description.joint_names
    base0, level = description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0])
    eps = 1e-6

    def corners(base: np.ndarray, quat: np.ndarray, q: np.ndarray) -> np.ndarray:
        model.com(base, quat, q)
        return np.concatenate([model.sole_corners(foot)[:, :2].ravel() for foot in description.feet])

    c0 = corners(base0, level, q0)
    base_columns = [(corners(base0 + eps * e, level, q0) - c0) / eps for e in np.eye(3)]
    base_columns += [(corners(base0, np.r_[0.5 * eps * e, 1.0], q0) - c0) / eps for e in np.eye(3)]
    joint_columns = []
    for name in joints:
        q = q0.copy()
        q[names.index(name)] += eps
        joint_columns.append((corners(base0, level, q) - c0) / eps)
    base_j = np.array(base_columns).T
    joint_j = np.array(joint_columns).T.reshape(-1, len(joints))
    # the corner motions no base motion makes: the feet moving relative to each other
    u, sv, _ = np.linalg.svd(base_j, full_matrices=False)
    u = u[:, sv > 1e-9]
    relative = joint_j - u @ (u.T @ joint_j)
    _, sv, vt = np.linalg.svd(relative, full_matrices=True)
    drags = vt[: int(np.sum(sv > 1e-4))]  # velocities moving a corner by 0.1 mm per rad or more
    return np.eye(len(joints)) - drags.T @ drags


def judged_commands(
    description: RobotDescription, joints: Sequence[str], control_dt: float, duration: float = OPEN_LOOP_S
) -> np.ndarray:
    """The judged open-loop sequence (k, len(joints)) [rad/s]: every task joint commanded
    :data:`OPEN_LOOP_SPEED` sin(2 pi t / :data:`OPEN_LOOP_PERIOD`) towards its farther limit (out
    and back to standing over one period), projected by :func:`no_slip_projection`, and scaled
    down where needed to keep every task joint :data:`LIMIT_MARGIN` inside its limits."""
    t = np.arange(int(round(duration / control_dt))) * control_dt
    signs = farther_limit_signs(description, joints)
    v = OPEN_LOOP_SPEED * np.sin(2 * np.pi * t[:, None] / OPEN_LOOP_PERIOD) * signs[None, :]
    v = v @ no_slip_projection(description, joints).T
    excursion = np.cumsum(v, axis=0) * control_dt
    q0 = description.standing_q()[[description.joint_names.index(j) for j in joints]]
    lower = np.array([description.joint(j).lower for j in joints]) + LIMIT_MARGIN
    upper = np.array([description.joint(j).upper for j in joints]) - LIMIT_MARGIN
    scale = 1.0
    for up, down, room_up, room_down in zip(
        excursion.max(axis=0, initial=0.0), -excursion.min(axis=0, initial=0.0), upper - q0, q0 - lower
    ):
        if up > 1e-12:
            scale = min(scale, max(room_up, 0.0) / up)
        if down > 1e-12:
            scale = min(scale, max(room_down, 0.0) / down)
    return v * scale


def open_loop_commands(n_joints: int, control_dt: float, duration: float = OPEN_LOOP_S) -> np.ndarray:
    """The falling open-loop sequence [rad/s]: one :data:`OPEN_LOOP_SPEED` sine per task joint,
    phases pi / 3 apart. Each joint alone drags a planted foot; humanoid25 and mini13 tip over on
    it in both engines (the check's only sequence until 26 Dec 2026; reported, not judged)."""
    t = np.arange(int(round(duration / control_dt))) * control_dt
    phase = np.arange(n_joints)[None, :] * np.pi / 3
    return OPEN_LOOP_SPEED * np.sin(2 * np.pi * t[:, None] / OPEN_LOOP_PERIOD + phase)


class OpenLoopTrace(NamedTuple):
    theta: np.ndarray  # (k + 1, n) task joint angles [rad], the start first
    com: np.ndarray  # (k + 1, 3) Pinocchio CoM [m]
    fell: bool  # came to the ground (a link that is no foot on the floor, or the CoM low)
    first_fall: int | None  # first sample on the ground or with the CoM outside the support polygon


def open_loop(
    robot: Robot, checker: FallChecker, start: InitialState, joints: Sequence[str], commands: np.ndarray
) -> OpenLoopTrace:
    """``commands`` (k, len(joints)) [rad/s] applied open loop from ``start``: the task joint angles
    and the CoM of every sample, whether the robot came to the ground, and the first sample at which
    it fell: on the ground, or tipping (its CoM outside the support polygon, or no foot down)."""
    obs = robot.reset(start, velocity_joints=joints)
    idx = robot.joint_indices(joints)
    status = checker(obs)
    theta, com, fell = [obs.q[idx]], [status.com], status.on_ground
    first = 0 if status.on_ground or status.unsupported else None
    for k, v in enumerate(commands, start=1):
        robot.apply(v)
        robot.step()
        obs = robot.observe()
        status = checker(obs)
        fell = fell or status.on_ground
        if first is None and (status.on_ground or status.unsupported):
            first = k
        theta.append(obs.q[idx])
        com.append(status.com)
    return OpenLoopTrace(np.array(theta), np.array(com), bool(fell), first)


@dataclass(frozen=True)
class OpenLoopComparison:
    """One open-loop sequence in every engine, compared with the first engine over the samples
    before the first fall of any engine."""

    judged: bool  # whether its differences are held to BEHAVIOUR_LIMITS
    duration: float  # [s] of the sequence
    reach: dict[str, float]  # task joint -> its commanded angle farthest from standing, from standing [rad]
    fall_s: dict[str, float | None]  # engine -> when it fell [s] (None: it did not)
    fell: dict[str, bool]  # engine -> came to the ground
    compared_s: float  # [s] compared: up to the first fall of any engine, else the whole sequence
    rms_angle: dict[str, float]  # engine after the first -> RMS task-joint angle difference to the first [rad]
    max_angle: dict[str, float]  # [rad]
    rms_com: dict[str, float]  # RMS CoM distance to the first engine's [m]
    scale: float = 1.0  # of the commands, :data:`JUDGED_SCALES`
    larger_fall_s: dict[str, float | None] | None = None  # engine -> fall [s] at the next larger scale

    def to_json(self) -> dict:
        return {
            "judged": self.judged,
            "scale": self.scale,
            "larger_fall_s": self.larger_fall_s,
            "duration_s": self.duration,
            "reach_rad": self.reach,
            "fall_s": self.fall_s,
            "fell": self.fell,
            "compared_s": self.compared_s,
            "rms_rad": self.rms_angle,
            "max_rad": self.max_angle,
            "com_rms_m": self.rms_com,
        }


def judged_open_loop(
    robots: dict[str, tuple[Robot, FallChecker]], start: InitialState, joints: Sequence[str], commands: np.ndarray
) -> tuple[dict[str, OpenLoopTrace], float, dict[str, OpenLoopTrace] | None]:
    """The judged sequence in every engine (name -> robot and its fall checker), at the largest of
    :data:`JUDGED_SCALES` at which no engine's robot falls (else the smallest): the traces, the
    scale, and the traces at the next larger scale (``None`` at full size)."""
    larger = None
    for scale in JUDGED_SCALES:
        traces = {
            e: open_loop(robot, checker, start, joints, scale * commands) for e, (robot, checker) in robots.items()
        }
        if all(tr.first_fall is None for tr in traces.values()) or scale == JUDGED_SCALES[-1]:
            return traces, scale, larger
        larger = traces
    raise AssertionError("unreachable")


def compare(
    traces: dict[str, OpenLoopTrace],
    commands: np.ndarray,
    joints: Sequence[str],
    control_dt: float,
    *,
    judged: bool,
    scale: float = 1.0,
    larger: dict[str, OpenLoopTrace] | None = None,
) -> OpenLoopComparison:
    """The :class:`OpenLoopComparison` of one sequence's traces (engine -> trace, the reference
    first), ``commands`` as run; ``scale`` and the traces at the next ``larger`` one, where tried."""
    engines = list(traces)
    ref = traces[engines[0]]
    falls = [tr.first_fall for tr in traces.values() if tr.first_fall is not None]
    cut = max(min(falls, default=len(ref.theta)), 1)  # the start sample is the same in every engine
    excursion = np.cumsum(commands, axis=0) * control_dt
    far = np.abs(excursion).argmax(axis=0) if len(excursion) else np.zeros(len(joints), dtype=int)
    reach = {j: float(excursion[far[k], k]) if len(excursion) else 0.0 for k, j in enumerate(joints)}
    others = {e: traces[e] for e in engines[1:]}

    def fall_s(tr: OpenLoopTrace) -> float | None:
        return None if tr.first_fall is None else tr.first_fall * control_dt

    return OpenLoopComparison(
        judged=judged,
        duration=len(commands) * control_dt,
        reach=reach,
        fall_s={e: fall_s(tr) for e, tr in traces.items()},
        fell={e: tr.fell for e, tr in traces.items()},
        compared_s=(cut - 1) * control_dt,
        rms_angle={e: float(np.sqrt(np.mean((tr.theta[:cut] - ref.theta[:cut]) ** 2))) for e, tr in others.items()},
        max_angle={e: float(np.max(np.abs(tr.theta[:cut] - ref.theta[:cut]))) for e, tr in others.items()},
        rms_com={
            e: float(np.sqrt(np.mean(np.sum((tr.com[:cut] - ref.com[:cut]) ** 2, axis=1)))) for e, tr in others.items()
        },
        scale=scale,
        larger_fall_s=None if larger is None else {e: fall_s(tr) for e, tr in larger.items()},
    )
