"""``lccfw render``: filmstrip PNGs and GIFs of a run's recorded episodes, drawn headless."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lccfw.analysis.replay import render_recording
from lccfw.cli._errors import progress_printer, reports_errors


@reports_errors
def render(
    run_dir: Annotated[
        Path, typer.Argument(help="A run directory, or an evaluation directory (RUN/evaluations/BACKEND).")
    ],
    backend: Annotated[
        str | None,
        typer.Option(
            help="Engine whose renderer draws the frames (default: the engine that recorded them). It draws the "
            "recorded states; it does not simulate again (for that: lccfw evaluate, then render the evaluation)."
        ),
    ] = None,
    episode: Annotated[
        list[str] | None,
        typer.Option(
            help="Recorded episode to draw: baseline, final, stage1_<joint> (repeatable). (default: baseline and final)"
        ),
    ] = None,
    frames: Annotated[int, typer.Option(help="Frames in the filmstrip.")] = 8,
    fps: Annotated[
        float, typer.Option(help="GIF frames per second of episode time (played back in real time).")
    ] = 10.0,
    width: Annotated[int, typer.Option(help="Frame width in pixels.")] = 320,
    height: Annotated[int, typer.Option(help="Frame height in pixels.")] = 240,
    overlay: Annotated[bool, typer.Option(help="Draw the CoM, its floor projection and the support polygon.")] = True,
    out: Annotated[Path | None, typer.Option(help="Folder for the images. (default: RUN_DIR/renders)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
) -> None:
    """Write <episode>_<engine>.png (a filmstrip, time under each frame) and <episode>_<engine>.gif for each episode."""
    progress = progress_printer(quiet)

    results = render_recording(
        run_dir,
        backend=backend,
        episodes=episode or None,
        out_dir=out,
        width=width,
        height=height,
        frames=frames,
        fps=fps,
        overlay=overlay,
        progress=progress,
    )
    for r in results:
        typer.echo(f"{r.episode}: {r.filmstrip}  {r.gif} ({r.gif_frames} frames, {r.seconds:.1f} s)")
