"""Where a part sits in a user's fixture: the part's seated pose in the fixture's mating feature.

The *seat* (:func:`seat`) is the part's planar pose (x, y, yaw) with its bottom on the feature's
(:class:`asmgrasp.tasks.feature.Feature`) floor at which the least gap between the part and the
fixture, over every layer they share, is largest: a part centred in its hole, a ring centred on
its shaft, a plate's holes centred on the pins. That gap is the fit's radial clearance (per side);
a part that overlaps the fixture in every pose has a negative one and cannot be assembled. The gap
between the part's lowest layer and the feature's top layer is its *capture*: how far off the part
may arrive and still be guided in by the chamfers.

The features and the layers they are read from are :mod:`asmgrasp.tasks.feature`'s (named here
too, for the callers that reach them through this module). Units: metres and radians.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely
from shapely import affinity

from asmgrasp.errors import InputError
from asmgrasp.parts.sections import polygons
from asmgrasp.tasks.feature import (
    Feature,
    Layer,
    extent,
    feature_from_json,
    feature_json,
    features,
    layers,
    long_axis,
    short_text,
    size_text,
)

__all__ = [
    "EQUAL_FIT",
    "OPEN_SIDE",
    "SAME_SEAT",
    "Feature",
    "Layer",
    "Seat",
    "check_walled",
    "choose",
    "clearance_at",
    "extent",
    "feature_from_json",
    "feature_json",
    "features",
    "held",
    "holes_for",
    "layers",
    "overlap_depth",
    "pairs",
    "refuse_overlap",
    "seat",
    "seat_each",
    "short_text",
    "size_text",
]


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
    yaw0, _ = long_axis(bottom if feature.kind != "pins" or len(polygons(ref)) < 2 else ref)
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
    """The part's seat in ``feature`` (see the module docstring): on its floor where it fits there,
    else on the lowest of its shoulders where it fits (a part wider than a counterbore's hole on the
    step, a ring too narrow for a stepped shaft's foot on its shoulder); where it fits nowhere, the
    least bad of those."""
    seats = []
    for at in feature.floors():
        try:
            s = _seat_at(part, fixture, at)
        except InputError:
            continue  # the part seated there does not reach into the feature (a floor deep below its entrance)
        if s.clearance >= 0:
            return s
        seats.append(s)
    if not seats:
        raise InputError(f"the part does not reach into {feature.describe()}")
    return max(seats, key=lambda s: s.clearance)


def _seat_at(part: list[Layer], fixture: list[Layer], feature: Feature) -> Seat:
    """The part's seat on ``feature``'s floor."""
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


def holes_for(part: list[Layer], feature: Feature) -> int:
    """How many holes of the part's bottom are as wide as the feature's bosses at least (a gear's bore,
    not the lightening holes of its web): a pattern of pins goes through as many, a shaft through one."""
    narrowest = min([feature.width, *(w for _, _, w in feature.steps)])  # a stepped shaft's top goes through first
    holes = [shapely.Polygon(r) for g in polygons(part[0].region) for r in g.interiors]
    return sum(1 for h in holes if 2.0 * float(shapely.maximum_inscribed_circle(h, 1e-6).length) >= narrowest - 1e-6)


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


#: Clearances (m) within which two features fit a part equally: the import will not choose between them.
EQUAL_FIT = 1e-5
#: Seats nearer than this (m) are one (a plate over two pins is seated alike by the pattern and by either pin).
SAME_SEAT = 1e-4


def seat_each(
    stack: list[Layer], part_stack: list[Layer], found: list[tuple[int, Feature]], depth: float | None
) -> list[tuple[int, Seat]]:
    """The part's seat in each of ``found`` (numbered; the floor ``depth`` below the entrance where given)."""
    out = []
    for k, f in found:
        if depth is not None:
            f = replace(f, floor=f.top - depth, steps=())
        if f.kind == "pins" and holes_for(part_stack, f) != f.bosses:  # a plate's two holes over one pin of two
            out.append((k, Seat(f, (f.centre[0], f.centre[1], f.floor, 0.0), -math.inf, -math.inf)))
            continue
        try:
            out.append((k, seat(part_stack, stack, f)))
        except InputError:  # the part does not reach into it (a floor far below the part's height)
            out.append((k, Seat(f, (f.centre[0], f.centre[1], f.floor, 0.0), -math.inf, -math.inf)))
    return out


def refuse_overlap(source: str, part_stack: list[Layer], stack: list[Layer], s: Seat, tried: int) -> None:
    if not math.isfinite(s.clearance):
        raise InputError(
            f"the part cannot fit {source!r}: {s.feature.describe()} does not take it (its holes do not match those "
            f"bosses, or it does not reach in; {tried} feature(s) tried)"
        )
    x, y, yaw = _starts_at_yaw(part_stack, s.feature, s.pose[3])[0]  # the fit's least area may lie off-centre: centred too
    centred = Seat(s.feature, (x, y, s.pose[2], yaw), s.clearance, s.capture)  # (a peg in a hole of few sides: 0.43 -> 0.25 mm)
    over = min(overlap_depth(part_stack, stack, s), overlap_depth(part_stack, stack, centred))
    raise InputError(
        f"the part cannot fit {source!r}: in {s.feature.describe()} it overlaps the fixture by {over * 1e3:.2f} mm at best "
        f"(clearance {-over * 1e3:.2f} mm; {tried} feature(s) tried)"
    )


def choose(
    source: str,
    stack: list[Layer],
    part_stack: list[Layer],
    shift: np.ndarray,
    feature: int | None = None,
    near: tuple[float, float] | None = None,
    depth: float | None = None,
) -> tuple[Seat, str]:
    """The part's seat in the fixture of layers ``stack`` and how it was chosen: in its ``feature``
    (numbered from 1 as :func:`features` orders them), in the feature nearest ``near`` (x, y in the
    fixture frame, m), or the tightest fit of those it fits (refused, listed, where several fit it
    equally in different places); ``depth``: the floor that far below each entrance; ``shift``: the
    file's origin in the fixture frame (where the refusals say where a feature is); ``source`` the
    fixture file the refusals name."""
    found = list(enumerate(features(stack), start=1))
    if not found:
        raise InputError(
            f"found no mating feature in {source!r} (no hole open at the top, no shaft or pins, no pocket between walls); "
            "give --frame X,Y,Z[,YAW]"
        )
    if feature is not None:
        if feature > len(found):
            raise InputError(
                f"--feature {feature}: {source!r} has {len(found)} mating feature(s), 1-{len(found)} "
                "(asmgrasp tasks features lists them)"
            )
        picked, how = [found[feature - 1]], f"--feature {feature}"
    elif near is not None:
        point = np.asarray(near, dtype=float)
        gaps = [float(np.hypot(*(np.asarray(f.centre) - point))) for _, f in found]
        picked = [kf for kf, g in zip(found, gaps, strict=True) if g <= min(gaps) + SAME_SEAT]  # a shaft, the pattern it centres
        how = "--near"
    else:
        picked, how = found, "auto"
    tried = seat_each(stack, part_stack, picked, depth)
    fits = [(k, s) for k, s in tried if s.clearance >= 0]
    if not fits:
        refuse_overlap(source, part_stack, stack, max((s for _, s in tried), key=lambda s: s.clearance), len(tried))
    distinct: list[tuple[int, Seat]] = []  # one per place: the first (nearest the centre) of features seating it alike
    for k, s in fits:
        if not any(np.max(np.abs(np.subtract(s.pose[:3], o.pose[:3]))) < SAME_SEAT for _, o in distinct):
            distinct.append((k, s))
    tightest = min(s.clearance for _, s in distinct)
    equal = [(k, s) for k, s in distinct if s.clearance <= tightest + EQUAL_FIT]
    if len(equal) > 1:
        listed = "; ".join(short_text(k, s.feature, shift) for k, s in equal)
        raise InputError(
            f"the part fits {len(equal)} features of {source!r} equally (clearance {tightest * 1e3:.3f} mm): {listed}; "
            "choose one with --feature N or --near X,Y (asmgrasp tasks features lists them)"
        )
    k, chosen = equal[0]
    if chosen.feature.kind == "pocket":
        check_walled(source, part_stack, stack, chosen)
    if how == "auto":
        how = f"auto: #{k}" + (f", the tightest of {len(distinct)} it fits" if len(distinct) > 1 else "")
    return chosen, how


def check_walled(source: str, part_stack: list[Layer], stack: list[Layer], s: Seat) -> None:
    """A pocket must hold the part between walls on opposite sides: two walls meeting in a corner
    leave it free away from them (a part is pushed into a corner, the corner task's motion)."""
    px, nx, py, ny = held(part_stack, stack, s)
    if not ((px and nx) or (py and ny)):
        sides = sum((px, nx, py, ny))
        raise InputError(
            f"{source!r}: {s.feature.describe()} holds the part on {sides} side(s), none opposite another: a corner "
            "between walls, where a part is pushed in, not lowered in; asmgrasp imports holes, shafts or pins, and "
            "pockets walled on opposite sides (a jig); give --frame to lower it into a place you choose"
        )
