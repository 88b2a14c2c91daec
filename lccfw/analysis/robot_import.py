"""``lccfw robots import``: a robot folder drafted from a published URDF or xacro description.

A vendor's robot description is a ROS package: a xacro (or URDF) whose meshes are named
``package://pkg/...`` or relative to the file, in formats some engines cannot read (MuJoCo reads
binary STL and OBJ, not DAE or ASCII STL). :func:`import_robot` expands the xacro (``$(find pkg)``
from ``packages``), copies every mesh into ``OUT/meshes/`` (DAE, ASCII STL and other formats
converted to binary STL with trimesh), rewrites the URDF's mesh filenames to those relative paths,
turns the base link's frame so that the robot faces +x (inferred from the knees and feet, or
``forward``) and levels tilted foot frames, and drafts ``robot.toml`` from the geometry at the zero
pose: the base link, the feet (the lowest links, one per leg, the left first), each foot's sole
rectangle (its collision geometry's bottom), the standing height that puts the lowest sole on the
floor, limits to give, and a ``[task]`` table for the one-leg task. What it guessed and what the
user must check comes back in an :class:`ImportReport`; ``lccfw robots check --robot OUT`` then
proves the folder.

The robot folder is written whole or not at all: it is built in a scratch folder beside ``out``
and renamed into place at the end. Reading the vendor's files (xacro, the kinematic tree, feet and
soles) is :mod:`lccfw.analysis.urdf_source`, its meshes :mod:`lccfw.analysis.urdf_meshes`, which way
it faces :mod:`lccfw.analysis.urdf_orientation`, its limits :mod:`lccfw.analysis.urdf_limits`; this
module drafts and writes the folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lccfw.analysis.urdf_limits import _limit_warnings
from lccfw.analysis.urdf_meshes import _copy_meshes
from lccfw.analysis.urdf_orientation import FORWARD_CHOICES, _orient
from lccfw.analysis.urdf_source import _expand_xacro, _floats, _mass, _prune_frames, _sole, _Tree
from lccfw.core.config import TaskConfig
from lccfw.core.description import load_description
from lccfw.core.exceptions import InvalidConfig

__all__ = ["ImportReport", "import_robot", "parse_packages", "TASK_SETPOINTS"]
#: the one-leg task's set points [rad] (those of humanoid25: back roll toward the stance foot, hip
#: flexed forward, knee folded back), signed by each drafted joint's axis
TASK_SETPOINTS = {"back": 0.4, "hip": 1.5, "knee": 1.5}


@dataclass(frozen=True)
class ImportReport:
    """What :func:`import_robot` wrote and drafted."""

    folder: Path  #: the robot folder written
    name: str  #: the robot's name (robot.toml ``name``)
    urdf: Path  #: the URDF in the folder
    base_link: str
    feet: tuple[str, ...]
    meshes: tuple[str, ...]  #: one line per mesh: where it came from, where it went, converted or copied
    guesses: tuple[str, ...]  #: what was guessed from the geometry and names: check each
    warnings: tuple[str, ...]  #: what the draft cannot know: fix or decide each (robot.toml says how)


def parse_packages(items: Sequence[str]) -> dict[str, Path]:
    """``NAME=DIR`` strings (``--package``) as package name -> existing folder."""
    out: dict[str, Path] = {}
    for item in items:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise InvalidConfig(
                f"--package '{item}' must be NAME=DIR (a ROS package name and its folder, e.g. my_robot_description=./src/my_robot_description)"
            )
        path = Path(folder).expanduser()
        if not path.is_dir():
            raise InvalidConfig(f"--package {name}={folder}: {folder} is not a folder")
        out[name] = path.resolve()
    return out


def import_robot(
    source: str | Path,
    out: str | Path,
    *,
    name: str | None = None,
    packages: Mapping[str, str | Path] | None = None,
    forward: str | None = None,
) -> ImportReport:
    """Draft the robot folder ``out`` from the URDF or xacro ``source`` (see the module doc).

    ``packages`` maps ROS package names to their folders, for ``$(find pkg)`` and
    ``package://pkg/...``. ``forward`` (``+x``, ``-x``, ``+y``, ``-y``) is the direction the robot
    faces in the URDF's base frame (default: inferred from the knees and the feet). ``out`` must
    not exist or be empty. Raises :class:`InvalidConfig` naming the file and the problem, and then
    leaves no ``out`` behind."""
    if forward is not None and forward not in FORWARD_CHOICES:
        raise InvalidConfig(
            f"--forward must be one of {', '.join(FORWARD_CHOICES)} (the direction the robot faces in its URDF's base frame), got '{forward}'"
        )
    source = Path(source)
    out = Path(out)
    pkgs = {k: Path(v).resolve() for k, v in (packages or {}).items()}
    if not source.is_file():
        raise InvalidConfig(f"{source}: no such file (give the robot's .urdf or .xacro)")
    kind = _kind(source)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InvalidConfig(
            f"--out {out} exists and is not empty: give a new folder (the import never writes into an existing robot)"
        )
    text = _expand_xacro(source, pkgs) if kind == "xacro" else source.read_text(errors="replace")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise InvalidConfig(f"{source} is not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise InvalidConfig(f"{source} is not a URDF: its root element is <{root.tag}>, not <robot>")
    robot_name = _robot_name(source, root, name)
    blocked = next((p for p in [out.parent, *out.parent.parents] if p.exists() and not p.is_dir()), None)
    if blocked is not None:
        raise InvalidConfig(f"--out {out} cannot be created: {blocked} is a file, not a folder")
    made = [p for p in [out.parent, *out.parent.parents] if not p.exists()]  # removed again if the import fails
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}.import-", dir=out.parent))
    except OSError as exc:
        raise InvalidConfig(f"--out {out} cannot be created: {exc.strerror or exc}") from None
    umask = os.umask(0)
    os.umask(umask)
    scratch.chmod(0o777 & ~umask)  # mkdtemp's folder is private; the robot folder is an ordinary one
    try:
        report = _draft(source, root, robot_name, scratch, pkgs, forward)
        if out.exists():
            out.rmdir()  # empty (checked above)
        os.replace(scratch, out)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        for folder in made:  # innermost first; only while empty
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    return dataclasses.replace(report, folder=out, urdf=out / report.urdf.name)


# -- reading the source -------------------------------------------------------------------------


def _kind(source: Path) -> str:
    suffix = source.suffix.lower()
    if suffix == ".xacro":
        return "xacro"
    if suffix == ".urdf":
        return "urdf"
    raise InvalidConfig(f"{source}: not a URDF or xacro file (expected a name ending in .urdf, .xacro or .urdf.xacro)")


def _robot_name(source: Path, root: ET.Element, name: str | None) -> str:
    given = name or root.get("name") or source.name.split(".")[0]
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", given):
        if name:
            raise InvalidConfig(
                f"--name '{name}' must be letters, digits, '_', '-' or '.' (it names the robot and its URDF file)"
            )
        given = re.sub(r"[^A-Za-z0-9_.-]+", "_", given).strip("_.-") or "robot"
    return given


# -- the draft ----------------------------------------------------------------------------------


def _draft(
    source: Path, root: ET.Element, name: str, folder: Path, packages: Mapping[str, Path], forward: str | None
) -> ImportReport:
    guesses: list[str] = []
    warnings: list[str] = []
    tree = _Tree(source, root)
    # a massless root on one fixed joint (base_footprint, world) carries nothing: the base is its child
    while (
        _mass(tree.links[tree.root]) == 0
        and len(tree.children[tree.root]) == 1
        and tree.children[tree.root][0].get("type") == "fixed"
    ):
        dummy, joint = tree.root, tree.children[tree.root][0]
        child = joint.find("child").get("link")  # type: ignore[union-attr]
        if tree.links[dummy].find("collision") is not None:
            break
        root.remove(tree.links[dummy])
        root.remove(joint)
        guesses.append(
            f"base_link = '{child}': the URDF's root '{dummy}' has no mass and hangs on one fixed joint '{joint.get('name')}', "
            f"so it was left out and '{child}' is the root (every engine's floating base is the root link)"
        )
        tree = _Tree(source, root)
    base = tree.root
    if not guesses:
        guesses.append(f"base_link = '{base}': the URDF's root link")
    tree = _prune_frames(source, root, guesses, warnings)
    for link_name, link in tree.links.items():
        if _mass(link) > 0 or link_name == base:
            continue
        joint = tree.parent_joint[link_name]
        if joint.get("type") == "fixed" and link.find("inertial") is None:
            inertial = ET.SubElement(link, "inertial")
            ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
            ET.SubElement(inertial, "mass", value="0")
            ET.SubElement(inertial, "inertia", ixx="0", ixy="0", ixz="0", iyy="0", iyz="0", izz="0")
            guesses.append(
                f"link '{link_name}' (fixed joint '{joint.get('name')}', a frame such as a sensor's) has no <inertial>: "
                "it was given an explicit zero one, because PyBullet gives a link without <inertial> 1 kg, fixed or not"
            )
        elif joint.get("type") != "fixed":
            warnings.append(
                f"link '{link_name}' on the movable joint '{joint.get('name')}' has no mass: give it the <inertial> of its part "
                "(PyBullet would give it 1 kg; robots check fails until then)"
            )
    if _mass(tree.links[base]) == 0:
        warnings.append(f"the base link '{base}' has no mass: give it its <inertial> (robots check fails until then)")
    for element in root.findall("mujoco"):  # MuJoCo reads its own compiler options from a URDF; lccfw sets them
        root.remove(element)
        options = " ".join(f"{c.tag} {k}='{v}'" for c in element for k, v in c.attrib.items())
        guesses.append(
            f"the URDF's <mujoco> element ({options or 'empty'}) was left out: lccfw sets MuJoCo's compiler options itself, and its meshdir would misplace meshes/"
        )
    meshes = _copy_meshes(source, root, folder, packages, warnings)
    frames, points, feet = _orient(tree, folder, forward, guesses, warnings)
    urdf = folder / f"{name}.urdf"
    ET.indent(root, space="  ")
    urdf.write_text(
        '<?xml version="1.0"?>\n<!-- drafted by lccfw robots import from '
        + source.name
        + " -->\n"
        + ET.tostring(root, encoding="unicode")
        + "\n"
    )
    soles = {f: _sole(points[f]) for f in feet}
    lowest = min(float((frames[f] @ np.append(c, 1.0))[2]) for f, (c, _) in soles.items())
    for f, (c, _) in soles.items():
        z = float((frames[f] @ np.append(c, 1.0))[2]) - lowest
        if z > 0.002:
            warnings.append(
                f"the {f} sole is {z * 1000:.1f} mm above the lowest sole at the zero pose: give standing.joints that level the feet"
            )
    height = -lowest
    guesses.append(
        f"standing.base_position = [0, 0, {height:.4f}]: puts the lowest sole on the floor with every joint at 0"
    )
    limits = _limit_warnings(tree, frames, feet, lowest, warnings)
    task = _task(tree, frames, feet, guesses, warnings)
    toml = folder / "robot.toml"
    toml.write_text(_robot_toml(name, urdf.name, base, feet, soles, height, limits, task, source))
    if task is not None and (balanced := _balanced(folder, task, warnings)) is not None:
        task = balanced
        toml.write_text(_robot_toml(name, urdf.name, base, feet, soles, height, limits, task, source))
    exclusions = _check_draft(folder, warnings)
    if exclusions:
        toml.write_text(
            toml.read_text()
            + "\n# Links in contact at the standing pose or along the task motion, as each engine collides them (a mesh\n"
            + "# as its convex hull) and as Pinocchio measures the URDF's shapes: excluded, so that the engines do not\n"
            + "# push them apart or lock a joint. An excluded pair passes through each other: keep a line only if the\n"
            + "# shapes overlap by design, and move the others apart (then remove their lines).\n"
            + "[contact]\nexclude = [\n"
            + "\n".join(exclusions)
            + "\n]\n"
        )
    return ImportReport(folder, name, urdf, base, tuple(feet), tuple(meshes), tuple(guesses), tuple(warnings))


def _balanced(folder: Path, task: dict, warnings: list[str]) -> dict | None:
    """The drafted task with the stance leg's hip and ankle roll added when its goal posture
    cannot stand (:func:`lccfw.analysis.goal_posture.balanced_task`), said in ``warnings``; None
    when it can, or when no such pair exists (``robots check`` then names the problem)."""
    from lccfw.analysis.goal_posture import balanced_task, goal_posture  # here: it imports Pinocchio

    try:
        description = load_description(folder)
    except InvalidConfig:  # said by _check_draft
        return None
    margin = TaskConfig.model_fields["goal_margin_m"].default
    found = balanced_task(description, task["joints"], task["setpoints"], task["lifted_foot"], margin_m=margin)
    if found is None:
        posture = goal_posture(description, task["joints"], task["setpoints"], task["lifted_foot"])
        if posture is not None and posture.margin_m < margin:
            warnings.append(
                f"[task]: the goal posture's CoM is {-posture.margin_m * 1000:.1f} mm "
                f"{'outside' if posture.margin_m < 0 else 'inside'} the {posture.stance_foot} sole held rigid on it "
                "(no controller can hold it on one leg), and the legs have no hip and ankle roll joints to shift the "
                "pelvis with: choose task joints and set points whose posture stands (robots check measures it)"
            )
        return None
    joints, setpoints, note = found
    warnings.append(f"[task]: {note}")
    return {**task, "joints": joints, "setpoints": setpoints}


def _check_draft(folder: Path, warnings: list[str]) -> list[str]:
    """What ``lccfw robots check`` would report on the draft (before any ``[contact] exclude``) beyond
    the warnings already given, added to ``warnings``; and the ``[contact] exclude`` lines of every
    pair of links in contact at the standing pose or along the draft's task motion, as MuJoCo and
    PyBullet collide them (:func:`lccfw.analysis.collisions.engine_contacts`) and as Pinocchio
    measures the URDF's shapes, each pair also a warning for the user to review."""
    from lccfw.analysis.collisions import engine_contacts, exclusion_lines, mesh_contacts, task_poses
    from lccfw.analysis.parity import model_problems
    from lccfw.core.config_load import load_config
    from lccfw.core.exceptions import LccfwError

    try:
        description = load_description(folder)
        task = load_config(None, [], cli={"robot": str(folder)}).task  # the draft's [task], as robots check takes it
        problems = model_problems(description, task.joints, task.setpoints)
    except InvalidConfig as exc:  # e.g. a movable link of mass 0: the draft is written, the user fixes it
        warnings.append(f"robots check will refuse the draft until this is fixed: {str(exc).replace(f'{folder}/', '')}")
        return []
    poses = task_poses(description, task.joints, task.setpoints)
    found = mesh_contacts(problems)  # Pinocchio's pairs, excluded below with the engines'
    # the other problems are for the user (the limits are said above, with the [limits] table to give)
    warnings += [f"robots check will report: {p}" for p in problems if not mesh_contacts([p]) and "limit" not in p]
    for engine in ("mujoco", "pybullet"):
        try:
            contacts, notes = engine_contacts(description, [engine], poses)
        except LccfwError as exc:  # the engine cannot load the draft: robots check says why
            warnings.append(f"contacts not checked on {engine}: {exc}")
            continue
        found += contacts
        warnings += notes
    lines = exclusion_lines(found)
    for line in lines:
        pair, why = line.strip().split(",  # ", 1)
        warnings.append(
            f"links {' and '.join(json.loads(pair))} are in contact ({why}): the draft's [contact] exclude lets them "
            "pass through each other; keep the pair only if they overlap by design, else move them apart"
        )
    return lines


