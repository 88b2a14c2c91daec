import os
import subprocess
import sys
import textwrap

import pytest

import lccfw
from lccfw.exceptions import DuplicatePluginError, PluginImportError, UnknownPluginError
from lccfw.plugins import get_plugin_manager, get_registry, reset
from lccfw.registry import Registry


@pytest.fixture()
def fresh_plugins():
    reset()
    yield get_plugin_manager()
    reset()


def test_builtins_register_through_the_hooks(fresh_plugins):
    reg = get_registry()
    assert reg.names("backend") == ["mujoco", "pybullet"]
    assert reg.names("learner") == ["fd", "wp"]
    assert reg.names("controller") == ["linear", "pid"]
    pid = reg.get("controller", "pid")
    assert pid.package.startswith("lccfw ") and pid.plugin == "lccfw-controllers"
    assert pid.reference == "lccfw.controllers.pid:PIDLayer"


def test_unknown_backend_names_the_registered_ones_and_suggests_the_closest(fresh_plugins):
    with pytest.raises(UnknownPluginError) as err:
        get_registry().get("backend", "pybulet")
    assert str(err.value) == "'pybulet' is not a registered backend (registered: mujoco, pybullet). Did you mean 'pybullet'?"


def test_a_plugin_registered_at_run_time_is_listed_and_loaded(fresh_plugins):
    class MyLearner(lccfw.Learner):
        def ask(self):
            return []

        def _update(self, candidates, costs):
            pass

    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_learners(self):
            return {"mine": MyLearner, "lazy": "collections:OrderedDict"}

    fresh_plugins.register(Plugin(), name="my-plugin")
    reg = Registry.from_plugin_manager(fresh_plugins)
    assert reg.names("learner") == ["fd", "lazy", "mine", "wp"]
    assert reg.load("learner", "mine") is MyLearner
    assert reg.get("learner", "mine").plugin == "my-plugin"
    import collections

    assert reg.load("learner", "lazy") is collections.OrderedDict


def test_duplicate_names_are_errors_naming_both_plugins(fresh_plugins):
    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backends(self):
            return {"pybullet": "somewhere:Else"}

    fresh_plugins.register(Plugin(), name="impostor")
    with pytest.raises(DuplicatePluginError, match="backend 'pybullet' is registered twice: by plugin 'lccfw-backends'.*and by plugin 'impostor'"):
        Registry.from_plugin_manager(fresh_plugins)


def test_misspelled_hook_implementation_fails_loudly(fresh_plugins):
    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backend(self):  # missing s
            return {}

    fresh_plugins.register(Plugin(), name="typo")
    from pluggy import PluginValidationError

    with pytest.raises(PluginValidationError, match="lccfw_register_backend"):
        fresh_plugins.check_pending()


def test_lazy_registration_of_a_missing_module_says_how_to_install_it(fresh_plugins):
    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backends(self):
            return {"ghost": "ghost_simulator_xyz.backend:Robot"}

    fresh_plugins.register(Plugin(), name="ghost-plugin")
    reg = Registry.from_plugin_manager(fresh_plugins)
    with pytest.raises(PluginImportError) as err:
        reg.load("backend", "ghost")
    assert "module 'ghost_simulator_xyz' is not installed. Install it with: pip install ghost_simulator_xyz" in str(err.value)


def _run(code, env_extra=None, path=None):
    env = {k: v for k, v in os.environ.items() if k != "LCCFW_DISABLE_PLUGIN_AUTOLOAD"}
    env.update(env_extra or {})
    if path:
        env["PYTHONPATH"] = os.pathsep.join([str(path), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)


def test_listing_plugins_imports_no_simulator():
    code = textwrap.dedent(
        """
        import sys
        from typer.testing import CliRunner
        from lccfw.cli import app
        out = CliRunner().invoke(app, ["plugins"])
        assert out.exit_code == 0, out.output
        assert "pybullet" in out.output
        print(sorted(m for m in ("pybullet", "mujoco", "pinocchio") if m in sys.modules))
        """
    )
    proc = _run(code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_third_party_package_is_found_through_the_lccfw_entry_point_group(tmp_path):
    (tmp_path / "lccfw_demo_plugin.py").write_text(
        textwrap.dedent(
            """
            import lccfw

            @lccfw.hookimpl
            def lccfw_register_learners():
                return {"demo": "lccfw_demo_plugin:Demo"}
            """
        )
    )
    dist = tmp_path / "lccfw_demo_plugin-1.2.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: lccfw-demo-plugin\nVersion: 1.2.3\n")
    (dist / "entry_points.txt").write_text("[lccfw]\ndemo = lccfw_demo_plugin\n")
    code = "from lccfw.cli import main; import sys; sys.argv = ['lccfw', 'plugins']; main()"
    proc = _run(code, path=tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = next(l for l in proc.stdout.splitlines() if " demo " in l)
    assert line.split()[:4] == ["learner", "demo", "lccfw-demo-plugin", "1.2.3"]
    # the built-ins are in the entry-point group too and are not registered twice
    assert sum(" wp " in l for l in proc.stdout.splitlines()) == 1
    off = _run(code, env_extra={"LCCFW_DISABLE_PLUGIN_AUTOLOAD": "1"}, path=tmp_path)
    assert off.returncode == 0 and " demo " not in off.stdout and " wp " in off.stdout
