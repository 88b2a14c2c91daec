"""The one lccfw error tree.

Every error that lccfw raises on purpose derives from :class:`LccfwError`; the CLI catches that
class in one place and prints ``Error: <message>`` without a traceback. Specific errors also derive
from the matching built-in exception so that ``except KeyError`` style code keeps working.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = [
    "LccfwError",
    "UnknownPluginError",
    "SkippedPluginError",
    "DuplicatePluginError",
    "PluginImportError",
    "InvalidConfig",
    "RunDirectoryError",
    "SimulationError",
    "ShapeError",
    "ExecutionError",
    "CheckpointError",
    "RenderError",
    "did_you_mean",
]


class LccfwError(Exception):
    """Base class of every error lccfw raises on purpose."""

    def __str__(self) -> str:  # KeyError quotes its message; we never want that.
        return str(self.args[0]) if self.args else ""


class UnknownPluginError(LccfwError, KeyError):
    """A backend, controller or learner name that no plugin registered."""


class SkippedPluginError(UnknownPluginError):
    """A name that comes from a plugin which was skipped (it failed to import or to register)."""


class DuplicatePluginError(LccfwError, ValueError):
    """Two plugins registered the same name for the same kind."""


class PluginImportError(LccfwError, ImportError):
    """A registered plugin object could not be imported (usually a missing optional dependency)."""


class InvalidConfig(LccfwError, ValueError):
    """A configuration value or key is invalid."""


class RunDirectoryError(LccfwError, FileExistsError):
    """The run directory cannot be created or would overwrite an earlier run."""


class SimulationError(LccfwError, RuntimeError):
    """The physics engine failed or produced a non-finite state."""


class ShapeError(LccfwError, ValueError):
    """An array has the wrong shape for the parameter or layer it is given to."""


class ExecutionError(LccfwError, RuntimeError):
    """An episode could not be evaluated by an executor (its worker died twice, or it raised)."""


class CheckpointError(LccfwError, ValueError):
    """A run directory cannot be resumed (no checkpoint, finished already, or another config)."""


class RenderError(LccfwError, RuntimeError):
    """An image or a window cannot be made (no OpenGL stack, no display, a backend that cannot render)."""


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """Return ``" Did you mean 'x'?"`` for the closest choice, or ``""`` when nothing is close."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f" Did you mean '{close[0]}'?" if close else ""
