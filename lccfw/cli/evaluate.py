"""``lccfw evaluate``: re-run a finished run's controllers on another backend."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lccfw.cli._errors import progress_printer, reports_errors, warn_skipped_plugins


@reports_errors
def evaluate(
    run_dir: Annotated[Path, typer.Argument(help="A finished run directory (it has result.json).")],
    backend: Annotated[str, typer.Option(help="Backend to evaluate on (see `lccfw plugins`).")],
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a config value, e.g. --set backend.integrator=implicit.")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
) -> None:
    """Evaluate the run's W = I and learned controllers on BACKEND; write RUN_DIR/evaluations/BACKEND/."""
    from lccfw.analysis.evaluate import evaluate_run

    progress = progress_printer(quiet)

    ev = evaluate_run(run_dir, backend=backend, overrides=set_ or [], progress=progress)
    warn_skipped_plugins()
    doc = ev.document
    typer.echo(f"Evaluated {run_dir} (trained on {doc['trained_on']}) on {doc['backend']} -> {ev.out}")
    for name in ("baseline", "final"):
        s = doc[name]
        label = "W = I  " if name == "baseline" else "learned"
        typer.echo(
            f"  {label}: fell {'yes' if s['fell'] else 'no '}  time on ground {s['time_on_ground_s']:6.2f} s  "
            f"on one leg {s['one_leg_time_s']:5.2f} s  stands on one leg at the end {'yes' if s['one_leg_stand'] else 'no'}  "
            f"goal (held) {'yes' if s['goal_reached'] else 'no'}{_hold_words(s.get('hold'))}  cost {s['cost']:.2f}"
        )


def _hold_words(hold: dict | None) -> str:
    """What follows the goal's verdict: " (held 10.02 s)" or " (held 1.38 s, then margin)", nothing where no hold was simulated."""
    if hold is None:
        return ""
    return f" (held {hold['held_s']:.2f} s" + ("" if hold["held"] else f", then {hold['ended_by']}") + ")"
