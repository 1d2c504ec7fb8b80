"""A polygon with holes cut exactly into convex cells (the cells a layer's pieces stand on).

Hertel-Mehlhorn on its triangulation, or, around a single convex hole (a bore), whichever is
fewer of that, of sectors cut outwards from the hole's corners, and of a core (a gear's root
polygon) in sectors with each lobe (a tooth) apart (:func:`convex_cells`). Coordinates in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import shapely

from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.sections import polygons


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
    cells = core_cells(core, hole, region, g2.convex_decomposition, len(plain))
    return plain if cells is None else cells


def core_cells(
    core: Any, hole: np.ndarray, region: Any, lobe_cells: Callable[[np.ndarray], list[np.ndarray]], most: float
) -> list[np.ndarray] | None:
    """``region`` (a polygon with the one ``hole``) cut as a ``core`` (shapely, convex; None: no
    core) in sectors about the hole (:func:`convex_cells`) and each lobe outside it in
    ``lobe_cells``' convex pieces; None where the core does not hold the hole, a lobe has a hole, the
    cells reach ``most`` or do not tile the region."""
    if core is None or not shapely.Polygon(hole).buffer(-1e-9).within(core):
        return None
    corner = g2.ccw(g2.quantize(np.asarray(core.exterior.coords)[:-1]))
    cells = convex_cells(corner, [hole])
    for lobe in polygons(region.difference(shapely.Polygon(corner))):
        if lobe.area < 1e-12:
            continue
        if lobe.interiors:
            return None
        cells += lobe_cells(g2.ccw(g2.quantize(np.asarray(lobe.exterior.coords)[:-1])))
        if len(cells) >= most:
            return None
    if abs(sum(shapely.Polygon(c).area for c in cells) - region.area) > 1e-7 * region.area:
        return None  # the pieces must tile the region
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
