"""The fixture's mating features: where a part goes, read from the fixture's cross-sections.

Both solids are read as stacks of horizontal cross-sections (:class:`Layer`: layers between the
heights of their horizontal faces, sloped faces cut finer: :func:`asmgrasp.parts.sections.levels`),
in the fixture frame (z up, the table at z = 0) and the part frame (bottom at z = 0).

A *feature* is where a part goes (:func:`features`), nearest the fixture's centre first:

* ``hole``: a hole of a cross-section (a round or prismatic hole, a slot, a socket), open at the
  top; the part rests on its floor (a through hole: on the table);
* ``pins``: a convex boss standing on the fixture (a shaft, a pin), each one a feature, and a
  pattern of two or more alike in height and width (dowel pins) one more; the part rests on what
  they stand on;
* ``pocket``: the open side of a wall that is not convex (a jig's three walls, a U); the part
  rests on the walls' floor.

A hole or a boss that steps (a counterbore, a stepped shaft) has *shoulders*: horizontal faces
where it narrows, each a floor a part too wide for what lies below rests on (:attr:`Feature.steps`).

Where the part sits in a feature is :mod:`asmgrasp.tasks.seat`'s. Units: metres and radians.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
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
#: The least shoulder (m, a side) a part rests on where a hole or a boss steps (a counterbore's step);
#: a narrower ledge is a detail of the fixture.
MIN_SHOULDER = 3e-4


@dataclass(frozen=True)
class Layer:
    """A solid's cross-section (shapely) over [z0, z1], m."""

    z0: float
    z1: float
    region: Any
    flat: bool = False  # whether upward horizontal faces lie at z0 (a floor, a shoulder), not a cut through a slope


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
        bosses: how many bosses a ``pins`` feature is (1: a shaft or a pin; more: a pattern); 0 for the others.
        steps: its shoulders above the floor, lowest first: (height, the region above it, its width).
        shoulder: whether ``floor`` is one of its shoulders (:meth:`floors`), not its floor.
    """

    kind: str
    centre: tuple[float, float]
    yaw: float
    top: float
    floor: float
    region: Any
    width: float
    round: bool
    bosses: int = 0
    steps: tuple[tuple[float, Any, float], ...] = ()
    shoulder: bool = False

    @property
    def label(self) -> str:
        """What a user calls it: hole, slot, shaft, boss, pins or pocket."""
        if self.kind == "pins":
            return "pins" if self.bosses > 1 else ("shaft" if self.round else "boss")
        if self.kind == "hole" and not self.round:
            length, width = extent(self.region)
            return "slot" if length > 1.5 * width else "hole"
        return self.kind

    def describe(self) -> str:
        what = {
            "hole": "a hole",
            "slot": "a slot",
            "shaft": "a shaft",
            "boss": "a boss",
            "pins": f"{self.bosses} pins",
            "pocket": "a pocket between walls",
        }[self.label]
        where = "shoulder" if self.shoulder else "floor"
        return (
            f"{what} {self.width * 1e3:.2f} mm wide at ({self.centre[0] * 1e3:.2f}, {self.centre[1] * 1e3:.2f}) mm, "
            f"its entrance at {self.top * 1e3:.2f} mm, its {where} at {self.floor * 1e3:.2f} mm"
        )

    def floors(self) -> list[Feature]:
        """The feature at its floor, then on each of its shoulders upwards (where a part wider than
        what lies below rests)."""
        out = [replace(self, steps=())]
        for z, region, width in self.steps:
            out.append(replace(self, floor=z, region=region, width=width, steps=(), shoulder=True))
        return out


def layers(mesh: Any) -> list[Layer]:
    """A trimesh solid's layers (bottom first)."""
    bounds = levels(mesh, MAX_LAYER)
    up = np.asarray(mesh.face_normals)[:, 2] > 1 - 1e-6
    flats = set(np.round(np.asarray(mesh.triangles_center)[up, 2], 6).tolist())
    out = []
    for a, b in itertools.pairwise(bounds):
        region = section(mesh, (a + b) / 2)
        if not region.is_empty:
            out.append(Layer(a, b, region, round(a, 6) in flats))
    return out


