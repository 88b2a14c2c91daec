"""Pinocchio's model of a robot: its centre of mass and the corners of its soles, from the
simulator's base pose and joint angles, the same way on every backend (what falls are judged on,
:mod:`lccfw.sim.falls`). Pinocchio is imported here, in the fall check and in the robustness
evaluator (which scales the model's masses), nowhere else.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from math import sqrt

import numpy as np
import pinocchio as pin

from lccfw.core.description import RobotDescription
from lccfw.core.exceptions import InvalidConfig
from lccfw.sim.robot import ModelInfo
from lccfw.sim.support import convex_hull, signed_distance_to_polygon

__all__ = ["pinocchio_model_info", "CenterOfMassModel", "pose_problems", "mesh_contacts"]


class CenterOfMassModel:
    """Pinocchio model of a robot description with a free-flyer base.

    ``joint_names`` is the order in which the simulator reports joint angles; it is mapped by
    name to Pinocchio's own (depth-first) joint order. Quaternions come in as (x, y, z, w), which
    is also Pinocchio's order for the free-flyer configuration ``[x, y, z, qx, qy, qz, qw, ...]``.
    """

    def __init__(self, description: RobotDescription, joint_names: Sequence[str] | None = None) -> None:
        self.description = description
        try:
            self.model = pin.buildModelFromUrdf(str(description.urdf), pin.JointModelFreeFlyer())
        except ValueError as exc:  # urdfdom prints its reason on stderr
            raise InvalidConfig(
                f"Pinocchio cannot read {description.urdf}: {exc}".rstrip(".") + " (urdfdom's reason is printed above)"
            ) from None
        self.data = self.model.createData()
        names = list(joint_names if joint_names is not None else description.joint_names)
        idx = []
        for n in names:
            if not self.model.existJointName(n):
                raise InvalidConfig(f"joint '{n}' is not in Pinocchio's model of {description.urdf.name}")
            idx.append(self.model.joints[self.model.getJointId(n)].idx_q)
        self._q_idx = np.array(idx, dtype=int)
        self._q = pin.neutral(self.model)
        self._neutral = self._q.copy()
        self._feet = {f: self.model.getFrameId(f) for f in description.feet}
        self._sole_corners = {
            foot: np.array([c + [sx * hx, sy * hy, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
            for foot, (c, (hx, hy)) in description.soles.items()
        }
        self.total_mass = float(pin.computeTotalMass(self.model))
        self._inertials: dict[str, tuple[float, np.ndarray]] | None = None

    def configuration(
        self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray, norm: float | None = None
    ) -> np.ndarray:
        """Pinocchio's configuration of a state (a buffer reused by the next call). ``norm``: the
        quaternion's norm exactly as computed here, where the caller has it (a compiled loop's)."""
        cfg = self._q
        cfg[:3] = base_position
        quat = np.asarray(base_quat_xyzw, dtype=float)
        # np.linalg.norm(quat) without its overhead (same arithmetic)
        cfg[3:7] = quat / (sqrt(quat.dot(quat)) if norm is None else norm)
        cfg[self._q_idx] = q
        return cfg

    def configurations(
        self, base_positions: np.ndarray, base_quats_xyzw: np.ndarray, qs: np.ndarray, norms: np.ndarray | None = None
    ) -> np.ndarray:
        """:meth:`configuration` of k states at once, as the rows of a (k, nq) array (each row
        bit for bit what :meth:`configuration` gives for that state). ``norms``: the quaternions'
        norms exactly as :meth:`configuration` computes them, where the caller has them."""
        cfg = np.tile(self._neutral, (len(qs), 1))
        cfg[:, :3] = base_positions
        if norms is None:
            # each quaternion's norm as configuration() computes it: a dot product per row, of a
            # contiguous row (a strided one, as numpy's a[:, index] can give, takes another BLAS
            # path whose sum can differ in the last bit)
            quats = np.ascontiguousarray(base_quats_xyzw, dtype=float)
            norms = np.array([sqrt(quat.dot(quat)) for quat in quats])
        cfg[:, 3:7] = base_quats_xyzw / np.asarray(norms, dtype=float).reshape(-1, 1)
        cfg[:, self._q_idx] = qs
        return cfg

    def com(
        self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray, norm: float | None = None
    ) -> np.ndarray:
        """World CoM [m]; also updates the kinematics used by :meth:`support_polygon`. ``norm``:
        see :meth:`configuration`."""
        return self.com_at(self.configuration(base_position, base_quat_xyzw, q, norm))

    def com_at(self, cfg: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """World CoM [m] of a Pinocchio configuration built as :meth:`configuration` builds it
        (:meth:`com` of that state), in ``out`` (3,) where given."""
        com = pin.centerOfMass(self.model, self.data, cfg)
        if out is None:
            return com.copy()
        out[:] = com
        return out

    def sole_corners(self, foot: str) -> np.ndarray:
        """World positions (4, 3) of a foot's sole corners, from the last :meth:`com` call."""
        oMf = pin.updateFramePlacement(self.model, self.data, self._feet[foot])
        return self._sole_corners[foot] @ oMf.rotation.T + oMf.translation

    def static_margin(self, q: np.ndarray, foot: str) -> float:
        """The posture ``q`` (joint angles [rad] in this model's joint order) standing still on
        ``foot`` alone, its sole flat on the floor: the signed distance [m] of the CoM's
        projection to the sole's edge (> 0 inside). Negative: no controller holds that posture
        still on that foot."""
        base = np.zeros(3)
        com = self.com(base, np.array([0.0, 0.0, 0.0, 1.0]), q)  # the kinematics of this posture
        frame = pin.updateFramePlacement(self.model, self.data, self._feet[foot])
        local = frame.rotation.T @ (com - frame.translation)  # the CoM in the foot's frame: gravity along -z
        return signed_distance_to_polygon(local[:2], convex_hull(self._sole_corners[foot][:, :2]))

    def link_positions(self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray) -> np.ndarray:
        """World positions (k, 3) [m] of every link frame origin and of every sole corner (for
        camera framing and motion measures; no simulator needed)."""
        cfg = self.configuration(base_position, base_quat_xyzw, q)
        pin.framesForwardKinematics(self.model, self.data, cfg)
        links = [self.data.oMf[i].translation for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY]
        corners = [self.sole_corners(foot) for foot in self._feet]
        return np.vstack([np.array(links), *corners])

    def support_polygon(self, feet_in_contact: Iterable[str]) -> np.ndarray:
        """Convex hull (k, 2) of the sole corners of the feet in contact (from the last :meth:`com`)."""
        pts = [self.sole_corners(f)[:, :2] for f in feet_in_contact]
        if not pts:
            return np.zeros((0, 2))
        return convex_hull(np.vstack(pts))

    def link_coms(
        self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray
    ) -> dict[str, tuple[float, np.ndarray]]:
        """Mass [kg] and world CoM [m] of each body, by URDF link name (for parity checks).

        Each link's own ``<inertial>`` from the URDF, placed by Pinocchio's kinematics of its link
        frame. (Pinocchio merges a link on a fixed joint into its parent joint's inertia, so the
        joint inertias would count such a link twice; a link without ``<inertial>`` has mass 0.)"""
        cfg = self.configuration(base_position, base_quat_xyzw, q)
        pin.framesForwardKinematics(self.model, self.data, cfg)
        inertials = self._link_inertials()
        out = {}
        for i, frame in enumerate(self.model.frames):
            if frame.type == pin.FrameType.BODY:
                mass, lever = inertials.get(frame.name, (0.0, np.zeros(3)))
                out[frame.name] = (mass, np.array(self.data.oMf[i].act(lever)))
        return out

    def _link_inertials(self) -> dict[str, tuple[float, np.ndarray]]:
        """Mass [kg] and CoM in the link frame [m] of every URDF link with an ``<inertial>``."""
        if self._inertials is None:
            root = ET.parse(self.description.urdf).getroot()
            self._inertials = {}
            for link in root.findall("link"):
                mass = link.find("inertial/mass")
                if mass is None:
                    continue
                origin = link.find("inertial/origin")
                xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
                self._inertials[link.get("name", "")] = (
                    float(mass.get("value", "0")),
                    np.array([float(v) for v in xyz.split()]),
                )
        return self._inertials


