"""What the engines do with one robot (``lccfw robots check --behaviour``): the same commands in
every engine, and the targets they must meet.

- **Joint response**: every joint commanded :data:`RESPONSE_SPEED` towards its farther limit for
  :data:`RESPONSE_STEPS` control periods, the base held; it must move the way it is commanded.
- **Standing**: 2 s with every joint held; the robot must stay up.
- **Hold and tracking** (:func:`hold_and_track`): a zero command held under load, a velocity
  command tracked (:data:`BEHAVIOUR_LIMITS`).
- **Open loop** (:mod:`lccfw.analysis.open_loop`): two command sequences on the task joints from
  standing, each compared with the first engine up to the first fall of any engine. The *judged*
  one moves the task joints out and back along motions that drag no planted foot; its differences
  must stay within :data:`BEHAVIOUR_LIMITS`. The *falling* one (the check's only sequence until
  26 Dec 2026) tips humanoid25 and mini13 over; it is reported, not judged.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass

import numpy as np

from lccfw.analysis.goal_posture import sign_change
from lccfw.analysis.open_loop import (
    OPEN_LOOP_SPEED,
    OpenLoopComparison,
    OpenLoopTrace,
    compare,
    farther_limit_signs,
    judged_commands,
    judged_open_loop,
    no_slip_projection,
    open_loop,
    open_loop_commands,
)
from lccfw.core.description import RobotDescription
from lccfw.core.plugins import get_registry
from lccfw.sim.falls import FallChecker
from lccfw.sim.kinematics import CenterOfMassModel
from lccfw.sim.robot import InitialState, Robot

__all__ = [
    "BEHAVIOUR_LIMITS",
    "BehaviourReport",
    "behaviour",
    "format_behaviour",
    "hold_and_track",
    "load_cases",
    "one_leg_state",
    "response_commands",
    "tracking_command",
]

RESPONSE_SPEED = 0.5  # [rad/s] commanded in the joint-response test, towards each joint's farther limit
RESPONSE_STEPS = 10  # control periods of the joint-response command
STANDING_S = 2.0  # [s] of the standing test
HOLD_S = 12.0  # [s] of zero command in the hold test (one episode)
TRACK_SPEED = 0.5  # [rad/s] commanded in the tracking test
TRACK_STEPS = 20  # control periods of the tracking command; the velocity is measured over the second half
#: the actuator targets: hold drift [rad], relative tracking error, open-loop difference between engines [rad], [m]
BEHAVIOUR_LIMITS = {
    "hold_drift_rad": 0.01,
    "step_tracking_error": 0.05,
    "open_loop_rms_rad": 0.03,
    "open_loop_com_rms_m": 0.003,
}


def one_leg_state(
    description: RobotDescription, joints: Sequence[str], setpoints: Sequence[float], lifted_foot: str
) -> InitialState | None:
    """A static stance on the foot that is not ``lifted_foot``, with the task joints at their set
    points (for humanoid25: back at 0.4 rad, left hip and knee at 1.5 rad, the left foot in the air).

    The stance leg's highest and lowest roll joints (axes along the world x axis at the standing
    pose: hip and ankle roll) are turned by +a and -a, which keeps the sole parallel to the pelvis
    and shifts the pelvis sideways; ``a`` puts the CoM projection over the sole's centre line.
    The base is level, with the stance sole on the floor. ``None`` when the robot has no single
    stance foot or no two roll joints in its stance leg (the case is then not checked)."""
    stance = [f for f in description.feet if f != lifted_foot]
    if len(stance) != 1 or lifted_foot not in description.feet:
        return None
    foot = stance[0]
    model = CenterOfMassModel(description)
    names = description.joint_names
    q = description.standing_q()
    for name, target in zip(joints, setpoints):
        q[names.index(name)] = target
    level = np.array([0.0, 0.0, 0.0, 1.0])
    chain = description.joints_above(foot)  # the joints from the stance foot up to the base
    model.com(np.zeros(3), level, q)
    pin_model, data = model.model, model.data
    rolls = [
        j
        for j in reversed(chain)
        if abs((data.oMi[pin_model.getJointId(j.name)].rotation @ np.asarray(j.axis, dtype=float))[0]) > 0.99
    ]
    if len(rolls) < 2:
        return None
    top, bottom = names.index(rolls[0].name), names.index(rolls[-1].name)

    def lateral_offset(a: float) -> tuple[float, np.ndarray]:
        trial = q.copy()
        trial[top] += a
        trial[bottom] -= a
        com = model.com(np.zeros(3), level, trial)
        return float(com[1] - model.sole_corners(foot)[:, 1].mean()), trial

    a = sign_change(lambda a: lateral_offset(a)[0], -0.5, 0.5)  # the offset is monotonic in a over this range
    if a is None:
        return None
    _, q1 = lateral_offset(a)
    sole_z = model.sole_corners(foot)[:, 2].min()
    return InitialState(np.array([0.0, 0.0, -sole_z]), level, q1)


def load_cases(
    description: RobotDescription,
    joints: Sequence[str],
    setpoints: Sequence[float],
    suspended: Sequence[str],
    *,
    lifted_foot: str | None = None,
    suspension_height: float = 0.1,
) -> dict[str, InitialState]:
    """The loaded cases of the actuator checks: standing on both feet; the base held with the
    suspended task joints at their set points (for humanoid25: hip and knee at 1.5 rad, the leg's
    weight on the hip); and, given the ``lifted_foot``, standing on the other foot with every task
    joint at its set point (:func:`one_leg_state`: the whole weight on one leg's held joints and on
    one sole's contacts, the posture the task ends in)."""
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    q0 = description.standing_q()
    q1 = q0.copy()
    for name, target in zip(joints, setpoints):
        if name in suspended:
            q1[description.joint_names.index(name)] = target
    cases = {
        "standing": InitialState(description.standing_base_position.copy(), quat, q0),
        "suspended_setpoints": InitialState(
            description.standing_base_position + [0.0, 0.0, suspension_height], quat.copy(), q1, fixed_base=True
        ),
    }
    one_leg = one_leg_state(description, joints, setpoints, lifted_foot) if lifted_foot is not None else None
    if one_leg is not None:
        cases["one_leg"] = one_leg
    return cases


def _tilt(quat_xyzw: np.ndarray, reference_xyzw: np.ndarray) -> float:
    """Angle [rad] between the base's up axes of two orientations."""

    def up(qt: np.ndarray) -> np.ndarray:
        x, y, z, w = qt / np.linalg.norm(qt)
        return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])

    return float(np.arccos(np.clip(up(quat_xyzw) @ up(reference_xyzw), -1.0, 1.0)))


