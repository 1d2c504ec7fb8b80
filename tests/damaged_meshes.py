"""The ways CAD exports arrive broken, made from a good mesh so the truth is known.

Each function takes a closed trimesh (any units) and returns a damaged copy (``nan_vertices``
writes the file itself, since trimesh will not export non-finite numbers faithfully):

* ``open_seam``: the faces on one side of a plane get their own copies of the vertices there,
  moved by ``gap`` (exporters that write each CAD face's tessellation separately leave such
  seams: the two sides' vertices differ in the last digits);
* ``t_junctions``: triangles on one side of edges split at the edge's midpoint while the
  neighbour across stays whole (a vertex lying on another face's edge);
* ``duplicated_shell``: the whole shell written twice (assemblies exported with a body twice);
* ``holes``: faces removed (a few triangles lost by the exporter);
* ``nan_vertices``: an STL (ASCII or binary) with some vertex coordinates NaN.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
import trimesh


def open_seam(mesh: Any, gap: float, axis: int = 0, at: float | None = None) -> Any:
    """Faces whose centroid lies above ``at`` (default: the middle) along ``axis`` get their own
    copies of the vertices they share with the other side, moved by ``gap`` along that axis."""
    m = mesh.copy()
    v, f = np.asarray(m.vertices, dtype=float), np.asarray(m.faces)
    cut = float(np.mean(m.bounds[:, axis])) if at is None else at
    upper = m.triangles_center[:, axis] > cut
    shared = np.intersect1d(np.unique(f[upper]), np.unique(f[~upper]))
    copies = v[shared].copy()
    copies[:, axis] += gap
    remap = np.arange(len(v))
    remap[shared] = len(v) + np.arange(len(shared))
    f = f.copy()
    f[upper] = remap[f[upper]]
    return trimesh.Trimesh(np.vstack([v, copies]), f, process=False)


def t_junctions(mesh: Any, count: int, seed: int = 0) -> Any:
    """``count`` edges (drawn with ``seed``) split at their midpoint in one of their two triangles."""
    m = mesh.copy()
    v, f = list(np.asarray(m.vertices, dtype=float)), [list(t) for t in np.asarray(m.faces)]
    rng = np.random.default_rng(seed)
    touched: set[int] = set()
    adjacency = np.asarray(m.face_adjacency)
    for a, b in adjacency[rng.permutation(len(adjacency))]:
        if len(touched) >= count:
            break
        if a in touched or b in touched:
            continue
        touched |= {int(a), int(b)}
        tri = f[a]
        shared = set(tri) & set(f[b])
        i = next(k for k in range(3) if tri[k] in shared and tri[(k + 1) % 3] in shared)
        p, q, r = tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]
        mid = len(v)
        v.append((np.asarray(v[p]) + np.asarray(v[q])) / 2)
        f[a] = [p, mid, r]
        f.append([mid, q, r])
    return trimesh.Trimesh(np.asarray(v), np.asarray(f), process=False)


def duplicated_shell(mesh: Any) -> Any:
    """The shell twice, on top of itself."""
    n = len(mesh.vertices)
    return trimesh.Trimesh(
        np.vstack([mesh.vertices, mesh.vertices]), np.vstack([mesh.faces, np.asarray(mesh.faces) + n]), process=False
    )


def holes(mesh: Any, count: int, seed: int = 0) -> Any:
    """``count`` faces (drawn with ``seed``, none sharing a vertex) removed."""
    rng = np.random.default_rng(seed)
    used: set[int] = set()
    drop = []
    for k in rng.permutation(len(mesh.faces)):
        if len(drop) >= count:
            break
        if used & set(mesh.faces[k].tolist()):
            continue
        used |= set(mesh.faces[k].tolist())
        drop.append(k)
    keep = np.setdiff1d(np.arange(len(mesh.faces)), drop)
    return trimesh.Trimesh(mesh.vertices.copy(), mesh.faces[keep], process=False)


def nan_vertices(mesh: Any, path: Path, count: int = 3, binary: bool = True) -> Path:
    """Write ``mesh`` as STL with the first coordinate of ``count`` triangles' first vertex NaN."""
    tri = np.asarray(mesh.triangles, dtype=np.float64).copy()
    tri[:count, 0, 0] = np.nan
    normals = np.asarray(mesh.face_normals, dtype=np.float64)
    if binary:
        rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
        rec["n"], rec["v"] = normals, tri
        path.write_bytes(b"damaged".ljust(80, b" ") + struct.pack("<I", len(tri)) + rec.tobytes())
    else:
        lines = ["solid damaged"]
        for n, t in zip(normals, tri, strict=True):
            lines.append(f"facet normal {n[0]:.9g} {n[1]:.9g} {n[2]:.9g}\n outer loop")
            lines += [f"  vertex {p[0]:.9g} {p[1]:.9g} {p[2]:.9g}" for p in t]
            lines.append(" endloop\nendfacet")
        lines.append("endsolid damaged")
        path.write_text("\n".join(lines) + "\n")
    return path
