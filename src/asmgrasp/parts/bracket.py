"""Brackets: a flat polygonal base plate with vertical walls on some of its edges.

Paper section 3.3: a base plate from a polygon of 4 to 8 vertices with at least one 90 degree
corner, and 1 to 5 walls of height 10 to 50 mm. The plate is drawn in one of three styles, so that
convex and concave plates both occur often:

* ``rectilinear``: rectangle (4), L (6), staircase or U (8): all corners 90/270 degrees;
* ``convex``: the corner plus points on a superellipse arc;
* ``concave``: a convex draft with some arc points pulled towards the corner (reflex vertices);
  a draft that still comes out convex is redrawn, so the style names the shape.

The 90 degree corner is built at the plate's minimum-x, minimum-y vertex with its edges along +x
and +y, so it is exact. Thicknesses (3-6 mm) are those of thick sheet metal or moulded/printed
plastic; thinner walls would be pierced by the simulator's pads at a 2 ms step. The footprint
(40-100 mm a side) leaves walls and plate edges that an 80 mm parallel gripper can span.

Walls stand on the plate's top face, have one thickness per bracket, and run along their edge's
inside. Where two walls meet at a convex corner the taller one owns the corner block and the
shorter one stops at its inner face, so the pieces never overlap. Two walls may not meet at a
reflex corner (they would touch along one line only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.config import check_range, check_value
from asmgrasp.errors import ConfigError, ValidationError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.family import Draft, Family, recentre_offset
from asmgrasp.parts.part import Part
from asmgrasp.parts.solid import Prism, extrude
from asmgrasp.parts.validate import AREA_TOL, Slab
from asmgrasp.types import Pose

STYLES = ("rectilinear", "convex", "concave")
#: The corner's angle must be this close to 90 degrees (issue 2).
CORNER_TOL_DEG = 0.1
#: Walls are convex to within the 10 nm coordinate grid (a shared corner may sit a grid step
#: inside a straight face); relative cross-product tolerance.
CONVEX_TOL = 1e-5


@dataclass(frozen=True)
class BracketConfig:
    """Bracket generation ranges ([min, max], SI units). Defaults follow the paper."""

    vertices: tuple[int, int] = (4, 8)
    plate_size: tuple[float, float] = (0.040, 0.100)  # extent along x and along y, m
    plate_thickness: tuple[float, float] = (0.003, 0.006)
    walls: tuple[int, int] = (1, 5)
    wall_height: tuple[float, float] = (0.010, 0.050)  # above the plate's top face, m
    wall_thickness: tuple[float, float] = (0.003, 0.006)
    min_edge: float = 0.008  # shortest plate edge, m
    min_wall_edge: float = 0.015  # shortest edge that carries a wall, m
    min_wall_length: float = 0.010  # shortest wall along its edge, after trimming at corners, m
    min_angle: float = 0.6108652  # smallest interior angle (and 2 pi minus the largest), rad (35 deg)
    style_weights: tuple[float, float, float] = (0.25, 0.40, 0.35)  # rectilinear, convex, concave

    def __post_init__(self) -> None:
        own = "BracketConfig"
        check_range(own, "vertices", self.vertices, 4, 8, integer=True)
        check_range(own, "plate_size", self.plate_size, 0.02, 0.30)
        check_range(own, "plate_thickness", self.plate_thickness, 0.0005, 0.02)
        check_range(own, "walls", self.walls, 1, 5, integer=True)
        check_range(own, "wall_height", self.wall_height, 0.002, 0.20)
        check_range(own, "wall_thickness", self.wall_thickness, 0.0005, 0.02)
        check_value(own, "min_edge", self.min_edge, 0.001, 0.05)
        check_value(own, "min_wall_edge", self.min_wall_edge, self.min_edge, 0.1)
        check_value(own, "min_wall_length", self.min_wall_length, 0.001, self.min_wall_edge)
        check_value(own, "min_angle", self.min_angle, 0.02, 1.55)
        w = self.style_weights
        if (
            not isinstance(w, (tuple, list))
            or len(w) != 3
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 for v in w)
            or not 0 < sum(w) < math.inf
        ):
            raise ConfigError(
                f"{own}.style_weights must be 3 non-negative weights (rectilinear, convex, concave) "
                f"with a positive sum, got {w!r}"
            )
        if self.wall_thickness[1] * 2 >= self.min_wall_edge:
            raise ConfigError(
                f"{own}.wall_thickness max {self.wall_thickness[1]} m must be under half of min_wall_edge {self.min_wall_edge} m"
            )


# --- plate ---------------------------------------------------------------------------------------


def _rectilinear(rng: np.random.Generator, cfg: BracketConfig, a: float, b: float) -> np.ndarray:
    choices = [n for n in (4, 6, 8) if cfg.vertices[0] <= n <= cfg.vertices[1]]
    if not choices:
        raise ValidationError("no rectilinear vertex count in range")
    n = int(rng.choice(choices))
    if n == 4:
        return np.array([[0, 0], [a, 0], [a, b], [0, b]], float)
    if n == 6:  # L: notch at the far corner
        x1, y1 = rng.uniform(0.3, 0.75) * a, rng.uniform(0.3, 0.75) * b
        return np.array([[0, 0], [a, 0], [a, y1], [x1, y1], [x1, b], [0, b]], float)
    if rng.random() < 0.5:  # staircase with two steps
        x2, x1 = np.sort(rng.uniform(0.25, 0.8, 2)) * a
        y1, y2 = np.sort(rng.uniform(0.25, 0.8, 2)) * b
        return np.array([[0, 0], [a, 0], [a, y1], [x1, y1], [x1, y2], [x2, y2], [x2, b], [0, b]], float)
    x1, x2 = np.sort(rng.uniform(0.2, 0.8, 2)) * a  # U: notch in the top edge
    y1 = rng.uniform(0.3, 0.7) * b
    return np.array([[0, 0], [a, 0], [a, b], [x2, b], [x2, y1], [x1, y1], [x1, b], [0, b]], float)


def _convex(rng: np.random.Generator, n: int, a: float, b: float) -> np.ndarray:
    """The corner (0, 0), (a, 0), n - 3 points on a superellipse arc, (0, b)."""
    p = rng.uniform(1.6, 5.0)
    k = n - 3  # stratified, so arc points rarely bunch into short edges
    t = (np.arange(k) + rng.uniform(0.15, 0.85, k)) / k * (math.pi / 2.0) if k else np.zeros(0)
    arc = np.stack([a * np.cos(t) ** (2.0 / p), b * np.sin(t) ** (2.0 / p)], axis=1)
    return np.concatenate([[[0.0, 0.0], [a, 0.0]], arc, [[0.0, b]]])


def _concave(rng: np.random.Generator, n: int, a: float, b: float) -> np.ndarray:
    poly = _convex(rng, n, a, b)
    inner = np.arange(2, n - 1)  # arc points (not the corner or its two neighbours)
    if len(inner) == 0:  # a quadrilateral: one reflex vertex inside the corner's triangle
        s = rng.uniform(0.2, 0.4)
        return np.array([[0, 0], [a, 0], [s * a, s * b], [0, b]], float)
    # Pull every other arc point (never two neighbours) towards the corner: reflex vertices.
    offset = int(rng.integers(2))
    candidates = inner[offset::2] if len(inner[offset::2]) else inner
    count = int(rng.integers(1, len(candidates) + 1))
    picked = rng.choice(candidates, size=count, replace=False)
    poly[picked] *= rng.uniform(0.45, 0.8, size=(count, 1))
    return poly


def draw_plate(rng: np.random.Generator, cfg: BracketConfig) -> tuple[str, np.ndarray]:
    """A plate polygon, counter-clockwise, its 90 degree corner at vertex 0 = (0, 0)."""
    a, b = rng.uniform(*cfg.plate_size, size=2)
    weights = np.asarray(cfg.style_weights, float)
    style = STYLES[int(rng.choice(3, p=weights / weights.sum()))]
    if style == "rectilinear":
        poly = _rectilinear(rng, cfg, a, b)
    else:
        n = int(rng.integers(cfg.vertices[0], cfg.vertices[1] + 1))
        poly = _convex(rng, n, a, b) if style == "convex" else _concave(rng, n, a, b)
    poly = g2.quantize(poly)
    _check_plate(poly, cfg)
    if style == "concave" and np.all(g2.turn_cross(poly) > 0):
        raise ValidationError("concave-style plate came out convex")
    return style, poly


def _check_plate(poly: np.ndarray, cfg: BracketConfig) -> None:
    n = len(poly)
    if not cfg.vertices[0] <= n <= cfg.vertices[1]:
        raise ValidationError(f"plate has {n} vertices, expected {cfg.vertices[0]}-{cfg.vertices[1]}")
    if g2.signed_area(poly) <= 0 or not shapely.Polygon(poly).is_valid:
        raise ValidationError("plate polygon is not simple and counter-clockwise")
    edges = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
    if edges.min() < cfg.min_edge:
        raise ValidationError(f"plate edge {edges.min() * 1e3:.2f} mm shorter than {cfg.min_edge * 1e3:.1f} mm")
    angles = g2.interior_angles(poly)
    if angles.min() < cfg.min_angle or angles.max() > 2 * math.pi - cfg.min_angle:
        lo, hi = np.degrees(angles.min()), np.degrees(angles.max())
        raise ValidationError(f"plate interior angles {lo:.1f}-{hi:.1f} deg out of range")
    if np.any(np.abs(np.degrees(angles) - 180.0) < 3.0):
        raise ValidationError("plate has a nearly straight vertex (not a genuine vertex)")


# --- walls ---------------------------------------------------------------------------------------


def _intersect(p: np.ndarray, d: np.ndarray, q: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Intersection of lines p + s d and q + t e."""
    den = d[0] * e[1] - d[1] * e[0]
    if abs(den) < 1e-12 * float(np.linalg.norm(d) * np.linalg.norm(e)):
        raise ValidationError("wall end lines are parallel")
    s = ((q[0] - p[0]) * e[1] - (q[1] - p[1]) * e[0]) / den
    return p + s * d


