"""``lccfw robustness``: a run's learned controller (and W = I) under perturbed conditions."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from lccfw.cli._errors import progress_printer, reports_errors, warn_skipped_plugins
from lccfw.sim.perturbations import RobustnessOptions


@reports_errors
def robustness(
    run_dir: Annotated[Path, typer.Argument(help="A finished run directory (it has result.json).")],
    backend: Annotated[
        list[str] | None,
        typer.Option(
            "--backend", "-b", help="Backend to evaluate on; repeat for several (default: every registered backend)."
        ),
    ] = None,
    samples: Annotated[int, typer.Option(help="Conditions per backend; sample 0 is the nominal one.")] = 20,
    seed: Annotated[int, typer.Option(help="Seed of the perturbations (the same seed draws the same conditions).")] = 0,
    name: Annotated[
        str | None,
        typer.Option(help="Name of the result directory RUN_DIR/robustness/NAME (default: from the options)."),
    ] = None,
    mass: Annotated[
        float,
        typer.Option(
            "--mass", help="Every link's mass and inertia times a factor uniform in [1-FRAC, 1+FRAC].", metavar="FRAC"
        ),
    ] = 0.0,
    friction: Annotated[
        float,
        typer.Option(
            "--friction", help="Foot/floor friction times a factor uniform in [1-FRAC, 1+FRAC].", metavar="FRAC"
        ),
    ] = 0.0,
    joint_noise: Annotated[
        float,
        typer.Option("--joint-noise", help="Uniform noise in [-RAD, RAD] on every initial joint angle.", metavar="RAD"),
    ] = 0.0,
    delay: Annotated[
        int, typer.Option("--delay", help="The command applied STEPS control steps late.", metavar="STEPS")
    ] = 0,
    sensor_noise: Annotated[
        float,
        typer.Option(
            "--sensor-noise", help="Gaussian noise (std RAD) on the measured task joint angles.", metavar="RAD"
        ),
    ] = 0.0,
    push: Annotated[
        float,
        typer.Option(
            "--push",
            help="A horizontal push of N newtons on the torso for 0.1 s, random direction and time.",
            metavar="N",
        ),
    ] = 0.0,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="Override a config value, e.g. --set task.duration=2.")
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="Worker processes (1: serial; default: the run's [execution]).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
) -> None:
    """Evaluate the run's learned controller and W = I under perturbations; write RUN_DIR/robustness/NAME/."""
    from lccfw.analysis.robustness import robustness_run

    options = RobustnessOptions(
        samples=samples,
        seed=seed,
        mass=mass,
        friction=friction,
        joint_noise=joint_noise,
        delay=delay,
        sensor_noise=sensor_noise,
        push=push,
    )
    record = robustness_run(
        run_dir,
        options,
        backends=backend,
        name=name,
        overrides=set_ or [],
        workers=workers,
        progress=progress_printer(quiet),
    )
    warn_skipped_plugins()
    doc = record.document
    typer.echo(f"Robustness of {run_dir} (trained on {doc['trained_on']}) -> {record.out}")
    for b, section in doc["backends"].items():
        for key, label in (("learned", "learned"), ("identity", "W = I  ")):
            s = section[key]
            margin = s["median_final_margin_m"]
            typer.echo(
                f"  {b:<9} {label}: goal {s['goal_rate']:6.1%}  fell {s['fall_rate']:6.1%}  "
                f"median cost {s['median_cost']:9.2f}  worst {s['worst_cost']:9.2f}  "
                f"median margin at T {'     -' if margin is None else format(margin * 1000, '6.2f')} mm  "
                f"nominal: goal {'yes' if s['nominal']['goal_reached'] else 'no '}  ({s['samples']} samples)"
            )
