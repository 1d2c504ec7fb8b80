"""Closing a user's mesh: what CAD exporters leave open, closed where it can honestly be closed.

The steps, each reported with what it changed (:class:`RepairReport`):

1. refused: any vertex that is not a finite number (NaN or infinite coordinates cannot be repaired
   into a shape anyone meant);
2. trimesh's cleaning: exactly equal vertices merged, degenerate and duplicate faces removed;
3. shells written twice (an assembly exported with a body twice) dropped;
4. open seams welded: the vertices of open edges that lie within :data:`WELD` (10 um) of each
   other merged (exporters that write each CAD face separately leave the two sides' vertices a
   few digits apart);
5. what is still open (T-junctions, where a vertex lies on another face's edge; small holes) closed
   by MeshFix (Attene 2010, PyPI ``pymeshfix``), one shell at a time;
6. normals made consistent and pointing outwards.

Then refused, with the numbers, if the mesh is still open, if the filled holes make up more than
:data:`MAX_AREA_ADDED` (0.5%) of its surface (holes of one missing triangle or quad, filled
exactly, do not count), or if repair changed its volume by more than
:data:`MAX_VOLUME_CHANGE` (1%): a repair that invents that much surface or material is a guess,
not a repair. The volume before repair is that of the mesh as it came (the signed volume
of an open surface, about its centroid: exact for a closed one, off by the holes' share for an
open one).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asmgrasp.errors import InputError

#: Open-edge vertices closer than this (m) are one vertex: an exporter's seam, far below any feature a task sees.
WELD = 1e-5
#: The largest relative volume change a repair may make before the mesh is refused (a fraction).
MAX_VOLUME_CHANGE = 0.01
#: A surface is refused as crossing itself when the solid its cross-sections enclose differs from
#: the volume it bounds (its signed volume) by more than this (a fraction): overlapping bodies count
#: their overlap twice (two boxes half overlapping: 37.5%), a surface turned inside out where it
#: crosses counts a part negative; a fine export's slivers that cross by float rounding change
#: nothing. (MeshFix's exact triangle test took a minute on a ring of 200 sections: not used.)
MAX_CROSSING_VOLUME = 0.01
#: The largest share of the surface that filled holes may make up (beyond it, the fill is a guess).
MAX_AREA_ADDED = 0.005


@dataclass
class RepairReport:
    """What repair found and changed. Volumes in m^3 (after scaling to metres)."""

    faces_before: int = 0
    faces_after: int = 0
    open_edges_before: int = 0
    open_edges_after: int = 0
    volume_before: float = 0.0
    volume_after: float = 0.0
    shells_dropped: int = 0
    area_added: float = 0.0  # the share of the surface MeshFix's fill makes up (a hole of 3 or 4 edges is filled exactly)
    notes: list[str] = field(default_factory=list)

    @property
    def volume_change(self) -> float:
        """|after - before| / after (a fraction)."""
        return abs(self.volume_after - self.volume_before) / max(abs(self.volume_after), 1e-300)

    def to_json(self) -> dict[str, Any]:
        return {
            "faces_before": self.faces_before,
            "faces_after": self.faces_after,
            "open_edges_before": self.open_edges_before,
            "open_edges_after": self.open_edges_after,
            "volume_change": round(self.volume_change, 9),
            "shells_dropped": self.shells_dropped,
            "area_added": round(self.area_added, 9),
            "notes": list(self.notes),
        }


def check_finite(mesh: Any, source: str) -> None:
    """Refuse a mesh with a vertex that is not a finite number."""
    bad = np.asarray(~np.isfinite(np.asarray(mesh.vertices, dtype=np.float64)).all(axis=1))
    if bad.any():
        raise InputError(
            f"{source} has {int(bad.sum())} of {bad.size} vertices that are not finite numbers (NaN or infinite); "
            "expected finite coordinates: re-export the mesh"
        )


def open_edges(mesh: Any) -> int:
    """Edges that belong to exactly one face (0 for a closed surface)."""
    import trimesh

    return len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1))


def repair(mesh: Any, source: str, body: str | int | None = None) -> tuple[Any, RepairReport]:
    """The closed, outward-facing mesh made from ``mesh`` (a trimesh.Trimesh in metres) and what
    was done; raises :class:`InputError` naming ``source`` when it cannot be closed honestly, when
    it holds several separate bodies (unless ``body`` picks one: ``"largest"`` or its number,
    largest first). (A surface that crosses itself is refused by the caller, which slices it:
    :data:`MAX_CROSSING_VOLUME`.)"""
    import trimesh

    check_finite(mesh, source)
    rep = RepairReport(faces_before=len(mesh.faces))
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=False)
    mesh = _clean(mesh, rep, source)
    rep.open_edges_before = open_edges(mesh)
    rep.volume_before = _signed_volume(mesh)
    if rep.open_edges_before:
        mesh = _close(mesh, rep)
    _orient(mesh, rep)
    _judge(mesh, rep, source)
    mesh = one_body(mesh, source, body, rep)
    return mesh, rep


def one_body(mesh: Any, source: str, body: str | int | None, rep: RepairReport) -> Any:
    """The mesh's one solid body (its shells: the outer surface and the voids inside it).

    A shell inside another (a void, or a body in a void) belongs to the shell that holds it. With
    several outer shells, ``body`` picks one (``"largest"``, or its number ordered by volume,
    largest first); without it the mesh is refused, naming each body's size and volume."""
    import trimesh

    shells = mesh.split(only_watertight=False)
    if len(shells) <= 1:
        _one_of_one(body, source)
        return mesh
    order = sorted(range(len(shells)), key=lambda k: -abs(float(shells[k].volume)))
    shells = [shells[k] for k in order]
    outer: list[int] = []  # indices of shells inside no other
    owner: dict[int, int] = {}
    for k, shell in enumerate(shells):
        probe = np.asarray(shell.vertices[0], dtype=np.float64)
        holders = [j for j in range(k) if abs(winding_number(shells[j], probe)) > 0.5]
        if holders:
            owner[k] = holders[-1]  # the smallest shell that holds it
        else:
            outer.append(k)
    if len(outer) == 1:
        _one_of_one(body, source)
        return mesh
    sizes = "; ".join(
        f"{k + 1}: {' x '.join(f'{1e3 * e:.1f}' for e in shells[j].extents)} mm, {1e9 * abs(float(shells[j].volume)):.4g} mm^3"
        for k, j in enumerate(outer[:4])
    )
    more = f"; and {len(outer) - 4} more" if len(outer) > 4 else ""
    if body is None:
        raise InputError(
            f"{source} holds {len(outer)} separate bodies ({sizes}{more}); expected one part: give --body largest or --body N"
        )
    pick = 0 if body == "largest" else int(body) - 1
    if not 0 <= pick < len(outer):
        raise InputError(f"--body {body}: {source} holds {len(outer)} separate bodies ({sizes}{more})")

    def root(k: int) -> int:
        while k in owner:
            k = owner[k]
        return k

    kept = [s for k, s in enumerate(shells) if root(k) == outer[pick]]
    rep.notes.append(
        f"kept body {pick + 1} of {len(outer)} ({' x '.join(f'{1e3 * e:.1f}' for e in shells[outer[pick]].extents)} mm)"
    )
    return trimesh.util.concatenate(kept) if len(kept) > 1 else kept[0]


