"""Where a part sits in a user's fixture: the fixture's mating feature and the part's seated pose in it.

Both solids are read as stacks of horizontal cross-sections (layers between the heights of their
horizontal faces, sloped faces cut finer: :func:`asmgrasp.parts.sections.levels`), in the
fixture frame (z up, the table at z = 0) and the part frame (bottom at z = 0).

A *feature* is where a part goes (:func:`features`), nearest the fixture's centre first:

* ``hole``: a hole of a cross-section (a round or prismatic hole, a slot, a socket), open at the
  top; the part rests on its floor (a through hole: on the table);
* ``pins``: one or more convex bosses standing on the fixture, alike in height and width (a
  shaft, dowel pins); the part rests on what they stand on;
* ``pocket``: the open side of a wall that is not convex (a jig's three walls, a U); the part
  rests on the walls' floor.

The *seat* (:func:`seat`) is the part's planar pose (x, y, yaw) with its bottom on the feature's
floor at which the least gap between the part and the fixture, over every layer they share, is
largest: a part centred in its hole, a ring centred on its shaft, a plate's holes centred on the
pins. That gap is the fit's radial clearance (per side); a part that overlaps the fixture in every
pose has a negative one and cannot be assembled. The gap between the part's lowest layer and the
feature's top layer is its *capture*: how far off the part may arrive and still be guided in by
the chamfers.

Units: metres and radians.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from shapely import affinity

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


@dataclass(frozen=True)
class Seat:
    """The part's seated pose in the fixture (fixture frame, m, rad).

    Attributes:
        feature: the feature it sits in.
        pose: (x, y, z, yaw) of the part frame (its bottom at ``z``).
        clearance: the least gap per side between part and fixture at the seat (< 0: they overlap).
        capture: the gap between the part's lowest layer and the feature's top layer.
    """

    feature: Feature
    pose: tuple[float, float, float, float]
    clearance: float
    capture: float

    def place(self, point: Any) -> np.ndarray:
        """A point of the part frame (3,) in the fixture frame at the seat."""
        x, y, z, yaw = self.pose
        c, s = math.cos(yaw), math.sin(yaw)
        p = np.asarray(point, dtype=float)
        return np.array([x + c * p[0] - s * p[1], y + s * p[0] + c * p[1], z + p[2]])


def layers(mesh: Any) -> list[Layer]:
    """A trimesh solid's layers (bottom first)."""
    bounds = levels(mesh, MAX_LAYER)
    out = []
    for a, b in itertools.pairwise(bounds):
        region = section(mesh, (a + b) / 2)
        if not region.is_empty:
            out.append(Layer(a, b, region))
    return out


def _axis(region: Any) -> tuple[float, bool]:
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
                yaw, roundish = _axis(narrowest)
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
                        yaw, roundish = _axis(pocket)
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
            yaw, roundish = _axis(region)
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


# --- the seat ------------------------------------------------------------------------------------


def pairs(part: list[Layer], fixture: list[Layer], feature: Feature) -> list[tuple[Any, Any, Any]]:
    """(part section, the fixture's material near the feature, a pocket's open side) of every
    height range the part seated on the feature's floor and the fixture share."""
    out = []
    for p in part:
        lo, hi = p.z0 + feature.floor, p.z1 + feature.floor
        for f in fixture:
            if min(hi, f.z1) - max(lo, f.z0) > 1e-7:
                out.append((p.region, *_local(feature, f.region)))
    return out


def _placed(region: Any, x: float, y: float, yaw: float) -> Any:
    return affinity.translate(affinity.rotate(region, yaw, origin=(0, 0), use_radians=True), x, y)


def _gap(a: Any, b: Any) -> float:
    """The gap between two regions (m); when they overlap, minus a length of the overlap's size."""
    if b.is_empty or not a.intersects(b):
        return float(a.distance(b)) if not b.is_empty else math.inf
    overlap = a.intersection(b).area
    return -math.sqrt(max(overlap, 1e-16)) if overlap > 1e-14 else 0.0


