"""``lccfw robots``: list robot descriptions and check that every engine reads one the same way."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Annotated

import typer

from lccfw.analysis.robot_import import import_robot, parse_packages
from lccfw.cli._errors import reports_errors
from lccfw.core.config_load import load_config, resolve_plugin_options
from lccfw.core.description import available_robots, load_description
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.plugins import get_registry

if TYPE_CHECKING:
    from lccfw.core.description import RobotDescription

app = typer.Typer(
    help="Robot descriptions: list them, import one from a URDF or xacro, check engine parity.", no_args_is_help=True
)


@app.command("list")
@reports_errors
def list_robots() -> None:
    """The installed robot descriptions."""
    for name in available_robots():
        d = load_description(name)
        typer.echo(f"{name:<14} {len(d.joints)} joints  {d.source_urdf or d.urdf}")


@app.command("import")
@reports_errors
def import_(
    path: Annotated[str, typer.Argument(help="The robot's .urdf or .xacro (e.g. a vendor's description package).")],
    out: Annotated[str, typer.Option("--out", help="The robot folder to write (must not exist, or be empty).")],
    name: Annotated[
        str | None, typer.Option("--name", help="The robot's name (default: the URDF's robot name).")
    ] = None,
    package: Annotated[
        list[str] | None,
        typer.Option(
            "--package",
            help="NAME=DIR: the folder of a ROS package, for $(find NAME) and package://NAME/ (repeatable).",
        ),
    ] = None,
    forward: Annotated[
        str | None,
        typer.Option(
            "--forward",
            help="+x, -x, +y or -y: the direction the robot faces in its URDF's base frame (default: inferred from the knees and the feet).",
        ),
    ] = None,
) -> None:
    """Draft a robot folder from a published URDF or xacro: the URDF with its meshes copied
    (DAE and ASCII STL converted to binary STL), turned to face +x with level foot frames, and a
    robot.toml (base link, feet, soles, standing height, task) guessed from the geometry. Prints
    what it guessed and what you must check."""
    report = import_robot(path, out, name=name, packages=parse_packages(package or []), forward=forward)
    lines = [
        f"wrote {report.folder}/: {report.urdf.name}, robot.toml"
        + (f", {len(report.meshes)} mesh(es) in meshes/" if report.meshes else "")
    ]
    lines += [f"  mesh: {m}" for m in report.meshes]
    lines += ["guessed (check each in robot.toml):"] + [f"  - {g}" for g in report.guesses]
    if report.warnings:
        lines += ["check and fix:"] + [f"  - {w}" for w in report.warnings]
    lines += [f"next: lccfw robots check --robot {report.folder}   (then: lccfw run --set robot={report.folder})"]
    typer.echo("\n".join(lines))


@app.command("check")
@reports_errors
def check(
    robot: Annotated[str, typer.Option(help="Robot name or folder.")] = "humanoid25",
    backend: Annotated[
        list[str] | None, typer.Option(help="Backend to check (repeatable). (default: every registered backend)")
    ] = None,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Also list every link mass and joint axis.")] = False,
    behaviour: Annotated[
        bool,
        typer.Option(
            "--behaviour", help="Also drive every engine with the same commands and measure how far they disagree."
        ),
    ] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Config value for the behaviour checks, e.g. task.joints=[...] or backend.servo_kp=800 (repeatable).",
        ),
    ] = None,
    format_: Annotated[str, typer.Option("--format", help="text, or json (one object on stdout).")] = "text",
) -> None:
    """Print Pinocchio's and each engine's masses, CoM, joints, limits, axes and actuator limits side by side.

    Exits non-zero on a problem in the robot files (links in contact, as Pinocchio or an engine
    sees them, included), when an engine disagrees with Pinocchio beyond the stated tolerance, or
    (with --behaviour) when an actuator misses its hold, tracking or cross-engine targets.
    """
    from lccfw.analysis.collisions import engine_contacts, task_poses
    from lccfw.analysis.goal_posture import goal_problems  # here, not at the top: it imports Pinocchio
    from lccfw.analysis.parity import format_report, model_infos, model_problems, parity_checks

    if format_ not in ("text", "json"):
        raise InvalidConfig(f"--format must be text or json, got '{format_}'")
    description = load_description(robot)
    names = backend or get_registry().names("backend")
    config = load_config(None, list(set_ or []), cli={"robot": robot})  # the robot's [task] table gives the task joints
    problems = model_problems(description, config.task.joints, config.task.setpoints)
    problems += goal_problems(description, config.task)
    infos = model_infos(description, names)
    poses = task_poses(description, config.task.joints, config.task.setpoints)
    contacts, not_checked = engine_contacts(description, names, poses)
    problems += [c.problem() for c in contacts]
    checks = parity_checks(infos)
    failed = [c.quantity for c in checks if not c.ok]
    doc: dict = {
        "robot": description.name,
        "urdf": str(description.source_urdf or description.urdf),
        "problems": problems,
        "contacts": [c.to_json() for c in contacts],
        "contacts_not_checked": not_checked,
        "checks": [
            {"quantity": c.quantity, "values": c.values, "max_diff": c.max_diff, "tolerance": c.tolerance, "ok": c.ok}
            for c in checks
        ],
    }
    extra = dict(config.backend.model_extra or {})
    registry = get_registry()
    # backend.* options apply to every checked engine that has them (backend.name is ignored here)
    options = {}
    for name in names:
        cls = registry.load("backend", name)
        own = {k: v for k, v in extra.items() if k in cls.Options.model_fields}
        options[name] = resolve_plugin_options("backend", cls.Options, own)
    # the servos the engines build: the robot's, with a checked engine's servo_kp / servo_kv / armature over every joint
    given = {k: v for o in options.values() for k, v in o.model_dump().items() if k in _SERVO_OPTIONS and v is not None}
    overrides = {_SERVO_OPTIONS[k]: v for k, v in given.items()}
    servos = {j: description.servo(j, **overrides)._asdict() for j in description.joint_names}
    doc["servos"] = servos
    text = [f"robot {description.name} ({description.source_urdf or description.urdf})"]
    text += [f"problem: {p}" for p in problems] + [f"note: {n}" for n in not_checked]
    text += [format_report(checks, infos, verbose=verbose)]
    text += [_servo_lines(description, servos, given)]
    behaviour_failed: list[str] = []
    if behaviour:
        from lccfw.analysis.behaviour import behaviour as run_behaviour
        from lccfw.analysis.behaviour import format_behaviour

        unknown = sorted(
            k for k in extra if not any(k in registry.load("backend", n).Options.model_fields for n in names)
        )
        if unknown:
            raise InvalidConfig(
                f"backend option(s) {', '.join(unknown)} belong to none of the checked engines ({', '.join(names)})"
            )
        t = config.task
        report = run_behaviour(
            description,
            names,
            t.joints,
            setpoints=t.setpoints,
            suspended=config.protocol.suspended_joints,
            lifted_foot=t.lifted_foot,
            options=options,
            physics_dt=t.physics_dt,
            control_dt=t.control_dt,
        )
        text += ["", format_behaviour(report, t.joints)]
        behaviour_failed = report.failures()  # every one: sign, standing, hold, tracking, open loop
        doc["behaviour"] = report.to_json()
    parity_failed = failed
    failed = parity_failed + behaviour_failed
    doc["failed"] = failed + (["robot model"] if problems else [])
    if format_ == "json":
        typer.echo(json.dumps(doc, indent=1))
    else:
        typer.echo("\n".join(text + _exclusion_text(description, contacts, problems)))
    if failed or problems:
        why = [f"{len(problems)} problem(s) in the robot files (the 'problem:' lines)"] if problems else []
        one = names[0] if len(names) == 1 else None
        if parity_failed:
            who = f"{one} disagrees" if one else "the engines disagree"
            why += [f"{who} with Pinocchio beyond tolerance on: {', '.join(parity_failed)}"]
        if behaviour_failed:
            who = f"{one} misses its behaviour targets" if one else "behaviour targets missed"
            why += [f"{who}: {'; '.join(behaviour_failed)}"]
        typer.echo(f"Error: {'; '.join(why)}", err=True)
        raise typer.Exit(code=1)
    if format_ == "text":
        met = "; every behaviour target met" if behaviour else ""
        typer.echo(f"all {len(checks)} checks within tolerance for {', '.join(infos)}{met}")


def _exclusion_text(description: RobotDescription, contacts: list, problems: list[str]) -> list[str]:
    """The ``[contact] exclude`` that accepts every pair in contact (the engines' and Pinocchio's),
    the robot's own exclusions kept, for the user to paste; [] when there is none."""
    from lccfw.analysis.collisions import exclusion_lines, mesh_contacts

    found = [*contacts, *mesh_contacts(problems)]
    if not found:
        return []
    kept = [f"  [{json.dumps(a)}, {json.dumps(b)}],  # excluded already" for a, b in description.contact_exclude]
    return [
        "",
        "To accept these contacts, give robot.toml's [contact] table this exclude (the robot's own pairs kept). The two "
        "links of an excluded pair pass through each other in every engine and are not checked again: exclude only "
        "shapes that overlap by design, and move the others apart.",
        "[contact]",
        "exclude = [",
        *kept,
        *exclusion_lines(found),
        "]",
    ]


#: backend options that set one servo value of every joint (MuJoCo's) -> the robot.toml [actuator] key
_SERVO_OPTIONS = {"servo_kp": "kp", "servo_kv": "kv", "armature": "armature"}


def _servo_lines(description: RobotDescription, servos: dict[str, dict[str, float]], given: dict[str, float]) -> str:
    """The joints' servos, one line per distinct setting (robot.toml [actuator], else the defaults)."""
    groups: dict[tuple, list[str]] = {}
    for joint, servo in servos.items():
        groups.setdefault(tuple(servo.values()), []).append(joint)
    source = (
        "robot.toml [actuator]" if description.actuator else "the defaults: humanoid25's, times E / 10 N m above 10 N m"
    )
    source += "; " + (
        ", ".join(f"backend.{k} = {v:g}" for k, v in given.items()) + " for every joint"
        if given
        else "backend options override them"
    )
    lines = [f"servos ({source}): kp [N m/rad], kv [N m s/rad], armature [kg m^2]"]
    for (kp, kv, armature), joints in groups.items():
        which = "every joint" if len(joints) == len(servos) else ", ".join(joints)
        lines.append(f"  {kp:g} / {kv:g} / {armature:g}: {which}")
    return "\n".join(lines)
