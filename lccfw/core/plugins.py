"""The plugin manager: built-in plugins, entry-point discovery, and the lazily built registry.

Built-in plugins are registered explicitly under the same names they have in lccfw's own
``lccfw`` entry-point group, so they work even when entry-point autoloading is turned off with
``LCCFW_DISABLE_PLUGIN_AUTOLOAD=1`` (as tests do to keep installed third-party plugins out).

A third-party plugin that cannot be loaded (its module fails to import, it implements a hook
that does not exist) is skipped, not fatal: every other plugin keeps working, and the reason is
kept in :attr:`PluginManager.skipped` (``lccfw plugins`` lists it; ``lccfw run`` warns). The
registry skips plugins whose hooks fail or clash in the same way (:mod:`lccfw.core.registry`).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
from functools import lru_cache

import pluggy

from lccfw.core import hookspecs
from lccfw.core.exceptions import did_you_mean
from lccfw.core.registry import Registry, SkippedPlugin

__all__ = [
    "BUILTIN_PLUGINS",
    "ENTRY_POINT_GROUP",
    "PluginManager",
    "hookimpl",
    "get_plugin_manager",
    "get_registry",
    "reset",
]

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


class PluginManager(pluggy.PluginManager):
    """pluggy's manager, with entry-point loading that skips a broken plugin instead of failing.

    :attr:`skipped` holds the plugins left out and why; :attr:`packages` maps each entry-point
    plugin's name to its ``"distribution version"``.
    """

    def __init__(self) -> None:
        super().__init__("lccfw")
        self.add_hookspecs(hookspecs)
        self.skipped: list[SkippedPlugin] = []
        self.packages: dict[str, str] = {}

    def load_entry_points(self, group: str = ENTRY_POINT_GROUP) -> int:
        """Import and register every entry point of ``group``; return how many were registered.

        Entry points are taken in the order of their distribution's name, then their own name,
        so that which of two clashing plugins is registered first does not depend on the order
        of ``sys.path``. Names already registered (lccfw's built-ins) are left alone.
        """
        found = {}
        for dist in importlib.metadata.distributions():
            for ep in dist.entry_points:
                if ep.group == group:
                    found.setdefault((_dist_name(dist), ep.name), (dist, ep))
        count = 0
        for (_, name), (dist, ep) in sorted(found.items()):
            package = f"{dist.metadata['Name']} {dist.version}"
            if self.has_plugin(name) or self.is_blocked(name):
                if self.packages.get(name, package) != package:
                    self.skipped.append(
                        SkippedPlugin(name, package, f"its entry point name '{name}' is taken by {self.packages[name]}")
                    )
                continue
            try:
                plugin = ep.load()
            except (
                Exception,
                SystemExit,
            ) as exc:  # any error (or exit) of a third-party import is that plugin's problem
                self.skipped.append(
                    SkippedPlugin(name, package, f"importing '{ep.value}' failed: {type(exc).__name__}: {exc}")
                )
                continue
            try:
                self.register(plugin, name=name)
            except (pluggy.PluginValidationError, ValueError) as exc:
                self.skipped.append(SkippedPlugin(name, package, f"pluggy refused it: {exc}"))
                continue
            unknown = sorted(hc.name for hc in self.get_hookcallers(plugin) or [] if not hc.has_spec())
            if unknown:
                self.unregister(plugin)
                hooks = [h for h in dir(hookspecs) if h.startswith("lccfw_")]
                self.skipped.append(
                    SkippedPlugin(
                        name,
                        package,
                        f"it implements '{unknown[0]}', which is not an lccfw hook (hooks: {', '.join(hooks)}).{did_you_mean(unknown[0], hooks)}",
                    )
                )
                continue
            self.packages[name] = package
            count += 1
        return count


def _dist_name(dist: importlib.metadata.Distribution) -> str:
    return (dist.metadata["Name"] or "").lower().replace("_", "-")


@lru_cache(maxsize=1)
def get_plugin_manager() -> PluginManager:
    """The process-wide plugin manager: built-ins, then entry points (unless disabled)."""
    pm = PluginManager()
    for name, module in BUILTIN_PLUGINS.items():
        pm.register(importlib.import_module(module), name=name)
        pm.packages[name] = _lccfw_package()
    if not _autoload_disabled():
        pm.load_entry_points(ENTRY_POINT_GROUP)
    pm.check_pending()
    return pm


def _lccfw_package() -> str:
    try:
        return f"lccfw {importlib.metadata.version('lccfw')}"
    except importlib.metadata.PackageNotFoundError:
        return "lccfw (not installed)"


@lru_cache(maxsize=1)
def get_registry() -> Registry:
    """The registry built from every registered plugin (cached; :func:`reset` clears it)."""
    return Registry.from_plugin_manager(get_plugin_manager())


def reset() -> None:
    """Forget the plugin manager and registry (for tests that register plugins at run time)."""
    get_registry.cache_clear()
    get_plugin_manager.cache_clear()
