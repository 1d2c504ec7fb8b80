"""Where a part sits in a socket entered from the side: a level mating axis (a socket in a wall, a
shaft lying flat), the part lying as it lay on the table and pushed in level.

Both solids are read as cross-sections across the axis (:func:`sections`, the layers of
:mod:`asmgrasp.tasks.feature` along the axis) in the *axis frame*: ``a`` along the axis, ``s``
across it to the left, ``z`` up (the fixture frame turned about the vertical). The seat
(:func:`side_seat`) has the part frame's origin at (a, s, z); its *entrance* is the first
cross-section of the fixture along the part that holds material, above what the part lies on,
within :data:`NEAR` across its path; its *depth* the part's leading end past the entrance; its
*clearance* the least gap, over the part's cross-sections past the entrance, between the part and
the socket's walls and roof (what it lies on is no gap: the gap is to the socket's opening swept
downwards); its *capture* that gap at the entrance. The sockets along the axis are
:func:`openings`; the fixture's convex pieces, the fixture as simulated, are measured the same way
(:func:`pieces_clearance`). Units: metres and radians.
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
from asmgrasp.parts.part import Part
from asmgrasp.parts.sections import polygons
from asmgrasp.tasks import seat as seats
from asmgrasp.tasks.assembly import DOWN, check_axis

#: What ``--axis`` names (the fixture file's frame, which the import only moves: the fixture frame's axes).
AXES: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "down": DOWN,
}

#: Material within this across the part's path (m) is its socket's: the widest clearance a task holds
#: (:func:`asmgrasp.tasks.directory.check_seat`).
NEAR = 0.02

#: A part this far (m) above what it would rest on drops when released: a given side seat must rest it.
RESTS = 1e-4

#: The least of the seated part (m) outside the socket's entrance: the fingers hold it there.
HOLD = 0.002

#: The table, as material under the fixture (axis frame's (s, z), m).
TABLE = shapely.box(-10.0, -10.0, 10.0, 0.0)


def parse_axis(text: str) -> tuple[float, float, float]:
    """``--axis``: +x, -x, +y, -y, down or three numbers, checked (:func:`check_axis`)."""
    word = text.strip().lower()
    if word in AXES:
        return AXES[word]
    try:
        values = [float(v) for v in word.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise InputError(f"--axis must be +x, -x, +y, -y, down or three numbers X,Y,Z (the way the part goes in), got {text!r}")
    return check_axis(values, "--axis")


def axis_text(axis: tuple[float, ...]) -> str:
    """An axis as ``--axis`` names it: its word, or its three numbers."""
    for word, v in AXES.items():
        if np.allclose(axis, v, atol=1e-9):
            return word
    return ",".join(f"{v:.6g}" for v in axis)


def turn(points: Any, angle: float) -> np.ndarray:
    """Points (N, 3) turned by ``angle`` about the vertical."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    c, s = math.cos(angle), math.sin(angle)
    return np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]])


def lengthwise(vertices: np.ndarray, faces: Any) -> tuple[Any, float]:
    """A solid (vertices in the axis frame: a along the axis, s across it to the left, z up) as a
    mesh whose height is the axis: (s, z, a - start), a cyclic turn of the axes (the faces keep their
    outward side), and ``start``, its least a (the mesh's z starts at 0, as a layer's heights do)."""
    import trimesh

    start = float(vertices[:, 0].min())
    return trimesh.Trimesh(np.column_stack([vertices[:, 1], vertices[:, 2], vertices[:, 0] - start]), faces, process=False), start


def sections(vertices: np.ndarray, faces: Any) -> list[seats.Layer]:
    """A solid's cross-sections across the axis (vertices in the axis frame): layers along a (their
    z0, z1 are a), regions in (s, z)."""
    mesh, start = lengthwise(vertices, faces)
    return [replace(layer, z0=layer.z0 + start, z1=layer.z1 + start) for layer in seats.layers(mesh)]


