"""Shapes: 1 to 5 axis-aligned cuboids joined face to face into one solid.

Paper section 3.3: cuboids of length 10-70 mm, width 20-30 mm and height 10-30 mm, adjacent
cuboids connected. All stand on the table (bottom at z = 0), so the footprint is what a slot
receives. Each new cuboid is attached to a side of an earlier one with at least ``min_contact`` of
shared face; any two cuboids either share such a face or keep ``min_gap`` apart, so no two touch
along a line or at a point only (which would not be one solid) and no crevice is too narrow for
the slot to follow. A footprint that encloses a hole is rejected (a slot could not receive it).
The insertion frame is at the centre of mass (uniform density), axes along the part frame's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.config import check_range, check_value
from asmgrasp.errors import InputError, ValidationError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.family import Draft, Family, recentre_offset
from asmgrasp.parts.part import Part
from asmgrasp.parts.solid import Prism, center_of_mass
from asmgrasp.parts.validate import Slab
from asmgrasp.types import Pose

_SIDES = ((1, 0), (-1, 0), (0, 1), (0, -1))


@dataclass(frozen=True)
class ShapeConfig:
    """Shape generation ranges ([min, max], SI units). Defaults follow the paper."""

    cuboids: tuple[int, int] = (1, 5)
    length: tuple[float, float] = (0.010, 0.070)
    width: tuple[float, float] = (0.020, 0.030)
    height: tuple[float, float] = (0.010, 0.030)
    min_contact: float = 0.010  # shared face length between attached cuboids, m
    min_gap: float = 0.004  # separation of cuboids that do not share a face, m

    def __post_init__(self) -> None:
        own = "ShapeConfig"
        check_range(own, "cuboids", self.cuboids, 1, 5, integer=True)
        check_range(own, "length", self.length, 0.002, 0.3)
        check_range(own, "width", self.width, 0.002, 0.3)
        check_range(own, "height", self.height, 0.002, 0.3)
        check_value(own, "min_contact", self.min_contact, 0.001, min(self.length[0], self.width[0]))
        check_value(own, "min_gap", self.min_gap, 0.0, 0.05)


def _rect(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def _relation(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], cfg: ShapeConfig) -> str:
    """'face' (share a face of at least min_contact), 'apart' (at least min_gap), or 'bad'."""
    (alo, ahi), (blo, bhi) = a, b
    gap = np.maximum(blo - ahi, alo - bhi)  # per axis: > 0 separated, < 0 overlapping
    if np.all(gap < 0):
        return "bad"  # interiors overlap
    axis = int(np.argmax(gap))
    if abs(gap[axis]) < 1e-12 and -gap[1 - axis] >= cfg.min_contact - 1e-12:
        return "face"  # tested first: with min_gap = 0 a shared face is still a face
    if gap.max() >= cfg.min_gap - 1e-12 and gap.max() > 1e-12:
        return "apart"
    return "bad"


#: Placements tried for a cuboid before the whole draft is discarded.
_PLACEMENT_TRIES = 30


def _attach(
    rng: np.random.Generator, boxes: list[tuple[np.ndarray, np.ndarray]], size: np.ndarray, cfg: ShapeConfig
) -> tuple[np.ndarray, np.ndarray]:
    """A box of ``size`` sharing a face (at least min_contact long) with a random earlier box,
    and only faces-or-distance with all the others."""
    for _ in range(_PLACEMENT_TRIES):
        parent = boxes[int(rng.integers(len(boxes)))]
        sx, sy = _SIDES[int(rng.integers(4))]
        axis = 0 if sx else 1
        other = 1 - axis
        lo = np.zeros(2)
        lo[axis] = parent[1][axis] if (sx + sy) > 0 else parent[0][axis] - size[axis]
        low, high = parent[0][other] - size[other] + cfg.min_contact, parent[1][other] - cfg.min_contact
        lo[other] = rng.uniform(low, max(low, high))  # equal within round-off when both are 2 min_contact
        lo = g2.quantize(lo)
        box = (lo, g2.quantize(lo + size))
        if all(_relation(box, b, cfg) != "bad" for b in boxes):
            return box
    raise ValidationError(f"no place for cuboid {len(boxes)} after {_PLACEMENT_TRIES} tries")


def draft_shape(rng: np.random.Generator, cfg: ShapeConfig) -> Draft:
    count = int(rng.integers(cfg.cuboids[0], cfg.cuboids[1] + 1))
    boxes: list[tuple[np.ndarray, np.ndarray]] = []
    dims: list[dict[str, Any]] = []
    for k in range(count):
        length, width = rng.uniform(*cfg.length), rng.uniform(*cfg.width)
        height = float(g2.quantize(rng.uniform(*cfg.height)))
        along_y = bool(rng.random() < 0.5) and k > 0
        size = g2.quantize(np.array([width, length] if along_y else [length, width]))
        box = (g2.quantize(-size / 2), g2.quantize(size / 2)) if k == 0 else _attach(rng, boxes, size, cfg)
        boxes.append(box)
        dims.append(
            {
                "length": float(size[1 if along_y else 0]),
                "width": float(size[0 if along_y else 1]),
                "height": height,
                "along_y": along_y,
            }
        )

    corners = np.concatenate([_rect(lo, hi) for lo, hi in boxes])
    shift = recentre_offset(corners)
    pieces, design, cuboids = [], [], []
    for (lo, hi), d in zip(boxes, dims, strict=True):
        rect = g2.quantize(_rect(lo + shift, hi + shift))
        pieces.append(Prism(rect, 0.0, d["height"]))
        design.append(Slab(shapely.Polygon(rect), 0.0, d["height"]))
        cuboids.append({**d, "min": rect[0].tolist(), "max": rect[2].tolist()})
    com = center_of_mass(pieces)
    footprint = shapely.unary_union([s.region for s in design])
    params = {"cuboids": cuboids, "footprint": _footprint_ring(footprint)}
    frame = Pose((float(com[0]), float(com[1]), float(com[2])))
    return Draft(params=params, pieces=pieces, design=design, insertion_frame=frame)


def _footprint_ring(footprint: Any) -> list[list[float]]:
    if footprint.geom_type != "Polygon" or len(footprint.interiors) > 0 or not footprint.is_valid:
        raise ValidationError("shape footprint is not one polygon without holes")
    ring = shapely.Polygon(footprint.exterior).normalize().exterior
    coords = np.asarray(ring.coords)[:-1]
    return g2.ccw(g2.drop_collinear(g2.ccw(coords))).tolist()


def footprint(part: Part) -> shapely.Polygon:
    """The shape's footprint on the table (union of the cuboids' rectangles), m; a part file
    without one (a hand-edited family) is refused."""
    points = part.params.get("footprint")
    if not (
        isinstance(points, list)
        and len(points) >= 3
        and all(isinstance(q, list) and len(q) == 2 and all(isinstance(v, int | float) for v in q) for q in points)
    ):
        raise InputError(f"shape part {part.name!r} has no params.footprint (its outline: 3 or more [x, y] points)")
    return shapely.Polygon(points)


def check_shape(part: Part, cfg: ShapeConfig) -> None:
    """Cuboid sizes, face-to-face connection of all cuboids, and a hole-free footprint."""
    cuboids = part.params["cuboids"]
    if not cfg.cuboids[0] <= len(cuboids) <= cfg.cuboids[1]:
        raise ValidationError(f"shape has {len(cuboids)} cuboids, expected {cfg.cuboids[0]}-{cfg.cuboids[1]}")
    boxes = []
    for k, c in enumerate(cuboids):
        for key in ("length", "width", "height"):
            lo, hi = getattr(cfg, key)
            if not lo - 1e-8 <= c[key] <= hi + 1e-8:
                raise ValidationError(f"cuboid {k} {key} {c[key] * 1e3:.2f} mm outside {lo * 1e3}-{hi * 1e3} mm")
        boxes.append((np.asarray(c["min"]), np.asarray(c["max"])))
    linked = {0}
    frontier = [0]
    while frontier:
        i = frontier.pop()
        for j in range(len(boxes)):
            if j not in linked and _relation(boxes[i], boxes[j], cfg) == "face":
                linked.add(j)
                frontier.append(j)
    if len(linked) != len(boxes):
        raise ValidationError(f"shape is not connected: {len(boxes) - len(linked)} cuboid(s) detached")
    com = np.asarray(part.center_of_mass)
    if np.linalg.norm(np.asarray(part.insertion_frame.position) - com) > 1e-8:
        raise ValidationError("shape insertion frame is not at the centre of mass")
    ring = shapely.Polygon(part.params["footprint"])
    union = shapely.unary_union([shapely.box(*b[0], *b[1]) for b in boxes])
    if ring.symmetric_difference(union).area > 1e-9 * union.area:
        raise ValidationError("stored footprint differs from the cuboids' union")


SHAPE = Family(
    name="shape",
    stream=3,
    config_type=ShapeConfig,
    draft=draft_shape,
    check=check_shape,
    code=2,
    task="slots",
    help="cuboids joined face to face, put into slots",
    context=2,
)
