"""Which way a vendor's robot faces, and its frames re-expressed for lccfw's convention.

lccfw takes a robot at identity base orientation to face +x with its left at +y (the drafted task's
pitch and roll joints, the one-leg stance of ``robots check``, the left foot). A URDF may face
another way: :func:`_infer_forward` reads the direction from the knees (a knee flexes so that the
foot goes backwards) and from the feet (the sole is longer than wide, its centre ahead of the ankle).
:func:`_reexpress` rewrites one link's frame in the URDF without moving anything: the root's yawed
so that the robot faces +x, a tilted foot's levelled so that its sole rectangle lies flat."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from lccfw.analysis.urdf_source import (
    FOOT_TOLERANCE,
    SOLE_DEPTH,
    _collision_points,
    _feet,
    _floats,
    _transform,
    _Tree,
)

__all__ = ["FORWARD_CHOICES"]

#: the directions ``--forward`` takes, in the URDF's base frame, and the yaw that turns each to +x
FORWARD_CHOICES = {
    "+x": np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float),
    "-x": np.array([[-1, 0, 0], [0, -1, 0], [0, 0, 1]], dtype=float),
    "+y": np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]], dtype=float),
    "-y": np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=float),
}
#: a knee: a pitch joint whose range reaches at least this far one way [rad] ...
KNEE_RANGE = 1.0
#: ... and at most this fraction of that the other way (knees: [-0.09, 2.5], [-2.3, 0.1], [0, 2.6])
KNEE_ASYMMETRY = 0.35
#: ... and between these fractions of the leg's length above the foot (a hip is at the top, an ankle at the foot)
KNEE_SPAN = (0.2, 0.8)
#: the sole is longer than wide by at least this factor for the feet to give the forward axis
SOLE_ELONGATION = 1.2
#: the sole's centre is ahead of the ankle by at least this fraction of its length for the feet to give the sign
SOLE_OFFSET = 0.05


def _direction(v: np.ndarray) -> str | None:
    """The choice of :data:`FORWARD_CHOICES` nearest the horizontal vector ``v`` (None when ``v``
    is not within 30 degrees of one)."""
    h = np.array([v[0], v[1]])
    if not np.linalg.norm(h) > 1e-9:
        return None
    h = h / np.linalg.norm(h)
    axis = int(np.argmax(np.abs(h)))
    if abs(h[axis]) < np.cos(np.radians(30)):
        return None
    return ("+" if h[axis] > 0 else "-") + "xy"[axis]


def _knees(tree: _Tree, frames: dict[str, np.ndarray], feet: list[str]) -> list[tuple[str, str]]:
    """Each leg's knee (its most one-sided horizontal-axis joint) and the forward direction it gives
    (a knee flexes so that the foot goes backwards)."""
    knees = []
    for foot in feet:
        best = None
        chain = tree.chain(foot)
        top = frames[chain[0].find("child").get("link")][:3, 3] if chain else frames[foot][:3, 3]  # type: ignore[union-attr]
        leg = float(np.linalg.norm(frames[foot][:3, 3] - top))
        for j in chain:
            limit = j.find("limit")
            if j.get("type") != "revolute" or limit is None:
                continue
            child = j.find("child").get("link")  # type: ignore[union-attr]
            axis = frames[child][:3, :3] @ _floats(
                j.find("axis").get("xyz") if j.find("axis") is not None else None, 3, "1 0 0"
            )
            axis = axis / (np.linalg.norm(axis) or 1.0)
            lo, hi = _floats(f"{limit.get('lower', '0')} {limit.get('upper', '0')}", 2, "0 0")
            far, near = max(abs(lo), abs(hi)), min(abs(lo), abs(hi))
            lever = float(np.linalg.norm(frames[foot][:3, 3] - frames[child][:3, 3]))
            if abs(axis[2]) > 0.3 or not far >= KNEE_RANGE or near > KNEE_ASYMMETRY * far:
                continue
            if not KNEE_SPAN[0] * leg <= lever <= KNEE_SPAN[1] * leg:  # a hip or an ankle, however one-sided
                continue
            if best is None or near / far < best[0]:
                best = (near / far, j, axis, 1.0 if abs(hi) > abs(lo) else -1.0, child)
        if best is None:
            continue
        _, j, axis, flex, child = best
        # flexing by `flex` moves the foot by flex * axis x (foot - knee): backwards
        back = flex * np.cross(axis, frames[foot][:3, 3] - frames[child][:3, 3])
        direction = _direction(-back)
        if direction is not None:
            knees.append((j.get("name", ""), direction))
    return knees


def _soles_ahead(
    tree: _Tree, frames: dict[str, np.ndarray], points: dict[str, np.ndarray], feet: list[str]
) -> tuple[str | None, str | None]:
    """The forward direction the feet give: the axis along which the soles are longer, signed by
    where their centres lie from the ankles (toes ahead); ``(axis, direction)``, either None."""
    axes, signs = [], []
    for foot in feet:
        pts = points[foot] @ frames[foot][:3, :3].T + frames[foot][:3, 3]
        if not len(pts):
            continue
        bottom = pts[pts[:, 2] <= pts[:, 2].min() + SOLE_DEPTH]
        lo, hi = bottom.min(axis=0), bottom.max(axis=0)
        size = hi[:2] - lo[:2]
        axis = int(np.argmax(size))
        if not size[axis] >= SOLE_ELONGATION * max(size[1 - axis], 1e-9):
            continue
        axes.append(axis)
        ankle = next((j for j in reversed(tree.chain(foot)) if j.get("type") in ("revolute", "continuous")), None)
        if ankle is None:
            continue
        at = frames[ankle.find("child").get("link")][:3, 3]  # type: ignore[union-attr]
        offset = (lo[axis] + hi[axis]) / 2 - at[axis]
        if abs(offset) >= SOLE_OFFSET * size[axis]:
            signs.append(("+" if offset > 0 else "-") + "xy"[axis])
    axis_name = "xy"[axes[0]] if axes and len(set(axes)) == 1 else None
    direction = signs[0] if signs and len(set(signs)) == 1 and signs[0][1] == axis_name else None
    return axis_name, direction


def _infer_forward(
    tree: _Tree,
    frames: dict[str, np.ndarray],
    points: dict[str, np.ndarray],
    feet: list[str],
    given: str | None,
    guesses: list[str],
    warnings: list[str],
) -> str:
    """The direction the robot faces in its URDF's base frame (one of :data:`FORWARD_CHOICES`):
    ``given`` (``--forward``), else what the knees and the feet say; what was found and how goes
    to ``guesses`` (and a disagreement or nothing found to ``warnings``)."""
    knees = _knees(tree, frames, feet)
    _, sole = _soles_ahead(tree, frames, points, feet)
    said = []
    knee = knees[0][1] if knees and len({d for _, d in knees}) == 1 else None
    if knee:
        said.append(f"the knees ({', '.join(n for n, _ in knees)}) flex so that the feet go {_opposite(knee)}")
    elif knees:
        warnings.append(
            "the knees disagree on which way the robot faces: "
            + ", ".join(f"'{n}' flexes so that its foot goes {_opposite(d)}" for n, d in knees)
            + " within its <limit> range; one knee's range is likely mirrored: check the knees' lower and upper limits"
        )
    if sole:
        said.append(f"the soles are longer along {sole[1]}, their centres {sole[0]}{sole[1]} of the ankles")
    evidence = {d for d in (knee, sole) if d}
    if given is not None:
        forward, how = given, "given with --forward"
        if evidence - {given}:
            warnings.append(f"--forward {given}, but {'; '.join(said)}: check --forward")
    elif len(evidence) == 2:  # the knees decide: a sole's centre may lie behind its ankle (THORMANG3's, 57 mm)
        forward, how = (
            knee,
            f"from the knees' bending ({said[0]}; the soles' centres lie {sole} of the ankles, which the knees overrule)",
        )  # type: ignore[assignment]
    elif evidence:
        forward = evidence.pop()
        which = " and ".join(w for w, d in (("the knees' bending", knee), ("the feet", sole)) if d)
        how = f"from {which} ({'; '.join(said)})"
    else:
        forward, how = "+x", "assumed (lccfw's convention): neither the knees nor the feet tell"
        warnings.append(
            "which way the robot faces was not found (no one-sided knee range, no sole longer than wide with its "
            "centre off the ankle): assumed +x; give --forward if it faces another way"
        )
    left = {"+x": "+y", "-x": "-y", "+y": "-x", "-y": "+x"}[forward]
    guesses.append(f"forward = {forward}, left = {left} in the URDF's base frame: {how}")
    return forward


def _opposite(direction: str) -> str:
    return ("-" if direction[0] == "+" else "+") + direction[1]


def _origin(element: ET.Element) -> ET.Element:
    origin = element.find("origin")
    if origin is None:
        origin = ET.Element("origin")
        element.insert(0, origin)
    return origin


def _set_origin(element: ET.Element, t: np.ndarray) -> None:
    """``element``'s ``<origin>`` set to the transform ``t`` (rpy: fixed-axis roll, pitch, yaw)."""
    r = t[:3, :3]
    pitch = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    if abs(r[2, 0]) < 1 - 1e-12:
        roll, yaw = float(np.arctan2(r[2, 1], r[2, 2])), float(np.arctan2(r[1, 0], r[0, 0]))
    else:  # gimbal lock: the roll folds into the yaw
        roll, yaw = 0.0, float(np.arctan2(-r[0, 1], r[1, 1]))
    origin = _origin(element)

    def text(values: list[float]) -> str:
        return " ".join(f"{0.0 if abs(v) < 1e-12 else v:.12g}" for v in values)

    origin.set("xyz", text(list(t[:3, 3])))
    origin.set("rpy", text([roll, pitch, yaw]))


