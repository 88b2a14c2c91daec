import os
import subprocess
import sys
import textwrap

import pytest
from helpers import doc_quote, fake_distribution
from helpers import lccfw as lccfw_cli

import lccfw
from lccfw.core.exceptions import DuplicatePluginError, PluginImportError, SkippedPluginError, UnknownPluginError
from lccfw.core.plugins import get_plugin_manager, get_registry, reset
from lccfw.core.registry import Registration, Registry


def lccfw_package():
    from importlib.metadata import version

    return f"lccfw {version('lccfw')}"


@pytest.fixture()
def fresh_plugins():
    reset()
    yield get_plugin_manager()
    reset()


def test_builtins_register_through_the_hooks(fresh_plugins):
    reg = get_registry()
    assert reg.names("backend") == ["mujoco", "pybullet"]
    assert reg.names("learner") == ["fd", "wp"]
    assert reg.names("controller") == ["linear", "mlp", "pid"]
    pid = reg.get("controller", "pid")
    assert pid.package.startswith("lccfw ") and pid.plugin == "lccfw-controllers"
    assert pid.reference == "lccfw.controllers.pid:PIDLayer"


def test_unknown_backend_names_the_registered_ones_and_suggests_the_closest(fresh_plugins):
    with pytest.raises(UnknownPluginError) as err:
        get_registry().get("backend", "pybulet")
    assert (
        str(err.value)
        == "'pybulet' is not a registered backend (registered: mujoco, pybullet). Did you mean 'pybullet'?"
    )


def test_a_plugin_registered_at_run_time_is_listed_and_loaded(fresh_plugins):
    class MyLearner(lccfw.Learner):
        def ask(self):
            return []

        def _update(self, candidates, costs):
            pass

    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_learners(self):
            return {
                "mine": MyLearner,
                "lazy": "lccfw.learners.weight_perturbation:WeightPerturbation",
                "notone": "collections:OrderedDict",
            }

    fresh_plugins.register(Plugin(), name="my-plugin")
    reg = Registry.from_plugin_manager(fresh_plugins)
    assert reg.names("learner") == ["fd", "lazy", "mine", "notone", "wp"]
    assert reg.load("learner", "mine") is MyLearner
    assert reg.get("learner", "mine").plugin == "my-plugin"
    from lccfw.learners.weight_perturbation import WeightPerturbation

    assert reg.load("learner", "lazy") is WeightPerturbation
    # what a lazy reference names is checked when it is loaded: a class of the right kind
    with pytest.raises(PluginImportError) as err:
        reg.load("learner", "notone")
    assert (
        str(err.value)
        == "learner 'notone' (from module test_plugins) is <class 'collections.OrderedDict'>, not a subclass of lccfw.learner.Learner"
    )


def test_a_plugin_registering_a_name_that_exists_is_skipped_naming_both_plugins(fresh_plugins):
    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backends(self):
            return {"pybullet": "somewhere:Else"}

        @lccfw.hookimpl
        def lccfw_register_learners(self):
            return {"other": "somewhere:Learner"}

    fresh_plugins.register(Plugin(), name="impostor")
    reg = Registry.from_plugin_manager(fresh_plugins)
    assert reg.get("backend", "pybullet").plugin == "lccfw-backends"  # the first registration stands
    (skip,) = reg.skipped
    assert str(skip) == (
        f"plugin 'impostor' ({skip.package}) was skipped: it registers backend 'pybullet', which plugin "
        f"'lccfw-backends' ({lccfw_package()}) registers already. Uninstall one of them or rename the backend."
    )
    # none of the skipped plugin's names is registered, and asking for one names the plugin
    with pytest.raises(SkippedPluginError) as err:
        reg.get("learner", "other")
    assert (
        str(err.value)
        == f"learner 'other' comes from plugin 'impostor' ({skip.package}), which was skipped: {skip.reason}"
    )


