"""``lccfw compare``: one table of runs and evaluations side by side, an overlay plot, RMS differences."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lccfw.cli._errors import reports_errors
from lccfw.core.exceptions import RunDirectoryError


@reports_errors
def compare(
    records: Annotated[
        list[Path], typer.Argument(help="Run directories and/or evaluation directories (RUN/evaluations/BACKEND).")
    ],
    format: Annotated[str, typer.Option("--format", "-f", help="markdown, csv or json.")] = "markdown",
    plot: Annotated[
        Path | None,
        typer.Option(help="Write the overlay plot of the learned controllers to this PNG file (none without it)."),
    ] = None,
) -> None:
    """Print a column per run or evaluation: backend, learner, seed, costs, falls, errors, CoM drift."""
    from lccfw.analysis.comparison import format_table, load_record, overlay_plot

    loaded = [load_record(p) for p in records]
    try:
        table = format_table(loaded, format)
    except (KeyError, TypeError, IndexError) as exc:
        cause = f"a record lacks {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise RunDirectoryError(
            f"the records cannot be compared: {cause} (is each a complete run or evaluation?)"
        ) from None
    path = overlay_plot(loaded, plot) if plot is not None else None
    typer.echo(table.rstrip("\n"))
    if path is not None:
        typer.echo(f"overlay plot: {path}", err=True)
