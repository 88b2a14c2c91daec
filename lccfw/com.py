"""Centre of mass and fall checks with Pinocchio. The only module of lccfw that imports pinocchio.

Falls are judged from physics, the same way on every backend: Pinocchio computes the centre of mass
(CoM) and the sole corners of the feet from the simulator's base pose and joint angles, and the
simulator reports which links touch the floor.

At every control step:

- ``on_ground``: a link that is not a foot touches the floor, or the CoM is lower than
  ``com_height_ratio`` times its height in the standing pose.
- ``unsupported``: the ground projection of the CoM lies outside the support polygon (the convex
  hull of the sole rectangles of the feet in contact), or no foot is in contact.

An episode *fell* if the robot was ever ``on_ground``, or ``unsupported`` for ``max_unsupported_s``
in a row (a robot that tips over is unsupported before it lands; a short hop is not a fall).
The time on the ground is the number of ``on_ground`` steps times the control period.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from math import isfinite, sqrt
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from lccfw.exceptions import InvalidConfig
from lccfw.robot import ModelInfo, Observation, RobotDescription

__all__ = [
    "pinocchio_model_info",
    "CenterOfMassModel",
    "FallStatus",
    "FallChecker",
    "EpisodeFallCheck",
    "convex_hull",
    "signed_distance_to_polygon",
    "support_margin",
    "support_margins",
]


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
            raise InvalidConfig(f"Pinocchio cannot read {description.urdf}: {exc}".rstrip(".") + " (urdfdom's reason is printed above)") from None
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

    def configuration(self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray, norm: float | None = None) -> np.ndarray:
        """Pinocchio's configuration of a state (a buffer reused by the next call). ``norm``: the
        quaternion's norm exactly as computed here, where the caller has it (a compiled loop's)."""
        cfg = self._q
        cfg[:3] = base_position
        quat = np.asarray(base_quat_xyzw, dtype=float)
        # np.linalg.norm(quat) without its overhead (same arithmetic)
        cfg[3:7] = quat / (sqrt(quat.dot(quat)) if norm is None else norm)
        cfg[self._q_idx] = q
        return cfg

    def configurations(self, base_positions: np.ndarray, base_quats_xyzw: np.ndarray, qs: np.ndarray, norms: np.ndarray | None = None) -> np.ndarray:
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

    def com(self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray, norm: float | None = None) -> np.ndarray:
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
                self._inertials[link.get("name", "")] = (float(mass.get("value", "0")), np.array([float(v) for v in xyz.split()]))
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
    the task motion locks a joint."""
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
    if not pin.WITH_COLLISION:
        return problems + ["collisions at the standing pose not checked: this Pinocchio has no collision support"]
    m = model.model
    try:
        geometry = pin.buildGeomFromUrdf(m, str(d.urdf), pin.GeometryType.COLLISION, package_dirs=[str(d.urdf.parent)])
    except (RuntimeError, ValueError) as exc:
        return problems + [f"collisions not checked: Pinocchio could not read the collision shapes of {d.urdf.name} ({exc})"]
    objects = list(geometry.geometryObjects)
    for a in range(len(objects)):
        for b in range(a + 1, len(objects)):
            ja, jb = objects[a].parentJoint, objects[b].parentJoint
            if ja != jb and m.parents[ja] != jb and m.parents[jb] != ja:
                geometry.addCollisionPair(pin.CollisionPair(a, b))
    data, geometry_data = m.createData(), pin.GeometryData(geometry)
    link = {i: m.frames[o.parentFrame].name for i, o in enumerate(objects)}
    seen = {pair for a, b in d.contact_exclude for pair in ((a, b), (b, a))}  # robot.toml [contact] exclude
    for pose, q in poses.items():
        pin.computeDistances(m, data, geometry, geometry_data, model.configuration(base, quat, q))
        for result, pair in zip(geometry_data.distanceResults, geometry.collisionPairs):
            links = (link[pair.first], link[pair.second])
            if result.min_distance < CONTACT_DISTANCE and links not in seen:
                seen.add(links)
                problems.append(f"links {links[0]} and {links[1]} are in contact (distance {result.min_distance * 1000:+.1f} mm) at the {pose}")
    return problems


