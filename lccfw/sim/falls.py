"""Falls judged from physics, the same way on every backend: Pinocchio computes the centre of mass
(CoM) and the sole corners of the feet from the simulator's base pose and joint angles
(:mod:`lccfw.sim.kinematics`), and the simulator reports which links touch the floor.

At every control step:

- ``on_ground``: a link that is not a foot touches the floor, or the CoM is lower than
  ``com_height_ratio`` times its height in the standing pose.
- ``unsupported``: the ground projection of the CoM lies outside the support polygon (the convex
  hull of the sole rectangles of the feet in contact), or no foot is in contact.

An episode *fell* if the robot was ever ``on_ground``, or ``unsupported`` for ``max_unsupported_s``
in a row (a robot that tips over is unsupported before it lands; a short hop is not a fall).
The time on the ground is the number of ``on_ground`` steps times the control period.

:class:`FallChecker` judges one sample; :class:`EpisodeFallCheck` a whole episode's samples at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from lccfw.core.description import RobotDescription
from lccfw.sim import _fall_compiled
from lccfw.sim.kinematics import CenterOfMassModel, _frame_placement
from lccfw.sim.robot import Observation
from lccfw.sim.support import (
    _SURE_TILT,
    SURELY_OUTSIDE_M,
    _segment_offsets,
    _surely_inside,
    _surely_outside,
    _within_arrays,
    support_margin,
    support_margins,
)

__all__ = ["FallStatus", "FallChecker", "EpisodeFallCheck"]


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
        (:mod:`lccfw.sim._fall_compiled`, the same bits; a few microseconds instead of about fifty)."""
        return self.judge(
            self.com_model.com(obs.base_position, obs.base_quat_xyzw, obs.q, quat_norm), obs.contacts, compiled=compiled
        )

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
            found = self._feet_of[contacts] = (
                names,
                frames,
                np.array(indices, dtype=np.int64),
                bool(contacts - self.feet),
            )
        return found

    def _compiled(self):
        """The compiled margin (lccfw.sim._fall_compiled) with its buffers, or None."""
        kernel = _fall_compiled.margin()
        if kernel is not None and self._buffer is None:
            soles = np.array([self.com_model._sole_corners[f] for f in sorted(self.feet)], dtype=float).reshape(
                -1, 4, 3
            )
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
    :data:`~lccfw.sim.support.SURELY_INSIDE` of the half extents of a sole in contact (in the sole's own coordinates),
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
        self,
        base_positions: np.ndarray,
        base_quats_xyzw: np.ndarray,
        qs: np.ndarray,
        contacts: Sequence[frozenset[str]],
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
        touching[rows] = np.array([[foot in c for foot in self._feet] for c in contacts], dtype=bool).reshape(
            k, len(self._feet)
        )
        feet = self._feet_set
        on_ground = np.array([not c <= feet for c in contacts], dtype=bool) | (coms[:, 2] < self.checker.min_com_height)
        self.surely_supported[rows], self.surely_outside[rows] = self._surely_judged(
            coms, touching[rows], self._rotation[rows], self._translation[rows]
        )
        self._com_xy[rows] = coms[:, :2]
        self.count = t0 + k
        return coms, on_ground

    def _surely_judged(
        self, coms: np.ndarray, touching: np.ndarray, rotation: np.ndarray, translation: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`_surely_inside` and then :func:`_surely_outside` of each row (CoM, the feet
        touching and their placements), the soles built as :meth:`add` builds them, in numpy arrays
        instead of Python floats."""
        k, n_feet = touching.shape
        px, py = coms[:, 0], coms[:, 1]
        with np.errstate(all="ignore"):  # rows without a foot down compute on zeros, then are masked
            soles, usable = [], np.zeros((k, n_feet), dtype=bool)
            for j, _foot, _frame, cx, cy, cz, hx, hy in self._frames:
                r, tr = rotation[:, j], translation[:, j]
                r00, r01, r02, r10, r11, r12 = r[:, 0, 0], r[:, 0, 1], r[:, 0, 2], r[:, 1, 0], r[:, 1, 1], r[:, 1, 2]
                ax, ay, bx, by = hx * r00, hx * r10, hy * r01, hy * r11
                det = ax * by - ay * bx
                usable[:, j] = touching[:, j] & (det * det > _SURE_TILT * (hx * hy) ** 2)
                soles.append(
                    (
                        r00 * cx + r01 * cy + r02 * cz + tr[:, 0],
                        r10 * cx + r11 * cy + r12 * cz + tr[:, 1],
                        ax,
                        ay,
                        bx,
                        by,
                        det,
                    )
                )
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
                [
                    (
                        self._soles[j] @ self._rotation[rows, j].transpose(0, 2, 1)
                        + self._translation[rows, j][:, None, :]
                    )[..., :2]
                    for j in np.flatnonzero(pattern)
                ],
                axis=1,
            )
            out[at] = support_margins(points, self._com_xy[rows])
        return out
