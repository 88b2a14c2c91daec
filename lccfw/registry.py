"""Name -> class lookups for every plugin kind, with owners, collisions and did-you-mean."""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from lccfw.exceptions import DuplicatePluginError, LccfwError, PluginImportError, UnknownPluginError, did_you_mean

if TYPE_CHECKING:
    import pluggy

__all__ = ["KINDS", "Registration", "Registry"]

#: plugin kind -> the hook that registers it.
KINDS: dict[str, str] = {
    "backend": "lccfw_register_backends",
    "controller": "lccfw_register_controllers",
    "learner": "lccfw_register_learners",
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

    @property
    def reference(self) -> str:
        if isinstance(self.target, str):
            return self.target
        return f"{self.target.__module__}:{self.target.__qualname__}"

    def load(self) -> Any:
        """Import (if lazy) and return the registered object."""
        if not isinstance(self.target, str):
            return self.target
        module_name, _, attr = self.target.partition(":")
        try:
            obj: Any = importlib.import_module(module_name)
        except ImportError as exc:
            missing = exc.name or module_name
            hint = _PIP_NAMES.get(missing.split(".")[0], missing.split(".")[0])
            raise PluginImportError(
                f"{self.kind} '{self.name}' (from {self.package}) cannot be used: "
                f"module '{missing}' is not installed. Install it with: pip install {hint}"
            ) from exc
        for part in attr.split(".") if attr else []:
            try:
                obj = getattr(obj, part)
            except AttributeError as exc:
                raise PluginImportError(
                    f"{self.kind} '{self.name}' (from {self.package}) refers to '{self.target}', "
                    f"but '{module_name}' has no attribute '{attr}'"
                ) from exc
        return obj


class Registry:
    """Every registered backend, controller and learner, by kind and name."""

    def __init__(self, registrations: list[Registration]) -> None:
        self._by_kind: dict[str, dict[str, Registration]] = {kind: {} for kind in KINDS}
        for reg in registrations:
            table = self._by_kind[reg.kind]
            if reg.name in table:
                other = table[reg.name]
                raise DuplicatePluginError(
                    f"{reg.kind} '{reg.name}' is registered twice: by plugin '{other.plugin}' "
                    f"({other.package}) and by plugin '{reg.plugin}' ({reg.package}). "
                    f"Uninstall one of them or rename the {reg.kind}."
                )
            table[reg.name] = reg

    @classmethod
    def from_plugin_manager(cls, pm: pluggy.PluginManager) -> Registry:
        packages = _plugin_packages(pm)
        registrations = []
        for kind, hook_name in KINDS.items():
            hook = getattr(pm.hook, hook_name)
            for impl in hook.get_hookimpls():
                package = packages.get(impl.plugin_name) or _package_of(impl.plugin)
                try:
                    result = impl.function()
                except Exception as exc:
                    raise LccfwError(
                        f"plugin '{impl.plugin_name}' ({package}) failed in {hook_name}: "
                        f"{type(exc).__name__}: {exc}"
                    ) from exc
                if result is None:
                    continue
                if not isinstance(result, dict):
                    raise LccfwError(
                        f"plugin '{impl.plugin_name}' ({package}): {hook_name} must return a dict "
                        f"of name -> class or 'module:Class', got {type(result).__name__}"
                    )
                for name, target in result.items():
                    if not isinstance(name, str) or not name:
                        raise LccfwError(f"plugin '{impl.plugin_name}' ({package}) registered an invalid {kind} name {name!r}")
                    if not isinstance(target, str) and not inspect.isclass(target):
                        raise LccfwError(
                            f"plugin '{impl.plugin_name}' ({package}) registered {kind} '{name}' as "
                            f"{target!r}; expected a class or a 'module:Class' string"
                        )
                    registrations.append(Registration(kind, name, target, impl.plugin_name, package))
        return cls(registrations)

    def names(self, kind: str) -> list[str]:
        return sorted(self._by_kind[kind])

    def all(self) -> list[Registration]:
        return [reg for kind in KINDS for _, reg in sorted(self._by_kind[kind].items())]

    def get(self, kind: str, name: str) -> Registration:
        table = self._by_kind[kind]
        if name not in table:
            known = ", ".join(sorted(table)) or "none"
            raise UnknownPluginError(
                f"'{name}' is not a registered {kind} (registered: {known}).{did_you_mean(name, table)}"
            )
        return table[name]

    def load(self, kind: str, name: str) -> Any:
        return self.get(kind, name).load()


def _plugin_packages(pm: pluggy.PluginManager) -> dict[str, str]:
    """pluggy plugin name -> "distribution version" for entry-point plugins."""
    out = {}
    for plugin, dist in pm.list_plugin_distinfo():
        name = pm.get_name(plugin)
        if name is not None:
            out[name] = f"{dist.metadata['Name']} {dist.version}"
    return out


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
