"""One place where lccfw errors become ``Error: ...`` and a non-zero exit (``LCCFW_DEBUG=1``: traceback)."""

from __future__ import annotations

import contextlib
import functools
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import typer

from lccfw.core.exceptions import LccfwError
from lccfw.core.plugins import get_registry

if TYPE_CHECKING:
    from lccfw.core.description import RobotDescription

F = TypeVar("F", bound=Callable[..., Any])


def reports_errors(func: F) -> F:
    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except LccfwError as exc:
            if os.environ.get("LCCFW_DEBUG", "") not in ("", "0"):
                raise
            typer.echo(f"Error: {exc}", err=True)
            raise typer.Exit(code=2 if isinstance(exc, ValueError | KeyError) else 1) from None
        except KeyboardInterrupt:  # Ctrl-C before the command's own handling (start-up, imports)
            if os.environ.get("LCCFW_DEBUG", "") not in ("", "0"):
                raise
            typer.echo("Interrupted.", err=True)
            raise typer.Exit(code=130) from None

    return wrapper  # type: ignore[return-value]


def warn_skipped_plugins() -> None:
    """One ``Warning:`` line on stderr per plugin that was skipped (the command goes on)."""
    for skip in get_registry().skipped:
        typer.echo(f"Warning: {skip}", err=True)


#: at most this many robot problems are printed as warnings (``lccfw robots check`` lists them all)
ROBOT_PROBLEMS_SHOWN = 5


def warn_robot_problems(description: RobotDescription, task_joints: Sequence[str], setpoints: Sequence[float]) -> None:
    """One ``Warning:`` line on stderr per problem ``lccfw robots check`` fails the robot on (a
    massless link, a placeholder limit, shapes in contact ...): the command goes on, but a result
    on such a robot is not one to trust without looking."""
    from lccfw.analysis.parity import model_problems

    problems = model_problems(description, task_joints, setpoints)
    for problem in problems[:ROBOT_PROBLEMS_SHOWN]:
        typer.echo(f"Warning: robot '{description.name}': {problem}", err=True)
    if problems:
        more = f" ({len(problems) - ROBOT_PROBLEMS_SHOWN} more)" if len(problems) > ROBOT_PROBLEMS_SHOWN else ""
        typer.echo(
            f"Warning: robot '{description.name}' has {len(problems)} problem(s){more}: `lccfw robots check --robot {description.folder}` lists them",
            err=True,
        )


def progress_printer(quiet: bool) -> Callable[[str], None]:
    """A progress function printing ``[   12.3 s] message`` lines to stderr (nothing if ``quiet``),
    timed from now."""
    import time

    started = time.perf_counter()

    def progress(message: str) -> None:
        if not quiet:
            typer.echo(f"[{time.perf_counter() - started:7.1f} s] {message}", err=True)

    return progress


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[list[int]]:
    """While the block runs, SIGTERM (a scheduler's stop: SLURM, kill) is raised as
    KeyboardInterrupt, as Ctrl-C is; the list it yields holds the signal once one came (for
    "Terminated" and exit code 143). The previous handler is back when the block ends."""
    terminated: list[int] = []

    def on_sigterm(signum: int, frame: object) -> None:
        terminated.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield terminated
    finally:
        signal.signal(signal.SIGTERM, previous)