#: hold-drift entries beside the task joints: every other (held) joint, and the base's tilt (free base)
HELD_JOINTS, BASE_TILT = "held joints", "base tilt"
#: load cases whose velocity tracking is measured (a tracking command on one leg would topple the robot)
TRACKED_CASES = ("standing", "suspended_setpoints")


def hold_and_track(
    robot,
    description: RobotDescription,
    joints: Sequence[str],
    cases: dict[str, InitialState],
    *,
    hold_s: float = HOLD_S,
    track: bool = True,
) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, float]]]:
    """Per load case: the drift over :data:`HOLD_S` of a zero command of every task joint, of the
    held joints (the largest, ``"held joints"``) and, with a free base, the largest tilt of the base
    from its start (``"base tilt"``); and per task joint of the :data:`TRACKED_CASES`, the relative
    error of the joint velocity reached under its command (:func:`tracking_command`), averaged over
    the second half of :data:`TRACK_STEPS` control periods. ``hold_s`` shortens the hold,
    ``track=False`` skips the tracking (for benchmarks)."""
    projector = no_slip_projection(description, joints)
    idx = robot.joint_indices(joints)
    held = np.setdiff1d(np.arange(len(robot.joint_names)), idx)
    dt = robot.control_dt
    drift: dict[str, dict[str, float]] = {}
    tracking: dict[str, dict[str, float]] = {}
    for case, state in cases.items():
        start = robot.reset(state, velocity_joints=joints)
        tilt = 0.0
        for _ in range(int(round(hold_s / dt))):
            robot.apply(np.zeros(len(joints)))
            robot.step()
            if not state.fixed_base:
                tilt = max(tilt, _tilt(robot.observe().base_quat_xyzw, start.base_quat_xyzw))
        end = robot.observe()
        drift[case] = dict(zip(joints, np.abs(end.q[idx] - start.q[idx]).tolist()))
        drift[case][HELD_JOINTS] = float(np.max(np.abs(end.q[held] - start.q[held]), initial=0.0))
        if not state.fixed_base:
            drift[case][BASE_TILT] = tilt
        if not track or case not in TRACKED_CASES:
            continue
        tracking[case] = {}
        for k, name in enumerate(joints):
            start = robot.reset(state, velocity_joints=joints).q[idx[k]]
            v = tracking_command(description, joints, k, start, None if state.fixed_base else projector)
            if v is None:
                continue
            angles = []
            for _ in range(TRACK_STEPS):
                robot.apply(v)
                robot.step()
                angles.append(robot.observe().q[idx[k]])
            half = TRACK_STEPS // 2
            reached = (angles[-1] - angles[half - 1]) / ((TRACK_STEPS - half) * dt)
            tracking[case][name] = float(abs(reached - v[k]) / abs(v[k]))
    return drift, tracking