def _piece_section(points: np.ndarray, a: float) -> Any:
    """A convex piece's cross-section (s, z) at ``a`` (its corners in the axis frame): the hull of
    where the segments between its corners cross the plane."""
    lo, hi = points[points[:, 0] <= a], points[points[:, 0] >= a]
    p, q = np.repeat(lo, len(hi), axis=0), np.tile(hi, (len(lo), 1))
    span = q[:, 0] - p[:, 0]
    keep = span > 1e-12
    t = ((a - p[keep, 0]) / span[keep])[:, None]
    cut = np.vstack([points[np.abs(points[:, 0] - a) < 1e-12, 1:], p[keep, 1:] + t * (q[keep, 1:] - p[keep, 1:])])
    hull = shapely.MultiPoint(cut).convex_hull if len(cut) >= 3 else shapely.Polygon()
    return hull if hull.geom_type == "Polygon" else shapely.Polygon()


#: How far apart (m) along the axis the simulated fixture's pieces are cut to check a side seat's fit.
PIECE_STEP = 0.001


def pieces_clearance(pieces: list[Any], alpha: float, placed: list[seats.Layer], entrance: float) -> float:
    """The seated part's least gap across the axis (:func:`side_gap`) to the fixture's convex
    pieces, the fixture as simulated, cut every :data:`PIECE_STEP` along the part past the entrance."""
    corners = [turn(p.vertices(), -alpha) for p in pieces]
    gap = math.inf
    for q in placed:
        lo = max(q.z0, entrance)
        if q.z1 <= lo + 1e-7:
            continue
        n = max(1, math.ceil((q.z1 - lo) / PIECE_STEP))
        for a in lo + (np.arange(n) + 0.5) * (q.z1 - lo) / n:
            near = [c for c in corners if c[:, 0].min() <= a <= c[:, 0].max()]
            material = shapely.union_all([_piece_section(c, float(a)) for c in near] + [TABLE])
            gap = min(gap, side_gap(q.region, material))
    return gap


def simulated_clearance(pieces: list[Any], part: Part, spec: dict[str, Any]) -> float:
    """A side task's seated part's least gap across its axis (m) to convex ``pieces`` (its fixture's,
    as the simulation holds it, or another decomposition's), from its ``task.json`` object."""
    axis = spec["seat"]["axis"]
    alpha = math.atan2(axis[1], axis[0])
    local = sections(turn(part.mesh.vertices, -part.insertion_frame.yaw), part.mesh.faces)
    a, s, z = (float(v) for v in turn(spec["seat"]["part_pose"][:3], -alpha)[0])
    return pieces_clearance(pieces, alpha, placed_layers(local, (a, s, z)), float(spec["feature"]["entrance"]))


def _swept_down(region: Any, drop: float) -> Any:
    """Everything ``region`` covers moved down by up to ``drop``: its sweep along the vertical."""
    pieces = [region, affinity.translate(region, 0.0, -drop)]
    for poly in polygons(region):
        for ring in (poly.exterior, *poly.interiors):
            c = np.asarray(ring.coords)
            for (a0, b0), (a1, b1) in itertools.pairwise(c):
                quad = shapely.Polygon([(a0, b0), (a1, b1), (a1, b1 - drop), (a0, b0 - drop)])
                if quad.is_valid and quad.area > 0:
                    pieces.append(quad)
    return shapely.union_all(pieces)


def overlaps(part: Any, material: Any) -> bool:
    """Whether a part's cross-section and the material overlap (more than touch: a part lies on its floor)."""
    return bool(part.intersects(material) and part.intersection(material).area > 1e-12)


