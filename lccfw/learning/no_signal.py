"""Stage 2 without a signal: every evaluation falls at about the same moment, so the costs hardly
differ and the learner has nothing to follow (docs/running.md, "When stage 2 gets no signal").

:func:`stage_signal` judges a stage's evaluations over its first :data:`NO_SIGNAL_ITERATIONS`
learner iterations (or the whole stage, if it ran fewer): whether every one of them fell, all
within one control step of each other or with costs that spread less than
:data:`NO_SIGNAL_SPREAD`. :func:`goal_static_margin` says whether the goal posture can be held at
all. The runner says so once those iterations are done, and
``lccfw run`` again at the end with what to try (:func:`advice`); result.json keeps the finding
(``stage2_signal``). Judging changes nothing the run computes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from lccfw.core.config import Config
from lccfw.core.records import Evaluation

if TYPE_CHECKING:
    from lccfw.learning.experiment import Experiment

__all__ = [
    "NO_SIGNAL_ITERATIONS",
    "NO_SIGNAL_SPREAD",
    "StageSignal",
    "stage_signal",
    "advice",
    "describe",
    "report",
    "early_warning",
    "goal_static_margin",
]

#: the learner iterations judged: the stage's first ones
NO_SIGNAL_ITERATIONS = 10
#: no signal below this relative spread of the costs, (max - min) / min, when every evaluation fell.
#: Measured on MuJoCo over stage 2's first 10 iterations (docs/running.md): 0.19 to 0.65 % on
#: Unitree H1 and JVRC-1 runs that learned nothing, 1.46 to 2.67 % on humanoid25 runs whose cost
#: then fell to a third (and 0.45 % on one that still did: a warning, not a stop)
NO_SIGNAL_SPREAD = 0.01
#: the set-point ramp advised (measured on humanoid25, Unitree H1 and JVRC-1: docs/running.md)
ADVISED_RAMP_S = 2.0
#: the perturbation size advised to a learner with a smaller ``sigma`` (wp's default is Table 1's
#: 0.032): measured on the imported JVRC-1 and Poppy, whose runs had no signal at 0.032 and
#: reached the held goal at 0.15 (docs/importing.md)
ADVISED_SIGMA = 0.15


@dataclass(frozen=True)
class StageSignal:
    """What the first iterations of a learning stage gave its learner (result.json's ``stage2_signal``)."""

    flat: bool  # no signal: every judged evaluation fell, at one moment or with costs that spread below the threshold
    iterations: int  # learner iterations judged (the first NO_SIGNAL_ITERATIONS, or all the stage ran)
    evaluations: int  # evaluations judged
    relative_spread: float  # (max - min) / min of their costs
    threshold: float  # NO_SIGNAL_SPREAD
    all_fell: bool  # every judged evaluation fell
    fell_from_s: float | None  # the earliest and latest moment of their falls [s] (duration - time on the ground)
    fell_to_s: float | None
    same_moment: bool  # every judged evaluation fell, all within one control step
    stage_relative_spread: float  # the same spread over every evaluation of the stage
    stage_evaluations: int
    goal: bool  # an evaluation of the stage reached the goal
    #: the goal posture held still on the stance foot alone (:func:`goal_static_margin`): the CoM's
    #: signed distance to the stance sole's edge [m], > 0 inside; None where it was not computed
    goal_static_margin_m: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _spread(costs: np.ndarray) -> float:
    low, high = float(costs.min()), float(costs.max())
    return (high - low) / max(abs(low), 1e-12)


def goal_static_margin(experiment: Experiment) -> float | None:
    """The goal posture (the task joints at their set points, every other joint at its standing
    angle) standing still on the stance foot alone, its sole flat: the CoM's signed distance [m]
    to the sole's edge (> 0 inside; humanoid25's is +2.95 mm). Negative: no controller of the task
    joints holds the goal still. None where the robot has not exactly one stance foot."""
    from lccfw.sim.posture import goal_posture  # here: it imports Pinocchio (lccfw --help does not)

    task = experiment.task
    found = goal_posture(experiment.description, task.joints, task.setpoints, task.lifted_foot)
    return None if found is None else found.margin_m


def stage_signal(
    rows: Sequence[Evaluation], *, duration: float, control_dt: float, goal_margin_m: float | None = None
) -> StageSignal | None:
    """The signal of one stage's learning evaluations ``rows`` (history rows, "selected" ones
    left out; ``duration``, ``control_dt``: the task's [s]; ``goal_margin_m``:
    :func:`goal_static_margin`); None without any. No signal (``flat``): every one of the first
    :data:`NO_SIGNAL_ITERATIONS` iterations' evaluations fell, and either all within one control
    step of each other or with costs that spread less than :data:`NO_SIGNAL_SPREAD`."""
    rows = [r for r in rows if r.role != "selected"]
    if not rows:
        return None
    first = min(r.iteration for r in rows)
    judged = [r for r in rows if r.iteration < first + NO_SIGNAL_ITERATIONS]
    costs = np.array([r.cost for r in judged])
    spread = _spread(costs)
    all_fell = all(r.fell for r in judged)
    falls = [duration - r.time_on_ground_s for r in judged if r.fell]
    same = bool(all_fell and max(falls) - min(falls) <= control_dt + 1e-9)
    return StageSignal(
        flat=bool(all_fell and (same or spread < NO_SIGNAL_SPREAD)),
        iterations=len({r.iteration for r in judged}),
        evaluations=len(judged),
        relative_spread=spread,
        threshold=NO_SIGNAL_SPREAD,
        all_fell=all_fell,
        fell_from_s=min(falls) if falls else None,
        fell_to_s=max(falls) if falls else None,
        same_moment=same,
        stage_relative_spread=_spread(np.array([r.cost for r in rows])),
        stage_evaluations=len(rows),
        goal=any(r.goal for r in rows),
        goal_static_margin_m=goal_margin_m,
    )


def describe(signal: StageSignal, *, duration: float) -> str:
    """One sentence: what the judged evaluations show."""
    low, high = signal.fell_from_s, signal.fell_to_s
    when = f"at {low:.2f} s" if signal.same_moment or low == high else f"between {low:.2f} and {high:.2f} s"
    if signal.same_moment and high != low:
        when += f" (within one control step, {low:.3f} to {high:.3f} s)"
    costs = f"their costs differ by {100 * signal.relative_spread:.2f} %"
    if signal.relative_spread < signal.threshold:
        costs += f" (less than {100 * signal.threshold:g} %)"
    return (
        f"stage 2 gets no signal: every one of its first {signal.evaluations} evaluations ({signal.iterations} iterations) "
        f"fell {when} into the {duration:g} s episode and {costs}: every coordination tried so far falls alike, which "
        "leaves the learner little to follow"
    )


def advice(
    *,
    robot: str,
    joints: Sequence[str],
    setpoints: Sequence[float],
    suspended: Sequence[str],
    ramp_s: float,
    backend: str,
    goal_margin_m: float | None = None,
    sigma: float | None = None,
) -> list[str]:
    """What to try, one line each (``robot``: the run's robot, a name or a folder; ``sigma``: the
    learner's perturbation size, when it has one)."""
    # the joints, set points and suspended joints are given together: a robot.toml [task] table
    # gives none of them once task.joints or task.setpoints is set
    names = ",".join(f'"{j}"' for j in joints)
    half = ",".join(f"{0.5 * s:g}" for s in setpoints)
    held = ",".join(f'"{j}"' for j in suspended)
    smaller = (
        f"--set 'task.joints=[{names}]' --set 'task.setpoints=[{half}]' --set 'protocol.suspended_joints=[{held}]'"
    )
    out = []
    if goal_margin_m is not None and goal_margin_m < 0:
        out.append(
            f"the goal posture cannot be held: standing still on the stance foot alone with the task joints at their set "
            f"points, the CoM is {-1000 * goal_margin_m:.1f} mm outside the stance sole, so no coordination of these joints "
            "holds it. Change the task (robot.toml [task], or task.joints, task.setpoints and protocol.suspended_joints "
            "together) so that the CoM is over the stance foot (humanoid25's goal posture has it 2.95 mm inside): "
            f"lccfw robots check --robot {robot} says where a task with the stance hip and ankle roll pair can"
        )
    if sigma is not None and sigma < ADVISED_SIGMA:
        out.append(
            f"wider perturbations: --set learner.sigma={ADVISED_SIGMA:g} (now {sigma:g}): around W = I every small change of "
            "W falls at the same moment, and a wider one reaches coordinations that fall later or stand (measured on "
            "JVRC-1 and Poppy: no signal at 0.032, the held goal at 0.15; docs/running.md)"
        )
    out.append(
        f"check that the robot stands and its joints respond: lccfw robots check --robot {robot} --behaviour --backend {backend}"
    )
    if ramp_s < ADVISED_RAMP_S:
        out.append(
            f"ramp the set points instead of stepping them: --set task.setpoint_ramp_s={ADVISED_RAMP_S:g} (the controllers' "
            "reference moves from standing to the set points over that long; it changes which seeds learn, and no ramp "
            "makes a goal posture that cannot be held learnable: docs/running.md)"
        )
    out.append(f"smaller set points, e.g. half of them, to see whether the robot can learn that task: {smaller}")
    return out


def report(signal: StageSignal, config: Config, *, sigma: float | None = None) -> list[str]:
    """The no-signal finding and what to try, as lines for the console (the first one a sentence);
    ``sigma``: the learner's perturbation size (:func:`learner_sigma`)."""
    t = config.task
    lines = [f"Warning: {describe(signal, duration=t.duration)}. What to try:"]
    tips = advice(
        robot=config.robot,
        joints=t.joints,
        setpoints=t.setpoints,
        suspended=config.protocol.suspended_joints,
        ramp_s=t.setpoint_ramp_s,
        backend=config.backend.name,
        goal_margin_m=signal.goal_static_margin_m,
        sigma=sigma,
    )
    return lines + [f"  - {tip}" for tip in tips]


def learner_sigma(experiment: Experiment) -> float | None:
    """The experiment's learner perturbation size (``learner.sigma``), when its learner has one."""
    value = getattr(experiment.learner_options, "sigma", None)
    return float(value) if isinstance(value, int | float) else None


def early_warning(history: Sequence[Evaluation], experiment: Experiment) -> str | None:
    """The warning once stage 2 has run its first :data:`NO_SIGNAL_ITERATIONS` iterations without
    a signal (and without the goal), else None."""
    config = experiment.config
    t = config.task
    signal = stage_signal([e for e in history if e.stage == "stage2"], duration=t.duration, control_dt=t.control_dt)
    if signal is None or not signal.flat or signal.goal:
        return None
    signal = replace(signal, goal_static_margin_m=goal_static_margin(experiment))
    return "\n".join(report(signal, config, sigma=learner_sigma(experiment)))
