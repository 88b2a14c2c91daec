"""The records lccfw stores and sends between processes: an episode's result, its trajectory
and hold, and the small records the runner, the executors and the checkpoints share.

Each is a frozen dataclass of data fields; :mod:`lccfw.core.datafile` builds them back from a
file by name (:data:`lccfw.core.datafile.RECORDS`), never from a pickle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Trajectory", "Hold", "EpisodeResult", "EpisodeSpec", "ConditionOutcome", "Evaluation", "StageResult", "Job"]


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
    controller simulated :attr:`~lccfw.task.definition.Task.hold_s` past T (:func:`~lccfw.task.episode.run_episode`). Samples T .. T + hold
    are judged; the first that fails ends the stand."""

    held_s: float  # how long past T the stand held [s]: Task.hold_steps control steps (at least hold_s), or when the first failing sample came
    held: bool  # held for the whole hold_s
    min_margin_m: float  # the smallest support margin over the samples that held (from T on) [m]
    max_error_rad: float  # the largest task-joint error over the samples that held (from T on) [rad]
    #: what ended the stand, None when it held: one of :func:`~lccfw.task.goal.stand_broken`'s reasons ("fell",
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


@dataclass(frozen=True)
class EpisodeSpec:
    """What one evaluation runs: which joints the controller drives and with which fixed parts.

    Picklable and small, so that an executor can send it to a worker with the parameters.
    """

    stage: str  # "stage1", "stage2", "baseline", "final"
    joints: tuple[str, ...]
    fixed_base: bool
    pid_gains: tuple[float, ...] | None = None  # fixed layer-1 parameters; None: x is layer 1
    coordination: bool = False  # True: x (or layer2_params) feeds layer 2


@dataclass(frozen=True)
class ConditionOutcome:
    """One evaluation's episode under one of ``protocol.conditions`` (a row of history.csv)."""

    condition: str  # the condition's name
    cost: float
    fell: bool
    time_on_ground_s: float
    one_leg: bool  # ended standing on one leg and never fell
    goal: bool
    one_leg_time_s: float
    diverged: bool


@dataclass(frozen=True)
class Evaluation:
    """One row of history.csv."""

    evaluation: int
    stage: str
    joint: str
    iteration: int
    role: str
    cost: float
    fell: bool
    time_on_ground_s: float
    one_leg: bool  # ended standing on one leg and never fell
    params: tuple[float, ...]
    goal: bool = False  # reached the goal configuration (EpisodeResult.goal_reached): the task's success
    one_leg_time_s: float = 0.0  # time with only the stance foot on the floor [s]
    diverged: bool = False  # the engine blew up in this episode (its cost is that of a fall)
    reported_cost: float | None = None  # what the learner reported after this iteration (Learner.recommend)
    #: under ``protocol.conditions``: the episode under each condition, in their order; the fields
    #: above are then the aggregate the learner saw (cost: the mean or max; fell, diverged: under
    #: any condition; one_leg, goal: under every one; times: the means). () : one nominal condition
    conditions: tuple[ConditionOutcome, ...] = ()


@dataclass(frozen=True)
class StageResult:
    stage: str
    joint: str
    initial_params: np.ndarray
    params: np.ndarray  # the selected (best or last) parameters
    initial_cost: float  # cost of the initial parameters (first evaluation)
    cost: float  # cost of the selected parameters, evaluated again
    episode: EpisodeResult  # the selected parameters' episode (recorded)
    stop_reason: str = "iterations"  # iterations, evaluations, target cost, no improvement, goal, one-leg stand
    iterations: int = 0  # learner iterations run
    #: under ``protocol.conditions``: the selected parameters under each condition (``cost`` is
    #: then their aggregate and ``episode`` the first condition's)
    conditions: tuple[ConditionOutcome, ...] = ()


@dataclass(frozen=True)
class Job:
    """One episode to evaluate: what to run, with which parameters, and how to name it in errors."""

    spec: EpisodeSpec
    x: np.ndarray
    record: bool = False
    label: str = "episode"
