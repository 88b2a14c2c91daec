"""Same robot, proven: what Pinocchio and every backend made of one robot description, side by side.

Each engine loads the URDF itself; the checks compare its own report (:meth:`Robot.model_info`,
after a reset to the standing pose) with Pinocchio's, quantity by quantity, against stated
tolerances. Any disagreement beyond a tolerance fails the check.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lccfw.core.description import RobotDescription, urdf_problems
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.plugins import get_registry
from lccfw.sim.falls import FallChecker
from lccfw.sim.kinematics import CenterOfMassModel, pinocchio_model_info, pose_problems
from lccfw.sim.robot import InitialState, ModelInfo, Robot

__all__ = [
    "TOLERANCES",
    "ParityCheck",
    "model_infos",
    "model_problems",
    "parity_checks",
    "format_report",
    "behaviour",
    "open_loop",
    "open_loop_commands",
]

#: quantity -> tolerance (absolute, in the quantity's unit)
TOLERANCES = {
    "total mass [kg]": 1e-6,
    "per-link masses [kg]": 1e-6,
    "CoM standing [m]": 1e-6,
    "per-link CoMs standing [m]": 1e-6,
    "joint names and order": 0.0,
    "joint limits [rad]": 1e-9,
    "joint axes (world) [-]": 1e-6,
    "actuator torque limits [N m]": 1e-9,
}


@dataclass(frozen=True)
class ParityCheck:
    quantity: str
    values: dict[str, str]  # engine -> printable value
    max_diff: float  # largest difference to Pinocchio over the engines
    tolerance: float

    @property
    def ok(self) -> bool:
        return self.max_diff <= self.tolerance


def model_infos(
    description: RobotDescription, backends: Sequence[str], *, physics_dt: float = 0.004, control_dt: float = 0.032
) -> dict[str, ModelInfo]:
    """Pinocchio's and each backend's model information in the standing pose."""
    base, quat, q = description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q()
    infos = {"pinocchio": pinocchio_model_info(CenterOfMassModel(description), base, quat, q)}
    registry = get_registry()
    for name in backends:
        cls = registry.load("backend", name)
        with cls(description, physics_dt=physics_dt, control_dt=control_dt) as robot:
            robot.reset(InitialState(base.copy(), quat.copy(), q.copy()), velocity_joints=[])
            infos[name] = robot.model_info()
    return infos


#: samples of the task motion checked for collisions, from the standing pose to the set points
TASK_MOTION_SAMPLES = 10


def model_problems(
    description: RobotDescription, task_joints: Sequence[str] = (), setpoints: Sequence[float] = ()
) -> list[str]:
    """Everything wrong with the robot files before any engine runs, one line each
    (:func:`lccfw.core.description.urdf_problems`, :func:`lccfw.sim.kinematics.pose_problems`): the collision check covers
    the standing pose and the task motion, the task joints moved from standing to their set points
    in :data:`TASK_MOTION_SAMPLES` equal steps (when the robot has every task joint)."""
    problems = urdf_problems(description)
    q0 = description.standing_q()
    poses = {"standing pose": q0}
    names = description.joint_names
    if task_joints and all(j in names for j in task_joints):
        idx = [names.index(j) for j in task_joints]
        for k in range(1, TASK_MOTION_SAMPLES + 1):
            q = q0.copy()
            q[idx] += k / TASK_MOTION_SAMPLES * (np.asarray(setpoints, dtype=float) - q0[idx])
            poses[f"task motion, {k}/{TASK_MOTION_SAMPLES} of the way to the set points"] = q
    try:
        model = CenterOfMassModel(description)
    except InvalidConfig as exc:
        return problems + [str(exc)]
    return problems + pose_problems(model, poses)


def _by_name(info: ModelInfo) -> dict[str, tuple[float, np.ndarray]]:
    return {n: (m, c) for n, m, c in zip(info.link_names, info.link_masses, info.link_coms_world)}


def parity_checks(infos: dict[str, ModelInfo]) -> list[ParityCheck]:
    ref = infos["pinocchio"]
    ref_links = _by_name(ref)
    checks = []

    def add(quantity: str, value, diff) -> None:
        values = {engine: value(info) for engine, info in infos.items()}
        worst = max((diff(info) for engine, info in infos.items() if engine != "pinocchio"), default=0.0)
        checks.append(ParityCheck(quantity, values, float(worst), TOLERANCES[quantity]))

    def link_diff(info: ModelInfo, k: int) -> float:
        links = _by_name(info)
        if set(links) != set(ref_links):
            return np.inf
        return max(float(np.max(np.abs(np.asarray(links[n][k]) - ref_links[n][k]))) for n in ref_links)

    add("total mass [kg]", lambda i: f"{i.total_mass:.6f}", lambda i: abs(i.total_mass - ref.total_mass))
    add("per-link masses [kg]", lambda i: f"{len(i.link_names)} links", lambda i: link_diff(i, 0))
    add(
        "CoM standing [m]",
        lambda i: "(" + ", ".join(f"{v:.5f}" for v in i.com) + ")",
        lambda i: float(np.max(np.abs(i.com - ref.com))),
    )
    add("per-link CoMs standing [m]", lambda i: f"{len(i.link_names)} links", lambda i: link_diff(i, 1))
    add(
        "joint names and order",
        lambda i: f"{len(i.joint_names)} joints" + ("" if i.joint_names == ref.joint_names else " (differ)"),
        lambda i: 0.0 if i.joint_names == ref.joint_names else np.inf,
    )

    def same_order(i: ModelInfo, field: str) -> float:
        if i.joint_names != ref.joint_names:
            return np.inf
        return float(np.max(np.abs(getattr(i, field) - getattr(ref, field))))

    add(
        "joint limits [rad]",
        lambda i: f"[{i.joint_lower.min():.2f}, {i.joint_upper.max():.2f}]",
        lambda i: max(same_order(i, "joint_lower"), same_order(i, "joint_upper")),
    )
    add(
        "joint axes (world) [-]",
        lambda i: f"{len(i.joint_axes_world)} axes",
        lambda i: same_order(i, "joint_axes_world"),
    )
    add(
        "actuator torque limits [N m]",
        lambda i: f"{i.joint_effort.min():g}..{i.joint_effort.max():g}",
        lambda i: same_order(i, "joint_effort"),
    )
    return checks


def format_report(checks: list[ParityCheck], infos: dict[str, ModelInfo], *, verbose: bool = False) -> str:
    engines = list(infos)
    header = ["quantity", *engines, "max diff", "tolerance", ""]
    rows = [header]
    for c in checks:
        rows.append(
            [
                c.quantity,
                *[c.values[e] for e in engines],
                f"{c.max_diff:.2e}",
                f"{c.tolerance:.0e}",
                "ok" if c.ok else "FAIL",
            ]
        )
    if verbose:
        for link in infos["pinocchio"].link_names:
            row = [f"  mass {link}"]
            for e in engines:
                m = _by_name(infos[e]).get(link)
                row.append("missing" if m is None else f"{m[0]:.4f}")
            rows.append(row + ["", "", ""])
        for k, joint in enumerate(infos["pinocchio"].joint_names):
            rows.append(
                [
                    f"  axis {joint}",
                    *[
                        "(" + ", ".join(f"{v + 0.0:+.2f}" for v in infos[e].joint_axes_world[k]) + ")"
                        if k < len(infos[e].joint_axes_world)
                        else "-"
                        for e in engines
                    ],
                    "",
                    "",
                    "",
                ]
            )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(r, widths)).rstrip() for r in rows)


# -- behaviour ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BehaviourReport:
    engines: tuple[str, ...]
    joint_response: dict[str, dict[str, float]]  # joint -> engine -> angle change [rad] for +v
    standing: dict[str, bool]  # engine -> stayed standing with every joint held
    open_loop_rms_angle: dict[str, float]  # engine -> RMS task-joint angle difference to the first engine [rad]
    open_loop_max_angle: dict[str, float]
    open_loop_rms_com: dict[str, float]  # [m]
    open_loop_fell: dict[str, bool]
    hold_drift: dict[
        str, dict[str, dict[str, float]]
    ]  # engine -> load case -> task joint, "held joints", "base tilt" -> |drift| over HOLD_S [rad]
    step_tracking: dict[
        str, dict[str, dict[str, float]]
    ]  # engine -> load case -> task joint -> relative velocity error

    def failures(self) -> list[str]:
        """The actuator targets this report misses (:data:`BEHAVIOUR_LIMITS`), one phrase each."""
        out = []
        for engine in self.engines:
            for kind, table in (("hold_drift_rad", self.hold_drift), ("step_tracking_error", self.step_tracking)):
                worst = max((v for case in table[engine].values() for v in case.values()), default=0.0)
                if worst > BEHAVIOUR_LIMITS[kind]:
                    out.append(f"{kind} {engine} {worst:.4f} > {BEHAVIOUR_LIMITS[kind]:g}")
        for engine in self.engines[1:]:
            for kind, table in (
                ("open_loop_rms_rad", self.open_loop_rms_angle),
                ("open_loop_com_rms_m", self.open_loop_rms_com),
            ):
                if table[engine] > BEHAVIOUR_LIMITS[kind]:
                    out.append(f"{kind} {engine} {table[engine]:.4f} > {BEHAVIOUR_LIMITS[kind]:g}")
        return out

    def to_json(self) -> dict:
        """The machine-readable report (``lccfw robots check --behaviour --format json``)."""
        others = self.engines[1:]
        return {
            "engines": list(self.engines),
            "reference_engine": self.engines[0],
            "limits": dict(BEHAVIOUR_LIMITS),
            "hold_drift_rad": self.hold_drift,
            "step_tracking_error": self.step_tracking,
            "open_loop_rms_rad": {e: self.open_loop_rms_angle[e] for e in others},
            "open_loop_max_rad": {e: self.open_loop_max_angle[e] for e in others},
            "open_loop_com_rms_m": {e: self.open_loop_rms_com[e] for e in others},
            "open_loop_fell": self.open_loop_fell,
            "joint_response_rad": self.joint_response,
            "standing": self.standing,
            "failures": self.failures(),
        }


RESPONSE_SPEED = 0.5  # [rad/s] commanded in the joint-response test, for 10 control periods
OPEN_LOOP_S = 4.0  # [s]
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
    by_child = {j.child: j for j in description.joints}
    chain, link = [], foot
    while link in by_child:  # the joints from the stance foot up to the base
        chain.append(by_child[link])
        link = by_child[link].parent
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

    lo, hi = -0.5, 0.5
    f_lo, f_hi = lateral_offset(lo)[0], lateral_offset(hi)[0]
    if np.sign(f_lo) == np.sign(f_hi):
        return None
    for _ in range(50):  # bisection: the offset is monotonic in a over this range
        mid = 0.5 * (lo + hi)
        f_mid, _ = lateral_offset(mid)
        if np.sign(f_mid) == np.sign(f_lo):
            lo, f_lo = mid, f_mid
        else:
            hi = mid
    _, q1 = lateral_offset(0.5 * (lo + hi))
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
    error of the joint velocity reached under a :data:`TRACK_SPEED` command (towards the farther
    joint limit; the other task joints commanded 0), averaged over the second half of
    :data:`TRACK_STEPS` control periods. ``hold_s`` shortens the hold, ``track=False`` skips the
    tracking (for benchmarks)."""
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
            info = description.joint(name)
            start = robot.reset(state, velocity_joints=joints).q[idx[k]]
            v = np.zeros(len(joints))
            v[k] = TRACK_SPEED if info.upper - start >= start - info.lower else -TRACK_SPEED
            angles = []
            for _ in range(TRACK_STEPS):
                robot.apply(v)
                robot.step()
                angles.append(robot.observe().q[idx[k]])
            half = TRACK_STEPS // 2
            reached = (angles[-1] - angles[half - 1]) / ((TRACK_STEPS - half) * dt)
            tracking[case][name] = float(abs(reached - v[k]) / TRACK_SPEED)
    return drift, tracking


