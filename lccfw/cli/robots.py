"""``lccfw robots``: list robot descriptions and check that every engine reads one the same way."""

from __future__ import annotations

from typing import Annotated

import typer

from lccfw.cli._errors import reports_errors

app = typer.Typer(help="Robot descriptions: list them, check engine parity.", no_args_is_help=True)


@app.command("list")
@reports_errors
def list_robots() -> None:
    """The installed robot descriptions."""
    from lccfw.robot import available_robots, load_description

    for name in available_robots():
        d = load_description(name)
        typer.echo(f"{name:<14} {len(d.joints)} joints  {d.urdf}")


@app.command("check")
@reports_errors
def check(
    robot: Annotated[str, typer.Option(help="Robot name or folder.")] = "humanoid25",
    backend: Annotated[list[str] | None, typer.Option(help="Backend to check (repeatable). (default: every registered backend)")] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Also list every link mass and joint axis.")] = False,
    behaviour: Annotated[
        bool, typer.Option("--behaviour", help="Also drive every engine with the same commands and measure how far they disagree.")
    ] = False,
) -> None:
    """Print Pinocchio's and each engine's masses, CoM, joints, limits, axes and actuator limits side by side.

    Exits non-zero when an engine disagrees with Pinocchio beyond the stated tolerance.
    """
    from lccfw.parity import model_infos, parity_checks, format_report
    from lccfw.plugins import get_registry
    from lccfw.robot import load_description

    description = load_description(robot)
    names = backend or get_registry().names("backend")
    infos = model_infos(description, names)
    checks = parity_checks(infos)
    typer.echo(f"robot {description.name} ({description.urdf})")
    typer.echo(format_report(checks, infos, verbose=verbose))
    failed = [c.quantity for c in checks if not c.ok]
    if behaviour:
        from lccfw.config import TaskConfig
        from lccfw.parity import behaviour as run_behaviour
        from lccfw.parity import format_behaviour

        joints = TaskConfig().joints
        report = run_behaviour(description, names, joints)
        typer.echo("")
        typer.echo(format_behaviour(report, joints))
        wrong = [j for j, v in report.joint_response.items() if any(x <= 0 for x in v.values())]
        failed += [f"joint response sign ({', '.join(wrong)})"] if wrong else []
        failed += [f"standing ({n})" for n, ok in report.standing.items() if not ok]
    if failed:
        typer.echo(f"Error: engines disagree beyond tolerance on: {', '.join(failed)}", err=True)
        raise typer.Exit(code=1)
    typer.echo(f"all {len(checks)} checks within tolerance for {', '.join(infos)}")