def side_gap(part: Any, material: Any) -> float:
    """The least gap (m) across the axis between a part's cross-section resting in a socket and the
    socket's walls and roof: the gap to the free space it is in, swept down (what it rests on is
    no gap: it lies there); negative where they overlap."""
    if overlaps(part, material):
        return -math.sqrt(part.intersection(material).area)
    box = shapely.box(*part.buffer(0.05).bounds)
    free = polygons(box.difference(material))
    if not free:
        return 0.0
    inside = max(free, key=lambda g: g.intersection(part).area)
    walls = box.difference(_swept_down(inside, box.bounds[3] - box.bounds[1]))
    return math.inf if walls.is_empty else float(part.distance(walls))


@dataclass(frozen=True)
class SideSeat:
    """The part seated in a socket entered along a level axis (axis frame: a along the axis, s
    across it, z up; m).

    Attributes:
        at: the part frame's origin (a, s, z), its bottom at z.
        entrance: a of the socket's entrance (its wall's face).
        depth: how far the part's leading end is past the entrance.
        out: how far the part sticks out of the entrance (the fingers hold it there).
        clearance: the least gap across the axis, per side (the floor it lies on is none).
        capture: that gap at the entrance (with its chamfers).
        drop: how far the part would fall onto what is under it.
        opening: the socket's cross-section at the entrance (s, z).
    """

    at: tuple[float, float, float]
    entrance: float
    depth: float
    out: float
    clearance: float
    capture: float
    drop: float
    opening: Any


def placed_layers(part: list[seats.Layer], at: tuple[float, float, float]) -> list[seats.Layer]:
    """The part's cross-sections (its origin at 0) with its origin moved to ``at`` (a, s, z)."""
    a, s, z = at
    return [seats.Layer(p.z0 + a, p.z1 + a, affinity.translate(p.region, s, z)) for p in part]


def side_seat(fixture: list[seats.Layer], part: list[seats.Layer], at: tuple[float, float, float]) -> SideSeat | None:
    """The part's seat with its frame's origin ``at`` (axis frame; ``part``: its cross-sections
    along the axis, its origin at 0), or None where no fixture lies near it: the entrance is the
    first cross-section of the fixture along the part with material above what the part lies on
    within :data:`NEAR` across its path."""
    placed = placed_layers(part, at)
    shadow = shapely.union_all([q.region for q in placed])
    lead, rear = max(q.z1 for q in placed), min(q.z0 for q in placed)
    above = shapely.box(-10.0, at[2] + 1e-5, 10.0, 10.0)  # what it lies on (a ledge before the wall) is no socket
    near = [
        f
        for f in fixture
        if f.z1 > rear + 1e-7 and not (w := f.region.intersection(above)).is_empty and w.distance(shadow) <= NEAR
    ]
    if not near or near[0].z0 >= lead - 1e-7:
        return None
    entrance = near[0].z0
    shared = sharing(fixture, placed)
    inside = sharing([f for f in fixture if f.z1 > entrance + 1e-7], placed)
    clearance = min((side_gap(q, m) for q, m in inside), default=math.inf)
    first = near[0].region.union(TABLE)
    leading = max(placed, key=lambda q: q.z1).region
    capture = side_gap(leading, first)
    box = shapely.box(*shadow.buffer(0.05).bounds)
    pieces = polygons(box.difference(first))
    opening = max(pieces, key=lambda g: g.intersection(shadow).area) if pieces else shapely.Polygon()
    return SideSeat(
        at, entrance, lead - entrance, entrance - rear, clearance, max(capture, clearance), _drop(shared, at[2]), opening
    )


def _drop(shared: list[tuple[Any, Any]], bottom: float) -> float:
    """How far (m) the part's sections fall before they meet the material (the table at the latest)."""
    if any(overlaps(p, m) for p, m in shared):
        return 0.0

    def clear(t: float) -> bool:
        return all(not overlaps(affinity.translate(p, 0.0, -t), m) for p, m in shared)

    lo, step = 0.0, 5e-4
    while lo + step < bottom and clear(lo + step):
        lo += step
    hi = min(lo + step, bottom)
    if clear(hi):
        return hi
    while hi - lo > 1e-8:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if clear(mid) else (lo, mid)
    return lo


