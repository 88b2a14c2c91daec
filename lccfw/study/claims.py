"""The paper's claims C1 to C5, each a test on one run's evidence, and their verdict.

Each claim is one :class:`Claim` of :data:`CLAIMS`: its criterion as printed in the report and
the function that tests it on one run, next to each other, with the thresholds as the named
constants at the top of this module. They were fixed before any reproduction was run and are
not tuned to pass.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "PAPER_PID",
    "PAPER_W",
    "Trace",
    "RunEvidence",
    "Outcome",
    "Claim",
    "CLAIMS",
    "verdict",
    "BACK",
    "HIP",
    "KNEE",
    "C3_MIN_OFF_DIAGONAL",
    "C4_BAND",
    "C5_LARGE_OVERSHOOT",
    "C5_SMALL_OVERSHOOT",
    "C5_STEADY_ERROR",
    "STEADY_WINDOW_S",
    "PAPER_JOINTS",
    "PAPER_OFF_DIAGONAL",
    "overshoot",
    "steady_state_error",
    "time_beyond",
    "step_size",
    "band_edge",
]

#: the task joints' columns in a run's arrays (the paper's joints 1, 2, 3)
BACK, HIP, KNEE = 0, 1, 2


#: C3: an off-diagonal term counts as grown from W0 = I when it reaches a tenth of W0's diagonal,
#: about three standard deviations (sigma = 0.032) of one weight-perturbation step
C3_MIN_OFF_DIAGONAL = 0.1


#: C4: "above its set point" means more than this fraction of the back's step past it (the 5 %
#: band of a settling time), so that a joint resting at its set point does not count
C4_BAND = 0.05


#: C5: a "large" overshoot is at least this fraction of the step (a damping ratio below about 0.46)
C5_LARGE_OVERSHOOT = 0.20
#: C5: "tracks well": an overshoot of at most this fraction of the step
C5_SMALL_OVERSHOOT = 0.10
#: C5: "no steady-state error": the mean error over the last second within this fraction of the step
C5_STEADY_ERROR = 0.05


# -- the paper's numbers (section 5) -------------------------------------------------------------------
#: learned gains [kp, kd, ki] (eq. 9's order) of the back, hip and knee: PID_1, PID_2, PID_3
PAPER_PID = ((0.746946, 0.109505, 0.0761541), (0.76541, 0.0300045, 0.0), (0.182792, 0.0114312, 0.00324704))
#: the learned coordination matrix (rows: motor of the back, hip, knee; columns: their PIDs)
PAPER_W = ((0.6612900, -0.3643360, -0.1936260), (-0.0497653, 1.0266600, -0.0684569), (0.0285586, 0.1469820, 0.9642390))
#: the paper's joints 1, 2, 3, as the task joints in this order
PAPER_JOINTS = ("back", "hip", "knee")
#: the off-diagonal terms the paper points at (0-based (row, column)): W12, W13, W32
PAPER_OFF_DIAGONAL = ((0, 1), (0, 2), (2, 1))


# -- what one run holds ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Trace:
    """One joint's angle over one recorded episode."""

    time: np.ndarray  # [s]
    theta: np.ndarray  # [rad]
    fell: bool


@dataclass(frozen=True)
class RunEvidence:
    """What the claims read of one finished run (one cell of the study)."""

    cell: str
    engine: str  # trained on
    seed: int
    result: dict[str, Any]  # its result.json
    joints: tuple[str, ...]
    setpoints: tuple[float, ...]
    #: task joint -> its stage-1 episode with its learned PID alone (trajectory.npz stage1_<joint>)
    stage1: dict[str, Trace] = field(default_factory=dict)
    #: the back joint with the learned PIDs and W = I / the learned W, simulated to the end of the
    #: episode on the training engine (evaluations/<engine>/, task.end_on_fall = false); None: missing
    back_before: Trace | None = None
    back_after: Trace | None = None
    #: engine -> the evaluation there: {"baseline_fell", "goal_reached", "one_leg_time_s", "time_on_ground_s"}
    transfer: dict[str, dict[str, Any]] = field(default_factory=dict)
    curve: list[float] = field(default_factory=list)  # stage-2 J(w) per iteration
    #: per stage-2 iteration: the lowest cost of its evaluations (w and w + z), and whether one reached the goal
    curve_best: list[float] = field(default_factory=list)
    curve_goal: list[bool] = field(default_factory=list)


