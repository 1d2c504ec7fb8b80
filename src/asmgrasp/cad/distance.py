"""The distance from points to a mesh's surface (m): how far a simplified copy strays from the mesh."""

from __future__ import annotations

from typing import Any

import numpy as np


def surface_distance(points: Any, mesh: Any, neighbours: int = 12, sample: int = 4000) -> float:
    """The largest distance (m) from ``points`` (up to ``sample`` of them, evenly spaced in their
    order) to the triangles of ``mesh``: each point against the ``neighbours`` triangles whose
    centroids are nearest it (exact point-triangle distances; an upper bound where the nearest
    triangle is not among them)."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    if len(pts) > sample:
        pts = pts[np.linspace(0, len(pts) - 1, sample).astype(np.int64)]
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    k = min(neighbours, len(tri))
    _, near = cKDTree(tri.mean(axis=1)).query(pts, k=k)
    near = np.asarray(near).reshape(len(pts), k)
    best = np.full(len(pts), np.inf)
    for j in range(k):
        best = np.minimum(best, _point_triangle(pts, tri[near[:, j]]))
    return float(best.max()) if len(best) else 0.0


def _point_triangle(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distances from points p (n, 3) to triangles (n, 3, 3), pairwise."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    unit = n / np.maximum(area2, 1e-300)[:, None]
    height = np.einsum("ij,ij->i", p - a, unit)
    q = p - height[:, None] * unit  # the projection onto the plane

    def inside(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.einsum("ij,ij->i", np.cross(v - u, q - u), unit) >= 0

    face = (area2 > 1e-300) & inside(a, b) & inside(b, c) & inside(c, a)

    def segment(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        d = v - u
        t = np.clip(np.einsum("ij,ij->i", p - u, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0.0, 1.0)
        return np.linalg.norm(p - (u + t[:, None] * d), axis=1)

    edges = np.minimum(np.minimum(segment(a, b), segment(b, c)), segment(c, a))
    return np.where(face, np.abs(height), edges)
