"""Every ``lccfw_*`` hook: the plugin reference.

A plugin is a module (or object) with functions decorated by ``@lccfw.hookimpl`` whose names are
the hooks below. Third-party plugins are found through the ``lccfw`` entry-point group::

    # pyproject.toml of the plugin package
    [project.entry-points.lccfw]
    my_plugin = "my_plugin"          # the module holding the hook implementations

The built-in backends, controllers and learners register through these same hooks (see
``lccfw/backends/__init__.py`` and friends).

Registration is by name. The value for a name is either the class itself or, preferably, a
lazy reference ``"package.module:ClassName"``: listing plugins (``lccfw plugins``) then never
imports a simulator, and the first real use imports it and turns an ``ImportError`` into a clear
"not installed" error.

A plugin that fails to import, whose hook raises or returns something malformed, or that
registers a name another plugin registered first (the built-ins come first) is skipped whole,
with a message naming it, its package and the reason; every other plugin keeps working. The
guide for plugin authors, with a complete minimal plugin, is ``docs/plugins.md``.
"""

from __future__ import annotations

import pluggy

__all__ = ["hookspec", "lccfw_register_backends", "lccfw_register_controllers", "lccfw_register_learners"]

hookspec = pluggy.HookspecMarker("lccfw")

#: What a registration hook returns: name -> class, or name -> "module:Class" (imported lazily).
Registrations = dict[str, "str | type"]


@hookspec
def lccfw_register_backends() -> Registrations:
    """Register simulator backends.

    When it is called: once, when the plugin registry is first built (``lccfw plugins``, any run).
    Receives: nothing.
    Returns: a dict mapping backend name (used as ``--backend NAME``) to a subclass of
    :class:`lccfw.sim.robot.Robot`, or to a lazy reference ``"module:Class"`` to one.
    """


@hookspec
def lccfw_register_controllers() -> Registrations:
    """Register controller layer families.

    When it is called: once, when the plugin registry is first built.
    Receives: nothing.
    Returns: a dict mapping family name (``--controller NAME``, ``controller.layer1`` /
    ``controller.layer2`` in the config) to a subclass of :class:`lccfw.controllers.base.Layer`, or to a
    lazy ``"module:Class"``. The class's ``role`` ("layer1" or "layer2") says which slot it fills.
    """


@hookspec
def lccfw_register_learners() -> Registrations:
    """Register learners (ask/tell optimisers over flat parameter vectors).

    When it is called: once, when the plugin registry is first built.
    Receives: nothing.
    Returns: a dict mapping learner name (used as ``--learner NAME``) to a subclass of
    :class:`lccfw.learners.base.Learner`, or to a lazy ``"module:Class"``.
    """
