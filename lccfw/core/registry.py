"""Name -> class lookups for every plugin kind, with owners, collisions and did-you-mean."""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lccfw.core.exceptions import (
    DuplicatePluginError,
    PluginImportError,
    SkippedPluginError,
    UnknownPluginError,
    did_you_mean,
)

if TYPE_CHECKING:
    import pluggy

__all__ = ["KINDS", "Registration", "Registry", "SkippedPlugin"]

#: plugin kind -> the hook that registers it.
KINDS: dict[str, str] = {
    "backend": "lccfw_register_backends",
    "controller": "lccfw_register_controllers",
    "learner": "lccfw_register_learners",
}

#: the class every registration of a kind must be a subclass of ("module:Class")
BASES: dict[str, str] = {
    "backend": "lccfw.sim.robot:Robot",
    "controller": "lccfw.controllers.base:Layer",
    "learner": "lccfw.learners.base:Learner",
}
#: how messages name each base: its stable import path (docs/layout.md), the one plugin authors import
BASE_NAMES: dict[str, str] = {
    "backend": "lccfw.robot.Robot",
    "controller": "lccfw.controller.Layer",
    "learner": "lccfw.learner.Learner",
}

#: import name -> pip name, for the "install it with" hint.
_PIP_NAMES = {"pinocchio": "pin", "pybullet": "pybullet", "mujoco": "mujoco"}


@dataclass(frozen=True)
class Registration:
    """One registered name: what it is, what provides it, and how to import it."""

    kind: str
    name: str
    target: Any  # a class, or "module:attr"
    plugin: str  # the pluggy plugin name
    package: str  # the distribution that provides the plugin, "name version"
    module: str = ""  # the module holding the plugin's hook implementations

    @property
    def reference(self) -> str:
        if isinstance(self.target, str):
            return self.target
        return f"{self.target.__module__}:{self.target.__qualname__}"

    def load(self) -> Any:
        """Import (if lazy) and return the registered class (checked to be a class of its kind)."""
        obj = self._load()
        module_name, _, base_name = BASES[self.kind].partition(":")
        base = getattr(importlib.import_module(module_name), base_name)
        if not (inspect.isclass(obj) and issubclass(obj, base)):
            raise PluginImportError(
                f"{self.kind} '{self.name}' (from {self.package}) is {obj!r}, not a subclass of {BASE_NAMES[self.kind]}"
            )
        return obj

    def _load(self) -> Any:
        if not isinstance(self.target, str):
            return self.target
        module_name, _, attr = self.target.partition(":")
        try:
            obj: Any = importlib.import_module(module_name)
        except ImportError as exc:
            missing = exc.name or module_name
            parts = module_name.split(".")
            home = self.module.split(".")[0]
            if parts[0] == home and missing in {".".join(parts[: k + 1]) for k in range(len(parts))}:
                # the reference names a module that the plugin's own package does not have (a typo
                # in the hook's "module:Class"), not a dependency that is not installed
                raise PluginImportError(
                    f"{self.kind} '{self.name}' (from {self.package}) refers to '{self.target}', but module "
                    f"'{missing}' was not found in the plugin's package '{home}': check the "
                    f'"module:Class" reference that its hook registers'
                ) from None
            hint = _PIP_NAMES.get(missing.split(".")[0], missing.split(".")[0])
            raise PluginImportError(
                f"{self.kind} '{self.name}' (from {self.package}) cannot be used: "
                f"module '{missing}' is not installed. Install it with: pip install {hint}"
            ) from exc
        except (Exception, SystemExit) as exc:  # a third-party module failing (or exiting) on import
            raise PluginImportError(
                f"{self.kind} '{self.name}' (from {self.package}) cannot be used: importing '{module_name}' failed: "
                f"{type(exc).__name__}: {exc}"
            ) from None
        for part in attr.split(".") if attr else []:
            try:
                obj = getattr(obj, part)
            except AttributeError as exc:
                raise PluginImportError(
                    f"{self.kind} '{self.name}' (from {self.package}) refers to '{self.target}', "
                    f"but '{module_name}' has no attribute '{attr}'"
                ) from exc
        return obj


@dataclass(frozen=True)
class SkippedPlugin:
    """A plugin that was left out of the registry, and why.

    ``names`` are the ``(kind, name)`` pairs it registers when they are all known (a plugin that
    registered a name another plugin has already); ``None`` when it failed before saying
    (it did not import, or one of its hooks raised).
    """

    plugin: str  # the pluggy plugin name (the entry point's name)
    package: str  # "distribution version"
    reason: str
    names: tuple[tuple[str, str], ...] | None = None

    @property
    def who(self) -> str:
        return f"plugin '{self.plugin}' ({self.package})"

    def __str__(self) -> str:
        return f"{self.who} was skipped: {self.reason}"