def _one_of_one(body: str | int | None, source: str) -> None:
    if body not in (None, "largest", 1):
        raise InputError(f"--body {body}: {source} holds one body (give --body 1, largest, or none)")


def winding_number(mesh: Any, point: np.ndarray) -> float:
    """The generalised winding number of a closed mesh about ``point`` (its triangles' solid
    angles over 4 pi; Jacobson et al. 2013): +-1 inside, 0 outside."""
    tri = np.asarray(mesh.triangles, dtype=np.float64) - point
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb
    return float(2.0 * np.arctan2(num, den).sum() / (4.0 * np.pi))


def _clean(mesh: Any, rep: RepairReport, source: str) -> Any:
    """Steps 2 and 3: exact duplicates merged, degenerate and duplicate faces removed, repeated shells dropped."""
    v0 = len(mesh.vertices)
    mesh.merge_vertices()
    if len(mesh.vertices) < v0:
        rep.notes.append(f"merged {v0 - len(mesh.vertices)} duplicate vertices")
    f0 = len(mesh.faces)
    faces = np.asarray(mesh.faces)
    distinct = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    mesh.update_faces(distinct)
    if not mesh.is_watertight:  # slivers of a closed mesh are harmless; of an open one, what MeshFix cannot mend
        mesh.update_faces(mesh.nondegenerate_faces(height=1e-10))
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < f0:
        rep.notes.append(f"removed {f0 - len(mesh.faces)} degenerate or duplicate faces")
    if len(mesh.faces) == 0:
        raise InputError(f"{source} has no triangle with an area")
    mesh, rep.shells_dropped = _drop_duplicate_shells(mesh)
    if rep.shells_dropped:
        rep.notes.append(f"dropped {rep.shells_dropped} shells that repeat another")
    return mesh