#: a sole corner further than this from the floor at the standing pose [m] is not on the floor
SOLE_ON_FLOOR_TOL = 0.002
#: collision shapes closer than this [m] are in contact (the engines would push them apart)
CONTACT_DISTANCE = 0.0005


def pose_problems(model: CenterOfMassModel, poses: dict[str, np.ndarray]) -> list[str]:
    """What is wrong in the robot's poses, one line each: the soles of the standing pose not on
    the floor (robot.toml's ``standing.base_position``), and collision shapes of two links that are
    not parent and child (the pairs both engines collide) in contact in any of ``poses`` (name ->
    every joint angle in the description's order, the base at its standing placement): a pair in
    contact at the standing pose is pressed apart by the engines from the first step, and one along
    the task motion locks a joint. The shapes are the URDF's, meshes as they are (not the convex
    hulls the engines collide: :meth:`lccfw.sim.robot.Robot.self_contacts` asks an engine)."""
    d = model.description
    base, quat = d.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0])
    problems = []
    model.com(base, quat, d.standing_q())
    for foot in d.feet:
        z = model.sole_corners(foot)[:, 2]
        if np.max(np.abs(z)) > SOLE_ON_FLOOR_TOL:
            problems.append(
                f"the {foot} sole is at z = {z.min():+.4f} .. {z.max():+.4f} m at the standing pose, not on the floor "
                f"(robot.toml standing.base_position = {list(map(float, base))}; every corner must be within {SOLE_ON_FLOOR_TOL} m of z = 0)"
            )
    contacts = mesh_contacts(model, poses)
    if isinstance(contacts, str):
        return problems + [contacts]
    return problems + [
        f"links {a} and {b} are in contact (distance {distance * 1000:+.1f} mm, Pinocchio on the URDF's shapes) at the {pose}"
        for a, b, distance, pose in contacts
    ]


