"""The watertight boundary mesh of a solid: :class:`TriMesh` and :func:`union_mesh`, which builds
it exactly for a union of prisms (:class:`asmgrasp.parts.solid.Prism`; metres, part frame)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from asmgrasp.errors import GeometryError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.solid import Array, Prism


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
        """Number of edge-connected components of the faces (label propagation, vectorized)."""
        labels = np.arange(len(self.vertices))
        while True:
            face_min = labels[self.faces].min(axis=1)
            new = labels.copy()
            np.minimum.at(new, self.faces, face_min[:, None])
            new = new[new]  # pointer jumping: shortcut chains of labels
            if np.array_equal(new, labels):
                break
            labels = new
        return len(np.unique(labels[np.unique(self.faces)]))


def union_mesh(prisms: Sequence[Prism]) -> TriMesh:
    """The watertight boundary mesh of the union of the prisms, built directly (no booleans).

    All our solids are *terraced*: cut into horizontal slabs at every distinct height, each
    slab's cross-section lies within the one below (walls on a plate, stacked gear layers,
    cuboids standing on the table). Such a solid is a set of vertical columns over the faces of
    one planar arrangement: the rings of every cross-section, noded together with snap rounding on
    the :data:`~asmgrasp.parts.geometry2d.QUANTUM` grid. Each arrangement face is a column
    [0, H]; the boundary is the faces' bottoms and tops, plus vertical walls on each arrangement
    edge between columns of different heights, split at every slab level so that all edges
    match (no T-junctions). Triangulated caps get back the collinear boundary points the
    triangulator drops. The result is closed and consistently oriented by construction; a
    configuration that would not be a 2-manifold (two columns touching along one line) shows up as
    an edge used twice in one direction, which :meth:`TriMesh.is_watertight` rejects.

    (Mesh booleans were tried first: Manifold neither merges solids that only touch nor always
    resolves coplanar overlaps without leaving zero-width cracks.)
    """
    if not prisms:
        raise GeometryError("cannot mesh a part with no pieces")
    levels = sorted({p.z0 for p in prisms} | {p.z1 for p in prisms})
    regions = _slab_regions(prisms, levels)
    lines = [ring for region in regions for poly in _polygons(region) for ring in (poly.exterior, *poly.interiors)]
    noded = shapely.unary_union(lines, grid_size=g2.QUANTUM)
    faces = [shapely.geometry.polygon.orient(f, 1.0) for f in shapely.polygonize(list(_lines(noded))).geoms]
    heights = [_column_height(f, regions, levels) for f in faces]

    nodes: dict[tuple[float, float], int] = {}
    vert_index: dict[tuple[int, int], int] = {}
    verts: list[tuple[float, float, float]] = []

    def vid(xy: tuple[float, float], level: int) -> int:
        n = nodes.setdefault(xy, len(nodes))
        key = (n, level)
        if key not in vert_index:
            vert_index[key] = len(verts)
            verts.append((xy[0], xy[1], levels[level]))
        return vert_index[key]

    tris: list[tuple[int, int, int]] = []
    left: dict[tuple[tuple[float, float], tuple[float, float]], int] = {}
    for f, (face, top) in enumerate(zip(faces, heights, strict=True)):
        for ring in (face.exterior, *face.interiors):
            pts = [tuple(map(float, c)) for c in ring.coords[:-1]]
            for a, b in zip(pts, pts[1:] + pts[:1], strict=True):
                left[(a, b)] = f  # type: ignore[index]
        if top == 0:
            continue
        for a, b, c in _cap_triangles(face):
            tris.append((vid(a, top), vid(b, top), vid(c, top)))
            tris.append((vid(a, 0), vid(c, 0), vid(b, 0)))
    for (a, b), f in left.items():
        inside, outside = heights[f], heights[left[(b, a)]] if (b, a) in left else 0
        for k in range(outside, inside):  # a wall facing right of a -> b, one band per slab
            tris.append((vid(a, k), vid(b, k), vid(b, k + 1)))
            tris.append((vid(a, k), vid(b, k + 1), vid(a, k + 1)))
    if not tris:
        raise GeometryError("union of the pieces is empty")
    return TriMesh(np.array(verts, dtype=np.float64), np.array(tris, dtype=np.int64))


def _slab_regions(prisms: Sequence[Prism], levels: list[float]) -> list[Any]:
    regions: list[Any] = []
    for za, zb in itertools.pairwise(levels):
        zm = 0.5 * (za + zb)
        region = shapely.unary_union([shapely.Polygon(p.polygon) for p in prisms if p.z0 < zm < p.z1], grid_size=g2.QUANTUM)
        if region.is_empty:
            raise GeometryError(f"part has a gap between z = {za} and {zb} m")
        # Quantized corners (10 nm) may leave nm-wide slivers past the slab below: tolerated here
        # and absorbed by snap rounding in the arrangement.
        if regions and region.difference(regions[-1]).area > region.length * g2.QUANTUM:
            raise GeometryError(f"slab at z = {za} m overhangs the slab below (solid is not terraced)")
        regions.append(region)
    return regions


def _column_height(face: shapely.Polygon, regions: list[Any], levels: list[float]) -> int:
    """Index of the level at the top of the column over ``face`` (0: empty)."""
    point = face.representative_point()
    inside = [bool(shapely.dwithin(region, point, 2 * g2.QUANTUM)) for region in regions]
    top = sum(inside)
    if inside != [True] * top + [False] * (len(regions) - top):
        raise GeometryError(f"column at {point.x:.6f}, {point.y:.6f} m is not filled from the bottom")
    return top


def _lines(geom: Any) -> list[Any]:
    if geom.geom_type == "LineString":
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if g.geom_type == "LineString"]


def _polygons(region: Any) -> list[shapely.Polygon]:
    if region.geom_type == "Polygon":
        return [region]
    if region.geom_type in ("MultiPolygon", "GeometryCollection"):
        return [g for g in region.geoms if g.geom_type == "Polygon"]
    raise GeometryError(f"cross-section is a {region.geom_type}, expected polygons")


def _cap_triangles(face: shapely.Polygon) -> list[tuple[tuple[float, float], ...]]:
    """Counter-clockwise triangles of a face that keep every boundary point as a vertex.

    The triangulator skips collinear boundary points; each triangle edge that jumped over such
    points is split into a fan from the opposite corner, so neighbouring walls meet it edge to edge.
    """
    rings = [np.asarray(r.coords)[:-1] for r in (face.exterior, *face.interiors)]
    verts, tri = g2.triangulate(rings[0], rings[1:])
    ring_of = np.concatenate([np.full(len(r), k) for k, r in enumerate(rings)])
    start = np.concatenate([[0], np.cumsum([len(r) for r in rings])[:-1]])
    used = np.zeros(len(verts), dtype=bool)
    used[tri.ravel()] = True

    def skipped(i: int, j: int) -> list[int]:
        k, n = int(ring_of[i]), len(rings[int(ring_of[i])])
        if ring_of[j] != k:
            return []
        out: list[int] = []
        cur = i
        for _ in range(n):
            cur = int(start[k] + (cur - start[k] + 1) % n)
            if cur == j:
                return out
            if used[cur]:
                return []  # j is not the next used point: a diagonal
            out.append(cur)
        return []

    out: list[tuple[tuple[float, float], ...]] = []
    for t in tri:
        poly = [int(v) for v in t]
        for e in range(3):
            a, b, c = poly[e], poly[(e + 1) % 3], poly[(e + 2) % 3]
            extra = skipped(a, b)
            if extra:
                chain = [a, *extra, b]
                fan = [(chain[m], chain[m + 1], c) for m in range(len(chain) - 1)]
                break
        else:
            fan = [(poly[0], poly[1], poly[2])]
        # a triangle with two jumped edges: split the remaining fan triangles again
        pending = fan
        while pending:
            tri3 = pending.pop()
            for e in range(3):
                a, b, c = tri3[e], tri3[(e + 1) % 3], tri3[(e + 2) % 3]
                extra = skipped(a, b)
                if extra:
                    chain = [a, *extra, b]
                    pending.extend((chain[m], chain[m + 1], c) for m in range(len(chain) - 1))
                    break
            else:
                out.append(tuple((float(verts[v][0]), float(verts[v][1])) for v in tri3))
    return out
