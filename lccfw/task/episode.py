"""One controlled episode: reset, then at every control step observe -> control -> apply -> step.

The controller sees the position errors of the task joints; layers that read the robot state
(:meth:`lccfw.controllers.base.Layer.observe`) get the step's observation right before.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lccfw.controllers.base import Controller
from lccfw.core.exceptions import SimulationError
from lccfw.core.records import EpisodeResult, Hold, Trajectory
from lccfw.sim.falls import EpisodeFallCheck, FallChecker
from lccfw.sim.robot import DIVERGENCE_COM_BELOW_FLOOR, BlockLoop, InitialState, Robot, check_state, divergence_speeds
from lccfw.task.definition import Task
from lccfw.task.goal import HoldCheck, at_rest, goal_reached

__all__ = ["run_episode", "below_floor_message"]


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
    With a set-point ramp (``task.setpoint_ramp_s``) the controller's errors are to the ramped
    reference (:meth:`Task.references`) over its first steps; the cost and the goal always take
    the set points.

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
    ramp = task.references(n_steps)  # the reference of the steps on the set-point ramp (none by default)
    n_ramp = len(ramp)
    loop = robot.block_loop(controller, targets, n_steps, command) if compiled and not observes else None
    if loop is not None and n_ramp and not hasattr(loop, "set_targets"):
        loop = None  # a backend's loop that takes only constant targets: the plain loop ramps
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
            loop,
            ramp,
            targets,
            idx,
            n_steps,
            limit,
            end_on_fall,
            record,
            falls,
            lifted,
            feet,
            below_floor,
            theta,
            dtheta,
            command,
            com,
            on_ground,
            on_one_leg,
            unsupported,
            margin,
            base,
            quat,
            q_all,
            contacts,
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
                    diverged = below_floor_message(com[t, 2], obs.time)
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
            v = controller((targets if t >= n_ramp else ramp[t]) - angles)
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
            del contacts[stopped + 1 :]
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
    goal_at_end = check and goal_reached(
        task,
        fell=fell,
        contacts=last_contacts,
        feet=fall_checker.feet,
        unsupported=bool(unsupported[-1]),
        final_errors=final_errors,
    )  # type: ignore[union-attr]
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
            contacts=np.array([[name in c for name in links] for c in contacts], dtype=bool).reshape(
                n_steps + 1, len(links)
            ),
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


def _hold(
    robot: Robot, task: Task, controller: Controller, start: InitialState, fall_checker: FallChecker, compiled: bool
) -> Hold:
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
        hold = check.add(
            contacts=contacts,
            on_ground=bool(tr.on_ground[s]),
            errors=task.targets - tr.theta[s],
            margin=float(tr.support_margin[s]),
        )
        if hold is not None:
            if hold.ended_by == "fell" and r.diverged is not None:
                return replace(hold, ended_by="diverged")  # the samples after a blow-up count as on the ground
            return hold
    raise AssertionError("a hold check ends by its last sample")


def _compiled_samples(
    loop: BlockLoop,
    ramp: np.ndarray,
    targets: np.ndarray,
    idx: np.ndarray,
    n_steps: int,
    limit: int,
    end_on_fall: bool,
    record: bool,
    falls: EpisodeFallCheck | None,
    lifted: str | None,
    feet: frozenset[str],
    below_floor: float,
    theta: np.ndarray,
    dtheta: np.ndarray,
    command: np.ndarray,
    com: np.ndarray,
    on_ground: np.ndarray,
    on_one_leg: np.ndarray,
    unsupported: np.ndarray,
    margin: np.ndarray,
    base: np.ndarray,
    quat: np.ndarray,
    q_all: np.ndarray,
    contacts: list[frozenset[str]],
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
    at ends the episode; what was simulated past it is discarded (its commands too). The steps
    on the set-point ramp (the rows of ``ramp``) are simulated one by one, each with its reference
    (:meth:`BlockLoop.set_targets`), the rest with ``targets``."""
    check = falls is not None
    judged = run = 0
    stopped: int | None = None
    diverged: str | None = None
    first, simulated, chunk = 0, 0, max(limit, 1)
    while True:
        last = min(n_steps, simulated + chunk) if end_on_fall else n_steps
        if last > simulated and _run_block(loop, simulated, last, ramp, targets) >= 0:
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
            on_one_leg[rows] = [
                not d and lifted not in c and not c.isdisjoint(feet) for d, c in zip(down.tolist(), got.contacts)
            ]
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
                diverged = below_floor_message(com[end, 2], got.time[end - first])
                stopped = end - 1
        if stopped is not None or last == n_steps:
            command[end:] = 0.0  # the plain loop computed no command from the sample it ended at on
            return stopped, diverged, judged, run, got.contacts[end - first]
        first = last + 1


def _run_block(loop: BlockLoop, t0: int, t1: int, ramp: np.ndarray, targets: np.ndarray) -> int:
    """``loop.run(t0, t1)``, the steps on the set-point ramp one at a time with their references."""
    k = len(ramp)
    if t0 >= k:
        return loop.run(t0, t1)
    for t in range(t0, min(t1, k)):
        loop.set_targets(ramp[t])  # type: ignore[attr-defined]
        status = loop.run(t, t + 1)
        if status >= 0:
            return status
    loop.set_targets(targets)  # type: ignore[attr-defined]
    return loop.run(k, t1) if t1 > k else -1


def below_floor_message(com_z: float, time: float) -> str:
    """The error of an episode whose CoM went below the floor (a blow-up the engine did not report)."""
    return f"the centre of mass went {-com_z:.3g} m below the floor at t={time:.3f} s"


def _first_fall(
    on_ground: np.ndarray, unsupported: np.ndarray, start: int, end: int, run: int, limit: int
) -> tuple[int | None, int]:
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
