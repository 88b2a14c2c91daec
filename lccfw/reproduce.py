"""``lccfw reproduce``: the paper's claims C1 to C5, measured over seeds on every engine.

It is a built-in study (:class:`lccfw.study.Study`, run by :func:`lccfw.study.run_study` like any
other): the default ``lccfw run`` config (stage 1 learns each joint's PID, stage 2 learns W, stage 2
stops at the goal), the grid ``backend.name`` x ``seed`` (seeds 0 to N-1), and every learned
controller evaluated on every engine (``lccfw evaluate``) with every episode simulated to its end
(``task.end_on_fall = false``: the back joint after a fall is part of Figure 6b). The report is
then built from the study directory alone (:func:`write_report`; ``lccfw reproduce --report``)::

    DIR/study.toml, DIR/runs/<cell>/, DIR/summary.*   as lccfw study writes them
    DIR/REPORT.md        each claim: the paper's statement, the criterion, the measured value and
                         verdict per engine and seed, the figures
    DIR/REPORT.html      the same, the figures embedded (base64 PNG)
    DIR/report.json      every claim's measured values and verdicts, for machines
    DIR/figures/*.png    the figures, redrawn like the paper's Figures 3 to 6

Each claim is one :class:`Claim` of :data:`CLAIMS`: its criterion as printed in the report and
the function that tests it on one run, next to each other, with the thresholds as the named
constants above them. They were fixed before any reproduction was run and are not tuned to pass.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from lccfw.exceptions import InvalidConfig, LccfwError, RunDirectoryError
from lccfw.io import atomic_write_bytes, atomic_write_json, atomic_write_text

__all__ = [
    "DESCRIPTION",
    "EVALUATE_SET",
    "REPORT_FILES",
    "PAPER_PID",
    "PAPER_W",
    "Trace",
    "RunEvidence",
    "Outcome",
    "Claim",
    "CLAIMS",
    "reproduce_study",
    "read_evidence",
    "verdict",
    "best_run",
    "Report",
    "build_report",
    "write_report",
]

DESCRIPTION = "lccfw reproduce: the claims C1 to C5 of 'Collaborative control in a humanoid dynamic task'"
#: the overrides of every evaluation: simulated to the end of the episode, falls included
EVALUATE_SET = ("task.end_on_fall=false",)
REPORT_FILES = ("REPORT.md", "REPORT.html", "report.json")
FIGURES = "figures"

# -- the paper's numbers (section 5) -------------------------------------------------------------------
#: learned gains [kp, kd, ki] (eq. 9's order) of the back, hip and knee: PID_1, PID_2, PID_3
PAPER_PID = ((0.746946, 0.109505, 0.0761541), (0.76541, 0.0300045, 0.0), (0.182792, 0.0114312, 0.00324704))
#: the learned coordination matrix (rows: motor of the back, hip, knee; columns: their PIDs)
PAPER_W = ((0.6612900, -0.3643360, -0.1936260), (-0.0497653, 1.0266600, -0.0684569), (0.0285586, 0.1469820, 0.9642390))
#: the paper's joints 1, 2, 3, as the task joints in this order
PAPER_JOINTS = ("back", "hip", "knee")
BACK, HIP, KNEE = 0, 1, 2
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
    text = f"fell{when}, {b['time_on_ground_s']:.2f} s on the ground" if fell else f"did not fall ({b['one_leg_time_s']:.2f} s on one leg)"
    return Outcome(fell, text, {"fell": fell, "time_on_ground_s": b["time_on_ground_s"], "ended_at_fall_s": b.get("ended_at_fall_s")})


def _c2(run: RunEvidence) -> Outcome:
    r = run.result
    f = r["final"]
    goal = bool(r["goal_reached"])
    errors = [float(v) for v in f["final_errors_rad"].values()]
    first = r.get("first_goal_evaluation")
    values = {
        "goal_reached": goal, "fell": bool(f["fell"]), "one_leg_time_s": f["one_leg_time_s"], "final_errors_rad": errors,
        "first_goal_evaluation": None if first is None else int(first) + 1, "evaluations": r["evaluations"],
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


#: C3: an off-diagonal term counts as grown from W0 = I when it reaches a tenth of W0's diagonal,
#: about three standard deviations (sigma = 0.032) of one weight-perturbation step
C3_MIN_OFF_DIAGONAL = 0.1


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
    text = (f"largest off-diagonal |W{i + 1}{j + 1}| = {largest:.3f} (paper: 0.364); {named}; "
            f"signs as the paper's: {sum(agree)} of {len(agree)} of these, {sum(agree_all)} of {len(agree_all)} off-diagonal terms")
    values = {
        "W": W.tolist(), "largest_off_diagonal": largest, "largest_at": [i + 1, j + 1],
        "paper_terms": {f"W{a + 1}{b + 1}": {"learned": float(W[a, b]), "paper": paper[a, b], "same_sign": s} for (a, b), s in zip(pointed, agree)},
        "same_sign_off_diagonal": sum(agree_all), "off_diagonal_terms": len(agree_all),
    }
    return Outcome(largest >= C3_MIN_OFF_DIAGONAL, text, values)


#: C4: "above its set point" means more than this fraction of the back's step past it (the 5 %
#: band of a settling time), so that a joint resting at its set point does not count
C4_BAND = 0.05


def _c4(run: RunEvidence) -> Outcome:
    before, after = run.back_before, run.back_after
    if before is None or after is None:
        return Outcome(None, f"no evaluation on {run.engine} with the episodes simulated to their end", {})
    setpoint = run.setpoints[BACK]
    band = C4_BAND * step_size(before, setpoint)
    t_before, t_after = time_beyond(before, setpoint, band), time_beyond(after, setpoint, band)
    o_before, o_after = overshoot(before, setpoint), overshoot(after, setpoint)
    text = (f"{t_before:.2f} s with W = I{' (fell)' if before.fell else ''} against {t_after:.2f} s learned"
            f"{' (fell)' if after.fell else ''} beyond {band_edge(before, setpoint, band):.3f} rad; peak overshoot {o_before:.0%} and {o_after:.0%}")
    values = {"band_rad": band, "time_beyond_before_s": t_before, "time_beyond_after_s": t_after, "overshoot_before": o_before,
              "overshoot_after": o_after, "fell_before": before.fell, "fell_after": after.fell}
    return Outcome(t_after < t_before, text, values)


#: C5: a "large" overshoot is at least this fraction of the step (a damping ratio below about 0.46)
C5_LARGE_OVERSHOOT = 0.20
#: C5: "tracks well": an overshoot of at most this fraction of the step
C5_SMALL_OVERSHOOT = 0.10
#: C5: "no steady-state error": the mean error over the last second within this fraction of the step
C5_STEADY_ERROR = 0.05
STEADY_WINDOW_S = 1.0


def _c5(run: RunEvidence) -> Outcome:
    joints = run.joints
    if len(joints) <= HIP:
        return Outcome(None, f"needs the back and the hip as the first two task joints (the task has {', '.join(joints)})", {})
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
        values[joints[k]] = {"overshoot": o, "steady_state_error": e, "fell": trace.fell, "learned_gains": gains,
                             "paper_gains": list(PAPER_PID[k]) if k < 3 else None}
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
        "C1", "With the learned PIDs and W = I the robot falls",
        "Fig. 3: the direct solution (each joint driven by its own PID, W = I) falls when it attempts the goal configuration.",
        "The run's baseline episode (its learned PIDs, W = I, on the engine it learned on) fell: a non-foot link on the floor, "
        "the CoM below 0.6 of its standing height, or the CoM outside the support polygon for 0.5 s (result.json baseline.fell).",
        _c1,
    ),
    Claim(
        "C2", "The learned W reaches the goal configuration on one leg without falling",
        "Fig. 5: after learning the coordination layer, the robot lifts its left leg to the goal configuration and keeps its balance.",
        "The run's final episode (learned PIDs and W) reached the held goal: it never fell, it ends on the stance foot alone with the CoM "
        "over it, every task joint within the goal tolerance (0.1 rad) of its set point, at rest, and the same controller simulated "
        "task.hold_s (10 s) past the episode keeps all of that with the CoM at least task.goal_margin_m (1 mm) inside the stance "
        "sole (result.json goal_reached, final.hold).",
        _c2,
    ),
    Claim(
        "C3", "The learned W has grown non-zero off-diagonal terms",
        "Section 5.2: the learned W has off-diagonal terms W12 = -0.364, W13 = -0.194, W32 = 0.147 (diagonal 0.66 to 1.03): "
        "'the non-diagonal parameters have grown, allowing the coordination'.",
        f"Some off-diagonal |W_ij| >= {C3_MIN_OFF_DIAGONAL} (W0 = I has none; {C3_MIN_OFF_DIAGONAL} is a tenth of its diagonal, about "
        "3 sigma of one perturbation). The signs of W12, W13 and W32 against the paper's are reported, not required: the paper's "
        "error sign is not the same in its section 2.1 and its eq. 9, and its joint axes are Webots'.",
        _c3,
    ),
    Claim(
        "C4", "After coordination learning the back joint's overshoot is shorter in time",
        "Fig. 6b: the back joint before (W = I) and after coordination learning; 'the overshoot must be shorter in time'.",
        f"The back joint spends less time more than {C4_BAND:.0%} of its step past its set point with the learned W than with W = I "
        "(learned PIDs in both), both episodes simulated to the end (task.duration, 12 s in the paper's protocol) on the engine the "
        "run learned on (lccfw evaluate with task.end_on_fall = false, so the fall of W = I is part of it).",
        _c4,
    ),
    Claim(
        "C5", "The learned back PID overshoots much with no steady-state error; the hip PID tracks well",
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


# -- the study -------------------------------------------------------------------------------------
def reproduce_study(
    *, seeds: int = 5, backends: Sequence[str] | None = None, evaluate_on: Sequence[str] | None = None, overrides: Sequence[str] = ()
) -> Any:
    """The study ``lccfw reproduce`` runs: seeds 0 to ``seeds`` - 1 on each of ``backends``
    (default: every registered backend), each learned controller evaluated on the engines it
    learned on and on ``evaluate_on`` (default: every registered backend), with every evaluation's
    episodes simulated to the end. ``overrides`` (``key=value``) change every run's config: the
    report then says that it is not the paper's protocol."""
    from lccfw.config import parse_set
    from lccfw.plugins import get_registry
    from lccfw.study import Study, _nest

    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise InvalidConfig(f"--seeds must be a whole number of seeds >= 1 (seeds 0 to N-1), got {seeds!r}")
    registry = get_registry()
    registered = sorted(registry.names("backend"))
    train = _names(backends, "--backends") or registered
    others = _names(evaluate_on, "--evaluate-on") or registered
    for name in (*train, *others):
        registry.get("backend", name)  # the registry's message, with did-you-mean
    base: dict[str, Any] = {}
    for item in overrides:
        keys, value = parse_set(item)
        key = ".".join(keys)
        if key == "seed" or key in ("backend", "backend.name"):
            what = "--seeds" if key == "seed" else "--backends"
            raise InvalidConfig(f"--set {item}: lccfw reproduce sets {key} itself; give {what} instead")
        if key == "execution" or key.startswith("execution."):
            raise InvalidConfig(f"--set {item}: how the runs are executed is given with --workers/--executor/--ray-address")
        base[key] = value
    doc = {
        "study": {"description": DESCRIPTION},
        "base": _nest(base),
        "grid": {"backend.name": list(train), "seed": list(range(seeds))},
        "evaluate": {"backends": list(dict.fromkeys([*train, *others])), "set": list(EVALUATE_SET)},
    }
    return Study.from_document(doc, source="lccfw reproduce")


