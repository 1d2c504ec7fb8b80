"""The top-down measures of a decomposition: height maps of a mesh and of its convex pieces,
their difference, and the bore the pieces leave clear.

The height map is what the depth image, the pre-shape and the insertion see of a part, so it is
the fair measure of a decomposition: a hull that bridges a bore shows in it as much as a terrace
does. Heights and lengths in metres, in the part frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.solid import Piece, Prism

#: (triangle, pixel) pairs per chunk of a height map (each pair holds ~20 float64 temporaries).
_PAIRS = 200_000


def mesh_heights(mesh: Any, pixels: int, pixel_size: float, centre: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """The mesh's top-down height map (m; 0 where it is absent) on the same grid as
    :class:`~asmgrasp.sim.depth.PlaneDepthCamera` centred at ``centre`` (x, y): the highest triangle
    over each pixel centre (exact, barycentric), vectorised over (triangle, pixel) pairs within
    each triangle's bounds."""
    return triangle_heights(np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)], pixels, pixel_size, centre)


def triangle_heights(
    triangles: np.ndarray, pixels: int, pixel_size: float, centre: tuple[float, float] = (0.0, 0.0)
) -> np.ndarray:
    """The top-down height map of triangles (k, 3, 3) as :func:`mesh_heights` describes."""
    n, s = pixels, pixel_size
    half = (n - 1) / 2
    tri = np.asarray(triangles, dtype=np.float64) - np.array([centre[0], centre[1], 0.0])
    lo, hi = tri[:, :, :2].min(axis=1), tri[:, :, :2].max(axis=1)
    c0 = np.clip(np.ceil(lo[:, 0] / s + half), 0, n).astype(np.int64)
    c1 = np.clip(np.floor(hi[:, 0] / s + half), -1, n - 1).astype(np.int64)
    r0 = np.clip(np.ceil(half - hi[:, 1] / s), 0, n).astype(np.int64)
    r1 = np.clip(np.floor(half - lo[:, 1] / s), -1, n - 1).astype(np.int64)
    ncol = np.maximum(c1 - c0 + 1, 0)
    counts = ncol * np.maximum(r1 - r0 + 1, 0)
    height = np.zeros(n * n)
    cum = np.cumsum(counts)
    chunks = np.split(np.arange(len(tri)), np.searchsorted(cum, np.arange(_PAIRS, int(cum[-1]) if len(cum) else 0, _PAIRS)))
    for part in chunks:  # at most _PAIRS (triangle, pixel) pairs and one triangle's at a time: memory stays small
        cnt = counts[part]
        total = int(cnt.sum())
        if not total:
            continue
        t = np.repeat(part, cnt)
        local = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        col = c0[t] + local % ncol[t]
        row = r0[t] + local // ncol[t]
        x = (col - half) * s
        y = -(row - half) * s
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            u = ((x - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (y - a[:, 1])) / det
            v = ((b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
            inside = (np.abs(det) > 1e-18) & (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12)
            z = a[:, 2] + u * (b[:, 2] - a[:, 2]) + v * (c[:, 2] - a[:, 2])
        np.maximum.at(height, (row * n + col)[inside], z[inside])
    return height.reshape(n, n)


def piece_triangles(pieces: list[Piece]) -> np.ndarray:
    """Triangles (k, 3, 3) whose highest point over every x, y is the pieces' top: each prism's top
    face (its sides are vertical) and every face of each hull."""
    from scipy.spatial import ConvexHull

    out = []
    for pc in pieces:
        if isinstance(pc, Prism):
            top = np.column_stack([pc.polygon, np.full(len(pc.polygon), pc.z1)])
            fan = np.arange(1, len(top) - 1)
            out.append(np.stack([np.broadcast_to(top[0], (len(fan), 3)), top[fan], top[fan + 1]], axis=1))
        else:
            out.append(pc.points[ConvexHull(pc.points).simplices])
    return np.concatenate(out)


def height_error(mesh: Any, pieces: list[Piece]) -> tuple[float, float]:
    """Mean |height| difference (m) between the pieces' and the mesh's top-down height maps, over
    the pixels either covers, and the share of those pixels that differ by more than 0.1 mm, on a
    grid of 0.5 mm (coarser above 256 mm) whose centres are offset by an odd fraction of a pixel
    (so that no pixel centre lies exactly on a CAD edge, where the two maps would disagree by a
    tie). Both maps are exact (barycentric over triangles), independent of the depth renderer."""
    extent = float(np.abs(mesh.bounds[:, :2]).max()) * 2 + 0.002
    size = max(0.0005, extent / 512)
    n = int(min(512, max(8, np.ceil(extent / size))))
    centre = (0.3137 * size, 0.1729 * size)
    truth = mesh_heights(mesh, n, size, centre)
    seen = triangle_heights(piece_triangles(pieces), n, size, centre)
    diff = np.abs(seen - truth)[(truth > 0) | (seen > 0)]
    return (float(diff.mean()), float((diff > 1e-4).mean())) if len(diff) else (0.0, 0.0)


def clear_bore(pieces: list[Piece], axis_xy: np.ndarray) -> float:
    """The widest vertical peg (m, diameter) on the axis at ``axis_xy`` that no piece meets."""
    return 2.0 * min(g2.distance_to_convex(axis_xy, pc.polygon) for pc in pieces)
