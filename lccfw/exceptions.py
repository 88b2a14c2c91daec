"""``lccfw.exceptions``: a stable import path. Its names now live in :mod:`lccfw.core.exceptions`
(docs/layout.md); they are re-exported here unchanged, so code written against this path keeps
working. Nothing inside lccfw imports this module."""

from lccfw.core.exceptions import (
    CheckpointError,
    DuplicatePluginError,
    ExecutionError,
    InvalidConfig,
    LccfwError,
    PluginImportError,
    RenderError,
    RunDirectoryError,
    ShapeError,
    SimulationError,
    SkippedPluginError,
    UnknownPluginError,
    did_you_mean,
)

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