def test_registry_built_by_hand_refuses_duplicate_names_naming_both_plugins():
    a = Registration("backend", "x", "m:A", "plugin-a", "pkg-a 1.0")
    b = Registration("backend", "x", "m:B", "plugin-b", "pkg-b 2.0")
    with pytest.raises(DuplicatePluginError) as err:
        Registry([a, b])
    assert str(err.value) == (
        "backend 'x' is registered twice: by plugin 'plugin-a' (pkg-a 1.0) and by plugin 'plugin-b' (pkg-b 2.0). "
        "Uninstall one of them or rename the backend."
    )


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
    assert "module 'ghost_simulator_xyz' is not installed. Install it with: pip install ghost_simulator_xyz" in str(
        err.value
    )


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


@pytest.fixture(scope="module")
def broken_plugins(tmp_path_factory):
    """One good third-party plugin beside four broken ones, each broken in its own way."""
    root = tmp_path_factory.mktemp("site")
    fake_distribution(
        root,
        "lccfw-good",
        "1.0.0",
        "good",
        "lccfw_good",
        """
        import lccfw
        from lccfw.learners.weight_perturbation import WeightPerturbation

        class Good(WeightPerturbation):
            name = "good"

        @lccfw.hookimpl
        def lccfw_register_learners():
            return {"good": Good}
        """,
    )
    fake_distribution(
        root,
        "lccfw-noimport",
        "0.1.0",
        "noimport",
        "lccfw_noimport",
        """
        import lccfw
        import not_a_module_xyz

        @lccfw.hookimpl
        def lccfw_register_learners():
            return {"noimp": "lccfw_noimport:X"}
        """,
    )
    fake_distribution(
        root,
        "lccfw-raiser",
        "0.2.0",
        "raiser",
        "lccfw_raiser",
        """
        import lccfw

        @lccfw.hookimpl
        def lccfw_register_controllers():
            return {"fine": "lccfw_raiser:Fine"}

        @lccfw.hookimpl
        def lccfw_register_learners():
            raise RuntimeError("boom")
        """,
    )
    fake_distribution(
        root,
        "lccfw-dup",
        "0.3.0",
        "dup",
        "lccfw_dup",
        """
        import lccfw

        @lccfw.hookimpl
        def lccfw_register_learners():
            return {"wp": "lccfw_dup:WP", "dupl": "lccfw_dup:Other"}
        """,
    )
    fake_distribution(
        root,
        "lccfw-typo",
        "0.4.0",
        "typo",
        "lccfw_typo",
        """
        import lccfw

        @lccfw.hookimpl
        def lccfw_register_learner():
            return {"typo": "lccfw_typo:T"}
        """,
    )
    return root


SKIPPED = [
    "plugin 'noimport' (lccfw-noimport 0.1.0) was skipped: importing 'lccfw_noimport' failed: "
    "ModuleNotFoundError: No module named 'not_a_module_xyz'",
    "plugin 'typo' (lccfw-typo 0.4.0) was skipped: it implements 'lccfw_register_learner', which is not an lccfw hook "
    "(hooks: lccfw_register_backends, lccfw_register_controllers, lccfw_register_learners). Did you mean 'lccfw_register_learners'?",
    "plugin 'dup' (lccfw-dup 0.3.0) was skipped: it registers learner 'wp', which plugin 'lccfw-learners' ({lccfw}) "
    "registers already. Uninstall one of them or rename the learner.",
    "plugin 'raiser' (lccfw-raiser 0.2.0) was skipped: lccfw_register_learners raised RuntimeError: boom",
]


