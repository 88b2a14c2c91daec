"""lccfw: Layered Cooperative Control of a simulated humanoid, learned by black-box policy search.

Importing lccfw imports no simulator: backends are registered lazily and imported on first use.
"""

from lccfw.controller import Controller, Layer, LayerContext, LayerOptions
from lccfw.exceptions import LccfwError
from lccfw.learner import Candidate, Learner, LearnerOptions
from lccfw.plugins import hookimpl
from lccfw.robot import InitialState, Observation, Robot, RobotDescription
from lccfw.task import Task

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "hookimpl",
    "Candidate",
    "Controller",
    "InitialState",
    "Layer",
    "LayerContext",
    "LayerOptions",
    "LccfwError",
    "Learner",
    "LearnerOptions",
    "Observation",
    "Robot",
    "RobotDescription",
    "Task",
]
