"""The ``lccfw`` command line: one Typer app, one module per command."""

from __future__ import annotations

import typer

from lccfw.cli import compare as _compare
from lccfw.cli import evaluate as _evaluate
from lccfw.cli import plugins as _plugins
from lccfw.cli import render as _render
from lccfw.cli import replay as _replay
from lccfw.cli import reproduce as _reproduce
from lccfw.cli import robots as _robots
from lccfw.cli import robustness as _robustness
from lccfw.cli import run as _run
from lccfw.cli import study as _study

__all__ = ["app", "main"]

app = typer.Typer(
    name="lccfw",
    help="Layered Cooperative Control: learn whole-body humanoid coordination by black-box policy search.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("run")(_run.run)
app.command("study")(_study.study)
app.command("reproduce")(_reproduce.reproduce)
app.command("evaluate")(_evaluate.evaluate)
app.command("compare")(_compare.compare)
app.command("robustness")(_robustness.robustness)
app.command("render")(_render.render)
app.command("replay")(_replay.replay)
app.command("plugins")(_plugins.plugins)
app.add_typer(_robots.app, name="robots")


def main() -> None:
    """The ``lccfw`` command: lccfw's errors (see :mod:`lccfw.cli._errors`) and the command line's
    own usage errors (an unknown option, ``--seed 1.5``) are one ``Error:`` line each."""
    import os
    import sys

    # Typer's click (its own copy in typer >= 0.22, click before): its exceptions by their bases
    usage_error = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "UsageError")
    click_exception = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
    try:
        if len(sys.argv) <= 1:  # no_args_is_help: the help, and click's exit code 2
            app(["--help"], standalone_mode=False)
            code = 2
        else:
            code = app(standalone_mode=False)
    except usage_error as exc:
        if os.environ.get("LCCFW_DEBUG", "") not in ("", "0"):
            raise
        # the command as a user types it ("lccfw run"), however this process was started (the
        # program name click derives would be "python -m lccfw" or the interpreter's own name)
        names, ctx = [], exc.ctx
        while ctx is not None and ctx.parent is not None:
            names.append(ctx.info_name)
            ctx = ctx.parent
        command = " ".join(["lccfw", *reversed(names)])
        typer.echo(f"Error: {exc.format_message()} (see '{command} --help')", err=True)
        code = exc.exit_code
    except typer.Abort:  # Ctrl-C before a command took over (start-up, a prompt)
        typer.echo("Interrupted.", err=True)
        code = 130
    except KeyboardInterrupt:
        typer.echo("Interrupted.", err=True)
        code = 130
    except click_exception as exc:
        typer.echo(f"Error: {exc.format_message()}", err=True)
        code = exc.exit_code
    sys.exit(code if isinstance(code, int) else 0)
