"""A mesh cut into layers of convex pieces, and the top-down height maps that measure the result.

The heights of the mesh's horizontal faces split it into layers; where faces slope, their height
range is cut into layers of at most ``max_layer`` (:func:`levels`). Each layer's cross-sections are
polygons with holes, simplified within ``tolerance`` (:func:`simplify_region`: Douglas-Peucker on
each ring; a hole only ever grows, so a bore never narrows, and a tessellated circle of 64 or 128
facets becomes the ~20 that the tolerance needs). The layer's shadow (the union of its
cross-sections) is cut exactly into convex cells (Hertel-Mehlhorn); each cell becomes

* a prism, where every face of the layer is vertical (exact);
* where faces slope (chamfers, bends, fillets), the convex hull of the cell's share of the
  cross-sections just above the layer's bottom, at its middle and just below its top, placed at
  the bottom, middle and top: a chamfer keeps its slope instead of becoming a step.

Consecutive layers whose shadows lie within ``tolerance`` of their union (a spur gear's teeth are
prismatic: only the chamfer layers differ, and by less than the chamfer) form a stack cut once into
cells, and each cell's pieces up the stack are joined (:func:`merge_column`) where their hull
strays no more than ``tolerance`` from them at any height: prisms of one cell into one prism, a
chamfered tooth's lofts and the prism between them into one hull.

The pieces cannot overlap: each lies inside its cell's column and its stack.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import GeometryError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.solid import Hull, Piece, Prism

#: A face is horizontal (vertical) when the vertical part of its unit normal is above 1 - this (below it).
LEVEL = 1e-3
#: How far (m) a face must move the cross-section's edge over its height to count as sloped (at least).
RUN = 1e-5
#: How far inside a layer (a share of the tolerance) a loft takes its end cross-sections when layers
#: are merged: a chamfer of up to 60 degrees from the vertical then moves the outline there by at
#: most ~0.4 of the tolerance.
INSET_MERGED = 0.25
#: The least such inset (m): the layers' marks are rounded to 1 um, a horizontal face may lie 0.5 um off.
MIN_INSET = 2e-6
#: (triangle, pixel) pairs per chunk of a height map (each pair holds ~20 float64 temporaries).
_PAIRS = 200_000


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


def slice_mesh(
    mesh: Any, boundaries: list[float], tolerance: float, merge: bool = True
) -> tuple[list[Piece], list[tuple[float, float]], list[bool]]:
    """The convex pieces of each layer between consecutive ``boundaries`` (see the module
    docstring), the layers, and whether each was sloped (its pieces hulls). Faces that move the
    cross-section by less than ``tolerance`` count as vertical. ``merge``: consecutive layers whose
    shadows lie within ``tolerance`` of each other are cut into the same cells, and each cell's
    pieces up that stack become one piece where their hull strays no more than ``tolerance`` from
    them (:func:`merge_column`): a chamfered tooth is one hull instead of one per layer."""
    spans = sloped_spans(mesh, max(tolerance, RUN))
    inset = INSET_MERGED if merge else None
    cuts = [_layer_cuts(mesh, z0, z1, spans, inset, tolerance) for z0, z1 in itertools.pairwise(boundaries)]
    groups = _stacks(cuts, tolerance) if merge else [[k] for k in range(len(cuts))]
    pieces: list[Piece] = []
    used: set[int] = set()
    for group in groups:
        shadow = simplify_region(shapely.union_all([cuts[k].shadow for k in group]).buffer(0), tolerance)
        for poly in polygons(shadow):
            if poly.area < 1e-9:
                continue
            outer = g2.ccw(g2.quantize(np.asarray(poly.exterior.coords)[:-1]))
            holes = [g2.quantize(np.asarray(h.coords)[:-1])[::-1] for h in poly.interiors]
            for cell in convex_cells(outer, holes):
                column = [(k, _cell_piece(cell, cuts[k], tolerance)) for k in group]
                found = [(k, pc) for k, pc in column if pc is not None]
                used.update(k for k, _ in found)
                pieces += merge_column([pc for _, pc in found], tolerance) if merge else [pc for _, pc in found]
    layers = [(cuts[k].q0, cuts[k].q1) for k in sorted(used)]
    return pieces, layers, [cuts[k].sloped for k in sorted(used)]


@dataclass(frozen=True)
class _Layer:
    """One layer's cross-sections: its quantised bottom and top (m), whether its faces slope, the
    cross-sections a loft takes (just above the bottom, the middle, just below the top) at the
    heights it places them, and its shadow (their union; the middle section where it is vertical)."""

    q0: float
    q1: float
    sloped: bool
    cuts: tuple[Any, ...]
    heights: tuple[float, ...]
    shadow: Any


def _layer_cuts(
    mesh: Any, z0: float, z1: float, spans: list[list[float]], inset: float | None = None, tolerance: float = 0.0
) -> _Layer:
    """The layer between ``z0`` and ``z1`` (m). A loft takes its end cross-sections 2% of the
    layer's height inside it; with ``inset`` (a share of ``tolerance``) at most that far, and at
    least :data:`MIN_INSET`: a 30 degree chamfer 2% into a 1.8 mm layer has moved the outline 0.06
    mm, more than the tolerance, and its layer would not stack with the straight one above."""
    q0, q1 = float(g2.quantize(np.array(z0))), float(g2.quantize(np.array(z1)))
    sloped = any(lo < z1 - 1e-7 and hi > z0 + 1e-7 for lo, hi in spans)
    if not sloped:
        middle = section(mesh, (z0 + z1) / 2)
        return _Layer(q0, q1, False, (middle,), ((q0 + q1) / 2,), middle)
    eps = 0.02 * (z1 - z0)
    if inset is not None:
        eps = min(eps, max(MIN_INSET, inset * tolerance))
    cuts = tuple(section(mesh, z) for z in (z0 + eps, (z0 + z1) / 2, z1 - eps))
    return _Layer(q0, q1, True, cuts, (q0, (q0 + q1) / 2, q1), shapely.union_all(cuts).buffer(0))


def _stacks(layers: list[_Layer], tolerance: float) -> list[list[int]]:
    """Runs of consecutive layers whose shadows all lie within ``tolerance`` of their union (holes
    included: the union's bore is the narrowest), so that one cut into cells serves them all."""
    groups: list[list[int]] = []
    union: Any = None
    for k, layer in enumerate(layers):
        if groups and not layer.shadow.is_empty:
            joined = shapely.union_all([union, layer.shadow]).buffer(0)
            members = [layers[j].shadow for j in groups[-1]] + [layer.shadow]
            if all(joined.difference(m.buffer(tolerance, join_style="round")).area <= 1e-12 for m in members):
                groups[-1].append(k)
                union = joined
                continue
        groups.append([k])
        union = layer.shadow
    return groups


def _cell_piece(cell: np.ndarray, layer: _Layer, tolerance: float) -> Piece | None:
    """The layer's piece in the convex ``cell``: its prism where the layer's faces are vertical,
    else the loft of its cross-sections' share of the cell (None where that has no volume)."""
    if not layer.sloped:
        return Prism(cell, layer.q0, layer.q1)
    return _loft(shapely.Polygon(cell), list(layer.cuts), layer.heights, tolerance)


def merge_column(pieces: list[Piece], tolerance: float) -> list[Piece]:
    """Consecutive pieces of one cell's column (bottom to top, each in its own layer) joined into
    one where their hull lies within ``tolerance`` (m) of them at every height (:func:`hull_excess`):
    prisms of the same cell exactly, lofts with the prisms between them as one hull. Greedy from
    the bottom: a run grows until the next piece would take its hull too far."""
    out: list[Piece] = []
    run: list[Piece] = []
    for piece in pieces:
        joined = _joined([*run, piece], tolerance) if run else piece
        if joined is None:
            out.append(_joined(run, tolerance) if len(run) > 1 else run[0])  # type: ignore[arg-type]
            run = [piece]
        else:
            run.append(piece)
    if run:
        out.append(_joined(run, tolerance) if len(run) > 1 else run[0])  # type: ignore[arg-type]
    return out


def _joined(run: list[Piece], tolerance: float) -> Piece | None:
    """The one piece ``run`` becomes (a prism where they are all prisms of one polygon), or None
    where their hull would stray more than ``tolerance`` or two of them do not touch."""
    if any(abs(a.z1 - b.z0) > 1e-9 for a, b in itertools.pairwise(run)):
        return None  # a layer without material in the cell between them: a hull would bridge it
    if all(isinstance(p, Prism) for p in run) and all(np.array_equal(p.polygon, run[0].polygon) for p in run):
        return Prism(run[0].polygon, run[0].z0, run[-1].z1)
    try:
        hull = Hull(np.concatenate([p.vertices() for p in run]))
    except GeometryError:
        return None
    return hull if hull_excess(hull, run) <= tolerance else None


def hull_excess(hull: Hull, pieces: list[Piece]) -> float:
    """How far (m) ``hull`` reaches beyond the stacked convex ``pieces`` it holds: the largest
    distance from a corner of its cross-section to theirs, at every height where a corner of the
    hull or of a piece lies (between those heights both cross-sections move linearly, so the
    largest distance is at one of them); at a height two pieces share, to either's."""
    heights = np.unique(np.round(np.concatenate([hull.points[:, 2], *[p.vertices()[:, 2] for p in pieces]]), 12))
    worst = 0.0
    for z in heights.tolist():
        inside = [p for p in pieces if p.z0 - 1e-12 <= z <= p.z1 + 1e-12]
        if not inside:
            return math.inf  # a gap between the pieces: the hull would bridge it
        outline = convex_section(hull.points, z)
        if outline is None:
            continue
        theirs = shapely.union_all([convex_section(p.vertices(), z) for p in inside])
        reach = shapely.distance(theirs, shapely.points(np.asarray(shapely.get_coordinates(outline))))
        worst = max(worst, float(np.max(reach)))
    return worst


def convex_section(points: np.ndarray, z: float) -> Any:
    """The cross-section at height ``z`` of the convex hull of ``points`` (n, 3), as a shapely
    geometry (a polygon, or a segment or point where it is thin); None where it misses it."""
    pts = np.asarray(points, dtype=np.float64)
    level = np.abs(pts[:, 2] - z) <= 1e-12
    below, above = pts[(pts[:, 2] < z) & ~level], pts[(pts[:, 2] > z) & ~level]
    found = [pts[level, :2]]
    if len(below) and len(above):
        b, a = np.repeat(below, len(above), axis=0), np.tile(above, (len(below), 1))
        t = ((z - b[:, 2]) / (a[:, 2] - b[:, 2]))[:, None]
        found.append(b[:, :2] + t * (a[:, :2] - b[:, :2]))
    xy = np.concatenate(found)
    if not len(xy):
        return None
    return shapely.MultiPoint(xy).convex_hull


def convex_cells(outer: np.ndarray, holes: list[np.ndarray]) -> list[np.ndarray]:
    """Convex polygons that partition the polygon ``outer`` with ``holes`` exactly: Hertel-Mehlhorn
    on its triangulation, or, around a single convex hole (a bore), the fewer of that and of
    sectors cut by rays from each of the hole's corners outwards along its bisector (each sector
    Hertel-Mehlhorn'd in turn; a convex piece can border only one edge of a hole, so sectors reach
    that bound where the outline is convex: an annulus of n facets in n pieces), and of a core
    (the hull of the outline's reflex corners: a gear's root polygon) in sectors with each lobe (a
    tooth) apart."""
    plain = g2.convex_decomposition(outer, holes or None)
    if len(holes) != 1 or len(plain) <= len(holes[0]):
        return plain
    best = min((plain, _sectors(outer, holes[0], plain), _core_and_lobes(outer, holes[0], plain)), key=len)
    return best


def _core_and_lobes(outer: np.ndarray, hole: np.ndarray, plain: list[np.ndarray]) -> list[np.ndarray]:
    """The core (the convex hull of the outline's reflex corners: a gear's root polygon) around the
    hole, cut into sectors, and each lobe outside it (a tooth) in its own convex pieces; ``plain``
    unless the core holds the hole and lies inside the outline."""
    outline = g2.ccw(np.asarray(outer, dtype=np.float64))
    reflex = outline[g2.turn_cross(outline) < 0]
    if len(reflex) < 3:
        return plain
    region = shapely.Polygon(outline, [hole])
    solid = shapely.Polygon(outline).buffer(1e-9)
    distance = np.linalg.norm(reflex - np.asarray(hole, dtype=np.float64).mean(axis=0), axis=1)
    core = None
    while len(reflex) >= 3:  # the farthest reflex corners go until the hull lies inside the outline
        hull = shapely.convex_hull(shapely.MultiPoint(reflex))
        if hull.geom_type == "Polygon" and hull.difference(solid).area <= 1e-12:
            core = hull
            break
        keep = distance < distance.max() - 1e-6
        reflex, distance = reflex[keep], distance[keep]
    if core is None or not shapely.Polygon(hole).buffer(-1e-9).within(core):
        return plain
    corner = g2.ccw(g2.quantize(np.asarray(core.exterior.coords)[:-1]))
    cells = convex_cells(corner, [hole])
    for lobe in polygons(region.difference(shapely.Polygon(corner))):
        if lobe.area < 1e-12:
            continue
        if lobe.interiors:
            return plain
        cells += g2.convex_decomposition(g2.ccw(g2.quantize(np.asarray(lobe.exterior.coords)[:-1])))
        if len(cells) >= len(plain):
            return plain
    if abs(sum(shapely.Polygon(c).area for c in cells) - region.area) > 1e-7 * region.area:
        return plain  # the pieces must tile the region
    return cells


def _sectors(outer: np.ndarray, hole: np.ndarray, plain: list[np.ndarray]) -> list[np.ndarray]:
    """Sectors cut by rays from each corner of the (convex) hole along its bisector, each in its own
    convex pieces; ``plain`` where that is not fewer or not possible."""
    ring = g2.ccw(np.asarray(hole, dtype=np.float64))
    if not g2.is_convex(ring):
        return plain
    edges = np.roll(ring, -1, axis=0) - ring
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])  # outward of a counter-clockwise hole
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    bisector = normals + np.roll(normals, 1, axis=0)  # at vertex k: edges k - 1 and k
    bisector /= np.maximum(np.linalg.norm(bisector, axis=1, keepdims=True), 1e-300)
    reach = 4.0 * float(np.ptp(outer, axis=0).max()) + 1.0
    far = ring + reach * bisector
    region = shapely.Polygon(outer, [ring[::-1]])
    cells: list[np.ndarray] = []
    n = len(ring)
    for k in range(n):
        wedge = shapely.Polygon([ring[k], far[k], far[(k + 1) % n], ring[(k + 1) % n]])
        if not wedge.is_valid:
            return plain
        for poly in polygons(region.intersection(wedge)):
            if poly.area < 1e-12:
                continue
            if poly.interiors:
                return plain
            part = g2.ccw(g2.quantize(np.asarray(poly.exterior.coords)[:-1]))
            cells += g2.convex_decomposition(part)
            if len(cells) >= len(plain):
                return plain
    if abs(sum(shapely.Polygon(c).area for c in cells) - region.area) > 1e-7 * region.area:
        return plain  # the sectors must tile the region
    return cells


