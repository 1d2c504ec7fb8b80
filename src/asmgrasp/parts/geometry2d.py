"""Exact planar geometry for extruded parts: polygons, triangulation, convex decomposition.

Every part family is an extrusion (a stack of prisms), so its convex decomposition is done exactly
in 2D: triangulate the polygon (with holes) without adding points, then merge triangles across
diagonals while the result stays convex (Hertel and Mehlhorn 1983, at most four times the minimum
number of pieces). The pieces use only the polygon's own vertices, so their union is the polygon
exactly and they do not overlap.

Polygons are float64 arrays of shape (n, 2), outer rings counter-clockwise, holes clockwise, no
repeated closing vertex. Coordinates are metres.
"""

from __future__ import annotations

import math

import mapbox_earcut
import numpy as np
from numpy.typing import ArrayLike, NDArray

from asmgrasp.errors import GeometryError

Array = NDArray[np.float64]

#: Grid that generated coordinates are snapped to, metres (10 nm). Snapping makes the written files
#: independent of last-bit differences between math libraries, far below any physical tolerance.
QUANTUM = 1e-8


def quantize(values: ArrayLike) -> Array:
    """Snap coordinates to the :data:`QUANTUM` grid."""
    return np.round(np.asarray(values, dtype=np.float64) / QUANTUM) * QUANTUM


def _next(a: Array) -> Array:
    """The array rotated by one: element i is a[i + 1] (cheaper than ``np.roll`` on small rings)."""
    return np.concatenate((a[1:], a[:1]))


def _prev(a: Array) -> Array:
    return np.concatenate((a[-1:], a[:-1]))


def signed_area(poly: ArrayLike) -> float:
    """Signed area (m^2) of a ring: positive when counter-clockwise."""
    p = np.asarray(poly, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, _next(y)) - np.dot(_next(x), y))


def centroid(poly: ArrayLike) -> Array:
    """Area centroid of a simple ring."""
    p = np.asarray(poly, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    xn, yn = _next(x), _next(y)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum()
    if area == 0.0:
        raise GeometryError("centroid of a polygon with zero area")
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * area)


def ccw(poly: ArrayLike) -> Array:
    """The ring oriented counter-clockwise."""
    p = np.asarray(poly, dtype=np.float64)
    return p if signed_area(p) > 0 else p[::-1].copy()


def turn_cross(poly: ArrayLike) -> Array:
    """For each vertex i, the cross product (p[i] - p[i-1]) x (p[i+1] - p[i]).

    Positive at a left turn (a convex vertex of a counter-clockwise ring), negative at a reflex one.
    """
    p = np.asarray(poly, dtype=np.float64)
    d_in = p - _prev(p)
    d_out = _next(p) - p
    return d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]


def interior_angles(poly: ArrayLike) -> Array:
    """Interior angle at each vertex of a counter-clockwise ring, radians in (0, 2 pi)."""
    p = np.asarray(poly, dtype=np.float64)
    d_in = p - _prev(p)
    d_out = _next(p) - p
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    dot = (d_in * d_out).sum(axis=1)
    turn = np.arctan2(cross, dot)  # exterior turn, (-pi, pi]
    return math.pi - turn


def is_convex(poly: ArrayLike, rel_tol: float = 1e-9) -> bool:
    """True if the counter-clockwise ring is convex (collinear vertices allowed) and simple."""
    p = np.asarray(poly, dtype=np.float64)
    if len(p) < 3 or signed_area(p) <= 0:
        return False
    d_in = p - _prev(p)
    d_out = _next(p) - p
    scale = np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1)
    cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
    if np.any(cross < -rel_tol * scale):
        return False
    # A convex ring turns once in total: the sum of exterior turns is 2 pi.
    turns = np.arctan2(cross, (d_in * d_out).sum(axis=1))
    return bool(abs(turns.sum() - 2.0 * math.pi) < 1e-6)


def drop_collinear(poly: ArrayLike, rel_tol: float = 1e-9) -> Array:
    """Remove vertices whose neighbours make a straight line through them (convex rings)."""
    p = np.asarray(poly, dtype=np.float64)
    while len(p) > 3:
        d_in = p - _prev(p)
        d_out = _next(p) - p
        scale = np.linalg.norm(d_in, axis=1) * np.linalg.norm(d_out, axis=1)
        cross = d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0]
        straight = (np.abs(cross) <= rel_tol * scale) & ((d_in * d_out).sum(axis=1) > 0)
        if not straight.any():
            break
        p = np.delete(p, int(np.argmax(straight)), axis=0)
    return p


def regular_polygon(n: int, radius: float, phase: float = 0.0, center: ArrayLike = (0.0, 0.0)) -> Array:
    """A counter-clockwise regular n-gon with circumradius ``radius``."""
    angles = phase + 2.0 * math.pi * np.arange(n) / n
    c = np.asarray(center, dtype=np.float64)
    return np.stack([c[0] + radius * np.cos(angles), c[1] + radius * np.sin(angles)], axis=1)


