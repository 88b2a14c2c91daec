"""docs/plugins.md: every hook of lccfw/hookspecs.py is documented there with its docstring, and the
complete minimal plugin it shows installs, passes its own tests and runs."""

import ast
import inspect
import re
import subprocess
import sys
from pathlib import Path

from lccfw import hookspecs
from helpers import lccfw, pip_install_target, with_plugins

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "plugins.md"


def hook_names():
    """The functions of hookspecs.py decorated with @hookspec (read from the source)."""
    tree = ast.parse(Path(hookspecs.__file__).read_text())
    return [
        node.name
        for node in tree.body
        if isinstance(node, ast.FunctionDef) and any(isinstance(d, ast.Name) and d.id == "hookspec" for d in node.decorator_list)
    ]


def guide_sections():
    """``### `name` `` heading -> the text under it, up to the next heading."""
    parts = re.split(r"^### `([^`]+)`\n", GUIDE.read_text(), flags=re.M)
    return {parts[i]: re.split(r"^#{1,3} ", parts[i + 1], flags=re.M)[0] for i in range(1, len(parts), 2)}


def test_every_hook_is_documented_in_the_plugin_guide_with_its_docstring():
    hooks = hook_names()
    assert hooks and hooks == [h for h in hookspecs.__all__ if h.startswith("lccfw_")]  # the parse found them all
    sections = guide_sections()
    documented = {name for name in sections if name.startswith("lccfw_")}
    assert documented == set(hooks), f"undocumented: {sorted(set(hooks) - documented)}, not hooks: {sorted(documented - set(hooks))}"
    for name in hooks:
        doc = inspect.cleandoc(getattr(hookspecs, name).__doc__)
        assert doc in sections[name], f"docs/plugins.md's section on {name} does not quote its docstring from hookspecs.py"


def minimal_plugin_files():
    """``**`path`**`` followed by a fenced block: the files of the guide's minimal plugin."""
    return dict(re.findall(r"^\*\*`([^`]+)`\*\*\n\n```\w*\n(.*?)^```", GUIDE.read_text(), flags=re.M | re.S))


def test_the_minimal_plugin_of_the_guide_installs_passes_its_tests_and_runs(tmp_path):
    files = minimal_plugin_files()
    assert sorted(files) == ["lccfw-diag/lccfw_diag.py", "lccfw-diag/pyproject.toml", "lccfw-diag/tests/test_diag.py"]
    for path, text in files.items():
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)
    site = tmp_path / "site"
    pip_install_target([tmp_path / "lccfw-diag"], site)
    listed = lccfw(site, "plugins")
    assert listed.returncode == 0, listed.stderr
    assert ["controller", "diag", "lccfw-diag", "0.1.0", "lccfw_diag:DiagLayer"] in [line.split() for line in listed.stdout.splitlines()]
    tests = subprocess.run(
        [sys.executable, "-m", "pytest", str(tmp_path / "lccfw-diag" / "tests"), "-q", "-p", "no:cacheprovider"],
        capture_output=True, text=True, env=with_plugins(site), cwd=tmp_path, timeout=300,
    )
    assert tests.returncode == 0 and "2 passed" in tests.stdout, tests.stdout + tests.stderr
    out = tmp_path / "run"
    run = lccfw(site, "run", "--backend", "mujoco", "--controller", "diag", "--iterations", "1", "--set", "task.duration=0.32", "--quiet", "--out", str(out))
    assert run.returncode == 0, run.stderr
    assert '"layer2": "diag"' in (out / "result.json").read_text()
