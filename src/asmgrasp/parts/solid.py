"""Solids made of convex prisms: mass properties and the watertight boundary mesh.

A part is stored as convex pieces; every piece here is a right prism: a convex polygon in the x-y
plane extruded from ``z0`` to ``z1`` (metres, part frame). Prisms of one part never overlap, so
mass properties are plain sums, and the boundary mesh is their exact union, computed with
Manifold (``manifold3d``), whose booleans always return a closed 2-manifold and which merges
pieces that share faces.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import manifold3d
import numpy as np
import shapely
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
        return cls(bottom[:, :2], float(bottom[0, 2]), float(top[0, 2]))


def total_volume(prisms: Sequence[Prism]) -> float:
    return float(sum(p.volume for p in prisms))


def center_of_mass(prisms: Sequence[Prism]) -> Array:
    """Centre of mass of the union for uniform density (pieces do not overlap)."""
    vols = np.array([p.volume for p in prisms])
    cents = np.array([p.centroid for p in prisms])
    return (vols[:, None] * cents).sum(axis=0) / vols.sum()


def bounds(prisms: Sequence[Prism]) -> tuple[Array, Array]:
    """Axis-aligned bounding box (lower, upper) corners."""
    pts = np.concatenate([p.vertices() for p in prisms])
    return pts.min(axis=0), pts.max(axis=0)


@dataclass(frozen=True, eq=False)
class TriMesh:
    """A triangle mesh: vertices (n, 3) metres, faces (m, 3) indices, outward counter-clockwise."""

    vertices: Array
    faces: NDArray[np.int64]

    def volume(self) -> float:
        v = self.vertices[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)

    def face_normals(self) -> Array:
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)

    def is_watertight(self) -> bool:
        """Every edge is used by exactly two faces, once in each direction (closed and oriented)."""
        f = self.faces
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        if len(np.unique(directed, axis=0)) != len(directed):
            return False  # an edge used twice in the same direction: non-manifold or flipped face
        reverse = directed[:, ::-1]
        key = directed[:, 0] * (len(self.vertices) + 1) + directed[:, 1]
        rkey = reverse[:, 0] * (len(self.vertices) + 1) + reverse[:, 1]
        return bool(np.isin(rkey, key).all())

    def components(self) -> int:
        """Number of edge-connected components of the faces."""
        parent = np.arange(len(self.vertices))

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = int(parent[i])
            return i

        for a, b, c in self.faces:
            for u, v in ((a, b), (b, c)):
                ru, rv = find(int(u)), find(int(v))
                if ru != rv:
                    parent[ru] = rv
        used = np.unique(self.faces)
        return len({find(int(i)) for i in used})


def union_mesh(prisms: Sequence[Prism]) -> TriMesh:
    """The watertight boundary mesh of the union of the prisms.

    Manifold does not merge solids that only touch (two boxes sharing a face stay two shells), so
    the union is built from overlapping solids instead. The pieces are cut into horizontal slabs
    at every distinct height; a slab's cross-section is the 2D union of the pieces crossing it.
    All our solids are *terraced*: each slab's cross-section lies within the one below (walls on
    a plate, stacked gear layers, cuboids standing on the table), so every slab can be extended
    down into the slab below without changing the union, and the 3D union of these overlapping
    extrusions is the exact boundary.
    """
    if not prisms:
        raise GeometryError("cannot mesh a part with no pieces")
    levels = sorted({p.z0 for p in prisms} | {p.z1 for p in prisms})
    solids = []
    below: shapely.Polygon | shapely.MultiPolygon | None = None
    for j, (za, zb) in enumerate(zip(levels[:-1], levels[1:], strict=True)):
        zm = 0.5 * (za + zb)
        region = shapely.unary_union([shapely.Polygon(p.polygon) for p in prisms if p.z0 < zm < p.z1])
        if region.is_empty:
            raise GeometryError(f"part has a gap between z = {za} and {zb} m")
        z_low = za
        if below is not None:
            if region.difference(below).area > 1e-9 * region.area:
                raise GeometryError(f"slab at z = {za} m overhangs the slab below (solid is not terraced)")
            z_low = za - 0.5 * (za - levels[j - 1])
        solids.extend(_extrusion(poly, z_low, zb) for poly in _polygons(region))
        below = region
    solid = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add) if len(solids) > 1 else solids[0]
    if solid.status() != manifold3d.Error.NoError:
        raise GeometryError(f"union of {len(prisms)} pieces failed: {solid.status()}")
    mesh = solid.to_mesh64()
    verts = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise GeometryError("union of the pieces is empty")
    return TriMesh(verts.copy(), faces.copy())


def _polygons(region: shapely.Polygon | shapely.MultiPolygon) -> list[shapely.Polygon]:
    if region.geom_type == "Polygon":
        return [region]
    if region.geom_type == "MultiPolygon":
        return list(region.geoms)
    raise GeometryError(f"cross-section is a {region.geom_type}, expected polygons")


def _extrusion(poly: shapely.Polygon, z0: float, z1: float) -> manifold3d.Manifold:
    """A closed, outward-oriented extrusion of a polygon with holes, as a Manifold."""
    outer = g2.ccw(np.asarray(poly.exterior.coords)[:-1])
    holes = [g2.ccw(np.asarray(r.coords)[:-1])[::-1] for r in poly.interiors]  # clockwise
    verts2d, tri = g2.triangulate(outer, [h[::-1] for h in holes])
    n = len(verts2d)
    verts = np.concatenate([np.column_stack([verts2d, np.full(n, z0)]), np.column_stack([verts2d, np.full(n, z1)])])
    faces = [tri[:, ::-1], tri + n]  # bottom faces down, top faces up
    start = 0
    for ring in [outer, *holes]:
        k = np.arange(len(ring)) + start
        k1 = np.roll(k, -1)
        faces.append(np.column_stack([k, k1, k1 + n]))
        faces.append(np.column_stack([k, k1 + n, k + n]))
        start += len(ring)
    mesh = manifold3d.Mesh64(vert_properties=verts, tri_verts=np.concatenate(faces).astype(np.uint64))
    solid = manifold3d.Manifold(mesh)
    if solid.status() != manifold3d.Error.NoError:
        raise GeometryError(f"extrusion over [{z0}, {z1}] m is not a valid solid: {solid.status()}")
    return solid


def extrude(polygon: Array, holes: list[Array] | None, z0: float, z1: float) -> list[Prism]:
    """Exact convex pieces of a polygon with holes extruded over [z0, z1]."""
    if not z1 > z0:
        raise GeometryError(f"extrusion needs z1 > z0, got [{z0}, {z1}]")
    return [Prism(poly, z0, z1) for poly in g2.convex_decomposition(polygon, holes)]
