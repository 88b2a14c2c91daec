"""The package's layout (docs/layout.md): layers one way down, no import cycle, modules of one job,
ruff clean, and the import paths of before the layers still working."""

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "lccfw"
#: a module longer than this does more than one job (docs/layout.md)
MAX_LINES = 600
#: the module paths of before the layers, kept for users and plugins (docs/layout.md)
#: the subpackages (and top modules) of the layers contract in pyproject.toml
LAYERS = (
    "core",
    "sim",
    "controllers",
    "learners",
    "backends",
    "task",
    "learning",
    "analysis",
    "study",
    "api",
    "gym",
    "testing",
    "cli",
)
STABLE_PATHS = ("robot", "controller", "learner", "com", "protocol", "config", "datafile", "exceptions", "plugins")


def _tool(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True)


def test_the_layers_contract_of_pyproject_is_kept():
    proc = _tool(
        "-c",
        "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())",
        "--no-cache",
    )
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on.discard(w)
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                out.append(sorted(scc))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return out


def test_no_import_cycle_among_lccfw_modules_counting_imports_inside_functions():
    # grimp reads every import statement, those inside functions too; type-only imports (under
    # TYPE_CHECKING) never run and are left out here (the layers contract counts them as well)
    graph = grimp.build_graph("lccfw", exclude_type_checking_imports=True, cache_dir=None)
    assert len(graph.modules) > 80
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle_through_a_function_level_import(tmp_path, monkeypatch):
    pkg = tmp_path / "cyc"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from cyc import b\n")
    (pkg / "b.py").write_text("import cyc.a\n")
    (pkg / "c.py").write_text("import cyc.b\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert _cycles(grimp.build_graph("cyc", cache_dir=None)) == [["cyc.a", "cyc.b"]]


def test_no_module_is_longer_than_one_job():
    long = {
        str(p.relative_to(ROOT)): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert long == {}


def test_the_code_is_ruff_clean_and_ruff_formatted():
    lint = _tool("-m", "ruff", "check", "--no-cache", ".")
    assert lint.returncode == 0, lint.stdout[-4000:] + lint.stderr
    fmt = _tool("-m", "ruff", "format", "--no-cache", "--check", ".")
    assert fmt.returncode == 0, fmt.stdout[-4000:] + fmt.stderr


@pytest.mark.parametrize("name", STABLE_PATHS)
def test_an_import_path_of_before_the_layers_gives_the_same_objects(name):
    """Each stable path re-exports, unchanged, names that live in a layer of the package."""
    old = importlib.import_module(f"lccfw.{name}")
    homes = {
        alias.asname or alias.name: node.module
        for node in ast.parse(Path(old.__file__).read_text()).body
        if isinstance(node, ast.ImportFrom)
        for alias in node.names
    }
    assert old.__all__ and sorted(homes) == sorted(old.__all__), name
    for attr, module in homes.items():
        assert module.split(".")[1] in LAYERS, (name, attr, module)
        assert getattr(old, attr) is getattr(importlib.import_module(module), attr)


def test_the_names_plugins_and_scripts_imported_before_still_import():
    # what plugins/, the docs and the benchmarks imported before the layers (a sample, by path)
    from lccfw.com import CenterOfMassModel, FallChecker, support_margins  # noqa: F401
    from lccfw.config import ROBOT_TASK_KEYS, load_config  # noqa: F401
    from lccfw.controller import Controller, Layer, LayerContext, LayerOptions  # noqa: F401
    from lccfw.datafile import decode_document, encode_document  # noqa: F401
    from lccfw.exceptions import InvalidConfig, LccfwError  # noqa: F401
    from lccfw.learner import Candidate, Learner, LearnerOptions  # noqa: F401
    from lccfw.plugins import get_registry, hookimpl, reset  # noqa: F401
    from lccfw.protocol import (  # noqa: F401
        EpisodeSpec,
        Evaluator,
        Experiment,
        ProtocolRunner,
        StagePlan,
        evaluator_from_config,
        run_protocol,
    )
    from lccfw.robot import InitialState, Observation, Robot, RobotDescription, load_description  # noqa: F401
    from lccfw.task import Task
    from lccfw.testing import check_layer, check_learner  # noqa: F401

    assert Task.__module__ == "lccfw.task.definition"
    # an evaluator factory written as "module:callable" with the old module still loads
    from lccfw.learning.executors.base import load_factory

    assert load_factory("lccfw.protocol:evaluator_from_config") is evaluator_from_config


def test_no_module_of_lccfw_imports_the_stable_paths_or_the_package_itself():
    # the second contract of pyproject.toml, and `import lccfw` at the top of a module of lccfw
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        if rel.parent == Path("lccfw"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                assert all(a.name != "lccfw" for a in node.names), path
            elif isinstance(node, ast.ImportFrom) and node.module == "lccfw":
                raise AssertionError(f"{path}: from lccfw import {[a.name for a in node.names]}")


def test_import_lccfw_is_lazy():
    code = "import sys, lccfw; print(sorted(m for m in sys.modules if m.startswith('lccfw')))"
    proc = _tool("-c", code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "['lccfw', 'lccfw.core']"
    code = "import lccfw; print(lccfw.Task.__name__, lccfw.load_run.__module__, 'Robot' in dir(lccfw), lccfw.robot.Robot.__name__)"
    proc = _tool("-c", code)
    assert proc.stdout.split() == ["Task", "lccfw.api", "True", "Robot"], proc.stderr
    proc = _tool("-c", "import lccfw; lccfw.not_a_name")
    assert proc.returncode == 1 and "module 'lccfw' has no attribute 'not_a_name'" in proc.stderr
