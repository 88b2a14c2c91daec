"""The plugin manager: built-in plugins, entry-point discovery, and the lazily built registry.

Built-in plugins are registered explicitly under the same names they have in lccfw's own
``lccfw`` entry-point group, so they work even when entry-point autoloading is turned off with
``LCCFW_DISABLE_PLUGIN_AUTOLOAD=1`` (as tests do to keep installed third-party plugins out).
"""

from __future__ import annotations

import importlib
import os
from functools import lru_cache

import pluggy

from lccfw import hookspecs
from lccfw.registry import Registry

__all__ = ["BUILTIN_PLUGINS", "ENTRY_POINT_GROUP", "hookimpl", "get_plugin_manager", "get_registry", "reset"]

ENTRY_POINT_GROUP = "lccfw"
AUTOLOAD_ENV = "LCCFW_DISABLE_PLUGIN_AUTOLOAD"

hookimpl = pluggy.HookimplMarker("lccfw")

#: plugin name -> module holding the hook implementations of a built-in family.
BUILTIN_PLUGINS: dict[str, str] = {
    "lccfw-backends": "lccfw.backends",
    "lccfw-controllers": "lccfw.controllers",
    "lccfw-learners": "lccfw.learners",
}


def _autoload_disabled() -> bool:
    return os.environ.get(AUTOLOAD_ENV, "").strip().lower() not in ("", "0", "false", "no")


@lru_cache(maxsize=1)
def get_plugin_manager() -> pluggy.PluginManager:
    """The process-wide plugin manager: built-ins, then entry points (unless disabled)."""
    pm = pluggy.PluginManager("lccfw")
    pm.add_hookspecs(hookspecs)
    for name, module in BUILTIN_PLUGINS.items():
        pm.register(importlib.import_module(module), name=name)
    if not _autoload_disabled():
        pm.load_setuptools_entrypoints(ENTRY_POINT_GROUP)
    pm.check_pending()
    return pm


@lru_cache(maxsize=1)
def get_registry() -> Registry:
    """The registry built from every registered plugin (cached; :func:`reset` clears it)."""
    return Registry.from_plugin_manager(get_plugin_manager())


def reset() -> None:
    """Forget the plugin manager and registry (for tests that register plugins at run time)."""
    get_registry.cache_clear()
    get_plugin_manager.cache_clear()