def _reexpress(tree: _Tree, link: str, c: np.ndarray) -> None:
    """Rewrite ``link``'s frame F as F C (``c`` a 3x3 rotation) without moving anything: its parent
    joint's origin T becomes T C and its axis C^T a; the origins T of its inertial, visual and
    collision elements and of its child joints become C^T T."""
    c4 = np.eye(4)
    c4[:3, :3] = c
    joint = tree.parent_joint.get(link)
    if joint is not None:
        _set_origin(joint, _transform(joint.find("origin")) @ c4)
        axis = joint.find("axis")
        if axis is not None or joint.get("type") in ("revolute", "continuous", "prismatic"):
            a = _floats(axis.get("xyz") if axis is not None else None, 3, "1 0 0")
            if axis is None:
                axis = ET.SubElement(joint, "axis")
            axis.set("xyz", " ".join(f"{0.0 if abs(v) < 1e-12 else v:.12g}" for v in c.T @ a))
    element = tree.links[link]
    for part in [*element.findall("inertial"), *element.findall("visual"), *element.findall("collision")]:
        _set_origin(part, c4.T @ _transform(part.find("origin")))
    for child in tree.children[link]:
        _set_origin(child, c4.T @ _transform(child.find("origin")))


def _mirror_knees(
    tree: _Tree, frames: dict[str, np.ndarray], feet: list[str], facing: str, warnings: list[str]
) -> None:
    """A knee whose ``<limit>`` range lets it flex only so that its foot goes forward (the other
    knee, the feet or ``--forward`` saying which way the robot faces) cannot fold: its range is the
    mirror of the real one (a vendor's sign convention for a mirrored motor, Poppy's left knee).
    The range is mirrored in the URDF copy, with a warning naming both ranges."""
    for name, direction in _knees(tree, frames, feet):
        if direction != _opposite(facing):
            continue
        joint = next(j for j in tree.joints if j.get("name") == name)
        limit = joint.find("limit")
        assert limit is not None  # _knees keeps joints with a <limit> only
        lo, hi = _floats(f"{limit.get('lower', '0')} {limit.get('upper', '0')}", 2, "0 0")
        limit.set("lower", f"{-hi:.12g}")
        limit.set("upper", f"{-lo:.12g}")
        warnings.append(
            f"the knee '{name}' flexes so that its foot goes {facing}, forward, "
            f"within its <limit> range [{lo:g}, {hi:g}], so it could not fold: the import mirrored its range to "
            f"[{-hi:g}, {-lo:g}] in the URDF copy (a mirrored motor's sign convention); check it against the other knee"
        )


