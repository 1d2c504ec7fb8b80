"""The fixture's mating features: where a part goes, read from the fixture's cross-sections.

Both solids are read as stacks of horizontal cross-sections (:class:`Layer`: layers between the
heights of their horizontal faces, sloped faces cut finer: :func:`asmgrasp.parts.sections.levels`),
in the fixture frame (z up, the table at z = 0) and the part frame (bottom at z = 0).

A *feature* is where a part goes (:func:`features`), nearest the fixture's centre first:

* ``hole``: a hole of a cross-section (a round or prismatic hole, a slot, a socket), open at the
  top; the part rests on its floor (a through hole: on the table);
* ``pins``: one or more convex bosses standing on the fixture, alike in height and width (a
  shaft, dowel pins); the part rests on what they stand on;
* ``pocket``: the open side of a wall that is not convex (a jig's three walls, a U); the part
  rests on the walls' floor.

Where the part sits in a feature is :mod:`asmgrasp.tasks.seat`'s. Units: metres and radians.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import InputError
from asmgrasp.parts.sections import levels, polygons, section

#: The layers' greatest height where faces slope, m.
MAX_LAYER = 0.001
#: A feature smaller than this across (m) is a detail of the fixture, not a place for a part.
MIN_FEATURE = 0.001
#: A boss is convex enough to be a pin or a shaft when it fills this much of its convex hull.
CONVEX = 0.85
#: Heights (m) within which two bosses stand alike (a pattern of pins).
SAME_HEIGHT = 1e-4
#: Widths (m) within which two bosses are alike: a board of pegs of different sizes is one feature per peg.
SAME_WIDTH = 1e-4


@dataclass(frozen=True)
class Layer:
    """A solid's cross-section (shapely) over [z0, z1], m."""

    z0: float
    z1: float
    region: Any


@dataclass(frozen=True)
class Feature:
    """Where a part goes in the fixture (fixture frame, m, rad).

    Attributes:
        kind: "hole", "pins" or "pocket".
        centre: (x, y) of its axis; ``yaw`` its long side's direction (0 for a round one).
        top: the entrance's height; ``floor`` where the part's bottom rests.
        region: the free space a part goes into (hole, pocket) or the bosses (pins), at its narrowest.
        width: its narrowest width across (a hole's, a pin's), m.
        round: whether it fixes no yaw (a round hole, one round shaft).
    """

    kind: str
    centre: tuple[float, float]
    yaw: float
    top: float
    floor: float
    region: Any
    width: float
    round: bool

    def describe(self) -> str:
        what = {"hole": "a hole", "pins": "bosses (a shaft or pins)", "pocket": "a pocket between walls"}[self.kind]
        return (
            f"{what} {self.width * 1e3:.2f} mm wide at ({self.centre[0] * 1e3:.2f}, {self.centre[1] * 1e3:.2f}) mm, "
            f"its entrance at {self.top * 1e3:.2f} mm, its floor at {self.floor * 1e3:.2f} mm"
        )


def layers(mesh: Any) -> list[Layer]:
    """A trimesh solid's layers (bottom first)."""
    bounds = levels(mesh, MAX_LAYER)
    out = []
    for a, b in itertools.pairwise(bounds):
        region = section(mesh, (a + b) / 2)
        if not region.is_empty:
            out.append(Layer(a, b, region))
    return out


def long_axis(region: Any) -> tuple[float, bool]:
    """The direction of a region's long side (rad, in [0, pi)) and whether it is round."""
    rect = region.minimum_rotated_rectangle
    pts = np.asarray(rect.exterior.coords)[:4] if rect.geom_type == "Polygon" else np.zeros((4, 2))
    sides = [pts[1] - pts[0], pts[2] - pts[1]]
    lengths = [float(np.hypot(*v)) for v in sides]
    long = sides[int(np.argmax(lengths))]
    circle = shapely.minimum_bounding_radius(region)
    roundish = region.area >= 0.97 * math.pi * circle**2
    return (0.0 if roundish else math.atan2(long[1], long[0]) % math.pi), bool(roundish)


def _width(region: Any) -> float:
    return 2.0 * float(shapely.maximum_inscribed_circle(region, 1e-6).length) if not region.is_empty else 0.0


def _holes(stack: list[Layer]) -> list[Feature]:
    """Holes open at the top: tracked down from the layer where they open."""
    out = []
    for k, layer in enumerate(stack):
        above = stack[k + 1].region if k + 1 < len(stack) else shapely.Polygon()
        for poly in polygons(layer.region):
            for ring in poly.interiors:
                hole = shapely.Polygon(ring)
                if _width(hole) < MIN_FEATURE or (not above.is_empty and above.intersects(hole.buffer(-1e-6))):
                    continue  # too small, or not open at the top (it continues above, or it is a closed cavity)
                narrowest, floor = hole, 0.0
                for below in reversed(stack[:k]):
                    inner = [shapely.Polygon(r) for p in polygons(below.region) for r in p.interiors]
                    match = [h for h in inner if h.intersects(hole.representative_point())]
                    if not match:
                        floor = below.z1
                        break
                    narrowest = narrowest.intersection(match[0]) if match[0].area < narrowest.area else narrowest
                yaw, roundish = long_axis(narrowest)
                c = narrowest.centroid
                out.append(Feature("hole", (c.x, c.y), yaw, layer.z1, floor, narrowest, _width(narrowest), roundish))
    return out


