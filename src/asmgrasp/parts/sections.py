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
        outer = shapely.Polygon(poly.exterior).simplify(tolerance)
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