def mesh_contacts(model: CenterOfMassModel, poses: dict[str, np.ndarray]) -> list[tuple[str, str, float, str]] | str:
    """The pairs of links of :func:`pose_problems`' collision check: ``(link_a, link_b, distance
    [m], pose)`` for each pair of shapes closer than :data:`CONTACT_DISTANCE` (negative: they
    overlap), at the first pose of ``poses`` where they are, in the order found; pairs in
    robot.toml's ``[contact] exclude`` are not checked. A string: why it could not be checked."""
    d = model.description
    base, quat = d.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0])
    if not pin.WITH_COLLISION:
        return "collisions at the standing pose not checked: this Pinocchio has no collision support"
    m = model.model
    try:
        geometry = pin.buildGeomFromUrdf(m, str(d.urdf), pin.GeometryType.COLLISION, package_dirs=[str(d.urdf.parent)])
    except (RuntimeError, ValueError) as exc:
        return f"collisions not checked: Pinocchio could not read the collision shapes of {d.urdf.name} ({exc})"
    objects = list(geometry.geometryObjects)
    for a in range(len(objects)):
        for b in range(a + 1, len(objects)):
            ja, jb = objects[a].parentJoint, objects[b].parentJoint
            if ja != jb and m.parents[ja] != jb and m.parents[jb] != ja:
                geometry.addCollisionPair(pin.CollisionPair(a, b))
    data, geometry_data = m.createData(), pin.GeometryData(geometry)
    link = {i: m.frames[o.parentFrame].name for i, o in enumerate(objects)}
    seen = {pair for a, b in d.contact_exclude for pair in ((a, b), (b, a))}  # robot.toml [contact] exclude
    found = []
    for pose, q in poses.items():
        pin.computeDistances(m, data, geometry, geometry_data, model.configuration(base, quat, q))
        for result, pair in zip(geometry_data.distanceResults, geometry.collisionPairs):
            links = (link[pair.first], link[pair.second])
            if result.min_distance < CONTACT_DISTANCE and links not in seen:
                seen.add(links)
                found.append((*links, float(result.min_distance), pose))
    return found


def _joint_axis(joint: pin.JointModel) -> np.ndarray:
    name = joint.shortname()
    if name.startswith("JointModelRevoluteUnaligned"):
        return np.asarray(joint.extract().axis, dtype=float)
    for letter, axis in zip("XYZ", np.eye(3)):
        if name in (f"JointModelR{letter}", f"JointModelRUB{letter}"):
            return axis
    raise InvalidConfig(f"joint type {name} is not a revolute joint")


def pinocchio_model_info(
    model: CenterOfMassModel, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray
) -> ModelInfo:
    """Pinocchio's view of the robot (limits, world axes, link masses and CoMs) in one state."""
    m = model.model
    links = model.link_coms(base_position, base_quat_xyzw, q)  # also runs forward kinematics
    names = model.description.joint_names
    ids = [m.getJointId(n) for n in names]
    return ModelInfo(
        joint_names=tuple(names),
        joint_lower=np.array([m.lowerPositionLimit[m.joints[i].idx_q] for i in ids]),
        joint_upper=np.array([m.upperPositionLimit[m.joints[i].idx_q] for i in ids]),
        joint_effort=np.array([m.effortLimit[m.joints[i].idx_v] for i in ids]),
        joint_axes_world=np.array([model.data.oMi[i].rotation @ _joint_axis(m.joints[i]) for i in ids]),
        link_names=tuple(links),
        link_masses=np.array([v[0] for v in links.values()]),
        link_coms_world=np.array([v[1] for v in links.values()]),
    )


_frame_placement = pin.updateFramePlacement
