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


def split_t_junctions(mesh: Any, tol: float) -> tuple[Any, int] | None:
    """Each face with an open edge (a, b) on which other open edges' vertices lie (within ``tol``
    of the segment, strictly between its ends) split into a fan through those vertices, so that
    the two sides share edges again; None when there is no such vertex."""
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
    splits: dict[int, list[tuple[float, int]]] = {}
    for chunk in np.array_split(loose, max(1, len(loose) * len(rows) // 2_000_000)):
        p = verts[chunk]
        t = np.einsum("pk,ek->pe", p, ab) - (a * ab).sum(axis=1)
        t = t / length2
        near = a[None] + t[..., None] * ab[None] - p[:, None]
        hit = (t > 1e-6) & (t < 1 - 1e-6) & ((near * near).sum(axis=2) < tol * tol)
        hit &= (chunk[:, None] != directed[rows, 0][None]) & (chunk[:, None] != directed[rows, 1][None])
        for i, e in zip(*np.nonzero(hit), strict=True):
            splits.setdefault(int(rows[e]), []).append((float(t[i, e]), int(chunk[i])))
    if not splits:
        return None
    keep = np.ones(len(faces), dtype=bool)
    extra = []
    for edge, points in splits.items():
        k, j = divmod(edge, 3)
        u, w, opposite = faces[k, j], faces[k, (j + 1) % 3], faces[k, (j + 2) % 3]
        chain = [u, *(m for _, m in sorted(points)), w]
        keep[k] = False
        extra += [(chain[i], chain[i + 1], opposite) for i in range(len(chain) - 1)]
    out = trimesh.Trimesh(verts.copy(), np.vstack([faces[keep], np.asarray(extra, dtype=faces.dtype)]), process=False)
    return out, len(splits)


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