def wall_footprints(
    poly: np.ndarray, walls: dict[int, float], thickness: float, min_length: float = 0.0
) -> dict[int, np.ndarray]:
    """Footprint quad of each wall ``{edge index: height}``, counter-clockwise, non-overlapping.

    Each corner of a quad is the meeting point of two named lines (an edge's outer line, its
    inner line at the wall thickness, or a square end), computed once per pair, so two walls that
    share a corner get bit-identical coordinates.
    """
    n = len(poly)
    reflex = g2.turn_cross(poly) < 0
    direction = np.roll(poly, -1, axis=0) - poly
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)  # inward (left of a CCW edge)
    lines: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]] = {}
    for k in range(n):
        lines[("outer", k)] = (poly[k], direction[k])
        lines[("inner", k)] = (poly[k] + thickness * normal[k], direction[k])
    meets: dict[tuple[tuple[str, int], tuple[str, int]], np.ndarray] = {}

    def meet(a: tuple[str, int], b: tuple[str, int]) -> np.ndarray:
        key = (min(a, b), max(a, b))
        if key not in meets:
            (p, d), (q, e) = lines[key[0]], lines[key[1]]
            meets[key] = g2.quantize(_intersect(p, d, q, e))
        return meets[key]

    def owns(i: int, j: int) -> bool:  # does wall i own the corner it shares with wall j?
        return (walls[i], -i) > (walls[j], -j)

    ends: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    owned: dict[tuple[int, int], np.ndarray] = {}  # (owner, which end) -> inner corner of the cut wall
    for i in walls:
        ends[i] = []
        for side, (vertex, other) in enumerate(((i, (i - 1) % n), ((i + 1) % n, (i + 1) % n))):
            if reflex[vertex]:
                if other in walls:
                    raise ValidationError("two walls meet at a reflex corner")
                lines[("square", vertex)] = (poly[vertex], normal[i])
                cut = ("square", vertex)
            elif other in walls and owns(other, i):
                cut = ("inner", other)
                owned[(other, 1 - side)] = meet(("inner", i), cut)
            else:
                cut = ("outer", other)
            ends[i].append((meet(("outer", i), cut), meet(("inner", i), cut)))
    quads = {}
    for i in walls:
        (o0, i0), (o1, i1) = ends[i]
        # The inner corner of a wall that stops against this one lies on this wall's inner face;
        # keeping it as a vertex makes the two walls share that face exactly (no 10 nm gap).
        extra = [owned[(i, side)] for side in (1, 0) if (i, side) in owned]
        quad = np.array([o0, o1, i1, *extra, i0])
        if not g2.is_convex(quad, CONVEX_TOL) or g2.signed_area(quad) <= 0:
            raise ValidationError(f"wall on edge {i} degenerates (edge too short for its neighbours)")
        if float(np.linalg.norm(o1 - o0)) < min_length:
            raise ValidationError(f"wall on edge {i} stands on only {np.linalg.norm(o1 - o0) * 1e3:.2f} mm of its edge")
        quads[i] = quad
    return quads


