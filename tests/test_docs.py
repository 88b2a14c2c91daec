"""The documentation: README.md, the pages of docs/ and the robot and plugin READMEs.

- The site (mkdocs.yml) builds with ``mkdocs build --strict``: every page is in the nav, every link
  and anchor resolves; and every relative link resolves where the files lie (as GitHub shows them).
- The README stays short, and its MuJoCo table is the one of docs/results.md.
- Every block that a page marks ``<!-- test: NAME -->`` is executed by a test at a small size, which
  checks the output the page claims (this file, tests/test_api.py, tests/test_checkpoint.py and
  tests/test_plugin_packages.py); every ``lccfw`` and ``python benchmarks/...`` command of the docs
  names options that exist.
- docs/plugins.md: every hook of lccfw/core/hookspecs.py is documented there with its docstring, and the
  complete minimal plugin it shows installs, passes its own tests and runs.
"""

import ast
import inspect
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import claimed_output, doc_block, doc_blocks, lccfw, pip_install_target, with_plugins

from lccfw.core import hookspecs

ROOT = Path(__file__).resolve().parents[1]
GUIDE = ROOT / "docs" / "plugins.md"
#: the markdown files of the site, as the mkdocs hook docs/hooks/repo_site.py collects them
MARKDOWN = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    *sorted(ROOT.glob("robots/*/README.md")),
    *sorted(ROOT.glob("plugins/*/README.md")),
]
FENCE = re.compile(r"^```.*?^```", flags=re.M | re.S)
LINK = re.compile(r"\]\(([^)\s]+)\)")

#: every block the docs mark for a test -> the test file that executes it
TESTED_BLOCKS = {
    ("docs/api.md", "python-api"): "tests/test_api.py",
    ("docs/gymnasium.md", "gymnasium-example"): "tests/test_docs.py",
    ("docs/gymnasium.md", "gymnasium-example-output"): "tests/test_docs.py",
    ("docs/robustness.md", "robustness-output"): "tests/test_docs.py",
    ("docs/running.md", "interrupt-message"): "tests/test_checkpoint.py",
    ("docs/controllers.md", "example-plugins"): "tests/test_plugin_packages.py",
    ("robots/humanoid25/README.md", "goal-posture-com"): "tests/test_docs.py",
    ("docs/plugins.md", "minimal-plugin-commands"): "tests/test_docs.py",
}


def rel(path):
    return path.relative_to(ROOT).as_posix()


def prose(text):
    """The text outside fenced code blocks."""
    return FENCE.sub("", text)


# -- the site ---------------------------------------------------------------------------------------


def mkdocs_build(config, site):
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file", str(config), "--site-dir", str(site)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(config).parent,
    )


def test_the_documentation_site_builds_strictly_without_a_warning(tmp_path):
    site = tmp_path / "site"
    proc = mkdocs_build(ROOT / "mkdocs.yml", site)
    assert proc.returncode == 0 and "WARNING" not in proc.stderr, proc.stderr
    home = (site / "index.html").read_text()
    assert "Quick start" in home and 'href="results/"' in home  # README.md is the home page, its links rewritten
    assert (site / "robots" / "humanoid25" / "index.html").is_file() and (
        site / "images" / "goal_mujoco_seed0.png"
    ).is_file()
    assert not (site / "hooks").exists()


