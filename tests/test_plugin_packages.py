"""The example plugin packages in plugins/ install with pip, are found through their entry points,
run end to end from the command line, and pass their own tests (which use lccfw.testing).

Each package is copied out of the source tree and installed with ``pip install --no-deps --target``
(its dependencies, cma included, come with lccfw's ``test`` extra); the commands then run in fresh
interpreters with that folder on PYTHONPATH and entry-point autoloading on.
"""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import doc_block, lccfw, pip_install_target, with_plugins

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"lccfw-pdgrav": "lccfw_pdgrav", "lccfw-cma": "lccfw_cma"}


@pytest.fixture(scope="session")
def site(tmp_path_factory):
    target = tmp_path_factory.mktemp("plugin-site") / "site"
    pip_install_target([ROOT / "plugins" / name for name in PACKAGES], target)
    return target


def test_installed_plugins_are_listed_with_their_packages(site):
    shown = doc_block("docs/controllers.md", "example-plugins").splitlines()  # what the docs tell a user to type
    assert shown[0] == "pip install " + " ".join(f"./plugins/{name}" for name in PACKAGES)  # the packages of `site`
    assert (
        shown[1].split("#")[0].split() == ["lccfw", "plugins"]
        and "lists pdgrav and cma with their packages" in shown[1]
    )
    proc = lccfw(site, "plugins")
    assert proc.returncode == 0, proc.stderr
    rows = {tuple(line.split()[:4]) for line in proc.stdout.splitlines()[1:] if line.strip()}
    assert ("controller", "pdgrav", "lccfw-pdgrav", "0.1.0") in rows
    assert ("learner", "cma", "lccfw-cma", "0.1.0") in rows
    assert "Skipped" not in proc.stdout and proc.stderr == ""
    # their registrations are lazy: listing imports neither Pinocchio nor cma (nor a simulator)
    code = (
        "import sys; from typer.testing import CliRunner; from lccfw.cli import app; "
        "assert CliRunner().invoke(app, ['plugins']).exit_code == 0; "
        "print(sorted(m for m in ('pinocchio', 'cma', 'mujoco', 'pybullet') if m in sys.modules))"
    )
    imported = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=with_plugins(site), timeout=120
    )
    assert imported.stdout.strip() == "[]", imported.stderr


def test_a_run_uses_a_plugin_layer_1_the_mlp_layer_2_and_the_cma_learner_end_to_end(site, tmp_path):
    out = tmp_path / "run"
    args = (
        doc_block("docs/controllers.md", "example-plugins").splitlines()[3].split()[1:]
    )  # the docs' command, at a small size:
    assert args == ["run", "--backend", "mujoco", "--controller", "pdgrav", "--layer2", "mlp", "--learner", "cma"]
    args += [
        "--set",
        "learner.popsize=4",
        "--set",
        "task.duration=0.5",
        "--iterations",
        "1",
        "--quiet",
        "--out",
        str(out),
    ]
    proc = lccfw(site, *args)
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["controller"] == {"layer1": "pdgrav", "layer2": "mlp"} and result["learner"] == "cma"
    assert "pid_gains" not in result and set(result["layer1_views"]["back_roll"]) == {"gains", "kp", "kd", "kg"}
    # stage 1: 3 joints x (mean + 4 samples + selected); stage 2 the same
    assert result["evaluations"] == 4 * 6
    assert "Stage 1, pdgrav parameters (kp, kd, kg) learned per joint" in proc.stdout
    # the resolved config repeats the run bit for bit, also on 2 worker processes (each loads the plugins)
    again = tmp_path / "again"
    proc = lccfw(site, "run", "--config", str(out / "config.toml"), "--out", str(again), "--quiet", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    assert (again / "history.csv").read_text() == (out / "history.csv").read_text()


def test_a_run_naming_a_plugin_that_is_not_installed_says_what_is_registered(tmp_path):
    if importlib.util.find_spec("lccfw_cma") is not None:
        pytest.skip("lccfw-cma is installed in this environment")
    proc = lccfw(tmp_path, "run", "--learner", "cma", "--out", str(tmp_path / "never"))
    assert proc.returncode != 0 and not (tmp_path / "never").exists()
    assert proc.stderr.startswith("Error: 'cma' is not a registered learner (registered: ")


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_each_plugin_passes_its_own_tests_when_installed(site, package, tmp_path):
    tests = ROOT / "plugins" / package / "tests"
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", str(tests), "-q", "-p", "no:cacheprovider"],
        capture_output=True,
        text=True,
        env=with_plugins(site),
        cwd=tmp_path,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert " passed" in proc.stdout.strip().splitlines()[-1] and "failed" not in proc.stdout.strip().splitlines()[-1]
    # the tests ran against the installed copy, not the source tree
    module = PACKAGES[package]
    code = f"import {module}; print({module}.__file__)"
    where = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=with_plugins(site), cwd=tmp_path, check=True
    ).stdout
    assert where.startswith(str(site))
