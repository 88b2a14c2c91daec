"""lccfw: Layered Cooperative Control of a simulated humanoid, learned by black-box policy search.

Importing lccfw imports no simulator: backends are registered lazily and imported on first use.

The Python API (:mod:`lccfw.api`): :func:`load_run` reads a finished run directory,
:meth:`RunRecord.evaluate` runs its controllers on any backend, :func:`learn` runs the protocol,
:func:`compare` tabulates runs and evaluations, :func:`run_study` runs a grid of runs
(``lccfw study``), :func:`study_summary` summarises one and :func:`import_robot` drafts a robot
folder from a URDF or xacro (``lccfw robots import``). Plugin authors use :func:`hookimpl`,
:class:`Layer`, :class:`Learner` and their options models (see docs/plugins.md).
"""

from lccfw.api import LearnedController, RunEvaluation, RunRecord, compare, import_robot, learn, load_run, run_study, study_summary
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
    "load_run",
    "learn",
    "compare",
    "run_study",
    "study_summary",
    "import_robot",
    "RunRecord",
    "RunEvaluation",
    "LearnedController",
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