def open_loop_commands(n_joints: int, control_dt: float, duration: float = OPEN_LOOP_S) -> np.ndarray:
    """A gentle, deterministic velocity sequence (one sine per joint, different phases) [rad/s]."""
    t = np.arange(int(round(duration / control_dt))) * control_dt
    phase = np.arange(n_joints)[None, :] * np.pi / 3
    return 0.3 * np.sin(2 * np.pi * t[:, None] / 4.0 + phase)


def open_loop(
    robot: Robot, checker: FallChecker, start: InitialState, joints: Sequence[str], commands: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool]:
    """``commands`` (k, len(joints)) [rad/s] applied open loop from ``start``: the task joint angles
    (k + 1, len(joints)) [rad] and the Pinocchio CoM (k + 1, 3) [m] of every sample, and whether
    the robot came to the ground."""
    obs = robot.reset(start, velocity_joints=joints)
    idx = robot.joint_indices(joints)
    theta, com, fell = [obs.q[idx]], [checker(obs).com], False
    for v in commands:
        robot.apply(v)
        robot.step()
        obs = robot.observe()
        status = checker(obs)
        fell = fell or status.on_ground
        theta.append(obs.q[idx])
        com.append(status.com)
    return np.array(theta), np.array(com), bool(fell)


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
    tracking under load (on one leg too, given the task's ``lifted_foot``), an open-loop sequence.
    ``options`` are backend options by engine name."""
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
    suspended = InitialState(base + [0.0, 0.0, 0.1], quat, q0.copy(), fixed_base=True)
    commands = open_loop_commands(len(joints), control_dt)
    response: dict[str, dict[str, float]] = {j: {} for j in description.joint_names}
    standing: dict[str, bool] = {}
    traces: dict[str, tuple[np.ndarray, np.ndarray, bool]] = {}
    for name in backends:
        cls = registry.load("backend", name)
        with cls(description, physics_dt=physics_dt, control_dt=control_dt, options=(options or {}).get(name)) as robot:
            checker = FallChecker(description, robot.joint_names)
            drift[name], track[name] = hold_and_track(robot, description, joints, cases)
            for k, joint in enumerate(description.joint_names):
                robot.reset(suspended, velocity_joints=[joint])
                for _ in range(10):
                    robot.apply(np.array([RESPONSE_SPEED]))
                    robot.step()
                response[joint][name] = float(robot.observe().q[k] - q0[k])
            robot.reset(standing_state, velocity_joints=[])
            ok = True
            for _ in range(int(round(2.0 / control_dt))):
                robot.step()
                status = checker(robot.observe())
                ok = ok and not status.on_ground and not status.unsupported
            standing[name] = bool(ok)
            traces[name] = open_loop(robot, checker, standing_state, joints, commands)
    ref_theta, ref_com, _ = traces[backends[0]]
    return BehaviourReport(
        engines=tuple(backends),
        joint_response=response,
        standing=standing,
        open_loop_rms_angle={e: float(np.sqrt(np.mean((tr[0] - ref_theta) ** 2))) for e, tr in traces.items()},
        open_loop_max_angle={e: float(np.max(np.abs(tr[0] - ref_theta))) for e, tr in traces.items()},
        open_loop_rms_com={
            e: float(np.sqrt(np.mean(np.sum((tr[1] - ref_com) ** 2, axis=1)))) for e, tr in traces.items()
        },
        open_loop_fell={e: tr[2] for e, tr in traces.items()},
        hold_drift=drift,
        step_tracking=track,
    )


def format_behaviour(report: BehaviourReport, joints: Sequence[str]) -> str:
    e = report.engines
    lines = [
        f"joint response to +{RESPONSE_SPEED} rad/s for 0.32 s, base held [rad] (ideal {RESPONSE_SPEED * 0.32:.3f}):"
    ]
    width = max(len(j) for j in report.joint_response)
    lines.append("  " + "joint".ljust(width) + "".join(f"  {n:>9}" for n in e))
    for joint, values in report.joint_response.items():
        lines.append("  " + joint.ljust(width) + "".join(f"  {values[n]:+9.4f}" for n in e))
    lines.append(
        "standing 2 s with every joint held: "
        + ", ".join(f"{n} {'stands' if report.standing[n] else 'FALLS'}" for n in e)
    )
    lines.append(
        f"open loop ({OPEN_LOOP_S:g} s of 0.3 rad/s sines on {', '.join(joints)}), difference to {e[0]}: "
        + "; ".join(
            f"{n}: RMS angle {report.open_loop_rms_angle[n]:.4f} rad (max {report.open_loop_max_angle[n]:.4f}), "
            f"RMS CoM {report.open_loop_rms_com[n] * 1000:.2f} mm, fell {'yes' if report.open_loop_fell[n] else 'no'}"
            for n in e[1:]
        )
    )
    lines.append(
        f"actuators under load (limits: drift {BEHAVIOUR_LIMITS['hold_drift_rad']:g} rad over {HOLD_S:g} s of zero command, "
        f"tracking error {BEHAVIOUR_LIMITS['step_tracking_error']:.0%} of {TRACK_SPEED} rad/s):"
    )
    for n in e:
        for case in report.hold_drift[n]:
            drift = ", ".join(f"{j} {v:.4f}" for j, v in report.hold_drift[n][case].items())
            track = ", ".join(f"{j} {v:.1%}" for j, v in report.step_tracking[n].get(case, {}).items())
            lines.append(f"  {n:<9} {case:<20} drift [rad]: {drift}" + (f"; tracking error: {track}" if track else ""))
    return "\n".join(lines)
