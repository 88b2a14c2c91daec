"""``lccfw reproduce``: the paper's claims C1 to C5, measured over seeds on every engine, as a report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lccfw.cli._errors import reports_errors
from lccfw.cli.study import exit_if_interrupted, exit_on_failed_cells, run_with_display
from lccfw.core.exceptions import InvalidConfig, RunDirectoryError
from lccfw.study.evidence import Report
from lccfw.study.report import verdict_lines, write_report
from lccfw.study.reproduce import is_reproduce_study, reproduce_study, study_overrides
from lccfw.study.spec import STUDY_FILE, Study, read_study_dir
from lccfw.study.summary import write_summary

#: where the study goes without --out (in the current directory)
DEFAULT_OUT = Path("reproduce")


@reports_errors
def reproduce(
    out: Annotated[
        Path | None,
        typer.Option(
            help="The study directory: DIR/runs/<cell>/, DIR/REPORT.md, REPORT.html, report.json, figures/. (default: ./reproduce, in the current directory)"
        ),
    ] = None,
    seeds: Annotated[int | None, typer.Option(help="Seeds 0 to N-1 on every engine. (default: 5)")] = None,
    backends: Annotated[
        list[str] | None,
        typer.Option(
            "--backends",
            help="Engines to learn on; repeat, or separate with commas. (default: every registered backend)",
        ),
    ] = None,
    evaluate_on: Annotated[
        list[str] | None,
        typer.Option(
            "--evaluate-on",
            help="Engines every learned controller is evaluated on, besides its own; repeat, or separate with commas. (default: every registered backend)",
        ),
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Override a config value of every run, e.g. --set task.duration=2 (repeatable); the report then says it is not the paper's protocol.",
        ),
    ] = None,
    report: Annotated[
        bool,
        typer.Option(
            "--report", help="Rebuild DIR's report (and summary) from its run directories alone (runs nothing)."
        ),
    ] = False,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Runs at the same time, one per process or Ray task; each run's episodes run serially. (default: this machine's cores, at most 8)"
        ),
    ] = None,
    executor: Annotated[
        str | None, typer.Option(help="serial, process or ray. (default: process if --workers > 1, else serial)")
    ] = None,
    ray_address: Annotated[
        str | None,
        typer.Option(
            help="Run on this Ray cluster ('auto', 'ray://host:10001'); every node must see DIR. (default: start a local Ray)"
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress display or lines.")] = False,
) -> None:
    """Reproduce the paper: learn with its protocol (the default `lccfw run` config) on every engine and seed, evaluate each result on every engine, and test claims C1 to C5.

    A study (as `lccfw study` runs one) into DIR: one run directory per engine and seed, then
    DIR/REPORT.md, REPORT.html (figures embedded) and report.json, each claim with its criterion,
    the value measured in every run and the verdict per engine. Re-running the same command skips
    finished runs and continues interrupted ones. The exit code is 1 when a run failed, 130 when
    interrupted.
    """
    directory = out if out is not None else DEFAULT_OUT
    if report:
        named = (
            ("seeds", seeds),
            ("backends", backends),
            ("evaluate-on", evaluate_on),
            ("set", set_),
            ("workers", workers),
            ("executor", executor),
            ("ray-address", ray_address),
        )
        clash = [f"--{k}" for k, v in named if v is not None]
        if clash:
            raise InvalidConfig(
                f"--report rebuilds the report of the study in --out; {', '.join(clash)} cannot be given with it"
            )
        if not (directory / STUDY_FILE).is_file():
            raise InvalidConfig(
                f"--report needs a study directory made by lccfw reproduce (one with {STUDY_FILE}), got --out '{directory}'"
            )
        if not is_reproduce_study(read_study_dir(directory)):
            raise InvalidConfig(
                f"--out '{directory}' holds a study that lccfw reproduce did not make; rebuild its summary with: lccfw study {directory} --summary"
            )
        write_summary(directory)
        _print(write_report(directory), directory)
        return
    the_study = reproduce_study(
        seeds=5 if seeds is None else seeds, backends=backends, evaluate_on=evaluate_on, overrides=set_ or []
    )
    _check_same(the_study, directory)
    outcome, terminated = run_with_display(
        the_study, directory, workers=workers, executor=executor, ray_address=ray_address, quiet=quiet
    )
    again = _command(directory, seeds, backends, evaluate_on, set_)
    exit_if_interrupted(outcome, terminated, "runs", again)
    _print(write_report(directory), directory)
    exit_on_failed_cells(outcome, directory / "REPORT.md", again)


def _check_same(the_study: object, out: Path) -> None:
    """A reproduction into a DIR that holds another one is refused, with the command that continues that one."""
    assert isinstance(the_study, Study)
    if not (out / STUDY_FILE).is_file():
        return
    held = read_study_dir(out)
    if not is_reproduce_study(held) or held.identity() == the_study.identity():
        return  # another kind of study: run_study refuses it with its own message
    trained = list(held.grid["backend.name"])
    others = [b for b in held.evaluate_backends if b not in trained]
    again = _command(out, len(held.grid["seed"]), trained, others or None, study_overrides(held) or None)
    n = len(held.grid["seed"])
    raise RunDirectoryError(
        f"--out '{out}' holds another reproduction ({n} seed{'s' if n != 1 else ''} on {', '.join(trained)}); "
        f"choose another --out, or continue that one with: {again}"
    )


def _command(
    out: Path, seeds: int | None, backends: list[str] | None, evaluate_on: list[str] | None, set_: list[str] | None
) -> str:
    """The command that continues this reproduction (the same options)."""
    import shlex

    words = ["lccfw", "reproduce", "--out", str(out)]
    if seeds is not None:
        words += ["--seeds", str(seeds)]
    for option, values in (("--backends", backends), ("--evaluate-on", evaluate_on)):
        if values:
            words += [option, ",".join(values)]
    for v in set_ or ():
        words += ["--set", v]
    return " ".join(shlex.quote(w) for w in words)


def _print(report: object, out: Path) -> None:
    assert isinstance(report, Report)
    finished = sum(c.finished for c in report.cells)
    typer.echo(
        f"Reproduction {out}: {len(report.cells)} runs, {finished} finished -> {out / 'REPORT.md'}, {out / 'REPORT.html'}, {out / 'report.json'}"
    )
    for line in verdict_lines(report):
        typer.echo(line)
