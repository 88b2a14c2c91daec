"""The task: its set points, cost and termination (:mod:`.definition`), its goal and hold
(:mod:`.goal`), and the episode loop that runs a controller on a robot and judges it
(:mod:`.episode`, :mod:`.perturbed`).

Imports :mod:`lccfw.core`, :mod:`lccfw.sim` and :mod:`lccfw.controllers`; a backend only
through the :class:`~lccfw.sim.robot.Robot` interface it implements.
"""

from typing import TYPE_CHECKING

__all__ = ["Task"]

if TYPE_CHECKING:
    from lccfw.task.definition import Task


def __getattr__(name: str):
    if name == "Task":  # lccfw.task.Task, as before the task became a package
        from lccfw.task.definition import Task

        return Task
    raise AttributeError(f"module 'lccfw.task' has no attribute '{name}'")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
