"""``lccfw study``: a grid of runs (and their evaluations) into one study directory, and its summary."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError

from lccfw.cli._errors import progress_printer, reports_errors, sigterm_as_interrupt, warn_skipped_plugins
from lccfw.cli._progress import StudyLiveProgress, format_study_status, wants_live_display
from lccfw.cli.run import _execution_error
from lccfw.core.config import ExecutionConfig
from lccfw.core.exceptions import InvalidConfig
from lccfw.study.runner import run_study
from lccfw.study.spec import STUDY_FILE, load_study
from lccfw.study.summary import StudySummary, summarize, summary_markdown, write_summary


@reports_errors
def study(
    path: Annotated[
        Path,
        typer.Argument(
            help="A STUDY.toml to run into --out, or a study directory (to continue it, or to rebuild its summary with --summary)."
        ),
    ],
    out: Annotated[
        Path | None, typer.Option(help="The study directory: DIR/study.toml, DIR/runs/<cell>/, DIR/summary.*.")
    ] = None,
    summary: Annotated[
        bool,
        typer.Option(
            "--summary", help="Rebuild DIR's summary files and plots from its run directories alone (runs nothing)."
        ),
    ] = False,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Cells run at the same time, one per process or Ray task; each cell's episodes run serially. (default: this machine's cores, at most 8)"
        ),
    ] = None,
    executor: Annotated[
        str | None, typer.Option(help="serial, process or ray. (default: process if --workers > 1, else serial)")
    ] = None,
    ray_address: Annotated[
        str | None,
        typer.Option(
            help="Run the cells on this Ray cluster ('auto', 'ray://host:10001'); every node must see DIR. (default: start a local Ray)"
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display or lines.")] = False,
) -> None:
    """Run every cell of a study's grid as a run directory, evaluate each learned controller as the study asks, and summarise them.

    Re-running the same command (or `lccfw study DIR`) skips finished cells and continues
    interrupted ones; two study processes on one DIR never run a cell twice. The exit code is
    1 when a cell failed (or another process still runs one), 130 when interrupted.
    """
    if summary:
        clash = [
            f"--{k}"
            for k, v in (("out", out), ("workers", workers), ("executor", executor), ("ray-address", ray_address))
            if v is not None
        ]
        if clash:
            raise InvalidConfig(
                f"--summary rebuilds the summary of the study directory given; {', '.join(clash)} cannot be given with it"
            )
        if not (path.is_dir() and (path / STUDY_FILE).is_file()):
            raise InvalidConfig(f"--summary needs a study directory (one with {STUDY_FILE}), got '{path}'")
        s = write_summary(path)
        typer.echo(_report(s, path))
        return
    if path.is_dir():
        if not (path / STUDY_FILE).is_file():
            raise InvalidConfig(
                f"'{path}' is a directory without {STUDY_FILE}: give a STUDY.toml file (with --out DIR), or a study directory"
            )
        if out is not None and out.resolve() != path.resolve():
            raise InvalidConfig(
                f"'{path}' is a study directory, which is its own --out; to copy the study elsewhere give {path / STUDY_FILE} --out {out}"
            )
        out = path
    elif out is None:
        raise InvalidConfig(f"--out DIR is needed: the study directory that '{path}' runs into")
    the_study = load_study(path)
    outcome, terminated = run_with_display(
        the_study, out, workers=workers, executor=executor, ray_address=ray_address, quiet=quiet
    )
    exit_if_interrupted(outcome, terminated, "cells", f"lccfw study {out}")

    typer.echo(_report(summarize(out), out))
    exit_on_failed_cells(outcome, out / "summary.md", f"lccfw study {out}")


def run_with_display(
    the_study: Any, out: Path, *, workers: int | None, executor: str | None, ray_address: str | None, quiet: bool
) -> tuple[Any, list[int]]:
    """Run ``the_study`` into ``out`` on the executor the options give, with the live display (a
    terminal) or plain progress lines; return the outcome and the SIGTERM list of
    :func:`sigterm_as_interrupt` (shared by ``lccfw study`` and ``lccfw reproduce``)."""
    given = {"executor": executor, "workers": workers, "ray_address": ray_address}
    try:
        ex = ExecutionConfig(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as exc:
        raise InvalidConfig(_execution_error(exc)) from None
    kind = ex.kind
    count = ex.workers if kind == "ray" else ex.local_workers

    live = StudyLiveProgress() if wants_live_display(quiet) else None
    progress = live.message if live is not None else progress_printer(quiet)
    # plain lines: the study's state every minute besides each cell's end (a long cell is silent)
    on_status = (
        live if live is not None else (None if quiet else _every(60.0, lambda s: progress(format_study_status(s))))
    )
    with sigterm_as_interrupt() as terminated:
        if live is not None:
            with live:
                outcome = run_study(
                    the_study,
                    out,
                    executor=kind,
                    workers=count,
                    ray_address=ex.ray_address,
                    progress=progress,
                    on_status=on_status,
                )
        else:
            outcome = run_study(
                the_study,
                out,
                executor=kind,
                workers=count,
                ray_address=ex.ray_address,
                progress=progress,
                on_status=on_status,
            )
    warn_skipped_plugins()
    return outcome, terminated


def exit_if_interrupted(outcome: Any, terminated: list[int], what: str, again: str) -> None:
    """After Ctrl-C or SIGTERM: how many ``what`` (cells, runs) finished, the command that
    continues, and exit code 130 (143 for SIGTERM)."""
    if not outcome.interrupted:
        return
    why = "Terminated (SIGTERM)" if terminated else "Interrupted"
    typer.echo(
        f"\n{why}: {outcome.count('done', 'skipped')} of {len(outcome.outcomes)} {what} finished; the others keep their learning state. "
        f"To continue: {again}",
        err=True,
    )
    raise typer.Exit(code=143 if terminated else 130)


def exit_on_failed_cells(outcome: Any, where: Path, again: str) -> None:
    """One ``Error:`` line and exit code 1 when cells failed or another process runs some."""
    failed = outcome.count("failed")
    busy = outcome.count("busy")
    if failed or busy:
        parts = [f"{failed} cell{'s' if failed != 1 else ''} failed (see error in {where})"] if failed else []
        if busy:
            parts.append(f"{busy} cell{'s' if busy != 1 else ''} being run by another process")
        typer.echo(f"Error: {'; '.join(parts)}; re-run `{again}` to try them again", err=True)
        raise typer.Exit(code=1)


def _every(seconds: float, call: Callable[[Any], None]) -> Callable[[Any], None]:
    """``call``, at most once every ``seconds`` (the first call waits that long too)."""
    last = [time.monotonic()]

    def throttled(value: Any) -> None:
        now = time.monotonic()
        if now - last[0] >= seconds:
            last[0] = now
            call(value)

    return throttled


def _report(s: object, out: Path) -> str:
    assert isinstance(s, StudySummary)
    counts = {k: sum(c.status == k for c in s.cells) for k in ("finished", "failed", "unfinished")}
    text = summary_markdown(s)
    groups = text.split("## Groups", 1)[1].split("## Cells", 1)[0]
    return (
        f"Study {out}: {len(s.cells)} cells, {counts['finished']} finished, {counts['failed']} failed, {counts['unfinished']} unfinished "
        f"-> {out / 'summary.md'}\n\n## Groups" + groups.rstrip()
    )