def tracking_command(
    description: RobotDescription, joints: Sequence[str], k: int, start: float, projector: np.ndarray | None
) -> np.ndarray | None:
    """The tracking test's command of task joint ``k`` [rad/s], standing at ``start``: towards its
    farther limit; with the robot on its feet (a ``projector``, :func:`no_slip_projection`), along
    the motion of the task joints that moves joint ``k`` and drags no foot (for humanoid25's and
    mini13's hip: the knee with it, 1.7 times as fast), the fastest joint at :data:`TRACK_SPEED`.
    Alone, the hip would drag the planted heel: mini13's 4 N m hip then sits at its torque limit
    (0.04 rad/s for a while, 13 % off on PyBullet). ``None`` where every motion of joint ``k`` drags
    a foot (a stance leg's hip roll: it is tracked with the base held only); with the base held,
    only joint ``k`` moves, at :data:`TRACK_SPEED`."""
    info = description.joint(joints[k])
    sign = 1.0 if info.upper - start >= start - info.lower else -1.0
    direction = np.zeros(len(joints))
    direction[k] = 1.0
    if projector is not None:
        if abs(projector[k, k]) <= 1e-3:
            return None
        direction = projector[:, k] / projector[k, k]
    return sign * TRACK_SPEED * direction / np.max(np.abs(direction))


def response_commands(description: RobotDescription) -> dict[str, float]:
    """Joint -> the joint-response command [rad/s]: :data:`RESPONSE_SPEED` towards its farther limit."""
    signs = farther_limit_signs(description, description.joint_names)
    return {j: float(s * RESPONSE_SPEED) for j, s in zip(description.joint_names, signs)}


@dataclass(frozen=True)
class BehaviourReport:
    engines: tuple[str, ...]
    joint_response: dict[str, dict[str, float]]  # joint -> engine -> angle change [rad] for its command
    response_command: dict[str, float]  # joint -> the command [rad/s], towards its farther limit
    standing: dict[str, bool]  # engine -> stayed standing with every joint held
    open_loop: OpenLoopComparison  # the judged sequence
    falling: OpenLoopComparison  # the falling sequence: reported, not judged
    hold_drift: dict[
        str, dict[str, dict[str, float]]
    ]  # engine -> load case -> task joint, "held joints", "base tilt" -> |drift| over HOLD_S [rad]
    step_tracking: dict[
        str, dict[str, dict[str, float]]
    ]  # engine -> load case -> task joint -> relative velocity error

    def failures(self) -> list[str]:
        """Every target this report misses, one phrase each naming the engine, and the joints or
        the load case: a joint that moved against its command, a robot that did not stand, a
        hold or tracking target (:data:`BEHAVIOUR_LIMITS`) missed, the judged open-loop sequence
        further from the first engine's than its limits."""
        out = []
        for engine in self.engines:
            wrong = [
                f"{j} {v[engine]:+.4f} rad for {self.response_command[j]:+g} rad/s"
                for j, v in self.joint_response.items()
                if v[engine] * self.response_command[j] <= 0
            ]
            if wrong:
                out.append(f"joint response sign on {engine}: {', '.join(wrong)}")
        out += [
            f"standing on {e}: falls within {STANDING_S:g} s, every joint held"
            for e, ok in self.standing.items()
            if not ok
        ]
        for engine in self.engines:
            for kind, table in (("hold_drift_rad", self.hold_drift), ("step_tracking_error", self.step_tracking)):
                for case, values in table[engine].items():
                    worst = max(values, key=values.get, default=None)
                    if worst is not None and values[worst] > BEHAVIOUR_LIMITS[kind]:
                        out.append(
                            f"{kind} on {engine}, {case}: {worst} {values[worst]:.4f} > {BEHAVIOUR_LIMITS[kind]:g}"
                        )
        ol, ref = self.open_loop, self.engines[0]
        span = "" if ol.compared_s >= ol.duration else f" over the {ol.compared_s:.2f} s before a fall"
        for engine in self.engines[1:]:
            for kind, table in (("open_loop_rms_rad", ol.rms_angle), ("open_loop_com_rms_m", ol.rms_com)):
                if table[engine] > BEHAVIOUR_LIMITS[kind]:
                    out.append(
                        f"{kind} on {engine} against {ref}{span}: {table[engine]:.4f} > {BEHAVIOUR_LIMITS[kind]:g}"
                    )
        return out

    def to_json(self) -> dict:
        """The machine-readable report (``lccfw robots check --behaviour --format json``)."""
        ol = self.open_loop
        return {
            "engines": list(self.engines),
            "reference_engine": self.engines[0],
            "limits": dict(BEHAVIOUR_LIMITS),
            "hold_drift_rad": self.hold_drift,
            "step_tracking_error": self.step_tracking,
            "open_loop_rms_rad": ol.rms_angle,
            "open_loop_max_rad": ol.max_angle,
            "open_loop_com_rms_m": ol.rms_com,
            "open_loop_fell": ol.fell,
            "open_loop": ol.to_json(),
            "open_loop_falling": self.falling.to_json(),
            "joint_response_rad": self.joint_response,
            "joint_response_command_rad_s": self.response_command,
            "standing": self.standing,
            "failures": self.failures(),
        }


