"""A mesh's cross-sections and the layers they are taken in.

The heights of the mesh's horizontal faces split it into layers; where faces slope, their height
range is cut into layers of at most ``max_layer`` (:func:`levels`). A cross-section is a region of
polygons with holes (:func:`section`), simplified within ``tolerance`` (:func:`simplify_region`:
Douglas-Peucker on each ring; a hole only ever grows, so a bore never narrows, and a tessellated
circle of 64 or 128 facets becomes the ~20 that the tolerance needs). The layers' cross-sections
become convex pieces in :mod:`asmgrasp.parts.slicing`.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import shapely

from asmgrasp.parts import geometry2d as g2

#: A face is horizontal (vertical) when the vertical part of its unit normal is above 1 - this (below it).
LEVEL = 1e-3
#: How far (m) a face must move the cross-section's edge over its height to count as sloped (at least).
RUN = 1e-5


def levels(mesh: Any, max_layer: float, run: float = RUN) -> list[float]:
    """Layer boundaries: the heights of horizontal faces and the ends of the height ranges that
    sloped faces cover; those ranges are cut into layers of at most ``max_layer``, the rest
    (vertical faces only between two levels) stays one layer however tall; ``run``: see
    :func:`sloped_faces`."""
    spans = sloped_spans(mesh, run)
    z = mesh.triangles[:, :, 2]
    flat = np.abs(mesh.face_normals[:, 2]) > 1 - LEVEL
    top = round(float(z.max()), 6)
    marks = {0.0, top} | set(np.round(z[flat].mean(axis=1), 6).tolist()) | {round(v, 6) for span in spans for v in span}
    out = sorted(v for v in marks if 0.0 <= v <= top)
    result = [out[0]]
    for a, b in itertools.pairwise(out):
        inside = any(lo - 1e-6 <= a and b <= hi + 1e-6 for lo, hi in spans)  # the marks are rounded to 1 um
        steps = max(1, int(np.ceil((b - a) / max_layer - 1e-9))) if inside else 1
        result += [a + (b - a) * k / steps for k in range(1, steps + 1)]
    return [v for i, v in enumerate(result) if i == 0 or v - result[i - 1] > 1e-5]


def sloped_faces(mesh: Any, run: float = RUN) -> np.ndarray:
    """Which faces slope: neither horizontal nor vertical, and moving the cross-section's edge
    by more than ``run`` (m) over their height (the spread of their corners along the horizontal
    part of their normal); the slivers CSG leaves on a faceted wall lean but move nothing."""
    normals = np.asarray(mesh.face_normals)
    tilted = (np.abs(normals[:, 2]) > LEVEL) & (np.abs(normals[:, 2]) <= 1 - LEVEL)
    across = normals[:, :2] / np.maximum(np.linalg.norm(normals[:, :2], axis=1, keepdims=True), 1e-300)
    reach = np.einsum("fkj,fj->fk", np.asarray(mesh.triangles)[:, :, :2], across)
    return tilted & (np.ptp(reach, axis=1) > run)


def sloped_spans(mesh: Any, run: float = RUN) -> list[list[float]]:
    """The union of the sloped faces' height ranges (m), as sorted [lo, hi] intervals."""
    z = mesh.triangles[:, :, 2]
    sloped = sloped_faces(mesh, run)
    spans: list[list[float]] = []
    for lo, hi in sorted(zip(z[sloped].min(axis=1).tolist(), z[sloped].max(axis=1).tolist(), strict=True)):
        if spans and lo <= spans[-1][1] + 1e-9:
            spans[-1][1] = max(spans[-1][1], hi)
        else:
            spans.append([lo, hi])
    return spans


def section(mesh: Any, z: float) -> Any:
    """The cross-section at height ``z`` as shapely polygons with holes (world x, y)."""
    path = mesh.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
    if path is None:
        return shapely.Polygon()
    flat, _ = path.to_2D(to_2D=np.eye(4))  # keep x and y as they are
    region: Any = shapely.Polygon()
    for ring in flat.polygons_closed:  # filled closed loops; even-odd: nested loops alternate solid, hole
        if ring is not None and not ring.is_empty:
            region = region.symmetric_difference(ring.buffer(0))
    return region.buffer(0)


def polygons(region: Any) -> list[shapely.Polygon]:
    if region.is_empty:
        return []
    if region.geom_type == "Polygon":
        return [region]
    return [g for g in getattr(region, "geoms", []) if g.geom_type == "Polygon" and not g.is_empty]