class Outcome(NamedTuple):
    """A claim tested on one run: ``holds`` (None: the run does not hold what it needs, ``text``
    says why), the measured values for people (``text``) and for machines (``values``)."""

    holds: bool | None
    text: str
    values: dict[str, Any]


@dataclass(frozen=True)
class Claim:
    id: str
    title: str
    paper: str  # what the paper states, and where
    criterion: str  # what must hold in one run, as the report prints it
    test: Callable[[RunEvidence], Outcome]


# -- measurements on traces (pure functions, unit-tested) ----------------------------------------
def overshoot(trace: Trace, setpoint: float) -> float:
    """How far the joint went past its set point, in the direction of its step, as a fraction of
    the step |theta* - theta(0)| (0 when it never passed it)."""
    step = setpoint - float(trace.theta[0])
    if step == 0:
        return 0.0
    past = np.sign(step) * (trace.theta - setpoint)
    return float(max(0.0, past.max()) / abs(step))


def steady_state_error(trace: Trace, setpoint: float, window_s: float) -> float:
    """|mean of theta - theta*| over the last ``window_s`` of the episode, as a fraction of the step."""
    step = abs(setpoint - float(trace.theta[0])) or 1.0
    last = trace.time >= trace.time[-1] - window_s - 1e-9
    return float(abs(np.mean(trace.theta[last] - setpoint)) / step)


def time_beyond(trace: Trace, setpoint: float, band: float) -> float:
    """Time [s] the joint spends more than ``band`` [rad] past its set point in the direction of
    its step: the sum of the sample intervals that start beyond it."""
    step = setpoint - float(trace.theta[0])
    direction = 1.0 if step >= 0 else -1.0
    beyond = direction * (trace.theta[:-1] - setpoint) > band
    return float(np.sum(np.diff(trace.time)[beyond]))


def step_size(trace: Trace, setpoint: float) -> float:
    return abs(setpoint - float(trace.theta[0]))


def band_edge(trace: Trace, setpoint: float, band: float) -> float:
    """The angle [rad] ``band`` past the set point in the direction of the step (what
    :func:`time_beyond` counts beyond)."""
    return setpoint + (band if setpoint - float(trace.theta[0]) >= 0 else -band)


# -- the claims ----------------------------------------------------------------------------------------
def _c1(run: RunEvidence) -> Outcome:
    b = run.result["baseline"]
    fell = bool(b["fell"])
    when = f" (stopped at {b['ended_at_fall_s']:.2f} s)" if b.get("ended_at_fall_s") is not None else ""
    text = (
        f"fell{when}, {b['time_on_ground_s']:.2f} s on the ground"
        if fell
        else f"did not fall ({b['one_leg_time_s']:.2f} s on one leg)"
    )
    return Outcome(
        fell,
        text,
        {"fell": fell, "time_on_ground_s": b["time_on_ground_s"], "ended_at_fall_s": b.get("ended_at_fall_s")},
    )


def _c2(run: RunEvidence) -> Outcome:
    r = run.result
    f = r["final"]
    goal = bool(r["goal_reached"])
    errors = [float(v) for v in f["final_errors_rad"].values()]
    first = r.get("first_goal_evaluation")
    values = {
        "goal_reached": goal,
        "fell": bool(f["fell"]),
        "one_leg_time_s": f["one_leg_time_s"],
        "final_errors_rad": errors,
        "first_goal_evaluation": None if first is None else int(first) + 1,
        "evaluations": r["evaluations"],
    }
    err = " / ".join(f"{e:+.3f}" for e in errors)
    hold = f.get("hold")
    if hold is not None:
        values["held_s"] = hold["held_s"]
    if goal:
        at = f"held goal at evaluation {int(first) + 1}" if first is not None else "held goal"
        held = f", held {hold['held_s']:.2f} s past T" if hold is not None else ""
        text = f"{at}; {f['one_leg_time_s']:.2f} s on one leg, final errors {err} rad{held}"
    else:
        why = "" if hold is None else f", the goal at T held {hold['held_s']:.2f} s past it ({hold['ended_by']})"
        text = f"no held goal in {r['evaluations']} evaluations ({'fell' if f['fell'] else 'did not fall'}, {f['one_leg_time_s']:.2f} s on one leg, final errors {err} rad{why})"
    return Outcome(goal, text, values)