def behaviour(
    description: RobotDescription,
    backends: Sequence[str],
    joints: Sequence[str],
    *,
    setpoints: Sequence[float] | None = None,
    suspended: Sequence[str] = (),
    lifted_foot: str | None = None,
    options: dict[str, object] | None = None,
    physics_dt: float = 0.004,
    control_dt: float = 0.032,
) -> BehaviourReport:
    """Run the same commands in every engine: joint responses, standing, the actuators' hold and
    tracking under load (on one leg too, given the task's ``lifted_foot``), the two open-loop
    sequences. ``options`` are backend options by engine name."""
    registry = get_registry()
    cases = load_cases(
        description,
        joints,
        setpoints if setpoints is not None else [0.0] * len(joints),
        suspended,
        lifted_foot=lifted_foot,
    )
    drift: dict[str, dict[str, dict[str, float]]] = {}
    track: dict[str, dict[str, dict[str, float]]] = {}
    base = description.standing_base_position
    quat = np.array([0.0, 0.0, 0.0, 1.0])
    q0 = description.standing_q()
    standing_state = InitialState(base.copy(), quat, q0.copy())
    held = InitialState(base + [0.0, 0.0, 0.1], quat, q0.copy(), fixed_base=True)
    sequences = {
        "judged": judged_commands(description, joints, control_dt),
        "falling": open_loop_commands(len(joints), control_dt),
    }
    command = response_commands(description)
    response: dict[str, dict[str, float]] = {j: {} for j in description.joint_names}
    standing: dict[str, bool] = {}
    falling: dict[str, OpenLoopTrace] = {}
    robots: dict[str, tuple[Robot, FallChecker]] = {}
    with ExitStack() as stack:
        for name in backends:
            cls = registry.load("backend", name)
            options_ = (options or {}).get(name)
            robot = stack.enter_context(
                cls(description, physics_dt=physics_dt, control_dt=control_dt, options=options_)
            )
            checker = FallChecker(description, robot.joint_names)
            robots[name] = (robot, checker)
            drift[name], track[name] = hold_and_track(robot, description, joints, cases)
            for k, joint in enumerate(description.joint_names):
                robot.reset(held, velocity_joints=[joint])
                for _ in range(RESPONSE_STEPS):
                    robot.apply(np.array([command[joint]]))
                    robot.step()
                response[joint][name] = float(robot.observe().q[k] - q0[k])
            robot.reset(standing_state, velocity_joints=[])
            ok = True
            for _ in range(int(round(STANDING_S / control_dt))):
                robot.step()
                status = checker(robot.observe())
                ok = ok and not status.on_ground and not status.unsupported
            standing[name] = bool(ok)
            falling[name] = open_loop(robot, checker, standing_state, joints, sequences["falling"])
        judged, scale, larger = judged_open_loop(robots, standing_state, joints, sequences["judged"])
    return BehaviourReport(
        engines=tuple(backends),
        joint_response=response,
        response_command=command,
        standing=standing,
        open_loop=compare(
            judged, scale * sequences["judged"], joints, control_dt, judged=True, scale=scale, larger=larger
        ),
        falling=compare(falling, sequences["falling"], joints, control_dt, judged=False),
        hold_drift=drift,
        step_tracking=track,
    )