def _names(values: Sequence[str] | None, option: str) -> list[str]:
    """Backend names from a repeatable option whose values may also be comma-separated."""
    out: list[str] = []
    for value in values or ():
        for name in (v.strip() for v in value.split(",")):
            if not name:
                raise InvalidConfig(f"{option} has an empty backend name in '{value}'")
            if name in out:
                raise InvalidConfig(f"{option} names '{name}' twice")
            out.append(name)
    return out


def is_reproduce_study(study: Any) -> bool:
    return study.description == DESCRIPTION and list(study.grid) == ["backend.name", "seed"] and study.evaluate_set == EVALUATE_SET


def study_overrides(study: Any) -> list[str]:
    """The ``key=value`` overrides of the paper's protocol in a reproduce study's [base]."""
    from lccfw.study import _flatten, _toml

    return [f"{k}={_toml(v)}" for k, v in _flatten(study.base).items()]


# -- reading the runs ------------------------------------------------------------------------------------
def _npz(path: Path) -> dict[str, np.ndarray]:
    from lccfw.datafile import DataError, read_npz

    try:
        return read_npz(path.read_bytes())
    except (OSError, DataError):
        return {}


def _trace(arrays: dict[str, np.ndarray], episode: str, column: int, max_unsupported_s: float) -> Trace | None:
    try:
        t = np.asarray(arrays[f"{episode}/time"], dtype=float)
        theta = np.asarray(arrays[f"{episode}/theta"], dtype=float)[:, column]
        on_ground = np.asarray(arrays[f"{episode}/on_ground"], dtype=bool)
        unsupported = np.asarray(arrays[f"{episode}/unsupported"], dtype=bool)
    except (KeyError, IndexError):
        return None
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    longest = run = 0
    for u in unsupported:
        run = run + 1 if u else 0
        longest = max(longest, run)
    return Trace(t, theta, bool(on_ground.any()) or longest * dt >= max_unsupported_s - 1e-12)