def _filled(region: Any) -> Any:
    return shapely.union_all([shapely.Polygon(g.exterior) for g in polygons(region)])


def _boss_down(stack: list[Layer], k: int, poly: Any) -> tuple[float, Any] | None:
    """Follow a top polygon of layer ``k`` down to what it stands on: (its floor, its widest
    polygon), or None when it is the fixture's body (nothing wider below it)."""
    body, floor = shapely.Polygon(poly.exterior), stack[k].z0
    for lower in reversed(stack[:k]):
        under = [g for g in polygons(_filled(lower.region)) if g.intersects(body.representative_point())]
        if not under:
            return None  # it overhangs: a roof, not a boss
        if under[0].area > 3.0 * body.area:
            return floor, body
        body, floor = (under[0] if under[0].area > body.area else body), lower.z0
    return None


def _bosses(stack: list[Layer]) -> tuple[list[Feature], list[Feature]]:
    """Bosses standing on the fixture (convex ones as pins, grouped by height; the pocket of one
    that is not convex, a wall)."""
    pins: list[tuple[float, float, Any]] = []  # (floor, top, polygon)
    pockets = []
    for k, layer in enumerate(stack):
        above = _filled(stack[k + 1].region) if k + 1 < len(stack) else shapely.Polygon()
        for poly in polygons(layer.region):
            if above.intersection(poly).area > 1e-9:
                continue  # more of it above: not its top
            found = _boss_down(stack, k, poly)
            if found is None:
                continue
            floor, body = found
            solid = body.area / body.convex_hull.area
            if solid >= CONVEX and _width(body) >= MIN_FEATURE:
                pins.append((floor, layer.z1, body))
            elif solid < CONVEX:
                free = polygons(body.convex_hull.difference(body))
                if free:
                    pocket = max(free, key=lambda g: g.area)
                    if _width(pocket) >= MIN_FEATURE:
                        yaw, roundish = long_axis(pocket)
                        c = pocket.centroid
                        pockets.append(Feature("pocket", (c.x, c.y), yaw, layer.z1, floor, pocket, _width(pocket), roundish))
    groups: dict[tuple[int, int, int], list[Any]] = {}
    for floor, top, poly in pins:
        key = (round(floor / SAME_HEIGHT), round(top / SAME_HEIGHT), round(_width(poly) / SAME_WIDTH))
        groups.setdefault(key, []).append(poly)  # a pattern: bosses alike in height and width (dowel pins)
    out = []
    for (floor_q, top_q, _), polys in groups.items():
        region = shapely.union_all(polys)
        cs = np.array([[p.centroid.x, p.centroid.y] for p in polys])
        centre = cs.mean(axis=0)
        if len(polys) > 1:
            far = max(itertools.combinations(range(len(polys)), 2), key=lambda ij: np.linalg.norm(cs[ij[0]] - cs[ij[1]]))
            d = cs[far[1]] - cs[far[0]]
            yaw, roundish = math.atan2(d[1], d[0]) % math.pi, False
        else:
            yaw, roundish = long_axis(region)
        width = min(_width(p) for p in polys)
        out.append(
            Feature(
                "pins",
                (float(centre[0]), float(centre[1])),
                yaw,
                top_q * SAME_HEIGHT,
                floor_q * SAME_HEIGHT,
                region,
                width,
                roundish,
            )
        )
    return out, pockets


def features(stack: list[Layer]) -> list[Feature]:
    """The fixture's features (see the module docstring), nearest its centre first."""
    found = _holes(stack)
    pins, pockets = _bosses(stack)
    found += pins + pockets
    lo = np.min([layer.region.bounds[:2] for layer in stack], axis=0)
    hi = np.max([layer.region.bounds[2:] for layer in stack], axis=0)
    mid = (lo + hi) / 2
    return sorted(found, key=lambda f: (round(float(np.hypot(f.centre[0] - mid[0], f.centre[1] - mid[1])), 5), -f.top))


def feature_json(f: Feature) -> dict[str, Any]:
    """What a task directory records of its feature (the region is found again from the mesh)."""
    return {
        "kind": f.kind,
        "centre": [f.centre[0], f.centre[1]],
        "yaw": f.yaw,
        "top": f.top,
        "floor": f.floor,
        "width": f.width,
        "round": f.round,
        "description": f.describe(),
    }


def feature_from_json(data: dict[str, Any], stack: list[Layer]) -> Feature:
    """The feature of ``stack`` that ``data`` (:func:`feature_json`) records: the same kind, nearest its centre."""
    try:
        kind, centre, top = str(data["kind"]), np.asarray(data["centre"], dtype=float), float(data["top"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"a task's feature is damaged: {type(exc).__name__} {exc}") from None
    same = [f for f in features(stack) if f.kind == kind and abs(f.top - top) < 1e-4]
    if not same:
        raise InputError(f"the fixture's mesh has no {kind} at {top * 1e3:.2f} mm as the task records")
    return min(same, key=lambda f: float(np.hypot(f.centre[0] - centre[0], f.centre[1] - centre[1])))
