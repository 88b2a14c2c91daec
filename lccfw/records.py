"""The small records that the runner, the executors and the checkpoints share.

They live here, apart from :mod:`lccfw.protocol`, :mod:`lccfw.checkpoint` and
:mod:`lccfw.executors`, so that those three modules import this one and not each other. They are
re-exported from their old places (``lccfw.protocol.Evaluation``, ``lccfw.executors.Job`` ...).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from lccfw.episode import EpisodeResult

__all__ = ["EpisodeSpec", "ConditionOutcome", "Evaluation", "StageResult", "Job"]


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
