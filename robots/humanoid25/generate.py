#!/usr/bin/env python3
"""Generate ``humanoid25.urdf`` from the parameter table below.

The URDF is the single robot description read by PyBullet, MuJoCo and
Pinocchio, so it uses primitive shapes only (box, cylinder, sphere): no
meshes, no ``package://`` paths, no xacro.  Every link's inertia tensor is
computed here from its primitive shape (solid, uniform density) with the
inertial frame at the shape's centre.

Usage::

    python generate.py          # (re)write humanoid25.urdf next to this script
    python generate.py --check  # exit 1 if humanoid25.urdf is not up to date

Standard library only.  The output is deterministic (fixed float formatting,
no timestamps), so ``--check`` can be run in CI.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# ---------------------------------------------------------------------------
# Parameter table
# ---------------------------------------------------------------------------
# Frame convention: x forward, y left, z up.  At q = 0 the robot stands
# upright, legs straight, feet flat, arms hanging down.
#
# Shapes: ("box", (sx, sy, sz)) full edge lengths; ("cylinder", (radius,
# length)) along the local z axis; ("sphere", (radius,)).
# ``center`` is the shape centre in the link frame (also the inertial origin).
# ``collision``: True = same shape used as collision geometry;
#                False = visual only (see README for why).
# ``collision_override``: optional (shape, size, center) used for the
#                collision geometry instead of the visual shape.

ROBOT_NAME = "humanoid25"

EFFORT = 10.0  # N m, every joint (paper: torques limited to [-10, 10] N m)
VELOCITY = 6.0  # rad/s, every joint
DAMPING = 0.01  # N m s/rad viscous joint damping
FRICTION = 0.0  # N m joint Coulomb friction

MATERIALS = {
    # name: rgba
    "body_grey": (0.75, 0.75, 0.78, 1.0),
    "dark_grey": (0.25, 0.25, 0.28, 1.0),
    "blue": (0.15, 0.35, 0.75, 1.0),
    "joint_black": (0.08, 0.08, 0.08, 1.0),
    "sole_red": (0.7, 0.15, 0.15, 1.0),
}

# Base link (root).  Its inertial origin is the link origin with identity
# rotation because PyBullet reports the base pose at the base inertial frame.
#
# The pelvis *collision* box is 2 cm shorter than the visual/inertial box
# (its bottom is at z = -0.01 instead of -0.03; the top stays at +0.03).
# With the full box the thigh box (half depth 0.025 m, pivot only 0.02 m below
# the pelvis bottom) penetrates the pelvis by ~5 mm once hip pitch exceeds
# ~0.9 rad, e.g. in the one-leg task (hip pitch 1.5).  MuJoCo only filters
# parent/child contacts, and pelvis/thigh are separated by two intermediate
# links.  With the bottom at -0.01 the whole hip-pitch range [-1.0, 1.8] is
# collision free.
PELVIS = {
    "name": "pelvis",
    "shape": ("box", (0.08, 0.12, 0.06)),
    "center": (0.0, 0.0, 0.0),
    "mass": 1.2,
    "material": "dark_grey",
    "collision": True,
    "collision_override": ("box", (0.08, 0.12, 0.04), (0.0, 0.0, 0.01)),
}

# Links of the upper body that are not duplicated per side.
UPPER_BODY_LINKS = [
    {
        "name": "torso",
        "shape": ("box", (0.08, 0.14, 0.13)),
        "center": (0.0, 0.0, 0.065),
        "mass": 2.0,
        "material": "body_grey",
        "collision": True,
    },
    {
        "name": "neck",
        "shape": ("cylinder", (0.015, 0.03)),
        "center": (0.0, 0.0, 0.015),
        "mass": 0.05,
        "material": "joint_black",
        "collision": False,
    },
    {
        "name": "head",
        "shape": ("sphere", (0.035,)),
        "center": (0.0, 0.0, 0.04),
        "mass": 0.3,
        "material": "body_grey",
        "collision": True,
    },
]

# Per-side links; names are prefixed with "left_" / "right_".
#
# UPPER_ARM_NOTE: with the full 0.08 m upper-arm cylinder, its bottom face
# touches the top face of the forearm cylinder at q = 0 (both end at the elbow
# axis) and any elbow flexion makes them interpenetrate; they are not
# parent/child (the elbow link sits between them), so MuJoCo would collide
# them.  The upper-arm collision cylinder therefore stops 0.02 m above the
# elbow axis (> forearm radius 0.016 m), which leaves the elbow free to flex.
ARM_LINKS = [
    {
        "name": "shoulder",
        "shape": ("sphere", (0.018,)),
        "center": (0.0, 0.0, 0.0),
        "mass": 0.05,
        "material": "joint_black",
        "collision": False,
    },
    # collision cylinder 2 cm shorter at the elbow end (see UPPER_ARM_NOTE)
    {
        "name": "upper_arm",
        "shape": ("cylinder", (0.018, 0.08)),
        "center": (0.0, 0.0, -0.04),
        "mass": 0.2,
        "material": "blue",
        "collision": True,
        "collision_override": ("cylinder", (0.018, 0.06), (0.0, 0.0, -0.03)),
    },
    {
        "name": "elbow",
        "shape": ("sphere", (0.016,)),
        "center": (0.0, 0.0, 0.0),
        "mass": 0.05,
        "material": "joint_black",
        "collision": False,
    },
    {
        "name": "forearm",
        "shape": ("cylinder", (0.016, 0.07)),
        "center": (0.0, 0.0, -0.035),
        "mass": 0.15,
        "material": "blue",
        "collision": True,
    },
    {
        "name": "hand",
        "shape": ("box", (0.04, 0.02, 0.04)),
        "center": (0.0, 0.0, -0.02),
        "mass": 0.08,
        "material": "body_grey",
        "collision": True,
    },
]

LEG_LINKS = [
    {
        "name": "hip_yaw_link",
        "shape": ("cylinder", (0.02, 0.02)),
        "center": (0.0, 0.0, -0.01),
        "mass": 0.05,
        "material": "joint_black",
        "collision": False,
    },
    {
        "name": "hip_roll_link",
        "shape": ("sphere", (0.02,)),
        "center": (0.0, 0.0, 0.0),
        "mass": 0.08,
        "material": "joint_black",
        "collision": False,
    },
    {
        "name": "thigh",
        "shape": ("box", (0.05, 0.05, 0.09)),
        "center": (0.0, 0.0, -0.045),
        "mass": 0.45,
        "material": "blue",
        "collision": True,
    },
    {
        "name": "shank",
        "shape": ("box", (0.045, 0.045, 0.09)),
        "center": (0.0, 0.0, -0.045),
        "mass": 0.35,
        "material": "blue",
        "collision": True,
    },
    {
        "name": "ankle_link",
        "shape": ("sphere", (0.015,)),
        "center": (0.0, 0.0, 0.0),
        "mass": 0.05,
        "material": "joint_black",
        "collision": False,
    },
    # sole plane at z = -0.035 in the foot frame
    {
        "name": "foot",
        "shape": ("box", (0.12, 0.07, 0.02)),
        "center": (0.015, 0.0, -0.025),
        "mass": 0.2,
        "material": "sole_red",
        "collision": True,
    },
]

# Joints: (name, parent, child, origin xyz, axis, lower, upper).
# For per-side joints "{s}" is replaced by left/right and "Y" in the origin
# by +1 (left) / -1 (right) times the given magnitude.
UPPER_BODY_JOINTS = [
    ("back_roll", "pelvis", "torso", (0.0, 0.0, 0.03), (1, 0, 0), -0.8, 0.8),
    ("neck_yaw", "torso", "neck", (0.0, 0.0, 0.13), (0, 0, 1), -1.5, 1.5),
    ("neck_pitch", "neck", "head", (0.0, 0.0, 0.03), (0, 1, 0), -0.8, 0.8),
]

SHOULDER_Y = 0.095
HIP_Y = 0.045

ARM_JOINTS = [
    ("{s}_shoulder_pitch", "torso", "{s}_shoulder", (0.0, "Y", 0.11), (0, -1, 0), -3.0, 3.0),
    ("{s}_shoulder_roll", "{s}_shoulder", "{s}_upper_arm", (0.0, 0.0, 0.0), (1, 0, 0), -1.6, 1.6),
    ("{s}_upper_arm_yaw", "{s}_upper_arm", "{s}_elbow", (0.0, 0.0, -0.08), (0, 0, 1), -1.6, 1.6),
    ("{s}_elbow_pitch", "{s}_elbow", "{s}_forearm", (0.0, 0.0, 0.0), (0, -1, 0), 0.0, 2.3),
    ("{s}_wrist_yaw", "{s}_forearm", "{s}_hand", (0.0, 0.0, -0.07), (0, 0, 1), -1.6, 1.6),
]

LEG_JOINTS = [
    ("{s}_hip_yaw", "pelvis", "{s}_hip_yaw_link", (0.0, "Y", -0.03), (0, 0, 1), -1.0, 1.0),
    ("{s}_hip_roll", "{s}_hip_yaw_link", "{s}_hip_roll_link", (0.0, 0.0, -0.02), (1, 0, 0), -0.8, 0.8),
    ("{s}_hip_pitch", "{s}_hip_roll_link", "{s}_thigh", (0.0, 0.0, 0.0), (0, -1, 0), -1.0, 1.8),
    ("{s}_knee_pitch", "{s}_thigh", "{s}_shank", (0.0, 0.0, -0.09), (0, 1, 0), -0.05, 2.4),
    ("{s}_ankle_pitch", "{s}_shank", "{s}_ankle_link", (0.0, 0.0, -0.09), (0, -1, 0), -1.2, 1.2),
    ("{s}_ankle_roll", "{s}_ankle_link", "{s}_foot", (0.0, 0.0, 0.0), (1, 0, 0), -0.6, 0.6),
]

SIDES = (("left", 1.0), ("right", -1.0))

# ---------------------------------------------------------------------------
# Inertia of solid primitives (about the centre, principal axes = link axes)
# ---------------------------------------------------------------------------


def box_inertia(m: float, size: tuple[float, float, float]) -> tuple[float, float, float]:
    a, b, c = size
    return (m / 12.0 * (b * b + c * c), m / 12.0 * (a * a + c * c), m / 12.0 * (a * a + b * b))


def cylinder_inertia(m: float, r: float, h: float) -> tuple[float, float, float]:
    # axis along z
    ixx = m / 12.0 * (3.0 * r * r + h * h)
    return (ixx, ixx, 0.5 * m * r * r)


def sphere_inertia(m: float, r: float) -> tuple[float, float, float]:
    i = 0.4 * m * r * r
    return (i, i, i)


def shape_inertia(m: float, shape: tuple) -> tuple[float, float, float]:
    kind, size = shape
    if kind == "box":
        return box_inertia(m, size)
    if kind == "cylinder":
        return cylinder_inertia(m, size[0], size[1])
    if kind == "sphere":
        return sphere_inertia(m, size[0])
    raise ValueError(f"unknown shape {kind!r}")


# ---------------------------------------------------------------------------
# Formatting
# ---------------------------------------------------------------------------


def f(x: float) -> str:
    """Stable, readable float: 8 significant digits, no '-0', no exponent
    for ordinary lengths (inertias may use exponent notation)."""
    x = float(x)
    if x == 0.0:
        return "0"
    s = f"{x:.8g}"
    if "e" not in s and "." in s:
        s = s.rstrip("0").rstrip(".")
    return s


def vec(v) -> str:
    return " ".join(f(x) for x in v)


def geometry_xml(shape: tuple) -> str:
    kind, size = shape
    if kind == "box":
        return f'<box size="{vec(size)}"/>'
    if kind == "cylinder":
        return f'<cylinder radius="{f(size[0])}" length="{f(size[1])}"/>'
    if kind == "sphere":
        return f'<sphere radius="{f(size[0])}"/>'
    raise ValueError(f"unknown shape {kind!r}")


def link_xml(link: dict) -> list[str]:
    name = link["name"]
    shape = link["shape"]
    center = link["center"]
    m = link["mass"]
    ixx, iyy, izz = shape_inertia(m, shape)
    out = [f'  <link name="{name}">']
    out.append("    <inertial>")
    out.append(f'      <origin xyz="{vec(center)}" rpy="0 0 0"/>')
    out.append(f'      <mass value="{f(m)}"/>')
    out.append(f'      <inertia ixx="{f(ixx)}" ixy="0" ixz="0" iyy="{f(iyy)}" iyz="0" izz="{f(izz)}"/>')
    out.append("    </inertial>")
    out.append("    <visual>")
    out.append(f'      <origin xyz="{vec(center)}" rpy="0 0 0"/>')
    out.append(f"      <geometry>{geometry_xml(shape)}</geometry>")
    out.append(f'      <material name="{link["material"]}"/>')
    out.append("    </visual>")
    if link["collision"]:
        cshape, ccenter = shape, center
        if "collision_override" in link:
            ckind, csize, ccenter = link["collision_override"]
            cshape = (ckind, csize)
        out.append("    <collision>")
        out.append(f'      <origin xyz="{vec(ccenter)}" rpy="0 0 0"/>')
        out.append(f"      <geometry>{geometry_xml(cshape)}</geometry>")
        out.append("    </collision>")
    out.append("  </link>")
    return out


def joint_xml(name, parent, child, xyz, axis, lower, upper) -> list[str]:
    return [
        f'  <joint name="{name}" type="revolute">',
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        f'    <origin xyz="{vec(xyz)}" rpy="0 0 0"/>',
        f'    <axis xyz="{" ".join(str(int(a)) for a in axis)}"/>',
        f'    <limit lower="{f(lower)}" upper="{f(upper)}" effort="{f(EFFORT)}" velocity="{f(VELOCITY)}"/>',
        f'    <dynamics damping="{f(DAMPING)}" friction="{f(FRICTION)}"/>',
        "  </joint>",
    ]


# ---------------------------------------------------------------------------
# Assembly
# ---------------------------------------------------------------------------


def _side_joint(spec, side: str, sign: float):
    name, parent, child, xyz, axis, lo, hi = spec
    mag = SHOULDER_Y if "shoulder_pitch" in name else HIP_Y
    xyz = tuple(sign * mag if c == "Y" else c for c in xyz)
    return (name.format(s=side), parent.format(s=side), child.format(s=side), xyz, axis, lo, hi)


def _side_link(spec, side: str) -> dict:
    link = dict(spec)
    link["name"] = f"{side}_{spec['name']}"
    return link


def build_links() -> list[dict]:
    links = [PELVIS] + list(UPPER_BODY_LINKS)
    for side, _ in SIDES:
        links += [_side_link(l, side) for l in ARM_LINKS]
    for side, _ in SIDES:
        links += [_side_link(l, side) for l in LEG_LINKS]
    return links


def build_joints() -> list[tuple]:
    joints = list(UPPER_BODY_JOINTS)
    for side, sign in SIDES:
        joints += [_side_joint(j, side, sign) for j in ARM_JOINTS]
    for side, sign in SIDES:
        joints += [_side_joint(j, side, sign) for j in LEG_JOINTS]
    return joints


def generate() -> str:
    links = build_links()
    joints = build_joints()
    assert len(joints) == 25, len(joints)
    total_mass = sum(l["mass"] for l in links)
    lines = [
        '<?xml version="1.0"?>',
        "<!-- GENERATED by robots/humanoid25/generate.py - do not edit by hand.",
        "     Regenerate with: python robots/humanoid25/generate.py",
        f"     25 revolute joints, {len(links)} links, total mass {f(round(total_mass, 6))} kg. -->",
        f'<robot name="{ROBOT_NAME}">',
    ]
    for mname, rgba in MATERIALS.items():
        lines.append(f'  <material name="{mname}"><color rgba="{vec(rgba)}"/></material>')
    lines.append("")
    for link in links:
        lines += link_xml(link)
    lines.append("")
    for j in joints:
        lines += joint_xml(*j)
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if the URDF on disk differs from what would be written"
    )
    parser.add_argument("--output", type=Path, default=Path(__file__).resolve().parent / f"{ROBOT_NAME}.urdf")
    args = parser.parse_args(argv)
    text = generate()
    if args.check:
        try:
            current = args.output.read_text(encoding="utf-8")
        except FileNotFoundError:
            print(f"{args.output} does not exist; run generate.py", file=sys.stderr)
            return 1
        if current != text:
            print(f"{args.output} is out of date; run generate.py", file=sys.stderr)
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
