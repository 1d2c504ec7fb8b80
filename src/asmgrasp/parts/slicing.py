"""A mesh cut into layers of convex pieces, and each cell's pieces merged up a stack of layers.

The layers and their cross-sections come from :mod:`asmgrasp.parts.sections`. The layer's shadow
(the union of its cross-sections) is cut exactly into convex cells (Hertel-Mehlhorn,
:mod:`asmgrasp.parts.cells`); each cell becomes

* a prism, where every face of the layer is vertical (exact);
* where faces slope (chamfers, bends, fillets), the convex hull of the cell's share of the
  cross-sections just above the layer's bottom, at its middle and just below its top, placed at
  the bottom, middle and top: a chamfer keeps its slope instead of becoming a step.

Consecutive layers whose shadows lie within ``tolerance`` of their union (a spur gear's teeth are
prismatic: only the chamfer layers differ, and by less than the chamfer) form a stack cut once into
cells, and each cell's pieces up the stack are joined (:func:`merge_column`) where their hull
strays no more than ``tolerance`` from them at any height: prisms of one cell into one prism, a
chamfered tooth's lofts and the prism between them into one hull.

Where layers are merged, a round hole (a bore) becomes the regular polygon of the fewest sides
within ``tolerance`` (:func:`round_holes`: a convex piece borders one side of a hole), a bore that
runs through several stacks is held by one sleeve of pieces up through all of them
(:mod:`asmgrasp.parts.sleeves`), and a gear's cells keep its root arcs in the core
(:func:`_rooted_core`; issue 40).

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
from asmgrasp.parts.cells import convex_cells, core_cells
from asmgrasp.parts.sections import RUN, polygons, section, simplify_region, sloped_spans
from asmgrasp.parts.sleeves import region as sleeve_region
from asmgrasp.parts.sleeves import sleeves, with_sleeve
from asmgrasp.parts.solid import Hull, Piece, Prism

#: How far inside a layer (a share of the tolerance) a loft takes its end cross-sections when layers
#: are merged: a chamfer of up to 60 degrees from the vertical then moves the outline there by at
#: most ~0.4 of the tolerance.
INSET_MERGED = 0.25
#: The least such inset (m): the layers' marks are rounded to 1 um, a horizontal face may lie 0.5 um off.
MIN_INSET = 2e-6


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
    shadows = []
    for group in groups:
        raw = shapely.union_all([cuts[k].shadow for k in group]).buffer(0)
        shadow = simplify_region(raw, tolerance)
        if merge:  # merge=False: every layer sliced apart as before layers were merged, bores and all
            shadow = round_holes(shadow, raw, tolerance)
        shadows.append(shadow)
    # a bore through several stacks: its pieces run up through all of them (asmgrasp.parts.sleeves)
    regions = [(shadow, group) for shadow, group in zip(shadows, groups, strict=True)]
    for sleeve in sleeves(shadows, tolerance) if merge else []:
        for k in sleeve.stacks:
            regions[k] = (with_sleeve(regions[k][0], sleeve), regions[k][1])
        regions.append((sleeve_region(sleeve), [k for i in sleeve.stacks for k in groups[i]]))
    pieces: list[Piece] = []
    used: set[int] = set()
    for shadow, group in regions:
        for poly in polygons(shadow):
            if poly.area < 1e-9:
                continue
            outer = g2.ccw(g2.quantize(np.asarray(poly.exterior.coords)[:-1]))
            holes = [g2.quantize(np.asarray(h.coords)[:-1])[::-1] for h in poly.interiors]
            for cell in _cells(outer, holes) if merge else convex_cells(outer, holes):
                column = [(k, _cell_piece(cell, cuts[k], tolerance)) for k in group]
                found = [(k, pc) for k, pc in column if pc is not None]
                used.update(k for k, _ in found)
                pieces += merge_column([pc for _, pc in found], tolerance) if merge else [pc for _, pc in found]
    layers = [(cuts[k].q0, cuts[k].q1) for k in sorted(used)]
    return pieces, layers, [cuts[k].sloped for k in sorted(used)]


def round_holes(shadow: Any, raw: Any, tolerance: float) -> Any:
    """``shadow`` (``raw`` simplified within ``tolerance``, m) with each round hole (a bore: its
    ring in ``raw`` within ``tolerance`` of a circle) the regular polygon of the fewest sides that
    holds it and strays no more than ``tolerance`` from it. A bore's sides are its pieces around it
    (a convex piece borders one side of a hole); Douglas-Peucker keeps ~1.6 times as many: a
    4 mm bore within 0.05 mm is 20 sides, not 32 (issue 40)."""
    rounds = []
    for poly in polygons(raw):
        for ring in poly.interiors:
            xy = np.asarray(ring.coords)[:-1]
            centre = np.asarray(shapely.Polygon(ring).centroid.coords[0])  # not the corners' mean: they bunch
            radii = np.linalg.norm(xy - centre, axis=1)
            lo, hi = float(radii.min()), float(radii.max())
            if len(xy) < 8 or hi - lo > tolerance / 2 or hi >= lo + tolerance:
                continue
            sides = max(3, math.ceil(math.pi / math.acos(hi / (lo + tolerance))))
            if sides >= len(xy):
                continue
            angles = 2 * math.pi * (np.arange(sides) + 0.5) / sides
            apothem = hi * (1 + 1e-9) + 1e-9  # its sides just outside the ring's farthest corner
            corners = centre + (apothem / math.cos(math.pi / sides)) * np.column_stack([np.cos(angles), np.sin(angles)])
            rounds.append((shapely.Polygon(ring), shapely.Polygon(corners)))
    if not rounds:
        return shadow
    out = []
    for poly in polygons(shadow):
        outline, holes = shapely.Polygon(poly.exterior), []
        for ring in poly.interiors:
            hole = shapely.Polygon(ring)
            match = [new for old, new in rounds if hole.contains(old.representative_point())]
            fits = len(match) == 1 and outline.contains(match[0])
            holes.append(np.asarray((match[0].exterior if fits else ring).coords))
        out.append(shapely.Polygon(poly.exterior, holes))
    return shapely.union_all(out)


def _cells(outer: np.ndarray, holes: list[np.ndarray]) -> list[np.ndarray]:
    """The convex cells of the polygon ``outer`` with ``holes``: :func:`convex_cells`', or, around
    one hole, those of a core that keeps the roots (:func:`_rooted_core`) where they are fewer."""
    cells = convex_cells(outer, holes)
    if len(holes) == 1:
        rooted = _rooted_core(outer, holes[0])
        if rooted is not None and len(rooted) < len(cells):
            return rooted
    return cells


def _rooted_core(outer: np.ndarray, hole: np.ndarray) -> list[np.ndarray] | None:
    """A gear's cells with its root circle kept whole: the core the convex hull of the outline's
    corners nearest the hole (the farthest dropped until it lies inside the outline: the root
    circle's arcs and the fillets' feet), cut into sectors about the hole, and each lobe outside
    it (a tooth and its fillets) in its own convex pieces. :func:`convex_cells`' core is the hull
    of the reflex corners only, and leaves each root arc a sliver of its own (issue 40). None
    where that is not possible."""
    outline = g2.ccw(np.asarray(outer, dtype=np.float64))
    region = shapely.Polygon(outline, [hole])
    solid = shapely.Polygon(outline).buffer(1e-9)
    distance = np.linalg.norm(outline - np.asarray(hole, dtype=np.float64).mean(axis=0), axis=1)
    kept, core = outline, None
    for limit in np.unique(distance)[::-1]:
        kept = outline[distance <= limit]
        if len(kept) < 3:
            return None
        hull = shapely.convex_hull(shapely.MultiPoint(kept))
        if hull.geom_type == "Polygon" and hull.difference(solid).area <= 1e-12:
            core = hull
            break
    return core_cells(core, hole, region, _fewest_cells, math.inf)  # no bound: the caller compares


def _fewest_cells(ring: np.ndarray) -> list[np.ndarray]:
    """A simple polygon's convex pieces: Hertel-Mehlhorn's, or, where fewer, those of the polygon
    first cut along a diagonal between two of its reflex corners (that resolves both; a tooth's
    base between its two fillets is such a cut, which Hertel-Mehlhorn's triangulation may miss)."""
    best = g2.convex_decomposition(ring)
    reflex = np.flatnonzero(g2.turn_cross(ring) < 0).tolist()
    if len(best) <= 2 or len(reflex) < 2:
        return best
    inside = shapely.Polygon(ring)
    n = len(ring)
    for i, j in itertools.combinations(reflex, 2):
        if (j - i) % n in (1, n - 1):
            continue
        a, b = ring[i], ring[j]
        inner = shapely.LineString([a + 1e-6 * (b - a), b - 1e-6 * (b - a)])
        if not inside.contains(inner):
            continue
        halves = [ring[i : j + 1], np.concatenate([ring[j:], ring[: i + 1]])]
        cells = [c for half in halves for c in g2.convex_decomposition(half)]
        if len(cells) < len(best):
            best = cells
    return best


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
