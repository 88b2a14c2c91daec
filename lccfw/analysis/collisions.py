"""Collisions as the engines see them: the pairs of links each engine would collide in a pose.

Pinocchio's check (:func:`lccfw.sim.kinematics.pose_problems`, part of
:func:`lccfw.analysis.parity.model_problems`) measures the distances between the URDF's collision
shapes as they are. MuJoCo and PyBullet collide a mesh as its convex hull, which holds the mesh and
may reach far beyond it (a concave part, a link drawn as an open shell), and each applies its own
filters (parent and child, links of one rigid body: :meth:`RobotDescription.adjacent_pairs`,
robot.toml's exclusions). :func:`engine_contacts` therefore asks each engine itself
(:meth:`lccfw.sim.robot.Robot.self_contacts`) which of its pairs overlap, in the poses of
:func:`task_poses`: the standing pose and the task motion from it to the set points. A pair in
contact at the standing pose is pushed apart by the engine from the first step; one along the task
motion stops the joints that bring it there. :func:`exclusion_lines` words the robot.toml lines
that exclude them (an excluded pair passes through each other in every engine).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from lccfw.core.description import RobotDescription
from lccfw.core.plugins import get_registry

__all__ = [
    "TASK_MOTION_SAMPLES",
    "STANDING_POSE",
    "EngineContact",
    "task_poses",
    "engine_contacts",
    "mesh_contacts",
    "exclusion_lines",
]

#: samples of the task motion checked for collisions, from the standing pose to the set points
TASK_MOTION_SAMPLES = 10
#: the label of the standing pose in :func:`task_poses`
STANDING_POSE = "standing pose"
#: the "engine" of :func:`mesh_contacts`' pairs (Pinocchio on the URDF's shapes, meshes not made convex)
PINOCCHIO = "pinocchio"


def task_poses(
    description: RobotDescription,
    task_joints: Sequence[str],
    setpoints: Sequence[float],
    samples: int = TASK_MOTION_SAMPLES,
) -> dict[str, np.ndarray]:
    """Pose label -> every joint angle [rad] (the description's order): the standing pose, and
    (when the robot has every task joint) the task motion, the task joints moved from standing to
    their ``setpoints`` in ``samples`` equal steps, ``"task motion, k/N of the way to the set points"``."""
    q0 = description.standing_q()
    poses = {STANDING_POSE: q0}
    names = description.joint_names
    if task_joints and all(j in names for j in task_joints):
        idx = [names.index(j) for j in task_joints]
        for k in range(1, samples + 1):
            q = q0.copy()
            q[idx] += k / samples * (np.asarray(setpoints, dtype=float) - q0[idx])
            poses[f"task motion, {k}/{samples} of the way to the set points"] = q
    return poses


@dataclass(frozen=True)
class EngineContact:
    """Two links whose collision shapes ``engine`` collides overlap: by ``depth_m`` [m] (the
    largest over the poses checked), first at ``pose`` (a label of :func:`task_poses`);
    ``link_a < link_b``, the URDF's names."""

    engine: str
    link_a: str
    link_b: str
    depth_m: float
    pose: str

    @property
    def links(self) -> tuple[str, str]:
        return self.link_a, self.link_b

    def problem(self) -> str:
        """One line for ``lccfw robots check``, naming the engine, the pair, the depth and the pose."""
        why = (
            "the engine pushes them apart from the first step"
            if self.pose == STANDING_POSE
            else "locks a joint on the way to the set points"
        )
        return (
            f"{self.engine}: links {self.link_a} and {self.link_b} overlap by up to {self.depth_m * 1000:.1f} mm, "
            f"first at the {self.pose} ({why})"
        )

    def to_json(self) -> dict:
        return {"engine": self.engine, "links": list(self.links), "depth_m": self.depth_m, "pose": self.pose}


def engine_contacts(
    description: RobotDescription, backends: Sequence[str], poses: Mapping[str, np.ndarray]
) -> tuple[list[EngineContact], list[str]]:
    """Every pair of links in contact in each engine of ``backends`` (registered backend names)
    in any of ``poses`` (label -> joint angles, as :func:`task_poses` gives them), with the base at
    the standing position, level: one :class:`EngineContact` per engine and pair, by engine, then
    pair. And one note per engine that cannot tell (its backend has no ``self_contacts``)."""
    registry = get_registry()
    base, quat = description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0])
    contacts: list[EngineContact] = []
    notes: list[str] = []
    for name in backends:
        cls = registry.load("backend", name)
        found: dict[tuple[str, str], tuple[float, str]] = {}
        with cls(description, physics_dt=0.004, control_dt=0.032) as robot:
            try:
                for pose, q in poses.items():
                    for a, b, depth in robot.self_contacts(base.copy(), quat.copy(), np.asarray(q, dtype=float)):
                        deepest, first = found.get((a, b), (0.0, pose))
                        found[(a, b)] = (max(deepest, float(depth)), first)
            except NotImplementedError:
                notes.append(f"contacts not checked on {name}: its backend does not report them (Robot.self_contacts)")
                continue
        contacts += [EngineContact(name, a, b, depth, pose) for (a, b), (depth, pose) in sorted(found.items())]
    return contacts, notes