def test_broken_plugins_are_listed_as_skipped_with_the_reason_and_the_others_still_work(broken_plugins):
    proc = lccfw_cli(broken_plugins, "plugins")
    assert proc.returncode == 0, proc.stderr
    table, _, skipped = proc.stdout.partition("\n\n")
    rows = {tuple(line.split()[:3]) for line in table.splitlines()[1:]}
    assert ("learner", "good", "lccfw-good") in rows and ("learner", "wp", "lccfw") in rows
    assert not {r[1] for r in rows} & {"noimp", "fine", "dupl", "typo"}  # nothing of a skipped plugin
    lines = skipped.strip().splitlines()
    assert lines[0] == "Skipped (none of their names is registered; every other plugin works):"
    assert [line.strip() for line in lines[1:]] == [s.format(lccfw=lccfw_package()) for s in SKIPPED]


def test_a_run_with_a_working_plugin_goes_on_and_warns_about_the_skipped_ones(broken_plugins, tmp_path):
    out = tmp_path / "run"
    proc = lccfw_cli(
        broken_plugins,
        "run",
        "--backend",
        "mujoco",
        "--learner",
        "good",
        "--iterations",
        "1",
        "--set",
        "task.duration=0.32",
        "--quiet",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines() == [f"Warning: {s.format(lccfw=lccfw_package())}" for s in SKIPPED]
    assert (out / "result.json").is_file()


def test_a_run_needing_a_skipped_plugin_names_it_its_package_and_why(broken_plugins, tmp_path):
    out = tmp_path / "never"
    proc = lccfw_cli(broken_plugins, "run", "--learner", "dupl", "--out", str(out))
    assert proc.returncode != 0 and not out.exists()
    assert proc.stderr.splitlines() == [
        f"Error: learner 'dupl' comes from plugin 'dup' (lccfw-dup 0.3.0), which was skipped: it registers learner 'wp', "
        f"which plugin 'lccfw-learners' ({lccfw_package()}) registers already. Uninstall one of them or rename the learner."
    ]
    assert proc.stderr.startswith(doc_quote("docs/plugins.md", "Error: learner 'dupl'"))  # the line the guide quotes
    # a name no plugin is known to register: the plugins that failed before saying are named
    proc = lccfw_cli(broken_plugins, "run", "--learner", "noimp", "--out", str(out))
    assert proc.returncode != 0 and not out.exists()
    (line,) = proc.stderr.splitlines()
    listed = lccfw_cli(broken_plugins, "plugins").stdout.partition("\n\n")[0].splitlines()[1:]
    learners = ", ".join(
        sorted(row.split()[1] for row in listed if row.startswith("learner "))
    )  # good, wp (+ any installed)
    assert line == (
        f"Error: 'noimp' is not a registered learner (registered: {learners}). Skipped plugins that may provide it: "
        + "; ".join(SKIPPED[i] for i in (0, 1, 3))
    )


def test_a_typo_in_a_lazy_reference_names_the_plugins_package_not_pip(fresh_plugins, tmp_path, monkeypatch):
    package = tmp_path / "lccfw_typo_plugin"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "learner.py").write_text(
        "from lccfw.learners.weight_perturbation import WeightPerturbation as MyLearner\n"
    )
    (package / "hooks.py").write_text(
        "import lccfw\n\n\n@lccfw.hookimpl\ndef lccfw_register_learners():\n"
        "    return {'typo': 'lccfw_typo_plugin.lerner:MyLearner', 'right': 'lccfw_typo_plugin.learner:MyLearner'}\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    fresh_plugins.register(importlib.import_module("lccfw_typo_plugin.hooks"), name="typo-plugin")
    reg = Registry.from_plugin_manager(fresh_plugins)
    with pytest.raises(PluginImportError) as err:
        reg.load("learner", "typo")
    package_name = reg.get("learner", "typo").package
    assert str(err.value) == (
        f"learner 'typo' (from {package_name}) refers to 'lccfw_typo_plugin.lerner:MyLearner', but module "
        "'lccfw_typo_plugin.lerner' was not found in the plugin's package 'lccfw_typo_plugin': check the "
        '"module:Class" reference that its hook registers'
    )
    assert "pip install" not in str(err.value)
    assert reg.load("learner", "right").__name__ == "WeightPerturbation"
