"""lccfw: Layered Cooperative Control of a simulated humanoid, learned by black-box policy search.

Importing lccfw imports no simulator: backends are registered lazily and imported on first use.

The Python API (:mod:`lccfw.api`): :func:`load_run` reads a finished run directory,
:meth:`RunRecord.evaluate` runs its controllers on any backend, :func:`learn` runs the protocol,
:func:`compare` tabulates runs and evaluations, :func:`run_study` runs a grid of runs
(``lccfw study``), :func:`study_summary` summarises one and :func:`import_robot` drafts a robot
folder from a URDF or xacro (``lccfw robots import``). Plugin authors use :func:`hookimpl`,
:class:`Layer`, :class:`Learner` and their options models (see docs/plugins.md).

The names below are imported on first use (a module ``__getattr__``, as Gymnasium does), so that
``import lccfw`` stays light and no module of lccfw needs to import the package itself. The
package's layers, one way down, are drawn in docs/layout.md.
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import TYPE_CHECKING, Any

from lccfw.core import __version__

if TYPE_CHECKING:
    from lccfw.api import (
        LearnedController,
        RunEvaluation,
        RunRecord,
        compare,
        import_robot,
        learn,
        load_run,
        run_study,
        study_summary,
    )
    from lccfw.controllers.base import Controller, Layer, LayerContext, LayerOptions
    from lccfw.core.description import RobotDescription
    from lccfw.core.exceptions import LccfwError
    from lccfw.core.plugins import hookimpl
    from lccfw.learners.base import Candidate, Learner, LearnerOptions
    from lccfw.sim.robot import InitialState, Observation, Robot
    from lccfw.task.definition import Task

#: each public name -> the module that defines it
_HOMES = {
    **dict.fromkeys(
        [
            "LearnedController",
            "RunEvaluation",
            "RunRecord",
            "compare",
            "import_robot",
            "learn",
            "load_run",
            "run_study",
            "study_summary",
        ],
        "lccfw.api",
    ),
    **dict.fromkeys(["Controller", "Layer", "LayerContext", "LayerOptions"], "lccfw.controllers.base"),
    **dict.fromkeys(["LccfwError"], "lccfw.core.exceptions"),
    **dict.fromkeys(["Candidate", "Learner", "LearnerOptions"], "lccfw.learners.base"),
    **dict.fromkeys(["hookimpl"], "lccfw.core.plugins"),
    **dict.fromkeys(["RobotDescription"], "lccfw.core.description"),
    **dict.fromkeys(["InitialState", "Observation", "Robot"], "lccfw.sim.robot"),
    **dict.fromkeys(["Task"], "lccfw.task.definition"),
}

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


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        # a submodule (lccfw.api, lccfw.robot, ...), as when import lccfw imported them all
        if not name.startswith("__") and importlib.util.find_spec(f"lccfw.{name}") is not None:
            return importlib.import_module(f"lccfw.{name}")
        raise AttributeError(f"module 'lccfw' has no attribute '{name}'")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