def triangulate(outer: ArrayLike, holes: list[Array] | None = None) -> tuple[Array, NDArray[np.int64]]:
    """Triangulate a polygon with holes using only its own vertices.

    Returns:
        (vertices (n, 2), triangles (m, 3) of indices, each counter-clockwise).
    """
    rings = [ccw(outer)] + [ccw(h)[::-1] for h in (holes or [])]
    verts = np.concatenate(rings, axis=0)
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    tri = np.asarray(mapbox_earcut.triangulate_float64(verts, ends), dtype=np.int64).reshape(-1, 3)
    if len(tri) == 0:
        raise GeometryError(f"triangulation of a polygon with {len(verts)} vertices produced no triangles")
    a, b, c = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    tri[cross < 0] = tri[cross < 0][:, ::-1]
    return verts, tri


def convex_decomposition(outer: ArrayLike, holes: list[Array] | None = None) -> list[Array]:
    """Partition a polygon with holes exactly into convex polygons (Hertel-Mehlhorn).

    The triangles of :func:`triangulate` are merged across their shared diagonals, longest first,
    whenever the merged polygon stays convex. Zero-area triangles (from collinear vertices) are
    dropped: they cover nothing.

    Returns:
        Counter-clockwise convex rings with collinear vertices removed.
    """
    verts, tri = triangulate(outer, holes)
    polys: dict[int, list[int]] = {}
    for i, t in enumerate(tri):
        area = signed_area(verts[t])
        if area > 0.0:
            polys[i] = [int(v) for v in t]
    owner: dict[tuple[int, int], int] = {}
    for pid, cyc in polys.items():
        for k, a in enumerate(cyc):
            owner[(a, cyc[(k + 1) % len(cyc)])] = pid
    diagonals = sorted(
        {(min(a, b), max(a, b)) for (a, b) in owner if (b, a) in owner},
        key=lambda e: (-float(np.hypot(*(verts[e[0]] - verts[e[1]]))), e),
    )
    for a, b in diagonals:
        if (a, b) not in owner or (b, a) not in owner:
            continue
        p_id, q_id = owner[(a, b)], owner[(b, a)]
        if p_id == q_id:
            continue
        merged = _merge(polys[p_id], polys[q_id], a, b)
        if merged is None or not _convex_at(verts, merged, (a, b)):
            continue
        for k, u in enumerate(polys[q_id]):
            owner.pop((u, polys[q_id][(k + 1) % len(polys[q_id])]), None)
        for k, u in enumerate(polys[p_id]):
            owner.pop((u, polys[p_id][(k + 1) % len(polys[p_id])]), None)
        del polys[q_id]
        polys[p_id] = merged
        for k, u in enumerate(merged):
            owner[(u, merged[(k + 1) % len(merged)])] = p_id
    return [drop_collinear(verts[cyc]) for _, cyc in sorted(polys.items())]


def _merge(p: list[int], q: list[int], a: int, b: int) -> list[int] | None:
    """Join cycle p (holding edge a->b) and cycle q (holding edge b->a) along that edge."""
    ip = p.index(a)
    p_rot = p[ip:] + p[:ip]  # starts a, b, ...
    iq = q.index(b)
    q_rot = q[iq:] + q[:iq]  # starts b, a, ...
    if p_rot[1] != b or q_rot[1] != a:
        return None
    # p: a b ... (back to a); q: b a ... (back to b). Merged: b ...(rest of p)... a ...(rest of q)...
    return [*p_rot[1:], a, *q_rot[2:]]


def _convex_at(verts: Array, cyc: list[int], at: tuple[int, ...], rel_tol: float = 1e-9) -> bool:
    n = len(cyc)
    for v in at:
        k = cyc.index(v)
        prev, cur, nxt = verts[cyc[k - 1]], verts[cyc[k]], verts[cyc[(k + 1) % n]]
        d_in, d_out = cur - prev, nxt - cur
        cross = d_in[0] * d_out[1] - d_in[1] * d_out[0]
        if cross < -rel_tol * float(np.linalg.norm(d_in) * np.linalg.norm(d_out)):
            return False
    return True


def point_in_convex(point: ArrayLike, poly: ArrayLike) -> bool:
    """True if the point lies strictly inside the counter-clockwise convex ring."""
    p = np.asarray(poly, dtype=np.float64)
    q = np.asarray(point, dtype=np.float64)
    edge = _next(p) - p
    rel = q - p
    return bool(np.all(edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0] > 0))


def distance_to_convex(point: ArrayLike, poly: ArrayLike) -> float:
    """Distance from a point to a convex ring's region (0 inside)."""
    p = np.asarray(poly, dtype=np.float64)
    if point_in_convex(point, p):
        return 0.0
    q = np.asarray(point, dtype=np.float64)
    ab = _next(p) - p
    t = np.clip(((q - p) * ab).sum(axis=1) / np.maximum((ab * ab).sum(axis=1), 1e-300), 0.0, 1.0)
    return float(np.linalg.norm(q - (p + t[:, None] * ab), axis=1).min())