def extent(region: Any) -> tuple[float, float]:
    """A region's length and width (m): the sides of its least rotated rectangle, longest first."""
    rect = region.minimum_rotated_rectangle
    if rect.geom_type != "Polygon":
        return 0.0, 0.0
    pts = np.asarray(rect.exterior.coords)[:3]
    a, b = float(np.hypot(*(pts[1] - pts[0]))), float(np.hypot(*(pts[2] - pts[1])))
    return max(a, b), min(a, b)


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
                narrowest, floor, upper = hole, 0.0, layer
                steps: list[tuple[float, Any, float]] = []
                for below in reversed(stack[:k]):
                    inner = [shapely.Polygon(r) for p in polygons(below.region) for r in p.interiors]
                    match = [h for h in inner if h.intersects(hole.representative_point())]
                    if not match:
                        floor = below.z1
                        break
                    if upper.flat and _width(match[0]) < _width(narrowest) - 2 * MIN_SHOULDER:
                        steps.append((upper.z0, narrowest, _width(narrowest)))  # a counterbore's step
                    narrowest = narrowest.intersection(match[0]) if match[0].area < narrowest.area else narrowest
                    upper = below
                yaw, roundish = long_axis(narrowest)
                c = narrowest.centroid
                out.append(
                    Feature(
                        "hole", (c.x, c.y), yaw, layer.z1, floor, narrowest, _width(narrowest), roundish, 0, tuple(steps[::-1])
                    )
                )
    return out


def _filled(region: Any) -> Any:
    return shapely.union_all([shapely.Polygon(g.exterior) for g in polygons(region)])


def _boss_down(stack: list[Layer], k: int, poly: Any) -> tuple[float, Any, list[tuple[float, Any, float]]] | None:
    """Follow a top polygon of layer ``k`` down to what it stands on: (its floor, its widest
    polygon, its shoulders lowest first), or None when it is the fixture's body (nothing wider below it)."""
    body, floor, upper = shapely.Polygon(poly.exterior), stack[k].z0, stack[k]
    above = body  # the boss's section just above the layer being looked at
    steps: list[tuple[float, Any, float]] = []
    for lower in reversed(stack[:k]):
        under = [g for g in polygons(_filled(lower.region)) if g.intersects(body.representative_point())]
        if not under:
            return None  # it overhangs: a roof, not a boss
        if under[0].area > 3.0 * body.area:
            return floor, body, steps[::-1]
        if upper.flat and _width(under[0]) > _width(above) + 2 * MIN_SHOULDER:
            steps.append((upper.z0, above, _width(above)))  # a stepped shaft's shoulder
        body, floor, upper, above = (under[0] if under[0].area > body.area else body), lower.z0, lower, under[0]
    return None


def _bosses(stack: list[Layer]) -> tuple[list[Feature], list[Feature]]:
    """Bosses standing on the fixture (each convex one a shaft or a pin, and those alike in height and
    width a pattern besides; the pocket of one that is not convex, a wall)."""
    pins: list[tuple[float, float, Any, list[tuple[float, Any, float]]]] = []  # (floor, top, polygon, shoulders)
    pockets = []
    for k, layer in enumerate(stack):
        above = _filled(stack[k + 1].region) if k + 1 < len(stack) else shapely.Polygon()
        for poly in polygons(layer.region):
            if above.intersection(poly).area > 1e-9:
                continue  # more of it above: not its top
            found = _boss_down(stack, k, poly)
            if found is None:
                continue
            floor, body, steps = found
            solid = body.area / body.convex_hull.area
            if solid >= CONVEX and _width(body) >= MIN_FEATURE:
                pins.append((floor, layer.z1, body, steps))
            elif solid < CONVEX:
                free = polygons(body.convex_hull.difference(body))
                if free:
                    pocket = max(free, key=lambda g: g.area)
                    if _width(pocket) >= MIN_FEATURE:
                        yaw, roundish = long_axis(pocket)
                        c = pocket.centroid
                        pockets.append(Feature("pocket", (c.x, c.y), yaw, layer.z1, floor, pocket, _width(pocket), roundish))
    out = []
    for floor, top, poly, steps in pins:
        yaw, roundish = long_axis(poly)
        c = poly.centroid
        out.append(Feature("pins", (c.x, c.y), yaw, top, floor, poly, _width(poly), roundish, 1, tuple(steps)))
    return out + _patterns(pins), pockets