def test_a_broken_anchor_or_a_page_missing_from_the_nav_fails_the_build(tmp_path):
    repo = tmp_path / "repo"
    shutil.copytree(ROOT / "docs", repo / "docs", ignore=shutil.ignore_patterns("__pycache__"))
    for path in MARKDOWN:
        if not path.is_relative_to(ROOT / "docs"):
            (repo / rel(path)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(path, repo / rel(path))
    shutil.copy(ROOT / "mkdocs.yml", repo / "mkdocs.yml")
    with (repo / "docs" / "learners.md").open("a") as f:
        f.write("\nSee [the results](results.md#no-such-heading).\n")
    (repo / "docs" / "orphan.md").write_text("# A page nobody listed\n")
    proc = mkdocs_build(repo / "mkdocs.yml", tmp_path / "site")
    assert proc.returncode != 0
    assert "no-such-heading" in proc.stderr and "orphan.md" in proc.stderr, proc.stderr


# -- links as GitHub shows them ---------------------------------------------------------------------


def github_anchors(text):
    """The anchors GitHub gives the headings of a markdown text (``-1``, ``-2`` for repeats)."""
    anchors, seen = set(), {}
    for heading in re.findall(r"^#{1,6} (.+)$", prose(text), flags=re.M):
        heading = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link counts by its text
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def test_the_link_check_gives_headings_the_anchors_github_gives_them():
    text = "# lccfw — Layered\n## The actuator, the fall rule: what `W` did\n```\n# a comment\n```\n## Same robot\n## Same robot\n"
    assert github_anchors(text) == {
        "lccfw--layered",
        "the-actuator-the-fall-rule-what-w-did",
        "same-robot",
        "same-robot-1",
    }


def test_every_relative_link_of_the_markdown_resolves_to_a_file_and_an_anchor():
    broken = []
    for path in MARKDOWN:
        text = path.read_text()
        for target in LINK.findall(prose(text)):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, flags=re.I):
                continue  # an external link
            file, _, anchor = target.partition("#")
            dest = (path.parent / file).resolve() if file else path
            if not dest.exists() or not dest.is_relative_to(ROOT):
                broken.append(f"{rel(path)}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in github_anchors(dest.read_text()):
                broken.append(f"{rel(path)}: {target} (no heading with that anchor in {rel(dest)})")
    assert not broken, "\n".join(broken)


# -- the README --------------------------------------------------------------------------------------


def test_the_readme_is_short_and_links_every_page_of_the_docs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) < 10_000
    linked = set(LINK.findall(readme))
    pages = {f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")}
    assert pages <= linked, f"the README's map of the docs misses {sorted(pages - linked)}"
    assert (
        "python3.11 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]' && pytest" in readme
    )  # .ci/run's command


def test_the_readmes_mujoco_table_is_the_one_of_the_measured_results():
    def rows(text):
        return [line for line in text.splitlines() if line.startswith("| mujoco |")]

    readme = rows((ROOT / "README.md").read_text())
    # the page's first table is the README's (seeds 0 to 4); the other seeds and robots follow it
    assert len(readme) == 5 and readme == rows((ROOT / "docs" / "results.md").read_text())[:5]


# -- the blocks the docs mark, and the commands they show -------------------------------------------


def test_every_block_the_docs_mark_is_executed_by_a_test():
    marked = {(rel(path), name) for path in MARKDOWN for name in doc_blocks(rel(path))}
    assert marked == set(TESTED_BLOCKS), (
        f"marked but not tested: {sorted(marked - set(TESTED_BLOCKS))}, gone: {sorted(set(TESTED_BLOCKS) - marked)}"
    )
    for (page, name), test in TESTED_BLOCKS.items():
        assert f'"{page}", "{name}"' in (ROOT / test).read_text(), f"{test} does not read the block {name} of {page}"


def shown_commands(prefix):
    """(file, command) for every line of a code block and every inline code span that starts with prefix."""
    found = []
    for path in MARKDOWN:
        text = path.read_text()
        for block in FENCE.findall(text):
            for line in block.splitlines()[1:-1]:
                line = re.sub(r"^(\$ )?(nice -n \d+ )?", "", line)
                if line.startswith(prefix):
                    found.append((rel(path), line))
        for span in re.findall(r"`([^`]+)`", prose(text)):
            span = re.sub(r"^nice -n \d+ ", "", " ".join(span.split()))
            if span.startswith(prefix):
                found.append((rel(path), span))
    return found


def command_words(command):
    words = shlex.split(command, comments=True)
    options = [m.split("=")[0] for w in words for m in re.findall(r"(?:^|\[)(--[a-z][\w-]*)", w)]
    return words, options


def test_every_lccfw_command_of_the_docs_names_a_command_and_options_that_exist():
    import typer

    from lccfw.cli import app

    root = typer.main.get_command(app)
    commands = shown_commands("lccfw ")
    assert len(commands) > 50
    wrong = []
    for where, command in commands:
        words, options = command_words(command)
        cmd, i = root, 1
        while hasattr(cmd, "commands") and i < len(words):  # a group (typer's click, vendored or not)
            cmd, i = cmd.commands.get(words[i]), i + 1
            if cmd is None:
                break
        if cmd is None:
            wrong.append(f"{where}: {command} (no such command)")
            continue
        known = {opt for param in cmd.params for opt in (*param.opts, *param.secondary_opts)} | {"--help"}
        wrong += [
            f"{where}: {command} ({opt} is not an option of lccfw {cmd.name})" for opt in options if opt not in known
        ]
    assert not wrong, "\n".join(wrong)


def test_every_benchmark_command_of_the_docs_has_the_options_it_shows():
    by_script = {}
    for where, command in shown_commands("python benchmarks/"):
        words, options = command_words(command)
        by_script.setdefault(words[1], []).append((where, command, options))
    assert "benchmarks/suite.py" in by_script
    wrong = []
    for script, uses in by_script.items():
        if not (ROOT / script).is_file():
            wrong.append(f"{uses[0][0]}: {uses[0][1]} (no such script)")
            continue
        proc = subprocess.run(
            [sys.executable, str(ROOT / script), "--help"], capture_output=True, text=True, timeout=120, cwd=ROOT
        )
        assert proc.returncode == 0, proc.stderr
        wrong += [
            f"{where}: {command} ({opt} is not in {script} --help)"
            for where, command, options in uses
            for opt in options
            if opt not in proc.stdout
        ]
    assert not wrong, "\n".join(wrong)


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """A finished MuJoCo run at a tiny size, as ``runs/demo`` of a working directory."""
    import lccfw

    cwd = tmp_path_factory.mktemp("docs-run")
    lccfw.learn(backend="mujoco", iterations=1, overrides=["task.duration=0.32"], out=cwd / "runs" / "demo")
    return cwd / "runs" / "demo"


def test_the_robustness_command_of_the_docs_prints_the_lines_it_shows(demo_run):
    shown = doc_block("docs/robustness.md", "robustness-output").splitlines()
    words, _ = command_words(shown[0].removeprefix("$ "))
    assert words[:2] == ["lccfw", "robustness"] and "--samples" in words
    args = [str(demo_run) if w == "RUN_DIR" else w for w in words[2:]]
    args[args.index("--samples") + 1] = "2"  # a small size: the nominal sample and one other
    from typer.testing import CliRunner

    from lccfw.cli import app

    res = CliRunner().invoke(app, ["robustness", *args])  # in this process: the run's execution is serial
    assert res.exit_code == 0, res.output
    printed = res.stdout.strip().splitlines()
    assert len(printed) == len(shown) - 1, res.output
    for claim, line in zip(shown[1:], printed):
        assert claimed_output(claim, RUN_DIR=demo_run).fullmatch(line.strip()), (
            f"the docs show\n{claim}\nit printed\n{line}"
        )


def test_the_gymnasium_example_of_the_docs_prints_the_lines_it_shows(demo_run, monkeypatch, capsys):
    code = doc_block("docs/gymnasium.md", "gymnasium-example")
    shown = doc_block("docs/gymnasium.md", "gymnasium-example-output").strip().splitlines()
    monkeypatch.chdir(demo_run.parent.parent)
    exec(compile(code, "docs/gymnasium.md (Gymnasium example)", "exec"), {})
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == len(shown) == 2
    for claim, line in zip(shown, printed):
        assert claimed_output(claim).fullmatch(line), f"the docs show\n{claim}\nit printed\n{line}"
    # "the cost that result.json reports for the learned W"
    final = json.loads((demo_run / "result.json").read_text())["final"]
    assert f"LCC policy: cost {final['cost']:.4f}, time on the ground {final['time_on_ground_s']:.2f} s" == printed[1]


def test_the_goal_posture_example_of_the_robot_readme_gives_the_figures_it_states(capsys):
    namespace: dict = {}
    exec(
        compile(doc_block("robots/humanoid25/README.md", "goal-posture-com"), "robots/humanoid25/README.md", "exec"),
        namespace,
    )
    assert capsys.readouterr().out.strip()
    text = (ROOT / "robots" / "humanoid25" / "README.md").read_text()
    assert (
        "the back roll can move the CoM only 13 mm to the\nright, so the goal posture is balanced on one foot with a 3 mm margin"
        in text
    )
    com, margin = (
        namespace["com"],
        namespace["signed_distance_to_polygon"](namespace["com"][:2], namespace["m"].support_polygon(["right_foot"])),
    )
    assert round(-com[1] * 1000) == 13 and round(abs(margin) * 1000) == 3


def hook_names():
    """The functions of hookspecs.py decorated with @hookspec (read from the source)."""
    tree = ast.parse(Path(hookspecs.__file__).read_text())
    return [
        node.name
        for node in tree.body
        if isinstance(node, ast.FunctionDef)
        and any(isinstance(d, ast.Name) and d.id == "hookspec" for d in node.decorator_list)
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
    assert documented == set(hooks), (
        f"undocumented: {sorted(set(hooks) - documented)}, not hooks: {sorted(documented - set(hooks))}"
    )
    for name in hooks:
        doc = inspect.cleandoc(getattr(hookspecs, name).__doc__)
        assert doc in sections[name], (
            f"docs/plugins.md's section on {name} does not quote its docstring from hookspecs.py"
        )


def minimal_plugin_files():
    """``**`path`**`` followed by a fenced block: the files of the guide's minimal plugin."""
    return dict(re.findall(r"^\*\*`([^`]+)`\*\*\n\n```\w*\n(.*?)^```", GUIDE.read_text(), flags=re.M | re.S))


def test_the_minimal_plugin_of_the_guide_installs_passes_its_tests_and_runs(tmp_path):
    files = minimal_plugin_files()
    assert sorted(files) == ["lccfw-diag/lccfw_diag.py", "lccfw-diag/pyproject.toml", "lccfw-diag/tests/test_diag.py"]
    for path, text in files.items():
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)
    shown = [line.split("#", 1) for line in doc_block("docs/plugins.md", "minimal-plugin-commands").splitlines()]
    assert [words.split() for words, *_ in shown] == [
        ["pip", "install", "./lccfw-diag"],
        ["lccfw", "plugins"],
        ["pytest", "lccfw-diag/tests"],
        ["lccfw", "run", "--backend", "mujoco", "--controller", "diag"],
    ]
    site = tmp_path / "site"
    pip_install_target([tmp_path / "lccfw-diag"], site)
    listed = lccfw(site, "plugins")
    assert listed.returncode == 0, listed.stderr
    assert shown[1][1].split() == [
        "controller",
        "diag",
        "lccfw-diag",
        "0.1.0",
        "lccfw_diag:DiagLayer",
    ]  # the row the guide shows
    assert shown[1][1].split() in [line.split() for line in listed.stdout.splitlines()]
    tests = subprocess.run(
        [sys.executable, "-m", "pytest", str(tmp_path / "lccfw-diag" / "tests"), "-q", "-p", "no:cacheprovider"],
        capture_output=True,
        text=True,
        env=with_plugins(site),
        cwd=tmp_path,
        timeout=300,
    )
    assert tests.returncode == 0 and "2 passed" in tests.stdout, tests.stdout + tests.stderr
    out = tmp_path / "run"
    run = lccfw(
        site, *shown[3][0].split()[1:], "--iterations", "1", "--set", "task.duration=0.32", "--quiet", "--out", str(out)
    )
    assert run.returncode == 0, run.stderr
    assert '"layer2": "diag"' in (out / "result.json").read_text()