def _joint_axis(joint: pin.JointModel) -> np.ndarray:
    name = joint.shortname()
    if name.startswith("JointModelRevoluteUnaligned"):
        return np.asarray(joint.extract().axis, dtype=float)
    for letter, axis in zip("XYZ", np.eye(3)):
        if name in (f"JointModelR{letter}", f"JointModelRUB{letter}"):
            return axis
    raise InvalidConfig(f"joint type {name} is not a revolute joint")


def pinocchio_model_info(model: CenterOfMassModel, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray) -> ModelInfo:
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


class FallStatus(NamedTuple):
    com: np.ndarray  # world CoM [m]
    on_ground: bool
    unsupported: bool
    support_margin: float  # signed distance [m] of the CoM projection to the support polygon edge (> 0 inside)


class FallChecker:
    """Decides on_ground / unsupported at each step from an :class:`Observation` (see module doc)."""

    def __init__(
        self,
        description: RobotDescription,
        joint_names: Sequence[str] | None = None,
        *,
        com_height_ratio: float = 0.6,
        max_unsupported_s: float = 0.5,
    ) -> None:
        self.com_model = CenterOfMassModel(description, joint_names)
        self.feet = frozenset(description.feet)
        q0 = description.standing_q()
        standing = self.com_model.com(description.standing_base_position, np.array([0, 0, 0, 1.0]), q0)
        self.standing_com_height = float(standing[2])
        self.com_height_ratio = float(com_height_ratio)
        self.min_com_height = self.com_height_ratio * self.standing_com_height
        self.max_unsupported_s = float(max_unsupported_s)
        self._feet_of: dict[frozenset[str], tuple[list[str], list[tuple[int, int]], np.ndarray, bool]] = {}
        self._kernel = None  # the compiled margin, once it runs
        self._buffer: np.ndarray | None = None  # its arrays

    def __call__(self, obs: Observation, *, quat_norm: float | None = None, compiled: bool = False) -> FallStatus:
        """The fall status of one state. ``quat_norm``: see :meth:`CenterOfMassModel.configuration`;
        ``compiled``: the support margin computed by numba-compiled code where it can run
        (:mod:`lccfw._fall_compiled`, the same bits; a few microseconds instead of about fifty)."""
        return self.judge(self.com_model.com(obs.base_position, obs.base_quat_xyzw, obs.q, quat_norm), obs.contacts, compiled=compiled)

    def judge(self, com: np.ndarray, contacts: frozenset[str], *, compiled: bool = False) -> FallStatus:
        """:meth:`__call__` of the state whose CoM ``com`` Pinocchio computed last (its
        kinematics place the soles), with its contact set."""
        names, frames, indices, others = self._feet_of.get(contacts) or self._feet(contacts)
        on_ground = others or com[2] < self.min_com_height
        if not names:
            margin = -np.inf
        elif compiled and (kernel := self._kernel or self._compiled()) is not None:
            pmodel, pdata = self._pinocchio
            placements = self._placements
            for j, frame in frames:
                placements[j] = _frame_placement(pmodel, pdata, frame).homogeneous
            try:
                margin = kernel(com, indices, self._buffer, self._stack)
            except Exception as exc:  # numba failed to compile it (it raises nothing once compiled)
                from lccfw import _fall_compiled

                _fall_compiled.give_up(exc)
                self._kernel = None
                margin = np.nan
            if margin != margin:  # a case support_margin hands to signed_distance_to_polygon
                margin = self._margin(com, names)
        else:
            margin = self._margin(com, names)
        return FallStatus(com, on_ground, margin < 0.0, margin)

    def _margin(self, com: np.ndarray, feet: Sequence[str]) -> float:
        """The support margin of the last :meth:`CenterOfMassModel.com` state, in Python."""
        corners = np.concatenate([self.com_model.sole_corners(f)[:, :2] for f in feet])  # np.vstack's result
        return support_margin(com[:2], corners)

    def _feet(self, contacts: frozenset[str]) -> tuple[list[str], list[tuple[int, int]], np.ndarray, bool]:
        """For a contact set (computed once, then kept in ``_feet_of``): its feet (sorted), their
        (index among the sorted feet, Pinocchio frame), the indices, and whether another link
        touches the floor."""
        found = self._feet_of.get(contacts)
        if found is None:
            names = sorted(self.feet & contacts)
            order = sorted(self.feet)
            indices = [order.index(f) for f in names]
            frames = [(j, self.com_model._feet[order[j]]) for j in indices]
            found = self._feet_of[contacts] = (names, frames, np.array(indices, dtype=np.int64), bool(contacts - self.feet))
        return found

    def _compiled(self):
        """The compiled margin (lccfw._fall_compiled) with its buffers, or None."""
        from lccfw import _fall_compiled

        kernel = _fall_compiled.margin()
        if kernel is not None and self._buffer is None:
            soles = np.array([self.com_model._sole_corners[f] for f in sorted(self.feet)], dtype=float).reshape(-1, 4, 3)
            self._buffer, self._stack, self._placements = _fall_compiled.buffers(soles)
            self._pinocchio = (self.com_model.model, self.com_model.data)
        self._kernel = kernel
        return kernel

    def episode(self, n_samples: int) -> EpisodeFallCheck:
        """A fall check of up to ``n_samples`` observations whose support margins are judged in one
        vectorised pass at the end (the same numbers as calling this checker at every sample)."""
        return EpisodeFallCheck(self, n_samples)