def overlap_by(shared: list[tuple[Any, Any]]) -> float:
    """How far (m) the part overlaps the fixture: the least shrinking of its sections that clears it."""
    lo, hi = 0.0, 0.05
    while hi - lo > 1e-5:
        mid = (lo + hi) / 2
        ok = all(not overlaps(p.buffer(-mid), m) for p, m in shared)
        lo, hi = (lo, mid) if ok else (mid, hi)
    return hi


def walled(fixture: list[seats.Layer], placed: list[seats.Layer], entrance: float) -> tuple[bool, bool]:
    """Whether the fixture, past the entrance and level with the part, stands within :data:`NEAR` on its
    left and on its right (across the axis): a socket's or a channel's walls."""
    left = right = False
    for q in placed:
        s0, z0, s1, z1 = q.region.bounds
        for f in fixture:
            if f.z1 <= max(entrance, q.z0) + 1e-7 or f.z0 >= q.z1 - 1e-7:
                continue
            left = left or not f.region.intersection(shapely.box(s0 - NEAR, z0 + 1e-5, s0, z1)).is_empty
            right = right or not f.region.intersection(shapely.box(s1, z0 + 1e-5, s1 + NEAR, z1)).is_empty
    return left, right


def sharing(fixture: list[seats.Layer], placed: list[seats.Layer]) -> list[tuple[Any, Any]]:
    """(part section, fixture section with the table) of every range along the axis they share."""
    return [(q.region, f.region.union(TABLE)) for f in fixture for q in placed if min(q.z1, f.z1) - max(q.z0, f.z0) > 1e-7]


def openings(fixture: list[seats.Layer]) -> list[tuple[float, float, Any]]:
    """The sockets along the axis: (entrance, end, cross-section): a hole of a cross-section (the
    table below closing it) open towards the entrance side, followed while the hole goes on; its
    end where the fixture closes it (a blind socket) or where the hole ends (a through one)."""
    solid = [f.region.union(TABLE) for f in fixture]
    filled = [shapely.union_all([shapely.Polygon(g.exterior) for g in polygons(r)]) for r in solid]

    def hole_at(k: int, point: Any) -> Any:
        return next(
            (shapely.Polygon(h) for g in polygons(solid[k]) for h in g.interiors if shapely.Polygon(h).contains(point)), None
        )

    def joined(k: int) -> bool:
        return k > 0 and abs(fixture[k - 1].z1 - fixture[k].z0) < 1e-7

    out = []
    for k, region in enumerate(solid):
        for g in polygons(region):
            for ring in g.interiors:
                hole = shapely.Polygon(ring)
                point = hole.representative_point()
                if joined(k) and filled[k - 1].contains(point):
                    continue  # the hole goes on from the layer before, or is closed on the entrance side
                end, j = fixture[k].z1, k
                while j + 1 < len(fixture) and joined(j + 1):
                    j += 1
                    if solid[j].contains(point):
                        break  # the blind socket's end
                    nxt = hole_at(j, point)
                    if nxt is None:
                        break  # a through socket: its hole ends
                    hole, end = hole.intersection(nxt), fixture[j].z1
                out.append((fixture[k].z0, end, hole))
    return out


def rest(shadow: Any, opening: Any) -> tuple[float, float] | None:
    """Where (s, z moves) the part's section lies in ``opening``: centred across, as low as it goes."""
    x0, z0, x1, z1 = opening.bounds
    p0, q0, p1, q1 = shadow.bounds
    ds = (x0 + x1) / 2 - (p0 + p1) / 2
    room = opening.buffer(1e-7)

    def fits(dz: float) -> bool:
        return bool(room.contains(affinity.translate(shadow, ds, dz)))

    lo, hi = z0 - q0, (z0 + z1) / 2 - (q0 + q1) / 2
    if fits(lo):
        return ds, lo
    if not fits(hi):
        return None
    while hi - lo > 1e-7:
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return ds, hi