def _patterns(pins: list[tuple[float, float, Any, Any]]) -> list[Feature]:
    """Bosses alike in floor, top and width (within :data:`SAME_HEIGHT` and :data:`SAME_WIDTH` of the
    first of them) as one pattern each (dowel pins), where there are two or more."""
    groups: list[list[tuple[float, float, Any]]] = []
    for floor, top, poly, _ in pins:
        width = _width(poly)
        for g in groups:
            f0, t0, p0 = g[0]
            if abs(f0 - floor) < SAME_HEIGHT and abs(t0 - top) < SAME_HEIGHT and abs(_width(p0) - width) < SAME_WIDTH:
                g.append((floor, top, poly))
                break
        else:
            groups.append([(floor, top, poly)])
    out = []
    for group in groups:
        if len(group) < 2:
            continue
        polys = [p for _, _, p in group]
        cs = np.array([[p.centroid.x, p.centroid.y] for p in polys])
        far = max(itertools.combinations(range(len(polys)), 2), key=lambda ij: np.linalg.norm(cs[ij[0]] - cs[ij[1]]))
        d = cs[far[1]] - cs[far[0]]
        centre = cs.mean(axis=0)
        out.append(
            Feature(
                "pins",
                (float(centre[0]), float(centre[1])),
                math.atan2(d[1], d[0]) % math.pi,
                float(np.mean([t for _, t, _ in group])),
                float(np.mean([f for f, _, _ in group])),
                shapely.union_all(polys),
                min(_width(p) for p in polys),
                False,
                len(polys),
            )
        )
    return out


def _one_per_hole(holes: list[Feature]) -> list[Feature]:
    """The holes without those that open at a lower layer inside a higher one's mouth onto the same
    floor (a chamfered entrance, cut into layers, opens at each)."""
    out: list[Feature] = []
    for h in sorted(holes, key=lambda f: -f.top):
        point = h.region.representative_point()
        if not any(abs(o.floor - h.floor) < 1e-6 and o.region.buffer(1e-6).contains(point) for o in out):
            out.append(h)
    return out


def features(stack: list[Layer]) -> list[Feature]:
    """The fixture's features (see the module docstring), nearest its centre first."""
    found = _one_per_hole(_holes(stack))
    pins, pockets = _bosses(stack)
    found += pins + pockets
    lo = np.min([layer.region.bounds[:2] for layer in stack], axis=0)
    hi = np.max([layer.region.bounds[2:] for layer in stack], axis=0)
    mid = (lo + hi) / 2
    return sorted(found, key=lambda f: (round(float(np.hypot(f.centre[0] - mid[0], f.centre[1] - mid[1])), 5), -f.top))


def size_text(f: Feature) -> str:
    """A feature's size: its diameter (round), width x length, or the pins' count and diameter (mm)."""
    if f.kind == "pins" and f.bosses > 1:
        return f"{f.bosses} x {f.width * 1e3:.2f} mm"
    if f.round:
        return f"{f.width * 1e3:.2f} mm across"
    length, _ = extent(f.region)
    return f"{f.width * 1e3:.2f} x {length * 1e3:.2f} mm"


def short_text(k: int, f: Feature, shift: np.ndarray) -> str:
    """``#k``, what it is and where in the fixture file (mm)."""
    x, y = (np.asarray(f.centre) - shift[:2]) * 1e3
    return f"#{k} {f.label} {size_text(f)} at ({x:.2f}, {y:.2f}) mm"


def feature_json(f: Feature) -> dict[str, Any]:
    """What a task directory records of its feature (the region is found again from the mesh)."""
    return {
        "kind": f.kind,
        "label": f.label,
        "bosses": f.bosses,
        "centre": [f.centre[0], f.centre[1]],
        "yaw": f.yaw,
        "top": f.top,
        "floor": f.floor,
        "width": f.width,
        "round": f.round,
        "shoulder": f.shoulder,
        "description": f.describe(),
    }


def feature_from_json(data: dict[str, Any], stack: list[Layer]) -> Feature:
    """The feature of ``stack`` that ``data`` (:func:`feature_json`) records: the same kind, nearest its centre."""
    try:
        kind, centre, top = str(data["kind"]), np.asarray(data["centre"], dtype=float), float(data["top"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"a task's feature is damaged: {type(exc).__name__} {exc}") from None
    same = [f for f in features(stack) if f.kind == kind and abs(f.top - top) < 1e-4]
    if isinstance(data.get("bosses"), int) and any(f.bosses == data["bosses"] for f in same):
        same = [f for f in same if f.bosses == data["bosses"]]  # a shaft, not the pattern it is the middle of
    if not same:
        raise InputError(f"the fixture's mesh has no {kind} at {top * 1e3:.2f} mm as the task records")
    return min(same, key=lambda f: float(np.hypot(f.centre[0] - centre[0], f.centre[1] - centre[1])))
