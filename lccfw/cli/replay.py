"""``lccfw replay``: play a recorded episode in the engine's window, or print its timeline."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lccfw.analysis.replay import replay_in_viewer, timeline
from lccfw.cli._errors import reports_errors


@reports_errors
def replay(
    run_dir: Annotated[
        Path, typer.Argument(help="A run directory, or an evaluation directory (RUN/evaluations/BACKEND).")
    ],
    episode: Annotated[str, typer.Option(help="Recorded episode: baseline, final, stage1_<joint>.")] = "final",
    gui: Annotated[
        bool, typer.Option("--gui", help="Open the PyBullet GUI or the MuJoCo viewer (needs a display).")
    ] = False,
    backend: Annotated[
        str | None,
        typer.Option(help="Engine whose window shows the recorded states (default: the engine that recorded them)."),
    ] = None,
    speed: Annotated[float, typer.Option(help="Playback speed (1: real time).")] = 1.0,
    loop: Annotated[bool, typer.Option(help="Play again until the window is closed.")] = True,
    every: Annotated[float, typer.Option(help="Without --gui: one timeline line per this many seconds.")] = 0.5,
) -> None:
    """Replay the recorded states of an episode (no simulation): in a window with --gui, else as a text timeline."""
    if gui:
        replay_in_viewer(
            run_dir,
            episode=episode,
            backend=backend,
            speed=speed,
            loop=loop,
            progress=lambda m: typer.echo(m, err=True),
        )
    else:
        typer.echo(timeline(run_dir, episode=episode, every_s=every))