#: a line of Pinocchio's collision check (:func:`lccfw.sim.kinematics.pose_problems`)
_PINOCCHIO_LINE = re.compile(
    r"links (?P<a>\S+) and (?P<b>\S+) are in contact \(distance (?P<mm>[-+0-9.]+) mm, Pinocchio on the URDF's shapes\) "
    r"at the (?P<pose>.+)$"
)


def mesh_contacts(problems: Iterable[str]) -> list[EngineContact]:
    """The pairs of Pinocchio's collision check among ``problems`` (the lines of
    :func:`lccfw.analysis.parity.model_problems`: the URDF's shapes closer than 0.5 mm, meshes as
    they are), as :class:`EngineContact` of engine ``"pinocchio"``: the depth is the overlap (0
    for shapes that only touch, and for meshes that intersect: Pinocchio measures no depth there).
    Read from the lines, so that the check, which costs seconds with vendor meshes, runs once."""
    out = []
    for line in problems:
        found = _PINOCCHIO_LINE.match(line)
        if found:
            a, b = sorted((found["a"], found["b"]))
            out.append(EngineContact(PINOCCHIO, a, b, max(0.0, -float(found["mm"]) / 1000), found["pose"]))
    return out


def exclusion_lines(contacts: Iterable[EngineContact]) -> list[str]:
    """robot.toml lines of ``[contact] exclude = [...]``, one per pair of links (over every
    engine), each saying who found it, how deep and where, e.g.
    ``  ["l_hip", "torso"],  # mujoco 12.3 mm, pybullet 8.1 mm at the standing pose``."""
    by_pair: dict[tuple[str, str], list[EngineContact]] = {}
    for c in contacts:
        by_pair.setdefault(c.links, []).append(c)
    lines = []
    for (a, b), found in sorted(by_pair.items()):
        found.sort(key=lambda c: (c.engine == PINOCCHIO, c.engine))
        depths = [_depth(c) for c in found]
        if len({c.pose for c in found}) == 1:
            why = f"{', '.join(depths)} at the {found[0].pose}"
        else:
            why = "; ".join(f"{d} at the {c.pose}" for d, c in zip(depths, found))
        lines.append(f"  [{json.dumps(a)}, {json.dumps(b)}],  # {why}")
    return lines


def _depth(contact: EngineContact) -> str:
    """``mujoco 12.3 mm``; Pinocchio's pairs are named as such (its distance between two meshes
    that intersect is 0: it tells no depth)."""
    if contact.engine != PINOCCHIO:
        return f"{contact.engine} {contact.depth_m * 1000:.1f} mm"
    return f"{PINOCCHIO} (URDF shapes) " + (f"{contact.depth_m * 1000:.1f} mm" if contact.depth_m > 0 else "in contact")
