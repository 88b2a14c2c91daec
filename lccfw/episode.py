"""One controlled episode: reset, then at every control step observe -> control -> apply -> step.

The controller sees the position errors of the task joints; layers that read the robot state
(:meth:`lccfw.controller.Layer.observe`) get the step's observation right before.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from lccfw.com import EpisodeFallCheck, FallChecker
from lccfw.controller import Controller
from lccfw.exceptions import SimulationError
from lccfw.robot import DIVERGENCE_COM_BELOW_FLOOR, BlockLoop, InitialState, Robot, check_state, divergence_speeds
from lccfw.task import Task

__all__ = ["Trajectory", "Hold", "HoldCheck", "EpisodeResult", "run_episode", "goal_reached", "stand_broken", "at_rest"]


@dataclass(frozen=True)
class Trajectory:
    """Samples t = 0 .. T of one episode (recorded on request)."""

    time: np.ndarray  # (T+1,) [s]
    joints: tuple[str, ...]  # the task joints
    theta: np.ndarray  # (T+1, n) task joint angles [rad]
    dtheta: np.ndarray  # (T+1, n) [rad/s]
    command: np.ndarray  # (T+1, n) velocity command applied after the sample [rad/s]
    com: np.ndarray  # (T+1, 3) [m]; NaN when the base was fixed
    base_position: np.ndarray  # (T+1, 3) [m]
    base_quat_xyzw: np.ndarray  # (T+1, 4)
    q: np.ndarray  # (T+1, n_robot_joints) every joint angle, URDF order [rad] (enough to replay)
    on_ground: np.ndarray  # (T+1,) bool
    unsupported: np.ndarray  # (T+1,) bool
    on_one_leg: np.ndarray  # (T+1,) bool: only the stance foot touches the floor
    support_margin: np.ndarray  # (T+1,) [m]
    contact_links: tuple[str, ...]  # links that touched the floor at some point
    contacts: np.ndarray  # (T+1, len(contact_links)) bool


@dataclass(frozen=True)
class Hold:
    """The hold check of an episode that reached the goal at T and was at rest there: the same
    controller simulated :attr:`Task.hold_s` past T (:func:`run_episode`). Samples T .. T + hold
    are judged; the first that fails ends the stand."""

    held_s: float  # how long past T the stand held [s]: Task.hold_steps control steps (at least hold_s), or when the first failing sample came
    held: bool  # held for the whole hold_s
    min_margin_m: float  # the smallest support margin over the samples that held (from T on) [m]
    max_error_rad: float  # the largest task-joint error over the samples that held (from T on) [rad]
    #: what ended the stand, None when it held: one of :func:`stand_broken`'s reasons ("fell",
    #: "foot down", "joint out of tolerance", "margin"), or "diverged" (the engine blew up)
    ended_by: str | None = None


@dataclass(frozen=True)
class EpisodeResult:
    cost: float
    joint_costs: np.ndarray  # (n,) eq. 10 per task joint
    fell: bool
    time_on_ground_s: float
    longest_unsupported_s: float
    final_errors: np.ndarray  # theta* - theta at the end [rad]
    one_leg_stand: bool  # ends standing, lifted foot off the floor, CoM over the stance foot
    one_leg_time_s: float  # time with only the stance foot on the floor and nothing else down [s]
    com_drift: float  # horizontal CoM displacement start -> end [m]
    trajectory: Trajectory | None = None
    diverged: str | None = None  # the engine's error when the simulation diverged (episode failed)
    goal_reached: bool = False  # the held goal: the configuration at T, at rest, held (see the fields below)
    ended_at_fall_s: float | None = None  # with Task.end_on_fall: when the simulation was stopped [s]
    #: how far the CoM projection is inside the support polygon at T [m]: < 0 outside, -inf with no
    #: foot down, NaN with the base fixed; for an episode ended at its fall or diverged, that of its
    #: last simulated sample (held to T). Under mass perturbations it decides the goal (docs/robustness.md)
    final_support_margin_m: float = float("nan")
    goal_at_end: bool = False  # the goal configuration at T alone (the criterion before the hold check)
    at_rest: bool = False  # goal_at_end, and at T every task joint under task.rest_joint_speed_rad_s, the CoM under rest_com_speed_m_s
    final_joint_speed_rad_s: float = float("nan")  # the fastest task joint at T [rad/s]
    final_com_speed_m_s: float = float("nan")  # the CoM's horizontal speed over the last control step [m/s]
    hold: Hold | None = None  # None: not simulated (no goal at rest at T, or task.hold_s = 0)


def run_episode(
    robot: Robot,
    task: Task,
    controller: Controller,
    start: InitialState,
    *,
    fall_checker: FallChecker | None = None,
    record: bool = False,
    compiled: bool = True,
) -> EpisodeResult:
    """Run ``task`` from ``start`` with ``controller`` mapping position errors to velocity commands.

    Without a ``fall_checker`` (fixed-base episodes) nothing can fall and the CoM is not computed.

    Where the backend has a compiled loop for the controller (:meth:`Robot.block_loop`: MuJoCo
    with numba installed, for the PID layer alone or with the linear layer) the engine's side of
    each control step runs there, a block of steps per call, and the samples are judged here as
    the plain loop judges them: the result is the plain loop's bit for bit. ``compiled=False``
    runs the plain loop. (With the compiled loop, an episode stopped early may leave the engine a
    few control steps past the last sample the plain loop would have simulated; the next reset
    puts it back.)
    """
    obs = robot.reset(start, velocity_joints=task.joints)
    controller.reset()
    observes = controller.observes  # a layer reads the state (False for PID + linear)
    idx = robot.joint_indices(task.joints)
    targets = task.targets
    n_steps = task.n_steps
    dt = robot.control_dt
    theta = np.empty((n_steps + 1, len(idx)))
    dtheta = np.empty_like(theta)
    command = np.zeros_like(theta)
    loop = robot.block_loop(controller, targets, n_steps, command) if compiled and not observes else None
    check = fall_checker is not None
    feet = fall_checker.feet if check else frozenset()  # type: ignore[union-attr]
    falls = fall_checker.episode(n_steps + 1) if check else None  # type: ignore[union-attr]
    on_ground = np.zeros(n_steps + 1, dtype=bool)
    on_one_leg = np.zeros(n_steps + 1, dtype=bool)
    unsupported = np.zeros(n_steps + 1, dtype=bool)
    margin = np.full(n_steps + 1, np.nan)
    com = np.full((n_steps + 1, 3), np.nan)
    base = np.empty((n_steps + 1, 3))
    quat = np.empty((n_steps + 1, 4))
    q_all = np.empty((n_steps + 1, len(robot.joint_names)))
    contacts: list[frozenset[str]] = []
    diverged: str | None = None
    stopped: int | None = None  # the last simulated sample, when the simulation stopped early
    end_on_fall = task.end_on_fall and check
    max_unsupported = fall_checker.max_unsupported_s if check else np.inf  # type: ignore[union-attr]
    limit = int(np.ceil(max_unsupported / dt - 1e-9)) if check else 0  # unsupported samples in a row that make a fall
    judged = 0  # with end_on_fall: samples whose support margins are judged already
    run = 0  # unsupported samples in a row up to the last judged one
    max_speed = divergence_speeds(robot.description)
    # the loop runs once per control step: what it calls is looked up once
    add = falls.add if check else None  # type: ignore[union-attr]
    observe_layers, apply, step, observe = controller.observe, robot.apply, robot.step, robot.observe
    lifted, below_floor = task.lifted_foot, -DIVERGENCE_COM_BELOW_FLOOR
    if loop is not None:
        outcome = _compiled_samples(
            loop, idx, n_steps, limit, end_on_fall, record, falls, lifted, feet, below_floor,
            theta, dtheta, command, com, on_ground, on_one_leg, unsupported, margin, base, quat, q_all, contacts,
        )
        if outcome is None:
            # a step the plain loop fails at (the engine diverged, a check failed): the episode
            # again in that loop, which gives the same samples up to it and words the error
            return run_episode(robot, task, controller, start, fall_checker=fall_checker, record=record, compiled=False)
        stopped, diverged, judged, run, last_contacts = outcome
    else:
        for t in range(n_steps + 1):
            angles = obs.q[idx]
            theta[t] = angles
            dtheta[t] = obs.dq[idx]
            if check:
                c, down = add(obs)  # type: ignore[misc]
                com[t] = c
                if t > 0 and c[2] < below_floor:  # a blow-up the engine does not report
                    diverged = _below_floor(com[t, 2], obs.time)
                    stopped = t - 1
                    break
                on_ground[t] = down
                on_one_leg[t] = not down and lifted not in obs.contacts and not obs.contacts.isdisjoint(feet)
            if record:
                base[t] = obs.base_position
                quat[t] = obs.base_quat_xyzw
                q_all[t] = obs.q
                contacts.append(obs.contacts)
            if t == n_steps:
                break
            if end_on_fall and (down or t + 1 - judged >= limit):
                # fallen? (Task.end_on_fall: the rest is not simulated). The support margins are judged
                # in blocks, at least every `limit` samples and at once when the robot is on the ground:
                # a block can only complete an unsupported run that makes a fall at its own samples, so
                # the first fallen sample is found exactly (samples simulated past it are discarded).
                _judge_support(falls, margin, unsupported, judged)  # type: ignore[arg-type]
                stopped, run = _first_fall(on_ground, unsupported, judged, t + 1, run, limit)
                judged = t + 1
                if stopped is not None:
                    break
            if observes:
                observe_layers(obs)
            v = controller(targets - angles)
            command[t] = v
            try:
                apply(v)
                step()
                obs = observe()
                check_state(obs, max_speed)  # blow-ups that the engine itself does not report
            except SimulationError as exc:
                # The engine diverged: the episode failed. Its remaining samples keep the last good
                # state and count as time on the ground, so the cost stays finite and comparable.
                diverged = f"{exc}"
                stopped = t
                break
        last_contacts = obs.contacts
    if check:
        _judge_support(falls, margin, unsupported, judged)  # type: ignore[arg-type]
        if end_on_fall and stopped is None and diverged is None:
            # the samples after the last block: an unsupported run that completes there is a fall
            # before the end too (as at any other sample but the last, which has nothing left to end)
            stopped, run = _first_fall(on_ground, unsupported, judged, n_steps, run, limit)
    if check:
        # the margins of samples surely supported are computed only where they are reported: the
        # whole trajectory when it is recorded, else the sample the episode's final margin is of
        last = stopped if stopped is not None else falls.count - 1  # type: ignore[union-attr]
        _fill_margins(falls, margin, np.arange(falls.count) if record else np.array([last]))  # type: ignore[arg-type]
    if stopped is not None:
        # the samples after the last simulated one keep its state, at zero velocity, on the ground
        rest = slice(stopped + 1, None)
        theta[rest], dtheta[rest], com[rest] = theta[stopped], 0.0, com[stopped]
        on_ground[rest] = True
        on_one_leg[rest] = False
        unsupported[rest] = check
        margin[rest] = margin[stopped]
        if record:
            base[rest], quat[rest], q_all[rest] = base[stopped], quat[stopped], q_all[stopped]
            del contacts[stopped + 1:]
            contacts.extend([contacts[-1]] * (n_steps - stopped))

    # A diverged episode is charged its held errors to the end (as it always was); one ended at its
    # fall only its simulated samples, the rest as time on the ground alone (what the joints of a
    # robot lying on the floor would do is not simulated, so it is not guessed either).
    ended = stopped if diverged is None else None
    charged = n_steps + 1 if ended is None else ended + 1
    joint_costs = task.joint_costs(theta[:charged], dtheta[:charged])
    time_on_ground = float(on_ground.sum()) * dt
    longest = _longest_run(unsupported) * dt
    fell = bool(on_ground.any()) or longest >= max_unsupported - 1e-12
    fell = fell or diverged is not None
    one_leg = bool(
        check
        and diverged is None
        and not fell
        and task.lifted_foot not in last_contacts
        and bool(last_contacts & fall_checker.feet)  # type: ignore[union-attr]
        and not unsupported[-1]
    )
    final_errors = targets - theta[-1]
    goal_at_end = check and goal_reached(task, fell=fell, contacts=last_contacts, feet=fall_checker.feet, unsupported=bool(unsupported[-1]), final_errors=final_errors)  # type: ignore[union-attr]
    joint_speed = float(np.abs(dtheta[-1]).max()) if len(idx) else 0.0
    com_speed = float(np.linalg.norm(com[-1, :2] - com[-2, :2]) / dt) if check and n_steps > 0 else float("nan")
    resting = goal_at_end and at_rest(task, joint_speed=joint_speed, com_speed=com_speed)
    hold = None
    if resting and task.hold_steps > 0:
        hold = _hold(robot, task, controller, start, fall_checker, compiled)  # type: ignore[arg-type]
    goal = resting and (hold is None or hold.held)
    drift = float(np.linalg.norm(com[-1, :2] - com[0, :2])) if check else 0.0
    trajectory = None
    if record:
        links = tuple(sorted(set().union(*contacts)))
        trajectory = Trajectory(
            time=np.arange(n_steps + 1) * dt,
            joints=tuple(task.joints),
            theta=theta,
            dtheta=dtheta,
            command=command,
            com=com,
            base_position=base,
            base_quat_xyzw=quat,
            q=q_all,
            on_ground=on_ground,
            unsupported=unsupported,
            on_one_leg=on_one_leg,
            support_margin=margin,
            contact_links=links,
            contacts=np.array([[name in c for name in links] for c in contacts], dtype=bool).reshape(n_steps + 1, len(links)),
        )
    return EpisodeResult(
        cost=float(joint_costs.sum() + task.fall_penalty(time_on_ground)),
        joint_costs=joint_costs,
        fell=fell,
        time_on_ground_s=time_on_ground,
        longest_unsupported_s=longest,
        final_errors=final_errors,
        one_leg_stand=one_leg,
        one_leg_time_s=float(on_one_leg.sum()) * dt,
        com_drift=drift,
        trajectory=trajectory,
        diverged=diverged,
        goal_reached=goal,
        ended_at_fall_s=None if ended is None else ended * dt,
        final_support_margin_m=float(margin[-1]),
        goal_at_end=goal_at_end,
        at_rest=resting,
        final_joint_speed_rad_s=joint_speed,
        final_com_speed_m_s=com_speed,
        hold=hold,
    )


def _hold(robot: Robot, task: Task, controller: Controller, start: InitialState, fall_checker: FallChecker, compiled: bool) -> Hold:
    """The hold check: the episode simulated again from ``start`` for ``task.hold_steps`` control
    steps past T with the same controller (its first T are the episode's own samples, bit for
    bit), and samples T .. T + hold judged in order by a :class:`HoldCheck`."""
    steps = task.n_steps + task.hold_steps
    longer = replace(task, duration=steps * task.control_dt, hold_s=0.0, end_on_fall=True)
    r = run_episode(robot, longer, controller, start, fall_checker=fall_checker, record=True, compiled=compiled)
    tr = r.trajectory
    assert tr is not None and len(tr.time) == steps + 1
    check = HoldCheck(task, fall_checker.feet)
    names = tr.contact_links
    for s in range(task.n_steps, steps + 1):
        contacts = frozenset(n for n, c in zip(names, tr.contacts[s]) if c)
        hold = check.add(contacts=contacts, on_ground=bool(tr.on_ground[s]), errors=task.targets - tr.theta[s], margin=float(tr.support_margin[s]))
        if hold is not None:
            if hold.ended_by == "fell" and r.diverged is not None:
                return replace(hold, ended_by="diverged")  # the samples after a blow-up count as on the ground
            return hold
    raise AssertionError("a hold check ends by its last sample")


class HoldCheck:
    """The hold judged sample by sample from T on, for :func:`run_episode`'s re-simulation and the
    Gymnasium env's hold phase alike: :meth:`add` each sample (the one at T first) until it returns
    the :class:`Hold`, on the first sample that breaks the stand (:func:`stand_broken`) or at the
    last of the hold's ``task.hold_steps``. The smallest margin and largest error are those of the
    samples that held (the sample at T alone when the stand is broken there)."""

    def __init__(self, task: Task, feet: frozenset[str]) -> None:
        self.task, self.feet = task, feet
        self.samples = 0  # samples judged so far
        self._low, self._high = np.inf, 0.0

    def add(self, *, contacts: frozenset[str], on_ground: bool, errors: np.ndarray, margin: float) -> Hold | None:
        """Judge the next sample; the Hold once the stand is broken or held to its end, else None."""
        task, k = self.task, self.samples
        why = stand_broken(task, contacts=contacts, feet=self.feet, on_ground=on_ground, errors=errors, margin=margin)
        self.samples += 1
        if why is None or k == 0:
            self._low, self._high = min(self._low, margin), max(self._high, float(np.abs(errors).max()))
        if why is not None:
            return Hold(k * task.control_dt, False, float(self._low), self._high, why)
        if k == task.hold_steps:
            return Hold(k * task.control_dt, True, float(self._low), self._high)
        return None

    def diverged(self) -> Hold:
        """The engine blew up on the step to the next sample: the stand ends there."""
        return Hold(self.samples * self.task.control_dt, False, float(self._low), self._high, "diverged")


def stand_broken(task: Task, *, contacts: frozenset[str], feet: frozenset[str], on_ground: bool, errors: np.ndarray, margin: float) -> str | None:
    """Why one sample of the hold breaks the stand, the first that applies in this order, or None:
    "fell" (on the ground), "foot down" (a link but the stance foot on the floor, or none),
    "joint out of tolerance" (a task joint's error ``errors`` [rad] beyond
    ``task.goal_tolerance_rad``), "margin" (the CoM projection less than ``task.goal_margin_m``
    inside the stance sole; ``margin`` [m] is its signed distance)."""
    if on_ground:
        return "fell"
    if not contacts or not contacts <= feet - {task.lifted_foot}:
        return "foot down"
    if np.abs(errors).max() > task.goal_tolerance_rad:
        return "joint out of tolerance"
    if not margin >= task.goal_margin_m:
        return "margin"
    return None


def at_rest(task: Task, *, joint_speed: float, com_speed: float) -> bool:
    """At rest at T: the fastest task joint [rad/s] and the CoM's horizontal speed [m/s] under the task's bounds."""
    return bool(joint_speed <= task.rest_joint_speed_rad_s and com_speed <= task.rest_com_speed_m_s)


def goal_reached(task: Task, *, fell: bool, contacts: frozenset[str], feet: frozenset[str], unsupported: bool, final_errors: np.ndarray) -> bool:
    """The paper's goal configuration at the end of an episode: the robot never fell, only the
    stance foot (every foot but ``task.lifted_foot``) touches the floor, the CoM projection is
    over the stance sole, and every task joint is within ``task.goal_tolerance_rad`` of its set
    point."""
    stance = feet - {task.lifted_foot}
    return bool(
        not fell
        and contacts and contacts <= stance
        and not unsupported
        and np.all(np.abs(final_errors) <= task.goal_tolerance_rad)
    )


def _compiled_samples(
    loop: BlockLoop, idx: np.ndarray, n_steps: int, limit: int, end_on_fall: bool, record: bool,
    falls: EpisodeFallCheck | None, lifted: str | None, feet: frozenset[str], below_floor: float,
    theta: np.ndarray, dtheta: np.ndarray, command: np.ndarray, com: np.ndarray, on_ground: np.ndarray, on_one_leg: np.ndarray,
    unsupported: np.ndarray, margin: np.ndarray, base: np.ndarray, quat: np.ndarray, q_all: np.ndarray, contacts: list[frozenset[str]],
) -> tuple[int | None, str | None, int, int, frozenset[str]] | None:
    """The plain loop's samples and decisions from a backend's compiled loop: the same arrays
    filled, and ``(stopped, diverged, judged, run, last contacts)`` as the plain loop leaves them;
    None where the compiled loop reports a step the plain loop would fail at.

    The loop simulates chunks of control steps (the whole episode, or with ``end_on_fall`` chunks
    that double from ``limit`` steps, so that little is simulated past a fall); each chunk's
    samples are added to the fall check at once (:meth:`EpisodeFallCheck.add_block`) and judged
    in one pass, and the plain loop's per-sample decisions are then replayed on them in order:
    the CoM below the floor, and with ``end_on_fall`` its judgements at every sample on the
    ground and at least every ``limit`` samples. The sample the plain loop would have stopped
    at ends the episode; what was simulated past it is discarded (its commands too)."""
    check = falls is not None
    judged = run = 0
    stopped: int | None = None
    diverged: str | None = None
    first, simulated, chunk = 0, 0, max(limit, 1)
    while True:
        last = min(n_steps, simulated + chunk) if end_on_fall else n_steps
        if last > simulated and loop.run(simulated, last) >= 0:
            return None
        simulated, chunk = last, 2 * chunk
        got = loop.samples(first, last + 1)
        rows = slice(first, last + 1)
        theta[rows] = got.q[:, idx]
        dtheta[rows] = got.dq[:, idx]
        if record:
            base[rows], quat[rows], q_all[rows] = got.base_position, got.base_quat_xyzw, got.q
            contacts.extend(got.contacts)
        end = last  # the sample the plain loop would break at, if in this chunk
        if check:
            coms, down = falls.add_block(got.base_position, got.base_quat_xyzw, got.q, got.contacts, got.quat_norms)  # type: ignore[union-attr]
            com[rows] = coms
            on_ground[rows] = down
            on_one_leg[rows] = [not d and lifted not in c and not c.isdisjoint(feet) for d, c in zip(down.tolist(), got.contacts)]
            below = np.flatnonzero(coms[:, 2] < below_floor) + first
            below = below[below > 0]
            blown = int(below[0]) if below.size else None  # a blow-up the engine does not report
            if end_on_fall:
                _judge_support(falls, margin, unsupported, first)  # type: ignore[arg-type]
                for t in range(first, last + 1):
                    if t == blown or t == n_steps:
                        break
                    if on_ground[t] or t + 1 - judged >= limit:  # the plain loop's judgement at sample t
                        stopped, run = _first_fall(on_ground, unsupported, judged, t + 1, run, limit)
                        judged = t + 1
                        if stopped is not None:
                            break
                end = t
            elif blown is not None:
                end = blown
            if stopped is None and end == blown:
                diverged = _below_floor(com[end, 2], got.time[end - first])
                stopped = end - 1
        if stopped is not None or last == n_steps:
            command[end:] = 0.0  # the plain loop computed no command from the sample it ended at on
            return stopped, diverged, judged, run, got.contacts[end - first]
        first = last + 1


def _below_floor(com_z: float, time: float) -> str:
    """The error of an episode whose CoM went below the floor (a blow-up the engine did not report)."""
    return f"the centre of mass went {-com_z:.3g} m below the floor at t={time:.3f} s"


def _first_fall(on_ground: np.ndarray, unsupported: np.ndarray, start: int, end: int, run: int, limit: int) -> tuple[int | None, int]:
    """The first sample of ``start .. end-1`` on the ground or completing ``limit`` unsupported
    samples in a row (``run`` of them up to ``start``), or None; and the run up to where it stopped."""
    for s in range(start, end):
        run = run + 1 if unsupported[s] else 0
        if on_ground[s] or run >= limit:
            return s, run
    return None, run


def _judge_support(falls: EpisodeFallCheck, margin: np.ndarray, unsupported: np.ndarray, start: int = 0) -> None:
    """``unsupported`` of the samples checked from ``start`` on (those before are judged already):
    a sample surely supported (:attr:`EpisodeFallCheck.surely_supported`) is supported, one surely
    outside (:attr:`EpisodeFallCheck.surely_outside`) unsupported, the others get their support
    margins in one pass. The margins of the surely decided samples are left NaN for
    :func:`_fill_margins`."""
    k = falls.count
    if k > start:
        outside = falls.surely_outside[start:k]
        unsupported[start:k][outside] = True
        rows = np.arange(start, k)[~(falls.surely_supported[start:k] | outside)]
        if rows.size:
            margin[rows] = falls.margins_at(rows)
            unsupported[rows] = margin[rows] < 0.0


def _fill_margins(falls: EpisodeFallCheck, margin: np.ndarray, samples: np.ndarray) -> None:
    """The support margins of ``samples`` that are not computed yet (surely decided ones)."""
    samples = samples[np.isnan(margin[samples])]
    if samples.size:
        margin[samples] = falls.margins_at(samples)


def _longest_run(flags: np.ndarray) -> int:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best