def _check_walls(plate: np.ndarray, quads: dict[int, np.ndarray]) -> None:
    plate_poly = shapely.Polygon(plate)
    shapes = {i: shapely.Polygon(q) for i, q in quads.items()}
    for i, s in shapes.items():
        if s.difference(plate_poly).area > AREA_TOL * s.area:
            raise ValidationError(f"wall on edge {i} sticks out of the plate")
    keys = sorted(shapes)
    for k, i in enumerate(keys):
        for j in keys[k + 1 :]:
            if shapes[i].intersection(shapes[j]).area > AREA_TOL * min(shapes[i].area, shapes[j].area):
                raise ValidationError(f"walls on edges {i} and {j} overlap")


# --- draft and check -----------------------------------------------------------------------------


def draft_bracket(rng: np.random.Generator, cfg: BracketConfig) -> Draft:
    style, plate = draw_plate(rng, cfg)
    t = float(g2.quantize(rng.uniform(*cfg.plate_thickness)))
    w = float(g2.quantize(rng.uniform(*cfg.wall_thickness)))
    edges = np.linalg.norm(np.roll(plate, -1, axis=0) - plate, axis=1)
    eligible = np.flatnonzero(edges >= cfg.min_wall_edge)
    lo, hi = cfg.walls
    if len(eligible) < lo:
        raise ValidationError(f"only {len(eligible)} edges long enough for a wall")
    count = int(rng.integers(lo, min(hi, len(eligible)) + 1))
    chosen = sorted(int(e) for e in rng.choice(eligible, size=count, replace=False))
    heights = {e: float(g2.quantize(rng.uniform(*cfg.wall_height))) for e in chosen}

    shift = recentre_offset(plate)
    plate = g2.quantize(plate + shift)
    quads = wall_footprints(plate, heights, w, cfg.min_wall_length)
    _check_walls(plate, quads)

    pieces = extrude(plate, None, 0.0, t)
    design = [Slab(shapely.Polygon(plate), 0.0, t)]
    for e in chosen:
        pieces.append(Prism(quads[e], t, t + heights[e]))
        design.append(Slab(shapely.Polygon(quads[e]), t, t + heights[e]))
    corner = plate[0]
    frame = Pose.planar(float(corner[0]), float(corner[1]), math.pi / 4.0)  # bisector of +x and +y
    params: dict[str, Any] = {
        "style": style,
        "convex": bool(np.all(g2.turn_cross(plate) > 0)),
        "plate": plate.tolist(),
        "plate_thickness": t,
        "corner_vertex": 0,
        "wall_thickness": w,
        "walls": [{"edge": e, "height": heights[e], "footprint": quads[e].tolist()} for e in chosen],
    }
    return Draft(params=params, pieces=pieces, design=design, insertion_frame=frame)


