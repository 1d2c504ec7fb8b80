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
from asmgrasp.parts.cells import convex_cells
from asmgrasp.parts.sections import RUN, polygons, section, simplify_region, sloped_spans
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