class EpisodeFallCheck:
    """The fall check of one episode, cheap per sample: :meth:`add` computes what needs the state
    of that sample (Pinocchio CoM, the placements of the feet in contact, ``on_ground``, and
    whether the CoM projection is surely inside or surely outside the support polygon);
    :meth:`add_block` does the same for a block of samples at once (a compiled loop's);
    :meth:`margins_at` judges the support polygons of any samples at once
    (:func:`support_margins`). All give bit for bit what :class:`FallChecker` gives sample by
    sample (tested).

    ``surely_supported[t]`` is True when sample ``t``'s CoM projection lies within
    :data:`SURELY_INSIDE` of the half extents of a sole in contact (in the sole's own coordinates),
    or between two such soles (:func:`_surely_inside`): such a sample's support margin is positive
    whatever the rounding,
    so the episode need not compute it to know that the sample is supported. It is False wherever
    that is not certain (near an edge, a foot tilted more than 60 degrees, no foot down, non-finite
    numbers); the margin itself is then computed, as it is for every sample of a recorded episode.
    ``surely_outside[t]`` is True when the CoM projection is surely outside the polygon
    (:func:`_surely_outside`): its margin is negative whatever the rounding."""

    def __init__(self, checker: FallChecker, n_samples: int) -> None:
        self.checker = checker
        model = checker.com_model
        self._feet = sorted(checker.feet)
        self._feet_set = checker.feet
        soles = model.description.soles
        # per foot: its index, name, Pinocchio frame, and the sole's centre and half extents (floats)
        self._frames = [
            (j, foot, model._feet[foot], *map(float, soles[foot][0]), *map(float, soles[foot][1]))
            for j, foot in enumerate(self._feet)
        ]
        self._soles = [model._sole_corners[foot] for foot in self._feet]
        # per sample and foot in contact, the foot frame's placement; the sole corners are computed
        # from them in margins_at() (one stacked matmul: the same products as sole_corners)
        # (as homogeneous matrices: one conversion from Pinocchio per placement instead of two)
        self._placement = np.zeros((n_samples, len(self._feet), 4, 4))
        self._rotation = self._placement[..., :3, :3]
        self._translation = self._placement[..., :3, 3]
        self._touching = np.zeros((n_samples, len(self._feet)), dtype=bool)
        self._com_xy = np.zeros((n_samples, 2))
        self.surely_supported = np.zeros(n_samples, dtype=bool)
        self.surely_outside = np.zeros(n_samples, dtype=bool)
        # per foot, the radius of the sole's circumscribed circle (every corner's projection lies
        # within it of the projected centre) plus the slack of SURELY_OUTSIDE_M
        self._reach = [float(np.hypot(hx, hy)) + SURELY_OUTSIDE_M for *_, hx, hy in self._frames]
        self.count = 0

    def add(self, obs: Observation) -> tuple[np.ndarray, bool]:
        """Record one sample; return its CoM [m] and whether the robot is ``on_ground``."""
        t, model = self.count, self.checker.com_model
        com = model.com(obs.base_position, obs.base_quat_xyzw, obs.q)
        pmodel, pdata = model.model, model.data
        contacts = obs.contacts
        on_ground = not contacts <= self._feet_set or com[2] < self.checker.min_com_height
        if contacts:
            soles = []  # the ground projections of the soles in contact: centre, half-edge vectors
            centres = []  # the projected centres of every sole in contact, with their reach
            for j, foot, frame, cx, cy, cz, hx, hy in self._frames:
                if foot in contacts:
                    placement = _frame_placement(pmodel, pdata, frame).homogeneous
                    self._placement[t, j] = placement
                    self._touching[t, j] = True
                    (r00, r01, r02, tx), (r10, r11, r12, ty), _, _ = placement.tolist()
                    ax, ay, bx, by = hx * r00, hx * r10, hy * r01, hy * r11
                    det = ax * by - ay * bx
                    x, y = r00 * cx + r01 * cy + r02 * cz + tx, r10 * cx + r11 * cy + r12 * cz + ty
                    centres.append((x, y, self._reach[j]))
                    if det * det > _SURE_TILT * (hx * hy) ** 2:
                        soles.append((x, y, ax, ay, bx, by, det))
            point = com.tolist()
            if soles:
                self.surely_supported[t] = _surely_inside(point, soles)
            if not self.surely_supported[t]:
                self.surely_outside[t] = _surely_outside(point, centres)
        self._com_xy[t] = com[:2]
        self.count = t + 1
        return com, bool(on_ground)

    def add_block(
        self, base_positions: np.ndarray, base_quats_xyzw: np.ndarray, qs: np.ndarray, contacts: Sequence[frozenset[str]],
        quat_norms: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`add` of k samples at once (rows of the arrays, the samples' contact sets): their
        CoMs (k, 3) [m] and ``on_ground`` flags (k,), bit for bit what :meth:`add` gives sample by
        sample. Only Pinocchio's calls run per sample; the soles' projections and the surely
        supported test are computed for the whole block in numpy, with the same IEEE operations in
        the same order as :meth:`add`'s Python floats. ``quat_norms``: see
        :meth:`CenterOfMassModel.configurations`."""
        t0, k, model = self.count, len(contacts), self.checker.com_model
        cfgs = model.configurations(base_positions, base_quats_xyzw, qs, quat_norms)
        pmodel, pdata = model.model, model.data
        com_of, placement_of = pin.centerOfMass, _frame_placement
        placements = self._placement
        known, feet_of = self.checker._feet_of, self.checker._feet  # per contact set: its feet's (index, frame)
        coms = np.empty((k, 3))
        for i in range(k):
            coms[i] = com_of(pmodel, pdata, cfgs[i])
            down = contacts[i]
            for j, frame in (known.get(down) or feet_of(down))[1]:
                placements[t0 + i, j] = placement_of(pmodel, pdata, frame).homogeneous
        rows = slice(t0, t0 + k)
        touching = self._touching
        touching[rows] = np.array([[foot in c for foot in self._feet] for c in contacts], dtype=bool).reshape(k, len(self._feet))
        feet = self._feet_set
        on_ground = np.array([not c <= feet for c in contacts], dtype=bool) | (coms[:, 2] < self.checker.min_com_height)
        self.surely_supported[rows], self.surely_outside[rows] = self._surely_judged(coms, touching[rows], self._rotation[rows], self._translation[rows])
        self._com_xy[rows] = coms[:, :2]
        self.count = t0 + k
        return coms, on_ground

    def _surely_judged(self, coms: np.ndarray, touching: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:func:`_surely_inside` and then :func:`_surely_outside` of each row (CoM, the feet
        touching and their placements), the soles built as :meth:`add` builds them, in numpy arrays
        instead of Python floats."""
        k, n_feet = touching.shape
        px, py = coms[:, 0], coms[:, 1]
        with np.errstate(all="ignore"):  # rows without a foot down compute on zeros, then are masked
            soles, usable = [], np.zeros((k, n_feet), dtype=bool)
            for j, foot, frame, cx, cy, cz, hx, hy in self._frames:
                r, tr = rotation[:, j], translation[:, j]
                r00, r01, r02, r10, r11, r12 = r[:, 0, 0], r[:, 0, 1], r[:, 0, 2], r[:, 1, 0], r[:, 1, 1], r[:, 1, 2]
                ax, ay, bx, by = hx * r00, hx * r10, hy * r01, hy * r11
                det = ax * by - ay * bx
                usable[:, j] = touching[:, j] & (det * det > _SURE_TILT * (hx * hy) ** 2)
                soles.append((r00 * cx + r01 * cy + r02 * cz + tr[:, 0], r10 * cx + r11 * cy + r12 * cz + tr[:, 1], ax, ay, bx, by, det))
            sure = np.zeros(k, dtype=bool)
            for j, sole in enumerate(soles):
                sure |= usable[:, j] & _within_arrays(px - sole[0], py - sole[1], sole)
            # exactly two usable soles: between them (the first and the second in foot order)
            pair = ~sure & (usable.sum(axis=1) == 2)
            if pair.any():
                rows = np.flatnonzero(pair)
                a, b = self._two(soles, usable, rows)
                dx, dy, length = _segment_offsets(px[rows], py[rows], a[0], a[1], b[0], b[1])
                sure[rows] = (length > 0.0) & _within_arrays(dx, dy, a) & _within_arrays(dx, dy, b)
            # surely outside: beyond the reach of the one sole down, or of the segment between two
            # (never with a non-finite number among the CoM and the centres of the soles down)
            outside = np.zeros(k, dtype=bool)
            total = np.zeros(k)
            for j, sole in enumerate(soles):  # the centres' sum in _surely_outside's order
                total = total + np.where(touching[:, j], sole[0] + sole[1], 0.0)
            finite = np.isfinite(px + py + total)
            down = touching.sum(axis=1)
            for j, sole in enumerate(soles):
                one = ~sure & (down == 1) & touching[:, j]
                if one.any():
                    ex, ey = px[one] - sole[0][one], py[one] - sole[1][one]
                    outside[one] = ex * ex + ey * ey > self._reach[j] * self._reach[j]
            two = ~sure & (down == 2)
            if two.any():
                rows = np.flatnonzero(two)
                centres = [(sole[0], sole[1], np.full(k, reach)) for sole, reach in zip(soles, self._reach)]
                (x1, y1, r1), (x2, y2, r2) = self._two(centres, touching, rows)
                dx, dy, _ = _segment_offsets(px[rows], py[rows], x1, y1, x2, y2)
                reach = np.maximum(r1, r2)
                outside[rows] = dx * dx + dy * dy > reach * reach
        return sure, outside & finite

    @staticmethod
    def _two(soles: list, flags: np.ndarray, rows: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """At ``rows`` (each with two flags set), the components of the first and the second sole
        flagged, in foot order."""
        if flags.shape[1] == 2:  # both feet of a biped: the first and the second
            return [part[rows] for part in soles[0]], [part[rows] for part in soles[1]]
        first = flags[rows].argmax(axis=1)
        second = flags.shape[1] - 1 - flags[rows, ::-1].argmax(axis=1)
        stacked = [np.stack(part) for part in zip(*soles)]  # per component, (n_feet, k)
        return [part[first, rows] for part in stacked], [part[second, rows] for part in stacked]

    def margins(self, start: int = 0) -> np.ndarray:
        """Support margins [m] of the samples added so far from ``start`` on (> 0 inside, ``-inf``
        without a foot down)."""
        return self.margins_at(np.arange(start, self.count))

    def margins_at(self, samples: np.ndarray) -> np.ndarray:
        """Support margins [m] of the given samples (indices below :attr:`count`)."""
        samples = np.asarray(samples, dtype=int)
        out = np.full(samples.size, -np.inf)
        touching = self._touching[samples]
        for pattern in np.unique(touching, axis=0):
            if not pattern.any():
                continue
            at = np.flatnonzero(np.all(touching == pattern, axis=1))
            rows = samples[at]
            # each foot's sole corners as CenterOfMassModel.sole_corners computes them, for all rows
            points = np.concatenate(
                [(self._soles[j] @ self._rotation[rows, j].transpose(0, 2, 1) + self._translation[rows, j][:, None, :])[..., :2]
                 for j in np.flatnonzero(pattern)],
                axis=1,
            )
            out[at] = support_margins(points, self._com_xy[rows])
        return out


def _surely_inside(com: list[float], soles: list[tuple[float, ...]]) -> bool:
    """Whether the CoM projection is surely inside the convex hull of the soles' projections (each
    a parallelogram: centre (cx, cy) + a s + b u for s, u in [-1, 1]). Inside one sole, or, with two,
    at P = (1 - lambda) (c1 + d) + lambda (c2 + d) with both c1 + d and c2 + d inside their soles:
    a convex combination of two points of the hull (lambda from P's projection on c1 c2)."""
    px, py = com[0], com[1]
    for sole in soles:
        if _within(px - sole[0], py - sole[1], sole):
            return True
    if len(soles) == 2:
        (x1, y1, *_), (x2, y2, *_) = soles
        dx, dy, length = _segment_offset(px, py, x1, y1, x2, y2)
        return length > 0.0 and _within(dx, dy, soles[0]) and _within(dx, dy, soles[1])
    return False


def _segment_offset(px: float, py: float, x1: float, y1: float, x2: float, y2: float) -> tuple[float, float, float]:
    """The offset (dx, dy) of the point (px, py) from the nearest point of the segment c1 c2 =
    (x1, y1)-(x2, y2), at c1 + lambda (c2 - c1) with lambda the weight of c2 (0 where the squared
    length, the third value, is not > 0)."""
    ex, ey = x2 - x1, y2 - y1
    length = ex * ex + ey * ey
    lam = min(max(((px - x1) * ex + (py - y1) * ey) / length, 0.0), 1.0) if length > 0.0 else 0.0
    return px - (x1 + lam * ex), py - (y1 + lam * ey), length


def _segment_offsets(px: np.ndarray, py: np.ndarray, x1: np.ndarray, y1: np.ndarray, x2: np.ndarray, y2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_segment_offset` of arrays (the same operations element by element)."""
    with np.errstate(all="ignore"):
        ex, ey = x2 - x1, y2 - y1
        length = ex * ex + ey * ey
        lam = np.where(length > 0.0, np.clip(((px - x1) * ex + (py - y1) * ey) / np.where(length > 0.0, length, 1.0), 0.0, 1.0), 0.0)
        return px - (x1 + lam * ex), py - (y1 + lam * ey), length


def _surely_outside(com: list[float], centres: list[tuple[float, float, float]]) -> bool:
    """Whether the CoM projection is surely outside the convex hull of the soles in contact, each
    given by its projected centre and reach (the radius of its circumscribed circle plus
    :data:`SURELY_OUTSIDE_M`): farther than its reach from the one sole's centre, or than the
    larger reach from the segment between two soles' centres (that capsule holds both soles and
    the hull between them). Never with three soles or more, or non-finite numbers."""
    px, py = com[0], com[1]
    if not isfinite(px + py + sum(x + y for x, y, _ in centres)):
        return False
    if len(centres) == 1:
        x, y, reach = centres[0]
        return (px - x) * (px - x) + (py - y) * (py - y) > reach * reach
    if len(centres) == 2:
        (x1, y1, r1), (x2, y2, r2) = centres
        dx, dy, _ = _segment_offset(px, py, x1, y1, x2, y2)
        reach = max(r1, r2)
        return dx * dx + dy * dy > reach * reach
    return False


def _within_arrays(dx: np.ndarray, dy: np.ndarray, sole: Sequence[np.ndarray]) -> np.ndarray:
    """:func:`_within` of arrays (a sole's components as arrays of the same length)."""
    _, _, ax, ay, bx, by, det = sole
    return (np.abs((dx * by - dy * bx) / det) < SURELY_INSIDE) & (np.abs((ax * dy - ay * dx) / det) < SURELY_INSIDE)


def _within(dx: float, dy: float, sole: tuple[float, ...]) -> bool:
    """Whether the offset (dx, dy) from a sole's centre is surely inside that sole."""
    _, _, ax, ay, bx, by, det = sole
    return abs((dx * by - dy * bx) / det) < SURELY_INSIDE and abs((ax * dy - ay * dx) / det) < SURELY_INSIDE


#: a CoM projection this far [m] beyond the circle around a sole's projected centre that holds its
#: corners (or beyond the capsule around two soles' centres) is surely outside the support polygon:
#: a million times what the hull's rounding to 1e-12 m and the float arithmetic can move it
SURELY_OUTSIDE_M = 1e-6

#: a CoM projection within this fraction of a sole's half extents (in the sole's own coordinates s,
#: u) is surely inside it: at least half a millionth of the sole's smaller half extent from each
#: edge (17.5 nm on humanoid25's 120 x 70 mm soles), ten thousand times what the hull's rounding to
#: 1e-12 m and the float arithmetic can move an edge
SURELY_INSIDE = 1.0 - 1e-6
#: soles whose projection has less than half their area (tilted more than 60 degrees) are left to the
#: exact check: a thin projection would make the bound above too small
_SURE_TILT = 0.25


_frame_placement = pin.updateFramePlacement


def support_margin(point: np.ndarray, points: np.ndarray) -> float:
    """``signed_distance_to_polygon(point, convex_hull(points))`` bit for bit, for one sample at
    a fraction of the cost: the hull's decisions and the distances inside and outside in Python
    floats (the same IEEE operations numpy applies element by element, the same ``np.hypot``);
    degenerate hulls and non-finite distances go to those functions."""
    pts = sorted(set(map(tuple, np.round(np.asarray(points, dtype=float), 12).tolist())))
    if len(pts) < 3:
        return signed_distance_to_polygon(point, convex_hull(points))

    def half(seq: list) -> list:  # convex_hull's, with _cross written out
        out: list = []
        for pt in seq:
            bx, by = pt
            while len(out) >= 2:
                (ox, oy), (ax, ay) = out[-2], out[-1]
                if not (ax - ox) * (by - oy) - (ay - oy) * (bx - ox) <= 0:
                    break
                out.pop()
            out.append(pt)
        return out

    lower, upper = half(pts), half(pts[::-1])
    hull = lower[:-1] + upper[:-1]
    if len(hull) < 3:
        return signed_distance_to_polygon(point, np.array(hull, dtype=float).reshape(-1, 2))
    px, py = float(point[0]), float(point[1])
    ex, ey, cross = [], [], []
    for (ax, ay), (bx, by) in zip(hull, hull[1:] + hull[:1]):
        dx, dy = bx - ax, by - ay
        ex.append(dx)
        ey.append(dy)
        cross.append(dx * (py - ay) - dy * (px - ax))
    inside = [c / h for c, h in zip(cross, np.hypot(ex, ey).tolist())]
    if min(inside) >= 0:
        return float(min(inside))
    # outside: signed_distance_to_polygon's nearest-edge distance, its element-wise operations in
    # floats (einsum's two-term dot products are a0 * b0 + a1 * b1; np.clip and np.maximum are
    # max and min for numbers that are not NaN; np.sqrt and math.sqrt are both correctly rounded)
    squares = []
    for (ax, ay), dx, dy in zip(hull, ex, ey):
        apx, apy = px - ax, py - ay
        t = min(max((apx * dx + apy * dy) / max(dx * dx + dy * dy, 1e-300), 0.0), 1.0)
        gx, gy = apx - t * dx, apy - t * dy
        squares.append(gx * gx + gy * gy)
    if not isfinite(sum(squares)):  # NaN or overflow: np.min's rules, not min()'s
        return signed_distance_to_polygon(point, np.array(hull, dtype=float))
    return -sqrt(min(squares))


def support_margins(points: np.ndarray, com_xy: np.ndarray) -> np.ndarray:
    """``signed_distance_to_polygon(com_xy[i], convex_hull(points[i]))`` for every row ``i`` of
    ``points`` (N, k, 2), bit for bit, in one vectorised pass: the same rounding, the same
    monotone chain decisions and the same per-element arithmetic as the functions it stands for.
    Rows whose rounded points repeat or whose hull has fewer than 3 vertices use those functions;
    fewer than ``_FEW_ROWS`` rows are judged one by one by :func:`support_margin` (the same bits)."""
    points = np.asarray(points, dtype=float)
    com_xy = np.asarray(com_xy, dtype=float)
    n, k = points.shape[:2]
    out = np.empty(n)
    if n == 0:
        return out
    if n < _FEW_ROWS:  # the vectorised pass costs about a millisecond whatever the rows; a row in floats, 50 us
        for i in range(n):
            out[i] = support_margin(com_xy[i], points[i])
        return out
    pts = np.round(points, 12)
    order = np.lexsort((pts[..., 1], pts[..., 0]), axis=-1)
    pts = np.take_along_axis(pts, order[..., None], axis=1)
    same = (pts[:, 1:, 0] == pts[:, :-1, 0]) & (pts[:, 1:, 1] == pts[:, :-1, 1])
    lower, n_lower = _monotone_chain(pts, range(k))
    upper, n_upper = _monotone_chain(pts, range(k - 1, -1, -1))
    size = n_lower + n_upper - 2
    slow = same.any(axis=1) | (size < 3) | ~np.all(np.isfinite(pts), axis=(1, 2)) | ~np.all(np.isfinite(com_xy), axis=1)
    for i in np.flatnonzero(slow):
        out[i] = signed_distance_to_polygon(com_xy[i], convex_hull(points[i]))
    fast = ~slow
    if not fast.any():
        return out
    # hull vertices row by row: lower[:-1] then upper[:-1], as convex_hull concatenates them
    j = np.arange(k)
    keep = np.concatenate([j < (n_lower - 1)[:, None], j < (n_upper - 1)[:, None]], axis=1) & fast[:, None]
    index = np.concatenate([lower, upper], axis=1)
    rows = np.nonzero(keep)[0]
    a = pts[rows, index[keep]]
    counts = keep.sum(axis=1)[fast]
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    following = np.arange(len(rows)) + 1
    following[starts + counts - 1] = starts  # np.roll(a, -1) within each polygon
    b = a[following]
    edge = b - a
    ap = com_xy[rows] - a
    inside = (edge[:, 0] * ap[:, 1] - edge[:, 1] * ap[:, 0]) / np.hypot(edge[:, 0], edge[:, 1])
    is_inside = np.logical_and.reduceat(inside >= 0, starts)
    t = np.clip(np.einsum("ij,ij->i", ap, edge) / np.maximum(np.einsum("ij,ij->i", edge, edge), 1e-300), 0.0, 1.0)
    gap = ap - t[:, None] * edge
    outside = -np.sqrt(np.minimum.reduceat(np.einsum("ij,ij->i", gap, gap), starts))
    out[fast] = np.where(is_inside, np.minimum.reduceat(inside, starts), outside)
    return out


#: below this many rows :func:`support_margins` judges them one by one with :func:`support_margin`
_FEW_ROWS = 16


def _monotone_chain(pts: np.ndarray, sequence: Iterable[int]) -> tuple[np.ndarray, np.ndarray]:
    """One half of Andrew's monotone chain (``convex_hull``'s ``half``) on every row at once:
    the stack of point indices (N, k) and its height (N,)."""
    n, k = pts.shape[:2]
    rows = np.arange(n)
    stack = np.zeros((n, k), dtype=int)
    height = np.zeros(n, dtype=int)
    for i in sequence:
        b = pts[:, i]
        while True:
            can = height >= 2
            if not can.any():
                break
            o = pts[rows, stack[rows, np.maximum(height - 2, 0)]]
            a = pts[rows, stack[rows, np.maximum(height - 1, 0)]]
            cross = (a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1]) - (a[:, 1] - o[:, 1]) * (b[:, 0] - o[:, 0])
            pop = can & (cross <= 0)
            if not pop.any():
                break
            height = height - pop
        stack[rows, height] = i
        height = height + 1
    return stack, height


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2-D points (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, np.round(np.asarray(points, dtype=float), 12))))
    if len(pts) <= 2:
        return np.array(pts, dtype=float).reshape(-1, 2)

    def half(seq: list) -> list:
        out: list = []
        for pt in seq:
            while len(out) >= 2 and _cross(out[-2], out[-1], pt) <= 0:
                out.pop()
            out.append(pt)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1], dtype=float)


def _cross(o: tuple, a: tuple, b: tuple) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def signed_distance_to_polygon(point: np.ndarray, polygon: np.ndarray) -> float:
    """Distance [m] from a point to the boundary of a counter-clockwise convex polygon:
    positive inside, negative outside, ``-inf`` for an empty polygon. Degenerate polygons (a point
    or a segment) have no inside: the result is minus the distance to them."""
    if len(polygon) == 0:
        return -np.inf
    p = np.asarray(point, dtype=float)
    a = np.asarray(polygon, dtype=float)
    if len(a) == 1:
        return -float(np.hypot(*(p - a[0])))
    b = np.roll(a, -1, axis=0) if len(a) > 2 else a[::-1]
    edge = b - a
    ap = p - a
    if len(a) > 2:
        # inward normal of a CCW polygon is the edge rotated by +90 degrees
        inside = (edge[:, 0] * ap[:, 1] - edge[:, 1] * ap[:, 0]) / np.hypot(edge[:, 0], edge[:, 1])
        if np.all(inside >= 0):
            return float(inside.min())
    # outside: minus the distance to the nearest edge (all edges at once)
    t = np.clip(np.einsum("ij,ij->i", ap, edge) / np.maximum(np.einsum("ij,ij->i", edge, edge), 1e-300), 0.0, 1.0)
    gap = ap - t[:, None] * edge
    return -float(np.sqrt(np.min(np.einsum("ij,ij->i", gap, gap))))