def check_bracket(part: Part, cfg: BracketConfig) -> None:
    """The bracket's own constraints, from its stored parameters and frames."""
    plate = np.asarray(part.params["plate"], float)
    _check_plate(plate, cfg)
    k = int(part.params["corner_vertex"])
    angle = math.degrees(float(g2.interior_angles(plate)[k]))
    if abs(angle - 90.0) > CORNER_TOL_DEG:
        raise ValidationError(f"insertion corner is {angle:.4f} deg, expected 90 +- {CORNER_TOL_DEG}")
    frame = part.insertion_frame
    if np.linalg.norm(np.asarray(frame.position) - [plate[k][0], plate[k][1], 0.0]) > 1e-9:
        raise ValidationError("insertion frame is not at the corner vertex on the bottom face")
    into = plate[(k + 1) % len(plate)] - plate[k]
    back = plate[k - 1] - plate[k]
    bisector = into / np.linalg.norm(into) + back / np.linalg.norm(back)
    expected_yaw = math.atan2(bisector[1], bisector[0])
    if abs(math.remainder(frame.yaw - expected_yaw, 2 * math.pi)) > math.radians(CORNER_TOL_DEG):
        raise ValidationError("insertion frame x axis is not along the corner's bisector")
    walls = part.params["walls"]
    if not cfg.walls[0] <= len(walls) <= cfg.walls[1]:
        raise ValidationError(f"bracket has {len(walls)} walls, expected {cfg.walls[0]}-{cfg.walls[1]}")
    plate_edge = shapely.Polygon(plate).boundary.buffer(2 * g2.QUANTUM)
    for wall in walls:
        if not cfg.wall_height[0] <= wall["height"] <= cfg.wall_height[1]:
            raise ValidationError(f"wall height {wall['height'] * 1e3:.2f} mm out of range")
        standing = shapely.Polygon(wall["footprint"]).boundary.intersection(plate_edge).length
        if standing < cfg.min_wall_length - 1e-7:
            raise ValidationError(f"wall on edge {wall['edge']} stands on only {standing * 1e3:.2f} mm of the plate's edge")


BRACKET = Family(
    name="bracket",
    stream=1,
    config_type=BracketConfig,
    draft=draft_bracket,
    check=check_bracket,
    code=0,
    task="corner",
    help="a plate with walls, put into a corner",
    context=0,
)
