"""The support polygon: margins of a point inside the convex hull of the soles in contact,
convex hulls and signed distances to polygons (pure numpy, no engine)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from math import isfinite, sqrt

import numpy as np

__all__ = ["convex_hull", "signed_distance_to_polygon", "support_margin", "support_margins", "SURELY_OUTSIDE_M"]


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


def _segment_offsets(
    px: np.ndarray, py: np.ndarray, x1: np.ndarray, y1: np.ndarray, x2: np.ndarray, y2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_segment_offset` of arrays (the same operations element by element)."""
    with np.errstate(all="ignore"):
        ex, ey = x2 - x1, y2 - y1
        length = ex * ex + ey * ey
        lam = np.where(
            length > 0.0,
            np.clip(((px - x1) * ex + (py - y1) * ey) / np.where(length > 0.0, length, 1.0), 0.0, 1.0),
            0.0,
        )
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