def _axis_world(frames: dict[str, np.ndarray], joint: ET.Element) -> np.ndarray:
    child = joint.find("child").get("link")  # type: ignore[union-attr]
    axis = _floats(joint.find("axis").get("xyz") if joint.find("axis") is not None else None, 3, "1 0 0")
    a = frames[child][:3, :3] @ axis
    return a / (np.linalg.norm(a) or 1.0)


def _task(
    tree: _Tree, frames: dict[str, np.ndarray], feet: list[str], guesses: list[str], warnings: list[str]
) -> dict | None:
    """The one-leg task's joints and set points, found from the axes: lift the left foot (the
    first); the hip and knee are the first two pitch (y-axis) joints on its chain; the back is the
    roll (x-axis) joint above no foot that carries the most mass (none when it carries less than
    20% of the robot's mass: the legs' rolls are added when the goal posture needs them,
    :func:`_balanced`)."""
    if len(feet) != 2:
        warnings.append(
            "no [task] table drafted (it needs two feet): give task joints, set points and lifted_foot by hand"
        )
        return None
    lifted = feet[0]
    chain = [j for j in tree.chain(lifted) if j.get("type") == "revolute"]
    pitch = [j for j in chain if abs(_axis_world(frames, j)[1]) > 0.9]
    leg_links = {a for f in feet for a in [f, *tree.ancestors(f)]}
    total = sum(_mass(link) for link in tree.links.values())
    rolls = []
    for j in tree.joints:
        child = j.find("child").get("link")  # type: ignore[union-attr]
        if j.get("type") == "revolute" and child not in leg_links and abs(_axis_world(frames, j)[0]) > 0.9:
            rolls.append((sum(_mass(tree.links[n]) for n in tree.subtree(child)), j))
    rolls.sort(key=lambda r: -r[0])
    if len(pitch) < 2:
        warnings.append(
            f"no [task] table drafted: found no two pitch joints on the chain of {lifted}; give task joints, set points and lifted_foot by hand"
        )
        return None
    stance_side = (
        -1.0 if frames[lifted][1, 3] > frames[feet[1]][1, 3] else 1.0
    )  # the stance foot's side: -y when lifting the left
    # positive rotation about world axis a moves a point above (0, 0, 1) by a x z = (a_y, -a_x, 0)
    # and a point below by (-a_y, a_x, 0): the back tilts toward the stance side, the thigh swings
    # forward (+x), the shank folds back (-x)
    if rolls and rolls[0][0] >= 0.2 * total:
        back = rolls[0][1]
        back_sign, back_why = (
            np.sign(-_axis_world(frames, back)[0] * stance_side),
            "the roll joint carrying the most mass, tilting toward the stance foot",
        )
    else:
        back, back_sign, back_why = None, 0.0, ""
        warnings.append(
            "the robot has no back roll joint carrying the upper body (one carrying at least 20% of the mass): "
            "the [task] lifts the leg with its hip and knee, and the body's weight shifts with the legs' hip and ankle rolls "
            "when the goal posture needs it (below); check the task joints and set points"
        )
    hip, knee = pitch[0], pitch[1]
    signs = {
        "back": back_sign,
        "hip": np.sign(-_axis_world(frames, hip)[1]),
        "knee": np.sign(_axis_world(frames, knee)[1]),
    }
    joints, setpoints = [], []
    roles = (("back", back), ("hip", hip), ("knee", knee)) if back is not None else (("hip", hip), ("knee", knee))
    for role, j in roles:
        value = float(signs[role] * TASK_SETPOINTS[role])
        limit = j.find("limit")
        if limit is not None and j.get("type") == "revolute":
            lo, hi = _floats(f"{limit.get('lower', '0')} {limit.get('upper', '0')}", 2, "0 0")
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise InvalidConfig(
                    f"{tree.source}: joint '{j.get('name')}' has <limit lower='{limit.get('lower')}' upper='{limit.get('upper')}'>, not numbers"
                )
            if not lo <= value <= hi:
                clipped = round(0.9 * (hi if value > 0 else lo), 3)
                warnings.append(
                    f"task set point of '{j.get('name')}' {value:+g} rad is outside its range [{lo:g}, {hi:g}]: drafted {clipped:+g}"
                )
                value = clipped
        joints.append(j.get("name", ""))
        setpoints.append(value)
    said = f"'{joints[0]}' {setpoints[0]:+g} rad ({back_why}), " if back is not None else ""
    guesses.append(
        f"[task]: lift {lifted}; {said}hip '{joints[-2]}' {setpoints[-2]:+g} (forward), "
        f"knee '{joints[-1]}' {setpoints[-1]:+g} (folding back), from the joint axes"
    )
    return {"joints": joints, "setpoints": setpoints, "lifted_foot": lifted, "suspended_joints": joints[-2:]}


