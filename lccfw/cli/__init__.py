"""The ``lccfw`` command line: one Typer app, one module per command."""

from __future__ import annotations

import typer

from lccfw.cli import compare as _compare
from lccfw.cli import evaluate as _evaluate
from lccfw.cli import plugins as _plugins
from lccfw.cli import render as _render
from lccfw.cli import replay as _replay
from lccfw.cli import robots as _robots
from lccfw.cli import run as _run

__all__ = ["app", "main"]

app = typer.Typer(
    name="lccfw",
    help="Layered Cooperative Control: learn whole-body humanoid coordination by black-box policy search.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("run")(_run.run)
app.command("evaluate")(_evaluate.evaluate)
app.command("compare")(_compare.compare)
app.command("render")(_render.render)
app.command("replay")(_replay.replay)
app.command("plugins")(_plugins.plugins)
app.add_typer(_robots.app, name="robots")


def main() -> None:
    app()