def _local(feature: Feature, fixture_region: Any) -> tuple[Any, Any]:
    """The fixture's material a seated part must keep clear of near the feature, and (a pocket) the
    space beyond its open side."""
    if feature.kind == "pins":
        return fixture_region, shapely.Polygon()
    window = feature.region.buffer(0.05)
    near = fixture_region.intersection(window)
    if feature.kind == "pocket":
        return near, window.difference(feature.region.union(fixture_region).convex_hull)
    return near, shapely.Polygon()


#: How much a pocket's fit prefers the part away from its open side: along the open direction the
#: walls leave it free, and it sits as far from the back wall as from the side walls.
OPEN_SIDE = 0.2


def clearance_at(
    pose: tuple[float, float, float], shared: list[tuple[Any, Any, Any]], feature: Feature, open_side: float = 0.0
) -> float:
    """The least gap between the part at planar ``pose`` (x, y, yaw) and the fixture over ``shared``
    (:func:`pairs`); ``open_side``: plus that times the least gap to a pocket's open side (the fit's objective)."""
    x, y, yaw = pose
    worst, beyond = math.inf, math.inf
    for p, f, open_region in shared:
        placed = _placed(p, x, y, yaw)
        if feature.kind == "pins":  # the bosses must pass through the part's holes
            holes = shapely.union_all([shapely.Polygon(r) for g in polygons(placed) for r in g.interiors])
            if holes.is_empty:
                return -1.0
            inside = feature.region.difference(holes.buffer(1e-7))
            if inside.area > 1e-12:
                return -math.sqrt(inside.area) - float(feature.region.centroid.distance(holes))
        elif not placed.intersects(feature.region):
            return -1.0 - float(placed.centroid.distance(feature.region))
        worst = min(worst, _gap(placed, f))
        if open_side and not open_region.is_empty:
            beyond = min(beyond, _gap(placed, open_region))
    return worst + (open_side * beyond if math.isfinite(beyond) else 0.0)


def _starts(part: list[Layer], feature: Feature) -> list[tuple[float, float, float]]:
    """Poses to start the fit from: the part's matching centre on the feature's, its long side along the feature's."""
    bottom = part[0].region
    if feature.kind == "pins":
        holes = [shapely.Polygon(r) for g in polygons(bottom) for r in g.interiors]
        ref = shapely.union_all(holes) if holes else bottom
    else:
        ref = bottom
    c = ref.centroid
    yaw0, _ = _axis(bottom if feature.kind != "pins" or len(polygons(ref)) < 2 else ref)
    if feature.kind == "pins" and len(polygons(ref)) >= 2:
        cs = np.array([[g.centroid.x, g.centroid.y] for g in polygons(ref)])
        far = max(itertools.combinations(range(len(cs)), 2), key=lambda ij: np.linalg.norm(cs[ij[0]] - cs[ij[1]]))
        d = cs[far[1]] - cs[far[0]]
        yaw0 = math.atan2(d[1], d[0])
    out = []
    for turn in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2):
        yaw = feature.yaw - yaw0 + turn
        cc, ss = math.cos(yaw), math.sin(yaw)
        x = feature.centre[0] - (cc * c.x - ss * c.y)
        y = feature.centre[1] - (ss * c.x + cc * c.y)
        out.append((x, y, yaw))
    return out


def _full(v: np.ndarray, free: int) -> np.ndarray:
    return v if free == 3 else np.array([v[0], v[1], 0.0])


def _starts_at_yaw(part: list[Layer], feature: Feature, yaw: float) -> list[tuple[float, float, float]]:
    """The start that puts the part's bottom centre on the feature's centre with the part at ``yaw``."""
    c = part[0].region.centroid if feature.kind != "pins" else _holes_centre(part[0].region)
    cc, ss = math.cos(yaw), math.sin(yaw)
    return [(feature.centre[0] - (cc * c.x - ss * c.y), feature.centre[1] - (ss * c.x + cc * c.y), yaw)]