def _close(mesh: Any, rep: RepairReport) -> Any:
    """Steps 4 and 5, each only while edges are still open: weld seams, split T-junctions, fill
    small holes exactly, then MeshFix (whose made-up share of the surface is recorded)."""
    import trimesh

    welded = _weld_open(mesh, WELD)
    if welded:
        mesh = welded[0]
        rep.notes.append(f"welded {welded[1]} vertices of open seams (within {WELD * 1e6:g} um)")
    if open_edges(mesh):
        split = _split_t_junctions(mesh, WELD)
        if split:
            mesh = split[0]
            rep.notes.append(f"split {split[1]} faces at T-junctions (a vertex on another face's edge)")
    if open_edges(mesh):
        before = open_edges(mesh)
        trimesh.repair.fill_holes(mesh)
        if open_edges(mesh) < before:
            rep.notes.append(f"filled small holes ({before - open_edges(mesh)} open edges)")
    if open_edges(mesh):
        before, area = open_edges(mesh), float(mesh.area)
        mesh = _meshfix(mesh)
        rep.area_added = max(float(mesh.area) - area, 0.0) / max(float(mesh.area), 1e-300)
        rep.notes.append(f"filled holes of {before} open edges with MeshFix")
    return mesh


def _orient(mesh: Any, rep: RepairReport) -> None:
    """Step 6: a consistent winding, normals outwards."""
    import trimesh

    winding = mesh.is_winding_consistent
    inside_out = mesh.is_watertight and winding and mesh.volume < 0
    trimesh.repair.fix_normals(mesh, multibody=True)
    if not winding:
        rep.notes.append("made the faces' winding consistent")
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
    if inside_out:
        rep.notes.append("turned the normals outwards (they pointed in)")


def _judge(mesh: Any, rep: RepairReport, source: str) -> None:
    """Refuse what is still open, or was closed only by making up surface or volume."""
    rep.open_edges_after = open_edges(mesh)
    rep.faces_after = len(mesh.faces)
    if rep.open_edges_after or not mesh.is_watertight:
        raise InputError(
            f"{source} is not a closed solid even after repair ({rep.open_edges_before} open edges before, "
            f"{rep.open_edges_after} after); expected a closed surface: export it closed"
        )
    rep.volume_after = float(mesh.volume)
    if rep.area_added > MAX_AREA_ADDED:
        raise InputError(
            f"{source}: closing its {rep.open_edges_before} open edges needs {100 * rep.area_added:.2f}% of its surface made up; "
            f"expected at most {100 * MAX_AREA_ADDED:g}%: the holes are too large to close without guessing, export it closed"
        )
    if rep.volume_before < 0 and rep.volume_after > 0:
        rep.volume_before = -rep.volume_before  # an inside-out mesh: its signed volume was negative
    if rep.open_edges_before and rep.volume_change > MAX_VOLUME_CHANGE:
        raise InputError(
            f"{source}: closing its {rep.open_edges_before} open edges changed its volume by {100 * rep.volume_change:.1f}% "
            f"({1e9 * rep.volume_before:.4g} -> {1e9 * rep.volume_after:.4g} mm^3); expected at most "
            f"{100 * MAX_VOLUME_CHANGE:g}%: the holes are too large to close without guessing, export it closed"
        )
    if rep.open_edges_before:
        rep.notes.append(
            f"closing it changed the volume by {100 * rep.volume_change:.3f}% "
            f"and made up {100 * rep.area_added:.3f}% of the surface"
        )


def _signed_volume(mesh: Any) -> float:
    """Sum of the signed tetrahedra from the vertices' centroid to each face (m^3)."""
    tri = np.asarray(mesh.triangles, dtype=np.float64) - np.asarray(mesh.vertices).mean(axis=0)
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def _drop_duplicate_shells(mesh: Any) -> tuple[Any, int]:
    """The mesh without shells whose vertices (to 1 um) repeat an earlier shell's."""
    import trimesh

    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    if labels.max(initial=0) == 0:
        return mesh, 0
    seen: set[bytes] = set()
    keep = np.zeros(len(mesh.faces), dtype=bool)
    dropped = 0
    for label in np.unique(labels):
        faces = np.flatnonzero(labels == label)
        verts = np.round(np.asarray(mesh.vertices)[np.unique(mesh.faces[faces])] / 1e-6).astype(np.int64)
        key = np.unique(verts, axis=0).tobytes()
        if key in seen:
            dropped += 1
            continue
        seen.add(key)
        keep[faces] = True
    if not dropped:
        return mesh, 0
    out = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces[keep], process=False)
    out.remove_unreferenced_vertices()
    return out, dropped


def _weld_open(mesh: Any, tol: float) -> tuple[Any, int] | None:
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


def _split_t_junctions(mesh: Any, tol: float) -> tuple[Any, int] | None:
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


def _meshfix(mesh: Any) -> Any:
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