def _open_loop_line(title: str, ol: OpenLoopComparison, engines: Sequence[str]) -> str:
    falls = [f"{e} at {t:.2f} s" for e, t in ol.fall_s.items() if t is not None]
    line = f"{title}; falls: {', '.join(falls) if falls else 'none'}"
    if len(engines) < 2:
        return line + "; one engine: nothing to compare"
    span = "the whole sequence" if ol.compared_s >= ol.duration else f"the {ol.compared_s:.2f} s before the first fall"
    return (
        line
        + f"; difference to {engines[0]} over {span}: "
        + "; ".join(
            f"{n}: RMS angle {ol.rms_angle[n]:.4f} rad (max {ol.max_angle[n]:.4f}), RMS CoM {ol.rms_com[n] * 1000:.2f} mm"
            for n in engines[1:]
        )
    )


def format_behaviour(report: BehaviourReport, joints: Sequence[str]) -> str:
    e = report.engines
    seconds = RESPONSE_STEPS * 0.032
    lines = [
        f"joint response to {RESPONSE_SPEED} rad/s towards the farther limit, base held [rad] "
        f"(ideal {RESPONSE_SPEED * seconds:.3f} after {RESPONSE_STEPS} control periods of 0.032 s):"
    ]
    width = max(len(j) for j in report.joint_response)
    lines.append("  " + "joint".ljust(width) + "  command" + "".join(f"  {n:>9}" for n in e))
    for joint, values in report.joint_response.items():
        lines.append(
            "  "
            + joint.ljust(width)
            + f"  {report.response_command[joint]:+7.1f}"
            + "".join(f"  {values[n]:+9.4f}" for n in e)
        )
    lines.append(
        f"standing {STANDING_S:g} s with every joint held: "
        + ", ".join(f"{n} {'stands' if report.standing[n] else 'FALLS'}" for n in e)
    )
    ol, fa = report.open_loop, report.falling
    reach = ", ".join(f"{j} {v:+.2f}" for j, v in ol.reach.items())
    still = max(map(abs, ol.reach.values()), default=0.0) < 1e-6
    motion = (
        "no motion of the task joints leaves the feet in place: the robot stands still"
        if still
        else f"the task joints out and back along motions that drag no foot, farthest {reach} rad"
    )
    if ol.larger_fall_s is not None:
        fell = ", ".join(f"{n} at {t:.2f} s" for n, t in ol.larger_fall_s.items() if t is not None)
        motion += f"; scaled to {ol.scale:g} of full size, at {ol.scale * 2:g} it falls: {fell}"
    lines.append(_open_loop_line(f"open loop, judged ({ol.duration:g} s from standing: {motion})", ol, e))
    lines.append(
        _open_loop_line(
            f"open loop, not judged ({fa.duration:g} s of {OPEN_LOOP_SPEED} rad/s sines on {', '.join(joints)}, "
            "phases pi/3 apart, the sequence judged until 26 Dec 2026)",
            fa,
            e,
        )
    )
    lines.append(
        f"actuators under load (limits: drift {BEHAVIOUR_LIMITS['hold_drift_rad']:g} rad over {HOLD_S:g} s of zero command, "
        f"tracking error {BEHAVIOUR_LIMITS['step_tracking_error']:.0%} of the command, {TRACK_SPEED} rad/s; "
        "standing, along a motion that drags no foot):"
    )
    for n in e:
        for case in report.hold_drift[n]:
            drift = ", ".join(f"{j} {v:.4f}" for j, v in report.hold_drift[n][case].items())
            tracked = report.step_tracking[n].get(case)
            track = ", ".join(f"{j} {v:.1%}" for j, v in (tracked or {}).items())
            untracked = [j for j in joints if tracked is not None and j not in tracked]
            track += f" (not tracked: {', '.join(untracked)}, every motion of it drags a foot)" if untracked else ""
            lines.append(f"  {n:<9} {case:<20} drift [rad]: {drift}" + (f"; tracking error: {track}" if track else ""))
    return "\n".join(lines)