def _c3(run: RunEvidence) -> Outcome:
    w = run.result.get("W")
    if w is None:
        return Outcome(None, "no W in result.json (layer 2 is not the linear W)", {})
    W = np.asarray(w, dtype=float)
    n = W.shape[0]
    off = [(i, j) for i in range(n) for j in range(n) if i != j]
    i, j = max(off, key=lambda ij: abs(W[ij]))
    largest = float(abs(W[i, j]))
    paper = np.asarray(PAPER_W)
    pointed = [(a, b) for a, b in PAPER_OFF_DIAGONAL if a < n and b < n]
    agree = [bool(np.sign(W[a, b]) == np.sign(paper[a, b])) for a, b in pointed]
    agree_all = [bool(np.sign(W[a, b]) == np.sign(paper[a, b])) for a, b in off if a < 3 and b < 3]
    named = "; ".join(f"W{a + 1}{b + 1} = {W[a, b]:+.3f} (paper {paper[a, b]:+.3f})" for a, b in pointed)
    text = (
        f"largest off-diagonal |W{i + 1}{j + 1}| = {largest:.3f} (paper: 0.364); {named}; "
        f"signs as the paper's: {sum(agree)} of {len(agree)} of these, {sum(agree_all)} of {len(agree_all)} off-diagonal terms"
    )
    values = {
        "W": W.tolist(),
        "largest_off_diagonal": largest,
        "largest_at": [i + 1, j + 1],
        "paper_terms": {
            f"W{a + 1}{b + 1}": {"learned": float(W[a, b]), "paper": paper[a, b], "same_sign": s}
            for (a, b), s in zip(pointed, agree)
        },
        "same_sign_off_diagonal": sum(agree_all),
        "off_diagonal_terms": len(agree_all),
    }
    return Outcome(largest >= C3_MIN_OFF_DIAGONAL, text, values)


def _c4(run: RunEvidence) -> Outcome:
    before, after = run.back_before, run.back_after
    if before is None or after is None:
        return Outcome(None, f"no evaluation on {run.engine} with the episodes simulated to their end", {})
    setpoint = run.setpoints[BACK]
    band = C4_BAND * step_size(before, setpoint)
    t_before, t_after = time_beyond(before, setpoint, band), time_beyond(after, setpoint, band)
    o_before, o_after = overshoot(before, setpoint), overshoot(after, setpoint)
    text = (
        f"{t_before:.2f} s with W = I{' (fell)' if before.fell else ''} against {t_after:.2f} s learned"
        f"{' (fell)' if after.fell else ''} beyond {band_edge(before, setpoint, band):.3f} rad; peak overshoot {o_before:.0%} and {o_after:.0%}"
    )
    values = {
        "band_rad": band,
        "time_beyond_before_s": t_before,
        "time_beyond_after_s": t_after,
        "overshoot_before": o_before,
        "overshoot_after": o_after,
        "fell_before": before.fell,
        "fell_after": after.fell,
    }
    return Outcome(t_after < t_before, text, values)


STEADY_WINDOW_S = 1.0


def _c5(run: RunEvidence) -> Outcome:
    joints = run.joints
    if len(joints) <= HIP:
        return Outcome(
            None, f"needs the back and the hip as the first two task joints (the task has {', '.join(joints)})", {}
        )
    missing = [joints[k] for k in (BACK, HIP) if joints[k] not in run.stage1]
    if missing:
        return Outcome(None, f"no stage-1 episode of {', '.join(missing)} (stage 1 not run)", {})
    parts, values, ok = [], {}, True
    for k in range(len(joints)):
        trace = run.stage1.get(joints[k])
        if trace is None:
            continue
        sp = run.setpoints[k]
        o, e = overshoot(trace, sp), steady_state_error(trace, sp, STEADY_WINDOW_S)
        gains = run.result.get("layer1_params", {}).get(joints[k])
        values[joints[k]] = {
            "overshoot": o,
            "steady_state_error": e,
            "fell": trace.fell,
            "learned_gains": gains,
            "paper_gains": list(PAPER_PID[k]) if k < 3 else None,
        }
        name = PAPER_JOINTS[k] if k < 3 else joints[k]
        if k == BACK:
            ok &= o >= C5_LARGE_OVERSHOOT and e <= C5_STEADY_ERROR and not trace.fell
            parts.append(f"back: overshoot {o:.0%}, steady-state error {e:.1%}{', fell' if trace.fell else ''}")
        elif k == HIP:
            ok &= o <= C5_SMALL_OVERSHOOT and e <= C5_STEADY_ERROR
            parts.append(f"hip: overshoot {o:.0%}, steady-state error {e:.1%}")
        else:
            parts.append(f"{name}: overshoot {o:.0%}, error {e:.1%} (no criterion)")
    return Outcome(bool(ok), "; ".join(parts), values)