def _toml_list(values: Sequence) -> str:
    return "[" + ", ".join(json.dumps(v) if isinstance(v, str) else f"{float(v):.6g}" for v in values) + "]"


def _robot_toml(
    name: str,
    urdf: str,
    base: str,
    feet: list[str],
    soles: dict,
    height: float,
    limits: dict[str, list[str]],
    task: dict | None,
    source: Path,
) -> str:
    lines = [
        f"# Drafted by `lccfw robots import` from {source.name}. Check every value, then run",
        "#   lccfw robots check --robot <this folder>",
        "# The keys are documented in lccfw's robots/README.md.",
        f"name = {json.dumps(name)}",
        f"urdf = {json.dumps(urdf)}",
        f"base_link = {json.dumps(base)}",
        f"feet = {_toml_list(feet)}  # the lowest links at the zero pose, one per leg",
        "",
        "[sole]  # each foot's collision geometry, its bottom seen from above, in the foot's frame [m]",
    ]
    first_c, first_h = soles[feet[0]]
    lines += [f"center = {_toml_list(first_c)}", f"half_extents = {_toml_list(first_h)}"]
    for foot in feet[1:]:
        c, h = soles[foot]
        if not (np.allclose(c, first_c, atol=1e-6) and np.allclose(h, first_h, atol=1e-6)):
            lines += ["", f"[sole.{foot}]", f"center = {_toml_list(c)}", f"half_extents = {_toml_list(h)}"]
    lines += [
        "",
        "[standing]",
        f"base_position = {_toml_list([0.0, 0.0, round(height, 6)])}  # the lowest sole on the floor at the zero pose",
        "joints = {}  # every joint at 0",
    ]
    if limits:
        units = {"effort": "[N m]", "velocity": "[rad/s]", "lower": "[rad]", "upper": "[rad]"}
        lines += [
            "",
            "# Limits missing, zero or placeholders in the URDF: give the actuators' real ones (then remove the #)",
            "# [limits]",
        ]
        lines += [f"# {k} = ...      # {units[k]}, every revolute joint" for k in limits.get("*", [])]
        for joint, keys in limits.items():
            if joint != "*":
                lines += [f"# [limits.{joint}]"] + [f"# {k} = ...      # {units[k]}" for k in keys]
    if task is not None:
        lines += [
            "",
            "[task]  # the one-leg task on this robot (guessed from the joint axes: check)",
            f"joints = {_toml_list(task['joints'])}",
            f"setpoints = {_toml_list(task['setpoints'])}",
            f"lifted_foot = {json.dumps(task['lifted_foot'])}",
            f"suspended_joints = {_toml_list(task['suspended_joints'])}",
        ]
    return "\n".join(lines) + "\n"