def read_evidence(run_dir: Path, cell: str, result: dict[str, Any]) -> RunEvidence:
    """What the claims need of the finished run in ``run_dir`` (missing parts are left empty)."""
    from lccfw.config import load_config
    from lccfw.study_summary import _curve

    try:
        max_unsupported = load_config(run_dir / "config.toml").fall.max_unsupported_s
    except LccfwError:
        max_unsupported = 0.5
    joints = tuple(result["task_joints"])
    engine = str(result["backend"])
    arrays = _npz(run_dir / "trajectory.npz")
    stage1 = {}
    for joint in joints:
        trace = _trace(arrays, f"stage1_{joint}", 0, max_unsupported)
        if trace is not None:
            stage1[joint] = trace
    transfer: dict[str, dict[str, Any]] = {}
    before = after = None
    evaluations = run_dir / "evaluations"
    for path in sorted(evaluations.iterdir()) if evaluations.is_dir() else []:
        try:
            doc = json.loads((path / "result.json").read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue
        if path.name != doc.get("backend"):  # evaluations/<backend>-2 and others: not the study's
            continue
        transfer[path.name] = {
            "baseline_fell": bool(doc["baseline"]["fell"]), "goal_reached": bool(doc["final"]["goal_reached"]),
            "final_fell": bool(doc["final"]["fell"]), "one_leg_time_s": doc["final"]["one_leg_time_s"],
        }
        if path.name == engine:
            ev = _npz(path / "trajectory.npz")
            before = _trace(ev, "baseline", BACK, max_unsupported)
            after = _trace(ev, "final", BACK, max_unsupported)
    curve, _ = _curve(run_dir)
    best, goal = _iterations(run_dir)
    return RunEvidence(cell, engine, int(result["seed"]), result, joints, tuple(float(s) for s in result["setpoints_rad"]), stage1,
                       before, after, transfer, curve, best, goal)


def _iterations(run_dir: Path) -> tuple[list[float], list[bool]]:
    """Per stage-2 iteration of history.csv: the lowest cost of its evaluations, and whether one reached the goal."""
    from lccfw.study_summary import stage2_rows

    per: dict[int, list[dict[str, str]]] = {}
    for r in stage2_rows(run_dir) or []:
        per.setdefault(int(r["iteration"]), []).append(r)
    its = sorted(per)
    return [min(float(r["cost"]) for r in per[i]) for i in its], [any(r.get("goal") == "1" for r in per[i]) for i in its]


# -- the report ---------------------------------------------------------------------------------------
@dataclass
class Report:
    out: Path
    study: Any
    overrides: list[str]
    engines: list[str]  # trained on
    evaluated_on: list[str]
    seeds: list[int]
    cells: list[Any]  # lccfw.study_summary.CellSummary
    runs: dict[str, RunEvidence]  # cell name -> evidence (finished cells)
    outcomes: dict[str, dict[str, Outcome]]  # claim id -> cell name -> outcome
    verdicts: dict[str, dict[str, dict[str, Any]]]  # claim id -> engine -> verdict
    best: dict[str, str]  # engine -> cell name of its best run
    figures: dict[str, str | None] = field(default_factory=dict)  # figure key -> path relative to out (None: not drawn)
    notes: list[str] = field(default_factory=list)

    def engine_cells(self, engine: str) -> list[Any]:
        return [c for c in self.cells if c.grid["backend.name"] == engine]


def best_run(runs: Sequence[RunEvidence]) -> RunEvidence | None:
    """The paper's 'best solution': of the runs that reached the goal the one with the lowest final
    cost; when none did, the lowest final cost."""
    if not runs:
        return None
    goal = [r for r in runs if r.result.get("goal_reached")]
    return min(goal or runs, key=lambda r: (float(r.result["final"]["cost"]), r.seed))


def build_report(out: Path) -> Report:
    """Read the reproduce study in ``out`` and test every claim on every finished run (no files written)."""
    from lccfw.study_summary import summarize

    out = Path(out)
    s = summarize(out)
    if not is_reproduce_study(s.study):
        raise RunDirectoryError(f"'{out}' holds a study that lccfw reproduce did not make (its summary: lccfw study {out} --summary)")
    engines = list(s.study.grid["backend.name"])
    runs: dict[str, RunEvidence] = {}
    for c in s.cells:
        if c.finished and c.result is not None:
            runs[c.name] = read_evidence(out / c.run_dir, c.name, c.result)
    outcomes = {claim.id: {name: claim.test(run) for name, run in runs.items()} for claim in CLAIMS}
    verdicts = {
        claim.id: {e: verdict([outcomes[claim.id].get(c.name) for c in s.cells if c.grid["backend.name"] == e]) for e in engines}
        for claim in CLAIMS
    }
    best = {}
    for e in engines:
        b = best_run([r for r in runs.values() if r.engine == e])
        if b is not None:
            best[e] = b.cell
    return Report(out, s.study, study_overrides(s.study), engines, list(s.study.evaluate_backends), list(s.study.grid["seed"]), s.cells,
                  runs, outcomes, verdicts, best)


# -- figures ---------------------------------------------------------------------------------------------
def _figure_path(report: Report, name: str) -> Path:
    return report.out / FIGURES / name


def _save(report: Report, key: str, fig: Any) -> None:
    from lccfw.plots import save_png

    path = _figure_path(report, f"{key}.png")
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    report.figures[key] = f"{FIGURES}/{key}.png"


def _fig4(report: Report) -> Any:
    import matplotlib.pyplot as plt

    engines = [e for e in report.engines if e in report.best]
    n = len(next(iter(report.runs.values())).joints) if report.runs else 3
    fig, axes = plt.subplots(max(1, len(engines)), n, figsize=(4.0 * n, 3.2 * max(1, len(engines))), squeeze=False)
    for row, e in zip(axes, engines):
        best = report.runs[report.best[e]]
        for k, ax in enumerate(row):
            joint = best.joints[k]
            for run in (r for r in report.runs.values() if r.engine == e):
                tr = run.stage1.get(joint)
                if tr is not None and run is not best:
                    ax.plot(tr.time, tr.theta, "-", color="0.7", lw=0.7)
            tr = best.stage1.get(joint)
            if tr is not None:
                ax.plot(tr.time, tr.theta, "-", color="tab:blue", lw=1.4, label=f"seed {best.seed} (best run)")
            ax.axhline(best.setpoints[k], color="k", ls="--", lw=0.8, label="set point")
            gains = best.result.get("layer1_params", {}).get(joint)
            learned = "[" + ", ".join(f"{g:.3f}" for g in gains) + "]" if gains else "?"
            paper = "[" + ", ".join(f"{g:.3f}" for g in PAPER_PID[k]) + "]" if k < 3 else "–"
            ax.set_title(f"{e}: {joint}\nlearned {learned}, paper {paper}", fontsize=8)
            ax.set_xlabel("time [s]")
            ax.set_ylabel("angle [rad]")
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 4: each joint under its learned PID alone (stage 1); grey: the other seeds", fontsize=10)
    fig.tight_layout()
    return fig


def _fig6a(report: Report, last: int = 20) -> Any:
    import matplotlib.pyplot as plt

    engines = [e for e in report.engines if e in report.best]
    fig, axes = plt.subplots(1, max(1, len(engines)), figsize=(4.6 * max(1, len(engines)), 3.4), squeeze=False)
    for ax, e in zip(axes[0], engines):
        run = report.runs[report.best[e]]
        curve = run.curve[-last:]
        first = len(run.curve) - len(curve)
        x = np.arange(first, first + len(curve))
        ax.plot(x, curve, "o-", color="tab:blue", ms=3, lw=1.2, label="J(w), the iterate")
        if len(run.curve_best) == len(run.curve):
            best, goal = np.array(run.curve_best[first:]), np.array(run.curve_goal[first:], dtype=bool)
            ax.plot(x, best, "s--", color="tab:orange", ms=3, lw=0.8, label="lowest J of the iteration (w, w + z)")
            if goal.any():
                ax.plot(x[goal], best[goal], "*", color="tab:green", ms=12, label="an evaluation reached the goal")
        ax.legend(fontsize=7)
        ax.set_title(f"{e}, seed {run.seed}: J(w), last {len(curve)} of {len(run.curve)} stage-2 iterations", fontsize=8)
        ax.set_xlabel("stage-2 iteration")
        ax.set_ylabel("J(w)")
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 6a: the cost of the best run over its last iterations", fontsize=10)
    fig.tight_layout()
    return fig


def _fig6b(report: Report) -> Any:
    import matplotlib.pyplot as plt

    engines = [e for e in report.engines if e in report.best]
    fig, axes = plt.subplots(1, max(1, len(engines)), figsize=(4.6 * max(1, len(engines)), 3.4), squeeze=False)
    for ax, e in zip(axes[0], engines):
        run = report.runs[report.best[e]]
        sp = run.setpoints[BACK]
        if run.back_before is not None and run.back_after is not None:
            b, a = run.back_before, run.back_after
            ax.plot(b.time, b.theta, ":", color="tab:red", lw=1.4, label=f"before: W = I{' (fell)' if b.fell else ''}")
            ax.plot(a.time, a.theta, "-", color="tab:blue", lw=1.2, label=f"after: learned W{' (fell)' if a.fell else ''}")
            band = C4_BAND * step_size(b, sp)
            ax.axhline(band_edge(b, sp, band), color="0.5", ls="-.", lw=0.7, label=f"{C4_BAND:.0%} of the step past the set point")
        else:
            ax.text(0.5, 0.5, "no evaluation simulated to the end", ha="center", va="center", transform=ax.transAxes)
        ax.axhline(sp, color="k", ls="--", lw=0.8, label="set point")
        ax.set_title(f"{e}, seed {run.seed}: {run.joints[BACK]}", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 6b: the back joint before and after coordination learning", fontsize=10)
    fig.tight_layout()
    return fig


def _open_renderer(engine: str, description: Any, *, width: int, height: int) -> Any:
    from lccfw.plugins import get_registry

    return get_registry().load("backend", engine).renderer(description, width=width, height=height)


def _renderer_engines(recorded_on: str) -> list[str]:
    """PyBullet's software TinyRenderer first (no OpenGL needed), then the recording's own engine."""
    from lccfw.plugins import get_registry

    names = get_registry().names("backend")
    return list(dict.fromkeys([*(["pybullet"] if "pybullet" in names else []), recorded_on]))


def _filmstrips(report: Report, *, frames: int = 8, width: int = 240, height: int = 180) -> None:
    """Figures 3 (W = I falls, simulated to the end) and 5 (the learned W) of each engine's best
    run, drawn by the first renderer that works; a note says why when none does."""
    from lccfw.replay import load_recording, render_filmstrip

    failures: dict[str, str] = {}
    for e in report.engines:
        if e not in report.best:
            continue
        run = report.runs[report.best[e]]
        run_dir = report.out / "runs" / run.cell
        wanted = [("fig3", run_dir / "evaluations" / e, "baseline", f"Fig. 3, {e} seed {run.seed}: learned PIDs and W = I (simulated to the end)"),
                  ("fig5", run_dir, "final", f"Fig. 5, {e} seed {run.seed}: learned PIDs and learned W")]
        for fig, path, episode, title in wanted:
            key = f"{fig}_{e}"
            report.figures[key] = None
            try:
                rec = load_recording(path)
                rec.episode(episode)
            except LccfwError as exc:
                report.notes.append(f"{key} ({title}) is not drawn: {exc}")
                continue
            for engine in _renderer_engines(rec.backend):
                try:
                    with _open_renderer(engine, rec.description, width=width, height=height) as renderer:
                        target = _figure_path(report, f"{key}.png")
                        target.parent.mkdir(parents=True, exist_ok=True)
                        render_filmstrip(rec, episode, renderer, target, frames=frames, title=f"{title}, drawn by {engine}")
                    report.figures[key] = f"{FIGURES}/{key}.png"
                    break
                except LccfwError as exc:
                    failures[engine] = str(exc)
            if report.figures[key] is None:
                why = "; ".join(f"{k}: {v}" for k, v in failures.items())
                report.notes.append(
                    f"{key} ({title}) is not drawn: no renderer works here ({why}). Draw it where one does: "
                    f"lccfw render {path} --episode {episode}"
                )


def write_figures(report: Report) -> None:
    if not report.best:
        report.notes.append("No run has finished yet: no figures.")
    else:
        _filmstrips(report)
        _save(report, "fig4", _fig4(report))
        _save(report, "fig6a", _fig6a(report))
        _save(report, "fig6b", _fig6b(report))
    # then, not before (a failed drawing leaves the earlier report's figures): a figure of an
    # earlier report that this one did not draw is not left behind
    drawn = {report.out / name for name in report.figures.values() if name}
    for key in ("fig3", "fig4", "fig5", "fig6a", "fig6b"):
        for path in (report.out / FIGURES).glob(f"{key}*.png") if (report.out / FIGURES).is_dir() else []:
            if path not in drawn:
                path.unlink()


# -- the documents ------------------------------------------------------------------------------------
def _yes(value: bool | None) -> str:
    return "–" if value is None else ("holds" if value else "does not hold")


def _blocks(report: Report) -> list[tuple]:
    """The report as blocks (("h", level, text), ("p", text), ("table", header, rows), ("img", path, alt),
    ("list", items)), written as markdown and as HTML from the same blocks."""
    b: list[tuple] = [("h", 1, "Reproduction of 'Collaborative control in a humanoid dynamic task'")]
    finished = sum(1 for c in report.cells if c.finished)
    failed = [c for c in report.cells if c.status == "failed"]
    unfinished = [c for c in report.cells if c.status == "unfinished"]
    versions = sorted({str(r.result.get("versions", {}).get("lccfw", "?")) for r in report.runs.values()})
    walls = [float(r.result["wall_time_s"]) for r in report.runs.values()]
    b.append(("p", f"Written by `lccfw reproduce` from the study directory alone (`lccfw reproduce --out {report.out} --report` "
                   f"rebuilds it). Engines trained on: {', '.join(report.engines)}; seeds {_seed_text(report.seeds)}; every learned "
                   f"controller evaluated on {', '.join(report.evaluated_on)}. Runs: {len(report.cells)}, {finished} finished, "
                   f"{len(failed)} failed, {len(unfinished)} unfinished. lccfw {', '.join(versions) or '–'}."))
    if walls:
        b.append(("p", f"Learning wall time per run (result.json): {min(walls):.1f} to {max(walls):.1f} s, median "
                       f"{float(np.median(walls)):.1f} s, {sum(walls):.1f} s in all."))
    if report.overrides:
        b.append(("p", "**This is not the paper's protocol.** Every run's config was changed with: "
                       + ", ".join(f"`{o}`" for o in report.overrides) + ". The verdicts below are those of these runs only."))
    else:
        its = next((r.result.get("iterations_per_stage") for r in report.runs.values() if r.result.get("iterations_per_stage")), None)
        budget = f"{its['stage1']} iterations each" if its else "its default iterations"
        until = f"at most {its['stage2']} iterations" if its else "its default budget"
        b.append(("p", f"Protocol: the default `lccfw run` config, the paper's (stage 1 learns each joint's PID alone, {budget}; "
                       f"stage 2 learns W from W0 = I until the first evaluation that reaches the goal, {until}; the learner "
                       "and the episodes as `lccfw run` has them: see each run's config.toml)."))
    b.append(("h", 2, "Verdicts"))
    header = ["claim", *report.engines]
    rows = [[f"{c.id}: {c.title}", *(f"{report.verdicts[c.id][e]['verdict']} ({report.verdicts[c.id][e]['text']})" for e in report.engines)]
            for c in CLAIMS]
    b.append(("table", header, rows))
    b.append(("p", "A claim holds on an engine when it holds in every seed measured there; the counts say in how many it does."))
    for claim in CLAIMS:
        b.append(("h", 2, f"{claim.id}: {claim.title}"))
        b.append(("p", f"**The paper.** {claim.paper}"))
        b.append(("p", f"**Criterion (one run).** {claim.criterion}"))
        rows = []
        for c in report.cells:
            o = report.outcomes[claim.id].get(c.name)
            seed, engine = c.grid["seed"], c.grid["backend.name"]
            if o is None:
                rows.append([engine, str(seed), f"run {c.status}" + (f": {c.error}" if c.error else ""), "–"])
            else:
                rows.append([engine, str(seed), o.text, _yes(o.holds)])
        b.append(("table", ["engine", "seed", "measured", "verdict"], rows))
        b.append(("p", "Per engine: " + "; ".join(f"{e}: {report.verdicts[claim.id][e]['verdict']}, {report.verdicts[claim.id][e]['text']}"
                                                   for e in report.engines) + "."))
        if claim.id == "C5":
            b += _gains_blocks(report)
        for key, alt in _claim_figures(claim.id, report):
            path = report.figures.get(key)
            if path is not None:
                b.append(("img", path, alt))
    b += _transfer_blocks(report)
    b.append(("h", 2, "How the figures were chosen"))
    items = [f"The best run of an engine (the paper's 'best solution'): of its runs that reached the goal the one with the lowest final "
             f"cost, else the lowest final cost: " + (", ".join(f"{e}: seed {report.runs[n].seed}" for e, n in report.best.items()) or "none") + ".",
             "Fig. 3 and Fig. 6b use the evaluation on the training engine with task.end_on_fall = false (the whole episode, the fall "
             "included); Fig. 5 the run's own final episode; Fig. 4 the stage-1 episodes in the run's trajectory.npz; Fig. 6a "
             "its history.csv (J(w) of the stage-2 iterate).",
             "The paper's Fig. 4a shows the back with a set point of 0.3 rad; here the back learns with the task's "
             + (", ".join(sorted({f"{r.setpoints[BACK]:g} rad" for r in report.runs.values()})) or "set point") + "."]
    b.append(("list", items))
    if report.notes:
        b.append(("h", 2, "Notes"))
        b.append(("list", list(report.notes)))
    return b


def _seed_text(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]} to {seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _claim_figures(claim: str, report: Report) -> list[tuple[str, str]]:
    if claim == "C1":
        return [(f"fig3_{e}", f"Fig. 3 on {e}: W = I falls") for e in report.engines]
    if claim == "C2":
        return [(f"fig5_{e}", f"Fig. 5 on {e}: the learned W") for e in report.engines] + [("fig6a", "Fig. 6a: J(w) of the best run")]
    if claim == "C4":
        return [("fig6b", "Fig. 6b: the back joint before and after")]
    if claim == "C5":
        return [("fig4", "Fig. 4: the stage-1 step responses")]
    return []


def _gains_blocks(report: Report) -> list[tuple]:
    names = next(iter(report.runs.values())).joints if report.runs else ()
    header = ["engine", "seed", *(f"{PAPER_JOINTS[k] if k < 3 else j} [kp, kd, ki]" for k, j in enumerate(names))]
    rows = [["paper", "–", *("[" + ", ".join(f"{g:.3f}" for g in PAPER_PID[k]) + "]" if k < 3 else "–" for k in range(len(names)))]]
    for c in report.cells:
        run = report.runs.get(c.name)
        if run is None:
            continue
        params = run.result.get("layer1_params", {})
        rows.append([run.engine, str(run.seed), *("[" + ", ".join(f"{g:.3f}" for g in params.get(j, [])) + "]" for j in names)])
    return [("p", "The learned gains beside the paper's ([kp, kd, ki] of eq. 9: the derivative and the integral per 32 ms control step, "
                   "the output a velocity command [rad/s]):"), ("table", header, rows)]


def _transfer_rows(report: Report) -> list[dict[str, Any]]:
    rows = []
    for e in report.engines:
        runs = [r for r in report.runs.values() if r.engine == e]
        for other in report.evaluated_on:
            known = [r.transfer[other] for r in runs if other in r.transfer]
            rows.append({"trained_on": e, "evaluated_on": other, "n": len(known),
                         "w_identity_fell": sum(k["baseline_fell"] for k in known), "learned_goal": sum(k["goal_reached"] for k in known)})
    return rows


def _transfer_blocks(report: Report) -> list[tuple]:
    rows = [[r["trained_on"], r["evaluated_on"], f"{r['w_identity_fell']} of {r['n']}", f"{r['learned_goal']} of {r['n']}"] for r in _transfer_rows(report)]
    return [
        ("h", 2, "Transfer: each run's controllers on every engine"),
        ("p", "C1 and C2 measured again with `lccfw evaluate` on every engine (each episode simulated to its end, task.end_on_fall = false, "
              "which changes neither a fall nor the goal): on the training engine "
              "they repeat the run's own episodes, on the others they test whether the result is a property of the method or of one simulator."),
        ("table", ["trained on", "evaluated on", "W = I fell (C1)", "learned W reached the goal (C2)"], rows),
    ]


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def report_markdown(blocks: list[tuple]) -> str:
    lines: list[str] = []
    for block in blocks:
        kind = block[0]
        if kind == "h":
            lines += ["#" * block[1] + " " + block[2], ""]
        elif kind == "p":
            lines += [block[1], ""]
        elif kind == "list":
            lines += [f"- {item}" for item in block[1]] + [""]
        elif kind == "table":
            header, rows = block[1], block[2]
            lines.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
            lines.append("| " + " | ".join("---" for _ in header) + " |")
            lines += ["| " + " | ".join(_md_cell(x) for x in row) + " |" for row in rows]
            lines.append("")
        elif kind == "img":
            lines += [f"![{block[2]}]({block[1]})", ""]
    return "\n".join(lines)


def _inline_html(text: str) -> str:
    """Markdown's ``code`` and **bold** of the report's own text, escaped."""
    out = []
    for k, part in enumerate(text.split("`")):
        if k % 2:
            out.append(f"<code>{html.escape(part, quote=False)}</code>")
        else:
            bold = part.split("**")
            out.append("".join(f"<strong>{html.escape(x, quote=False)}</strong>" if i % 2 else html.escape(x, quote=False) for i, x in enumerate(bold)))
    return "".join(out)


def report_html(blocks: list[tuple], out: Path) -> str:
    title = blocks[0][2] if blocks and blocks[0][0] == "h" else "lccfw reproduce"
    parts = [
        "<!DOCTYPE html>", "<html lang=\"en\">", "<head>", "<meta charset=\"utf-8\">", f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em;line-height:1.4}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.25em .5em;text-align:left;vertical-align:top}"
        "th{background:#eee}img{max-width:100%}code{background:#f4f4f4}</style>",
        "</head>", "<body>",
    ]
    for block in blocks:
        kind = block[0]
        if kind == "h":
            parts.append(f"<h{block[1]}>{_inline_html(block[2])}</h{block[1]}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "list":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(item)}</li>" for item in block[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(h)}</th>" for h in block[1])
            body = "".join("<tr>" + "".join(f"<td>{_inline_html(x)}</td>" for x in row) + "</tr>" for row in block[2])
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "img":
            data = base64.b64encode((out / block[1]).read_bytes()).decode("ascii")
            parts.append(f"<figure><img alt=\"{html.escape(block[2])}\" src=\"data:image/png;base64,{data}\"><figcaption>{html.escape(block[2])}</figcaption></figure>")
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_value(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def report_document(report: Report) -> dict[str, Any]:
    claims = []
    for claim in CLAIMS:
        runs = []
        for c in report.cells:
            o = report.outcomes[claim.id].get(c.name)
            runs.append({"cell": c.name, "engine": c.grid["backend.name"], "seed": c.grid["seed"], "status": c.status,
                         "holds": None if o is None else o.holds, "measured": None if o is None else o.text,
                         "values": None if o is None else o.values})
        claims.append({"id": claim.id, "title": claim.title, "paper": claim.paper, "criterion": claim.criterion,
                       "engines": report.verdicts[claim.id], "runs": runs})
    return _json_value({
        "kind": "reproduce-report",
        "study": report.study.document(),
        "paper_protocol": not report.overrides,
        "overrides": report.overrides,
        "engines": report.engines,
        "evaluated_on": report.evaluated_on,
        "seeds": report.seeds,
        "thresholds": {"C3_MIN_OFF_DIAGONAL": C3_MIN_OFF_DIAGONAL, "C4_BAND": C4_BAND, "C5_LARGE_OVERSHOOT": C5_LARGE_OVERSHOOT,
                       "C5_SMALL_OVERSHOOT": C5_SMALL_OVERSHOOT, "C5_STEADY_ERROR": C5_STEADY_ERROR, "STEADY_WINDOW_S": STEADY_WINDOW_S},
        "paper": {"pid": {n: list(g) for n, g in zip(PAPER_JOINTS, PAPER_PID)}, "W": [list(r) for r in PAPER_W]},
        "runs": [
            {"cell": c.name, "engine": c.grid["backend.name"], "seed": c.grid["seed"], "status": c.status, "error": c.error,
             "run_dir": c.run_dir, "goal_reached": None if c.result is None else c.result.get("goal_reached"),
             "evaluations": None if c.result is None else c.result.get("evaluations"),
             "wall_time_s": None if c.result is None else c.result.get("wall_time_s"),
             "W": None if c.result is None else c.result.get("W"),
             "layer1_params": None if c.result is None else c.result.get("layer1_params")}
            for c in report.cells
        ],
        "claims": claims,
        "transfer": _transfer_rows(report),
        "best_runs": dict(report.best),
        "figures": dict(report.figures),
        "notes": list(report.notes),
    })


def write_report(out: Path) -> Report:
    """Build the report of the reproduce study in ``out`` from its files and write its figures,
    REPORT.md, REPORT.html and report.json (each atomically)."""
    report = build_report(out)
    write_figures(report)
    blocks = _blocks(report)
    atomic_write_text(report.out / "REPORT.md", report_markdown(blocks))
    atomic_write_bytes(report.out / "REPORT.html", report_html(blocks, report.out).encode("utf-8"))
    atomic_write_json(report.out / "report.json", report_document(report))
    return report


def verdict_lines(report: Report) -> list[str]:
    """The verdicts as lines for the terminal."""
    width = max(len(c.id) for c in CLAIMS)
    lines = []
    for claim in CLAIMS:
        per = "; ".join(f"{e}: {report.verdicts[claim.id][e]['verdict']} ({report.verdicts[claim.id][e]['text']})" for e in report.engines)
        lines.append(f"{claim.id:<{width}} {claim.title}: {per}")
    return lines