def simplify_region(region: Any, tolerance: float) -> Any:
    """``region`` with each ring simplified within ``tolerance`` (m) (Douglas-Peucker); holes grown
    until they hold their original (a bore stays at least as wide as the mesh's)."""
    out = []
    for poly in polygons(region):
        if poly.area < 1e-12:
            continue
        outer = straighten_coves(shapely.Polygon(poly.exterior).simplify(tolerance), poly.exterior, tolerance)
        holes = []
        for ring in poly.interiors:
            original = shapely.Polygon(ring)
            simple = original.simplify(tolerance)
            if simple.is_empty or simple.area <= 0:
                holes.append(original)
                continue
            coords = np.asarray(ring.coords)[:-1]
            outside = ~shapely.contains_xy(simple, coords[:, 0], coords[:, 1])
            if outside.any():
                reach = float(shapely.distance(simple.exterior, shapely.points(coords[outside])).max())
                simple = simple.buffer(reach * 1.001 + 1e-9, join_style="mitre", mitre_limit=4.0)
            holes.append(simple)
        out.append(outer.difference(shapely.union_all(holes)) if holes else outer)
    return shapely.union_all(out) if out else shapely.Polygon()


def straighten_coves(outer: Any, raw: Any, tolerance: float) -> Any:
    """The simplified outline ``outer`` with each cove (three reflex corners in a row: a root
    fillet) drawn with one side fewer where that strays no more than ``tolerance`` (m) from the
    mesh's outline ``raw``. Douglas-Peucker keeps its corners on the outline, so a cove deeper than
    the tolerance keeps two sides, and each reflex corner costs a convex cell. Here the middle
    corner is dropped and the cove drawn as the chord between its neighbours moved half the cove's
    depth into it, each end sliding along its neighbouring side: that strays half as far, on both
    sides (a root fillet of 0.3 modules turning 80 degrees is about 0.07 modules deep). A gear's
    tooth then needs two convex cells, not three (issue 40)."""
    if outer.geom_type != "Polygon" or outer.is_empty:
        return outer
    ring = np.asarray(outer.exterior.coords)[:-1]
    if len(ring) < 6:
        return outer
    if not outer.exterior.is_ccw:
        ring = ring[::-1]
    line = shapely.LinearRing(raw)
    points = np.asarray(line.coords)
    k, kept, changed = 0, set(), False  # kept: the coves that stay as they are (their middle corner)
    while k < len(ring) and len(ring) >= 6:
        n = len(ring)
        a0, a, m, b, b1 = (ring[(k + d) % n] for d in (-2, -1, 0, 1, 2))
        if g2.turn_cross(np.array([a0, a, m, b, b1]))[1:4].max() < 0 and tuple(m) not in kept:  # a, m, b reflex
            ends = _chord_ends(a0, a, m, b, b1, tolerance)
            if ends is not None:
                new = np.array([*(ring[(k + 2 + j) % n] for j in range(n - 3)), *ends])  # b1 .. a0, then a', b'
                if _within(new, np.array([a0, *ends, b1]), np.array([a0, a, m, b, b1]), line, points, tolerance):
                    ring, k, changed = new, 0, True
                    continue
            kept.add(tuple(m))
        k += 1
    return shapely.Polygon(ring) if changed else outer


def _chord_ends(
    a0: np.ndarray, a: np.ndarray, m: np.ndarray, b: np.ndarray, b1: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """Where the chord a-b moved half of m's depth towards m meets the lines a0-a and b-b1 (None
    where it meets them far off: sides nearly parallel to it)."""
    d = b - a
    normal = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-15)
    depth = float(normal @ (m - a))
    if depth < 0:
        normal, depth = -normal, -depth
    offset = float(normal @ a) + depth / 2
    out = []
    for p, q in ((a0, a), (b1, b)):
        u = q - p
        along = float(normal @ u)
        if abs(along) < 1e-12:
            return None
        t = (offset - float(normal @ p)) / along
        x = p + t * u
        if np.hypot(*(x - q)) > 20 * tolerance:
            return None
        out.append(x)
    return out[0], out[1]


def _within(ring: np.ndarray, path: np.ndarray, old: np.ndarray, line: Any, points: np.ndarray, tolerance: float) -> bool:
    """Whether the outline ``ring``, its changed ``path`` in place of ``old``, stays within
    ``tolerance`` of the mesh's outline ``line`` (its vertices ``points``) both ways there."""
    polygon = shapely.Polygon(ring)
    if not polygon.is_valid:
        return False
    step = tolerance / 4
    dense = [
        p + f * (q - p)
        for p, q in itertools.pairwise(path)
        for f in np.linspace(0.0, 1.0, max(2, int(np.hypot(*(q - p)) / step) + 1))
    ]
    zone = shapely.union_all([shapely.LineString(path), shapely.LineString(old)]).buffer(2 * tolerance)
    nearby = shapely.clip_by_rect(line, *zone.bounds)  # a point of the path farther than that is out anyway
    if nearby.is_empty or float(shapely.distance(shapely.points(np.array(dense)), nearby).max()) > tolerance:
        return False
    x0, y0, x1, y1 = zone.bounds
    box = points[(points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)]
    local = box[shapely.contains_xy(zone, box[:, 0], box[:, 1])]
    return len(local) == 0 or float(shapely.distance(shapely.points(local), polygon.exterior).max()) <= tolerance
