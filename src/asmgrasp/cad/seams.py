"""Closing what a mesh leaves open: seams welded, T-junctions split, holes filled by MeshFix.

The tools :func:`asmgrasp.cad.repair.repair` applies, each only while edges are still open; it
judges what they made up. Lengths in metres.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

#: A vertex this close (m) to an open edge's line lies on it to rounding: a T-junction even where the
#: other side's open edges do not run along the edge (a seam opened across it).
ON_EDGE = 1e-9


def weld_open(mesh: Any, tol: float) -> tuple[Any, int] | None:
    """The mesh with the vertices of open edges within ``tol`` of each other merged (and the faces
    that collapse removed), and how many vertices went; None when none are that close."""
    import trimesh
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    edges = mesh.edges_sorted[trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)]
    loose = np.unique(edges)
    pairs = cKDTree(mesh.vertices[loose]).query_pairs(tol, output_type="ndarray")
    if not len(pairs):
        return None
    n = len(mesh.vertices)
    graph = coo_matrix((np.ones(len(pairs)), (loose[pairs[:, 0]], loose[pairs[:, 1]])), shape=(n, n))
    count, labels = connected_components(graph, directed=False)
    first = np.full(count, n)
    np.minimum.at(first, labels, np.arange(n))
    faces = first[labels][mesh.faces]
    keep = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    out = trimesh.Trimesh(mesh.vertices.copy(), faces[keep], process=False)
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    return out, n - count


def split_t_junctions(mesh: Any, tol: float, strict: bool = False) -> tuple[Any, int] | None:
    """Each face with an open edge (a, b) on which other open edges' vertices lie (within ``tol``
    of the segment, strictly between its ends) split into a fan through those vertices (from the
    opposite corner; from the face's centroid where two or three of its edges are split), so that
    the two sides share edges again; how many faces were split, or None when there is no such vertex."""
    import trimesh

    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    directed = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # face k's edges at 3k, 3k+1, 3k+2
    rows = trimesh.grouping.group_rows(np.sort(directed, axis=1), require_count=1)
    if not len(rows):
        return None
    loose = np.unique(directed[rows])
    a, b = verts[directed[rows, 0]], verts[directed[rows, 1]]
    ab = b - a
    length2 = np.maximum((ab * ab).sum(axis=1), 1e-300)
    splits: dict[int, list[tuple[float, int, bool]]] = {}  # edge row: (t, vertex, on the line to rounding)
    for chunk in np.array_split(loose, max(1, len(loose) * len(rows) // 2_000_000)):
        p = verts[chunk]
        t = np.einsum("pk,ek->pe", p, ab) - (a * ab).sum(axis=1)
        t = t / length2
        near = a[None] + t[..., None] * ab[None] - p[:, None]
        hit = (t > 1e-6) & (t < 1 - 1e-6) & ((near * near).sum(axis=2) < tol * tol)
        hit &= (chunk[:, None] != directed[rows, 0][None]) & (chunk[:, None] != directed[rows, 1][None])
        off = (near * near).sum(axis=2)
        if strict:  # a vertex splits the one edge it lies nearest, not each edge of a thin fan it passes close to
            nearest = np.argmin(np.where(hit, off, np.inf), axis=1)
            hit &= np.arange(hit.shape[1])[None] == nearest[:, None]
        for i, e in zip(*np.nonzero(hit), strict=True):
            splits.setdefault(int(rows[e]), []).append((float(t[i, e]), int(chunk[i]), bool(off[i, e] < ON_EDGE**2)))
    if not splits:
        return None
    open_set = {(int(min(u, w)), int(max(u, w))) for u, w in directed[rows]}
    by_face: dict[int, dict[int, list[int]]] = {}
    for edge, points in splits.items():
        k, j = divmod(edge, 3)
        ordered = sorted(points)
        if strict:
            chain = _along(int(faces[k, j]), [m for _, m, _ in ordered], int(faces[k, (j + 1) % 3]), open_set)
            chain = chain or [m for _, m, exact in ordered if exact]
        else:
            chain = [m for _, m, _ in ordered]
        if chain:
            by_face.setdefault(k, {})[j] = chain
    if not by_face:
        return None
    keep = np.ones(len(faces), dtype=bool)
    extra: list[tuple[int, int, int]] = []
    centres: list[np.ndarray] = []
    for k, edges in by_face.items():
        keep[k] = False
        if len(edges) == 1 or not strict:  # a fan from the corner opposite each split edge
            for j, inner in edges.items():
                u, w, opposite = int(faces[k, j]), int(faces[k, (j + 1) % 3]), int(faces[k, (j + 2) % 3])
                fan = [u, *inner, w]
                extra += [(fan[i], fan[i + 1], opposite) for i in range(len(fan) - 1)]
            continue
        # split on two or three edges (a CAD face's loose triangle among finer neighbours): every corner
        # fan would have a flat triangle along a split edge, so fan from the face's centroid instead
        ring = [int(v) for j in range(3) for v in (faces[k, j], *edges.get(j, []))]
        centre = len(verts) + len(centres)
        centres.append(verts[faces[k]].mean(axis=0))
        extra += [(ring[i], ring[(i + 1) % len(ring)], centre) for i in range(len(ring))]
    points_out = np.vstack([verts, *centres]) if centres else verts.copy()
    out = trimesh.Trimesh(points_out, np.vstack([faces[keep], np.asarray(extra, dtype=faces.dtype)]), process=False)
    return out, len(by_face)


def _along(a: int, points: list[int], b: int, open_set: set[tuple[int, int]]) -> list[int]:
    """Of the ``points`` near the open edge (a, b) (sorted from a to b), those that the other side's
    open edges run through from a to b (the longest such chain); [] when no chain of them joins a to b.
    A vertex merely near a long sliver's edge (a CAD fan of thin triangles passes within a micrometre
    of its neighbours' corners) is on no such chain."""
    nodes = [a, *points, b]
    best: list[list[int] | None] = [[0], *([None] * (len(nodes) - 1))]  # the longest chain from a to each node
    for j in range(1, len(nodes)):
        for i in range(j):
            chain, edge = best[i], (min(nodes[i], nodes[j]), max(nodes[i], nodes[j]))
            if chain is None or (i == 0 and j == len(nodes) - 1) or edge not in open_set:
                continue  # (a, b) itself is open: a chain passes through a point
            if best[j] is None or len(chain) + 1 > len(best[j] or []):
                best[j] = [*chain, j]
    end = best[-1]
    return [nodes[i] for i in end[1:-1]] if end else []


def meshfix(mesh: Any) -> Any:
    """The holes of each open shell filled by MeshFix (closed shells as they are)."""
    import pymeshfix
    import trimesh

    shells = mesh.split(only_watertight=False)
    out = []
    for shell in shells:
        if shell.is_watertight:
            out.append(shell)
            continue
        with _silent():  # MeshFix prints its progress to the process's stdout
            fix = pymeshfix.PyTMesh()
            fix.load_array(np.asarray(shell.vertices, dtype=np.float64), np.asarray(shell.faces, dtype=np.int32))
            fix.fill_small_boundaries(nbe=0, refine=True)
            points, tris = fix.return_arrays()
        if len(tris):
            out.append(trimesh.Trimesh(np.asarray(points, dtype=np.float64), np.asarray(tris), process=False))
    if not out:
        return mesh
    return trimesh.util.concatenate(out)


@contextlib.contextmanager
def _silent() -> Iterator[None]:
    """File descriptors 1 and 2 sent to /dev/null meanwhile (C++ libraries write to them directly)."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)
