"""Solids made of convex pieces and their mass properties.

A part is stored as convex pieces. Generated parts and sliced meshes are made of right prisms
(:class:`Prism`: a convex polygon in the x-y plane extruded from ``z0`` to ``z1``, metres, part
frame); a user's mesh decomposed by CoACD is made of general convex polyhedra (:class:`Hull`).
Both speak the same interface: ``vertices()``, ``halfspaces()``, ``volume``, ``centroid``, and a
conservative prism around them (``polygon``, the piece's x-y shadow, over [``z0``, ``z1``]), which
the gripper's pre-shape plans against. Pieces of one part do not overlap (CoACD's hulls by at most
its concavity), so mass properties are plain sums; the boundary mesh of a union of prisms is built
exactly by :func:`asmgrasp.parts.boundary.union_mesh`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import GeometryError
from asmgrasp.parts import geometry2d as g2

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Prism:
    """A convex piece: a counter-clockwise convex polygon (n, 2) extruded over [z0, z1], metres."""

    polygon: Array
    z0: float
    z1: float

    def __post_init__(self) -> None:
        poly = np.asarray(self.polygon, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise GeometryError(f"a prism needs an (n >= 3, 2) polygon, got shape {poly.shape}")
        object.__setattr__(self, "polygon", poly)
        object.__setattr__(self, "_area", g2.signed_area(poly))

    @property
    def area(self) -> float:
        return float(self._area)  # type: ignore[attr-defined]

    @property
    def height(self) -> float:
        return self.z1 - self.z0

    @property
    def volume(self) -> float:
        return self.area * self.height

    @property
    def centroid(self) -> Array:
        c = g2.centroid(self.polygon)
        return np.array([c[0], c[1], 0.5 * (self.z0 + self.z1)])

    def vertices(self) -> Array:
        """(2n, 3) vertices: the bottom ring, then the top ring."""
        n = len(self.polygon)
        bottom = np.column_stack([self.polygon, np.full(n, self.z0)])
        top = np.column_stack([self.polygon, np.full(n, self.z1)])
        return np.concatenate([bottom, top])

    def translated(self, dx: float, dy: float, dz: float = 0.0) -> Prism:
        return Prism(self.polygon + np.array([dx, dy]), self.z0 + dz, self.z1 + dz)

    def halfspaces(self) -> tuple[Array, Array]:
        """The faces as half-spaces ``n . p <= d``: normals (m, 3), offsets (m,): the sides, top, bottom."""
        poly = self.polygon
        edge = np.roll(poly, -1, axis=0) - poly
        out = np.column_stack([edge[:, 1], -edge[:, 0]]) / np.linalg.norm(edge, axis=1, keepdims=True)
        normals = np.zeros((len(poly) + 2, 3))
        normals[:-2, :2] = out
        normals[-2] = (0.0, 0.0, 1.0)
        normals[-1] = (0.0, 0.0, -1.0)
        offsets = np.concatenate([np.einsum("ij,ij->i", out, poly), [self.z1, -self.z0]])
        return normals, offsets

    @classmethod
    def from_vertices(cls, vertices: Array) -> Prism:
        """Inverse of :meth:`vertices`; raises GeometryError if the points are not such a prism."""
        v = np.asarray(vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 6 or len(v) % 2:
            raise GeometryError(f"a prism piece needs an even number (>= 6) of [x, y, z] vertices, got shape {v.shape}")
        n = len(v) // 2
        bottom, top = v[:n], v[n:]
        if not (np.all(bottom[:, 2] == bottom[0, 2]) and np.all(top[:, 2] == top[0, 2])):
            raise GeometryError("a prism piece's bottom and top rings must each be level")
        if not np.array_equal(bottom[:, :2], top[:, :2]) or top[0, 2] <= bottom[0, 2]:
            raise GeometryError("a prism piece's top ring must lie straight above its bottom ring")
        if not (g2.signed_area(bottom[:, :2]) > 0.0 and g2.is_convex(bottom[:, :2], 1e-5)):
            raise GeometryError("a prism piece's ring must be convex and counter-clockwise")
        return cls(bottom[:, :2], float(bottom[0, 2]), float(top[0, 2]))


@dataclass(frozen=True, eq=False)
class Hull:
    """A convex piece of any shape: the convex hull of ``points`` (n >= 4, 3), metres. Only the
    hull's corners are kept; faces come from Qhull (coplanar facets merged)."""

    points: Array
    polygon: Array = field(init=False)  # the x-y shadow, counter-clockwise

    def __post_init__(self) -> None:
        from scipy.spatial import ConvexHull, QhullError

        pts = np.asarray(self.points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4 or not np.all(np.isfinite(pts)):
            raise GeometryError(f"a hull piece needs (n >= 4, 3) finite points, got shape {pts.shape}")
        try:
            hull = ConvexHull(pts)
        except QhullError as exc:
            raise GeometryError(f"a hull piece must span a volume: {str(exc).splitlines()[0]}") from None
        corners = pts[np.sort(hull.vertices)]
        eq = np.round(hull.equations, 9)  # merge the triangles of one face
        _, first = np.unique(eq, axis=0, return_index=True)
        planes = hull.equations[np.sort(first)]
        # volume and centroid: tetrahedra from an interior point to each triangle
        inner = corners.mean(axis=0)
        tri = pts[hull.simplices]
        vol = np.abs(np.einsum("ij,ij->i", tri[:, 0] - inner, np.cross(tri[:, 1] - inner, tri[:, 2] - inner))) / 6.0
        cent = (vol[:, None] * (tri.sum(axis=1) + inner) / 4.0).sum(axis=0) / vol.sum()
        shadow = _shadow(corners[:, :2])
        object.__setattr__(self, "points", corners)
        object.__setattr__(self, "_normals", planes[:, :3])
        object.__setattr__(self, "_offsets", -planes[:, 3])
        object.__setattr__(self, "_volume", float(vol.sum()))
        object.__setattr__(self, "_centroid", cent)
        object.__setattr__(self, "polygon", shadow)

    @property
    def z0(self) -> float:
        return float(self.points[:, 2].min())

    @property
    def z1(self) -> float:
        return float(self.points[:, 2].max())

    @property
    def volume(self) -> float:
        return float(self._volume)  # type: ignore[attr-defined]

    @property
    def centroid(self) -> Array:
        return np.asarray(self._centroid).copy()  # type: ignore[attr-defined]

    def vertices(self) -> Array:
        return self.points.copy()

    def halfspaces(self) -> tuple[Array, Array]:
        return self._normals.copy(), self._offsets.copy()  # type: ignore[attr-defined]

    def translated(self, dx: float, dy: float, dz: float = 0.0) -> Hull:
        return Hull(self.points + np.array([dx, dy, dz]))


def _shadow(xy: Array) -> Array:
    """The counter-clockwise convex hull of points in the plane (Andrew's monotone chain)."""
    pts = sorted(set(map(tuple, np.asarray(xy).tolist())))
    if len(pts) < 3:
        raise GeometryError("a hull piece's shadow must have an area")

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 0:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    ring = np.array(lower[:-1] + upper[:-1])
    if len(ring) < 3:
        raise GeometryError("a hull piece's shadow must have an area")
    return ring


#: A convex piece of a part: a prism, or a general hull (a user's mesh decomposed by CoACD).
Piece = Prism | Hull


def piece_from_vertices(vertices: Array) -> Piece:
    """The piece stored as ``vertices``: a prism if they are one (bottom ring, then top ring), else their hull."""
    try:
        return Prism.from_vertices(vertices)
    except GeometryError:
        return Hull(np.asarray(vertices, dtype=np.float64))


def total_volume(prisms: Sequence[Piece]) -> float:
    return float(sum(p.volume for p in prisms))


def center_of_mass(prisms: Sequence[Piece]) -> Array:
    """Centre of mass of the union for uniform density (pieces do not overlap)."""
    vols = np.array([p.volume for p in prisms])
    cents = np.array([p.centroid for p in prisms])
    return (vols[:, None] * cents).sum(axis=0) / vols.sum()


def bounds(prisms: Sequence[Piece]) -> tuple[Array, Array]:
    """Axis-aligned bounding box (lower, upper) corners."""
    pts = np.concatenate([p.vertices() for p in prisms])
    return pts.min(axis=0), pts.max(axis=0)


def extrude(polygon: Array, holes: list[Array] | None, z0: float, z1: float) -> list[Prism]:
    """Exact convex pieces of a polygon with holes extruded over [z0, z1]."""
    if not z1 > z0:
        raise GeometryError(f"extrusion needs z1 > z0, got [{z0}, {z1}]")
    return [Prism(poly, z0, z1) for poly in g2.convex_decomposition(polygon, holes)]
