"""The goal and the hold: when an episode ends in the goal configuration on one leg, at rest,
and still stands there ``task.hold_s`` after its end (docs/modelling.md, "The goal is a stand
that holds")."""

from __future__ import annotations

import numpy as np

from lccfw.core.records import Hold
from lccfw.task.definition import Task

__all__ = ["HoldCheck", "goal_reached", "stand_broken", "at_rest"]


class HoldCheck:
    """The hold judged sample by sample from T on, for :func:`~lccfw.task.episode.run_episode`'s re-simulation and the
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


def stand_broken(
    task: Task, *, contacts: frozenset[str], feet: frozenset[str], on_ground: bool, errors: np.ndarray, margin: float
) -> str | None:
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


def goal_reached(
    task: Task,
    *,
    fell: bool,
    contacts: frozenset[str],
    feet: frozenset[str],
    unsupported: bool,
    final_errors: np.ndarray,
) -> bool:
    """The paper's goal configuration at the end of an episode: the robot never fell, only the
    stance foot (every foot but ``task.lifted_foot``) touches the floor, the CoM projection is
    over the stance sole, and every task joint is within ``task.goal_tolerance_rad`` of its set
    point."""
    stance = feet - {task.lifted_foot}
    return bool(
        not fell
        and contacts
        and contacts <= stance
        and not unsupported
        and np.all(np.abs(final_errors) <= task.goal_tolerance_rad)
    )
