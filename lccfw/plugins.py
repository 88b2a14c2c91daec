"""``lccfw.plugins``: a stable import path. Its names now live in :mod:`lccfw.core.plugins`
(docs/layout.md); they are re-exported here unchanged, so code written against this path keeps
working. Nothing inside lccfw imports this module."""

from lccfw.core.plugins import (
    AUTOLOAD_ENV,
    BUILTIN_PLUGINS,
    ENTRY_POINT_GROUP,
    PluginManager,
    get_plugin_manager,
    get_registry,
    hookimpl,
    reset,
)

__all__ = [
    "BUILTIN_PLUGINS",
    "ENTRY_POINT_GROUP",
    "PluginManager",
    "hookimpl",
    "get_plugin_manager",
    "get_registry",
    "reset",
    "AUTOLOAD_ENV",
]