def _loft(cell: shapely.Polygon, cuts: list[Any], heights: tuple[float, ...], tolerance: float) -> Hull | None:
    """The hull of the cell's share of each cross-section (simplified within ``tolerance``) at its
    height; None if it has no volume."""
    points = []
    for cut, z in zip(cuts, heights, strict=True):
        for poly in polygons(cut.intersection(cell).simplify(tolerance)):
            ring = np.asarray(poly.exterior.coords)[:-1]
            points.append(np.column_stack([ring, np.full(len(ring), z)]))
    if not points:
        return None
    try:
        return Hull(np.concatenate(points))
    except GeometryError:
        return None  # a sliver with no volume


def mesh_heights(mesh: Any, pixels: int, pixel_size: float, centre: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The mesh's top-down height map (m; 0 where it is absent) on the same grid as
    :class:`~asmgrasp.sim.depth.PlaneDepthCamera` centred at ``centre`` (x, y): the highest triangle
    over each pixel centre (exact, barycentric), vectorised over (triangle, pixel) pairs within
    each triangle's bounds."""
    return triangle_heights(np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)], pixels, pixel_size, centre)


def triangle_heights(
    triangles: np.ndarray, pixels: int, pixel_size: float, centre: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """The top-down height map of triangles (k, 3, 3) as :func:`mesh_heights` describes."""
    n, s = pixels, pixel_size
    half = (n - 1) / 2
    tri = np.asarray(triangles, dtype=np.float64) - np.array([centre[0], centre[1], 0.0])
    lo, hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    c0 = np.clip(np.ceil(lo[:, 0] / s + half), 0, n).astype(np.int64)
    c1 = np.clip(np.floor(hi[:, 0] / s + half), -1, n - 1).astype(np.int64)
    r0 = np.clip(np.ceil(half - hi[:, 1] / s), 0, n).astype(np.int64)
    r1 = np.clip(np.floor(half - lo[:, 1] / s), -1, n - 1).astype(np.int64)
    ncol = np.maximum(c1 - c0 + 1, 0)
    counts = ncol * np.maximum(r1 - r0 + 1, 0)
    height = np.zeros(n * n)
    cum = np.cumsum(counts)
    chunks = np.split(np.arange(len(tri)), np.searchsorted(cum, np.arange(_PAIRS, int(cum[-1]) if len(cum) else 0, _PAIRS)))
    for part in chunks:  # at most _PAIRS (triangle, pixel) pairs and one triangle's at a time: memory stays small
        cnt = counts[part]
        total = int(cnt.sum())
        if not total:
            continue
        t = np.repeat(part, cnt)
        local = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        col = c0[t] + local % ncol[t]
        row = r0[t] + local // ncol[t]
        x = (col - half) * s
        y = -(row - half) * s
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            u = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / det
            v = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
            inside = (np.abs(det) > 1e-18) & (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12)
            z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
        np.maximum.at(height, (row * n + col)[inside], z[inside])
    return height.reshape(n, n)


def piece_triangles(pieces: list[Piece]) -> np.ndarray:
    """Triangles (k, 3, 3) whose highest point over every x, y is the pieces' top: each prism's top
    face (its sides are vertical) and every face of each hull."""
    from scipy.spatial import ConvexHull

    out = []
    for pc in pieces:
        if isinstance(pc, Prism):
            top = np.column_stack([pc.polygon, np.full(len(pc.polygon), pc.z1)])
            fan = np.arange(1, len(top) - 1)
            out.append(np.stack([np.broadcast_to(top[0], (len(fan), 3)), top[fan], top[fan + 1]], axis=1))
        else:
            out.append(pc.points[ConvexHull(pc.points).simplices])
    return np.concatenate(out)


def height_error(mesh: Any, pieces: list[Piece]) -> tuple[float, float]:
    """Mean |height| difference (m) between the pieces' and the mesh's top-down height maps, over
    the pixels either covers, and the share of those pixels that differ by more than 0.1 mm, on a
    grid of 0.5 mm (coarser above 256 mm) whose centres are offset by an odd fraction of a pixel
    (so that no pixel centre lies exactly on a CAD edge, where the two maps would disagree by a
    tie). Both maps are exact (barycentric over triangles), independent of the depth renderer."""
    extent = float(np.abs(mesh.bounds[:, :2]).max()) * 2 + 0.002
    size = max(0.0005, extent / 512)
    n = int(min(512, max(8, np.ceil(extent / size))))
    centre = (0.3137 * size, 0.1729 * size)
    truth = mesh_heights(mesh, n, size, centre)
    seen = triangle_heights(piece_triangles(pieces), n, size, centre)
    diff = np.abs(seen - truth)[(truth > 0) | (seen > 0)]
    return (float(diff.mean()), float((diff > 1e-4).mean())) if len(diff) else (0.0, 0.0)


def clear_bore(pieces: list[Piece], axis_xy: np.ndarray) -> float:
    """The widest vertical peg (m, diameter) on the axis at ``axis_xy`` that no piece meets."""
    return 2.0 * min(g2.distance_to_convex(axis_xy, pc.polygon) for pc in pieces)