def _holes_centre(region: Any) -> Any:
    holes = [shapely.Polygon(r) for g in polygons(region) for r in g.interiors]
    return (shapely.union_all(holes) if holes else region).centroid


def seat(part: list[Layer], fixture: list[Layer], feature: Feature) -> Seat:
    """The part's seat in ``feature`` (see the module docstring)."""
    from scipy.optimize import minimize

    shared = pairs(part, fixture, feature)
    if not shared:
        raise InputError(f"the part does not reach into {feature.describe()}")
    scale = np.array([1e-3, 1e-3, 0.02])  # the search in mm and 1/50 rad

    free = 2 if feature.round else 3  # a round feature fixes no yaw: the part keeps its own

    def cost(v: np.ndarray) -> float:
        return -clearance_at(tuple(_full(v, free) * scale), shared, feature, OPEN_SIDE)

    found = []
    starts = _starts(part, feature)
    if feature.round:
        starts = [(x0 + 0.0, y0, 0.0) for x0, y0, _ in _starts_at_yaw(part, feature, 0.0)]
    for start in starts:
        v = (np.asarray(start) / scale)[:free]
        for step in (0.5, 0.05):  # a wide simplex, then a fine one from where it ended
            simplex = np.vstack([v, v + np.diag([step, step, step * 2.5][:free])])
            opts = {"initial_simplex": simplex, "xatol": 1e-4, "fatol": 1e-10, "maxiter": 800}
            v = minimize(cost, v, method="Nelder-Mead", options=opts).x
        pose = _full(v, free) * scale
        gap = clearance_at(tuple(pose), shared, feature)
        turn = abs(math.remainder(float(pose[2]), 2 * math.pi))
        found.append(((round(gap / 1e-6), -cost(v), -turn), gap, pose))  # the widest fit; of equal ones the part turned least
    best = max(found, key=lambda f: f[0])[1:]
    assert best is not None
    gap, (x, y, yaw) = best
    top_pair = [
        (part[0].region, *_local(feature, f.region)) for f in fixture if f.z0 < feature.top - 1e-7 and f.z1 >= feature.top - 1e-7
    ]
    capture = clearance_at((x, y, yaw), top_pair, feature) if top_pair else gap
    return Seat(feature, (float(x), float(y), feature.floor, float(yaw) % (2 * math.pi)), gap, max(capture, gap))


def overlap_depth(part: list[Layer], fixture: list[Layer], s: Seat) -> float:
    """How far (m) the part overlaps the fixture at the seat: the least shrinking of the part
    (grown negatively, bisected to 10 um) that clears it."""
    x, y, _, yaw = s.pose
    shared = pairs(part, fixture, s.feature)
    lo, hi = 0.0, 0.05
    while hi - lo > 1e-5:
        mid = (lo + hi) / 2
        shrunk = [(p.buffer(-mid), f) for p, f, _ in shared]
        ok = all(q.is_empty or _gap(_placed(q, x, y, yaw), f) >= 0 for q, f in shrunk)
        lo, hi = (lo, mid) if ok else (mid, hi)
    return hi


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


def held(part: list[Layer], fixture: list[Layer], s: Seat) -> tuple[bool, bool, bool, bool]:
    """Whether the fixture's material stops the seated part moved its clearance and half a
    millimetre more along +x, -x, +y and -y of the feature's axes: a hole or a jig holds it on two
    opposite sides at least, a corner of two walls on two adjacent ones only."""
    shared = pairs(part, fixture, s.feature)
    x, y, _, yaw = s.pose
    step = max(s.clearance, 0.0) + 5e-4
    out = []
    for turn in (0.0, math.pi, math.pi / 2, -math.pi / 2):
        a = s.feature.yaw + turn
        moved = (x + step * math.cos(a), y + step * math.sin(a), yaw)
        out.append(min(_gap(_placed(p, *moved), f) for p, f, _ in shared) < 0)
    return out[0], out[1], out[2], out[3]