class Registry:
    """Every registered backend, controller and learner, by kind and name.

    :attr:`skipped` lists the plugins that were left out (see :meth:`from_plugin_manager`);
    asking for a name one of them provides raises :class:`~lccfw.core.exceptions.SkippedPluginError`
    naming it, its package and the reason.
    """

    def __init__(self, registrations: list[Registration], skipped: Sequence[SkippedPlugin] = ()) -> None:
        self._by_kind: dict[str, dict[str, Registration]] = {kind: {} for kind in KINDS}
        self.skipped = tuple(skipped)
        for reg in registrations:
            table = self._by_kind[reg.kind]
            if reg.name in table:
                raise DuplicatePluginError(_duplicate_message(reg, table[reg.name]))
            table[reg.name] = reg

    @classmethod
    def from_plugin_manager(cls, pm: pluggy.PluginManager) -> Registry:
        """Call every plugin's registration hooks, plugin by plugin in registration order.

        A plugin whose hook raises or returns something malformed, or which registers a name that
        an earlier plugin registered (the built-ins come first), is skipped whole: none of its
        names are registered, and it is listed in :attr:`skipped` with the reason. Plugins that
        failed earlier, at entry-point loading, come from ``pm.skipped``
        (:class:`lccfw.core.plugins.PluginManager`).
        """
        packages = _plugin_packages(pm)
        skipped = list(getattr(pm, "skipped", ()))
        owners: dict[tuple[str, str], Registration] = {}
        for plugin_name, plugin in pm.list_name_plugin():
            if plugin is None:  # blocked
                continue
            package = packages.get(plugin_name) or _package_of(plugin)
            regs, problem = _registrations_of(pm, plugin_name, plugin, package)
            names: tuple[tuple[str, str], ...] | None = None
            if problem is None:
                names = tuple((r.kind, r.name) for r in regs)
                clash = next((r for r in regs if (r.kind, r.name) in owners), None)
                if clash is not None:
                    other = owners[(clash.kind, clash.name)]
                    problem = (
                        f"it registers {clash.kind} '{clash.name}', which plugin '{other.plugin}' ({other.package}) "
                        f"registers already. Uninstall one of them or rename the {clash.kind}."
                    )
            if problem is not None:
                skipped.append(SkippedPlugin(plugin_name, package, problem, names))
                continue
            owners.update(((r.kind, r.name), r) for r in regs)
        return cls(list(owners.values()), skipped)

    def names(self, kind: str) -> list[str]:
        return sorted(self._by_kind[kind])

    def all(self) -> list[Registration]:
        return [reg for kind in KINDS for _, reg in sorted(self._by_kind[kind].items())]

    def get(self, kind: str, name: str) -> Registration:
        table = self._by_kind[kind]
        if name not in table:
            for skip in self.skipped:
                if skip.names is not None and (kind, name) in skip.names:
                    raise SkippedPluginError(f"{kind} '{name}' comes from {skip.who}, which was skipped: {skip.reason}")
            known = ", ".join(sorted(table)) or "none"
            unsure = [str(skip) for skip in self.skipped if skip.names is None]
            maybe = f" Skipped plugins that may provide it: {'; '.join(unsure)}" if unsure else ""
            raise UnknownPluginError(
                f"'{name}' is not a registered {kind} (registered: {known}).{did_you_mean(name, table)}{maybe}"
            )
        return table[name]

    def load(self, kind: str, name: str) -> Any:
        return self.get(kind, name).load()


def _duplicate_message(reg: Registration, other: Registration) -> str:
    return (
        f"{reg.kind} '{reg.name}' is registered twice: by plugin '{other.plugin}' ({other.package}) "
        f"and by plugin '{reg.plugin}' ({reg.package}). Uninstall one of them or rename the {reg.kind}."
    )


def _registrations_of(
    pm: pluggy.PluginManager, plugin_name: str, plugin: object, package: str
) -> tuple[list[Registration], str | None]:
    """The registrations one plugin makes through every registration hook, or the problem."""
    out: list[Registration] = []
    for kind, hook_name in KINDS.items():
        for impl in getattr(pm.hook, hook_name).get_hookimpls():
            if impl.plugin is not plugin:
                continue
            try:
                result = impl.function()
            except (Exception, SystemExit) as exc:
                return out, f"{hook_name} raised {type(exc).__name__}: {exc}"
            if result is None:
                continue
            if not isinstance(result, dict):
                return (
                    out,
                    f"{hook_name} must return a dict of name -> class or 'module:Class', got {type(result).__name__}",
                )
            for name, target in result.items():
                if not isinstance(name, str) or not name:
                    return out, f"{hook_name} registered an invalid {kind} name {name!r}"
                if not isinstance(target, str) and not inspect.isclass(target):
                    return (
                        out,
                        f"{hook_name} registered {kind} '{name}' as {target!r}; expected a class or a 'module:Class' string",
                    )
                out.append(Registration(kind, name, target, plugin_name, package, _module_of(plugin)))
    return out, None


def _plugin_packages(pm: pluggy.PluginManager) -> dict[str, str]:
    """pluggy plugin name -> "distribution version" for entry-point plugins."""
    out = dict(getattr(pm, "packages", {}))
    for plugin, dist in pm.list_plugin_distinfo():
        name = pm.get_name(plugin)
        if name is not None:
            out[name] = f"{dist.metadata['Name']} {dist.version}"
    return out


def _module_of(plugin: object) -> str:
    """The module a plugin's hook implementations live in (the plugin object itself, or its class's)."""
    return getattr(plugin, "__name__", None) or type(plugin).__module__


def _package_of(plugin: object) -> str:
    """Best guess of the distribution providing a plugin registered by hand."""
    module = getattr(plugin, "__name__", None) or type(plugin).__module__
    top = module.split(".")[0]
    dists = importlib.metadata.packages_distributions().get(top, [])
    if dists:
        try:
            return f"{dists[0]} {importlib.metadata.version(dists[0])}"
        except importlib.metadata.PackageNotFoundError:
            return dists[0]
    return f"module {module}"