def _orient(
    tree: _Tree, folder: Path, forward: str | None, guesses: list[str], warnings: list[str]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], list[str]]:
    """The feet found, the robot turned to face +x and each tilted foot frame levelled, in the URDF
    (``tree``'s elements are rewritten): every link frame at the zero pose, every link's collision
    points in its frame, and the feet, the robot's left first."""
    frames = tree.world()
    points = {n: _collision_points(tree.source, tree.links[n], folder) for n in tree.links}
    feet = _feet(tree, frames, points, warnings)
    facing = _infer_forward(tree, frames, points, feet, forward, guesses, warnings)
    _mirror_knees(tree, frames, feet, facing, warnings)
    if facing != "+x":
        _reexpress(tree, tree.root, FORWARD_CHOICES[facing].T)
        points[tree.root] = _collision_points(tree.source, tree.links[tree.root], folder)
        guesses.append(
            f"the base link '{tree.root}' faces {facing}: the import turned its frame in the URDF copy (the origins of its "
            "inertial, visual, collision and child joints), so that the robot faces +x and its left is +y at the standing "
            "pose, as lccfw assumes; every other link and joint is as the vendor wrote it"
        )
        frames = tree.world()
    for foot in feet:
        if frames[foot][2, 2] < 1 - 1e-6:
            turn = frames[foot][:3, :3]
            _reexpress(tree, foot, turn.T)
            points[foot] = points[foot] @ turn.T
            guesses.append(
                f"the {foot} frame is tilted at the zero pose (its z axis is {np.round(turn[:, 2], 3).tolist()} "
                f"and its x axis {np.round(turn[:, 0], 3).tolist()}): the import re-expressed it level (x forward, y left, "
                "z up at the standing pose) in the URDF copy, so that the sole rectangle lies flat; the foot's geometry, "
                "inertia and joints stay where they were"
            )
    frames = tree.world()
    feet.sort(key=lambda n: -frames[n][1, 3])  # the robot's left (+y) first
    guesses.append(
        f"feet = {json.dumps(feet)}, the robot's left first: the links whose collision geometry reaches within "
        f"{FOOT_TOLERANCE * 1000:g} mm of the lowest point at the zero pose, one per leg (floor contact of any other link is a fall)"
    )
    return frames, points, feet