CLAIMS: tuple[Claim, ...] = (
    Claim(
        "C1",
        "With the learned PIDs and W = I the robot falls",
        "Fig. 3: the direct solution (each joint driven by its own PID, W = I) falls when it attempts the goal configuration.",
        "The run's baseline episode (its learned PIDs, W = I, on the engine it learned on) fell: a non-foot link on the floor, "
        "the CoM below 0.6 of its standing height, or the CoM outside the support polygon for 0.5 s (result.json baseline.fell).",
        _c1,
    ),
    Claim(
        "C2",
        "The learned W reaches the goal configuration on one leg without falling",
        "Fig. 5: after learning the coordination layer, the robot lifts its left leg to the goal configuration and keeps its balance.",
        "The run's final episode (learned PIDs and W) reached the held goal: it never fell, it ends on the stance foot alone with the CoM "
        "over it, every task joint within the goal tolerance (0.1 rad) of its set point, at rest, and the same controller simulated "
        "task.hold_s (10 s) past the episode keeps all of that with the CoM at least task.goal_margin_m (1 mm) inside the stance "
        "sole (result.json goal_reached, final.hold).",
        _c2,
    ),
    Claim(
        "C3",
        "The learned W has grown non-zero off-diagonal terms",
        "Section 5.2: the learned W has off-diagonal terms W12 = -0.364, W13 = -0.194, W32 = 0.147 (diagonal 0.66 to 1.03): "
        "'the non-diagonal parameters have grown, allowing the coordination'.",
        f"Some off-diagonal |W_ij| >= {C3_MIN_OFF_DIAGONAL} (W0 = I has none; {C3_MIN_OFF_DIAGONAL} is a tenth of its diagonal, about "
        "3 sigma of one perturbation). The signs of W12, W13 and W32 against the paper's are reported, not required: the paper's "
        "error sign is not the same in its section 2.1 and its eq. 9, and its joint axes are Webots'.",
        _c3,
    ),
    Claim(
        "C4",
        "After coordination learning the back joint's overshoot is shorter in time",
        "Fig. 6b: the back joint before (W = I) and after coordination learning; 'the overshoot must be shorter in time'.",
        f"The back joint spends less time more than {C4_BAND:.0%} of its step past its set point with the learned W than with W = I "
        "(learned PIDs in both), both episodes simulated to the end (task.duration, 12 s in the paper's protocol) on the engine the "
        "run learned on (lccfw evaluate with task.end_on_fall = false, so the fall of W = I is part of it).",
        _c4,
    ),
    Claim(
        "C5",
        "The learned back PID overshoots much with no steady-state error; the hip PID tracks well",
        "Fig. 4: the back joint under its learned PID 'presents big overshoot, but no stationary error'; the hip's 'better solution' "
        "tracks its set point. PID_1 = [0.747, 0.110, 0.076], PID_2 = [0.765, 0.030, 0], PID_3 = [0.183, 0.011, 0.003].",
        f"In the stage-1 episodes (each joint with its learned PID alone, as stage 1 evaluates it: the back standing, the hip "
        f"suspended), the back overshoots by at least {C5_LARGE_OVERSHOOT:.0%} of its step, its mean error over the last "
        f"{STEADY_WINDOW_S:g} s is within {C5_STEADY_ERROR:.0%} of its step and it did not fall; the hip overshoots by at most "
        f"{C5_SMALL_OVERSHOOT:.0%} and its error over the last {STEADY_WINDOW_S:g} s is within {C5_STEADY_ERROR:.0%}.",
        _c5,
    ),
)


def verdict(outcomes: Sequence[Outcome | None]) -> dict[str, Any]:
    """A claim on one engine over its seeds: ``holds`` runs of ``measured`` (None outcomes are runs
    that did not finish), and the word for it."""
    measured = [o for o in outcomes if o is not None and o.holds is not None]
    k = sum(bool(o.holds) for o in measured)
    n = len(measured)
    if n == 0:
        word = "not measured"
    elif k == n:
        word = "holds"
    elif k == 0:
        word = "does not hold"
    else:
        word = "holds in some seeds"
    text = "not measured" if n == 0 else f"holds in {k} of {n} seed{'s' if n != 1 else ''}"
    unmeasured = len(outcomes) - n
    if unmeasured and n:
        text += f" ({unmeasured} not measured)"
    return {"verdict": word, "holds": k, "measured": n, "runs": len(outcomes), "text": text}
