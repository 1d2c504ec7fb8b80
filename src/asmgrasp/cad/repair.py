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

The shells and the one body: :mod:`asmgrasp.cad.bodies`; the tools of steps 4 and 5:
:mod:`asmgrasp.cad.seams`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asmgrasp.cad.bodies import drop_duplicate_shells, one_body
from asmgrasp.cad.seams import meshfix, split_t_junctions, weld_open
from asmgrasp.errors import InputError

#: Open-edge vertices closer than this (m) are one vertex: an exporter's seam, far below any feature a task sees.
WELD = 1e-5
#: The largest relative volume change a repair may make before the mesh is refused (a fraction).
MAX_VOLUME_CHANGE = 0.01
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
    :data:`~asmgrasp.cad.crossing.MAX_CROSSING_VOLUME`.)"""
    import trimesh

    check_finite(mesh, source)
    rep = RepairReport(faces_before=len(mesh.faces))
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=False)
    mesh = _clean(mesh, rep, source)
    rep.open_edges_before = open_edges(mesh)
    rep.volume_before = _signed_volume(mesh)
    if rep.open_edges_before:
        mesh = _close(mesh, rep)
    gap = _widest_gap(mesh) if open_edges(mesh) else None
    _orient(mesh, rep)
    _judge(mesh, rep, source, gap)
    mesh = one_body(mesh, source, body, rep.notes)
    return mesh, rep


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
    mesh, rep.shells_dropped = drop_duplicate_shells(mesh)
    if rep.shells_dropped:
        rep.notes.append(f"dropped {rep.shells_dropped} shells that repeat another")
    return mesh


def _close(mesh: Any, rep: RepairReport) -> Any:
    """Steps 4 and 5, each only while edges are still open: weld seams, split T-junctions, fill
    small holes exactly, then MeshFix (whose made-up share of the surface is recorded)."""
    import trimesh

    welded = weld_open(mesh, WELD)
    if welded:
        mesh = welded[0]
        rep.notes.append(f"welded {welded[1]} vertices of open seams (within {WELD * 1e6:g} um)")
    split_faces = 0
    for _ in range(4):  # a split fan's new edges may meet a vertex of a finer neighbour's in turn
        split = split_t_junctions(mesh, WELD) if open_edges(mesh) else None
        if split and _overfull(split[0]) > _overfull(mesh):
            # a vertex only near an edge (CAD's fans of thin triangles) split it too: stacked faces; only the
            # splits along which the other side's open edges run (or exactly on the line) this time
            split = split_t_junctions(mesh, WELD, strict=True)
        if not split:
            break
        mesh, split_faces = split[0], split_faces + split[1]
    if split_faces:
        rep.notes.append(f"split {split_faces} faces at T-junctions (a vertex on another face's edge)")
    if welded or split_faces:
        # the volume the fills are judged against: that of the surface joined so far (an export of loose
        # triangles has no volume to speak of before its seams are welded, and their windings may disagree)
        trimesh.repair.fix_winding(mesh)
        rep.volume_before = _signed_volume(mesh)
    if open_edges(mesh):
        before = open_edges(mesh)
        trimesh.repair.fill_holes(mesh)
        if open_edges(mesh) < before:
            rep.notes.append(f"filled small holes ({before - open_edges(mesh)} open edges)")
    if open_edges(mesh):
        before, area = open_edges(mesh), float(mesh.area)
        mesh = meshfix(mesh)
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


def _judge(mesh: Any, rep: RepairReport, source: str, gap: tuple[float, np.ndarray] | None = None) -> None:
    """Refuse what is still open, or was closed only by making up surface or volume; ``gap``: the
    widest gap left before the fills (:func:`_widest_gap`), named in the refusal of an open mesh."""
    rep.open_edges_after = open_edges(mesh)
    rep.faces_after = len(mesh.faces)
    if rep.open_edges_after or not mesh.is_watertight:
        where = ""
        if gap is not None:
            size, at = gap
            where = (
                f"; its longest opening runs {1e3 * size:.3g} mm round ({', '.join(f'{1e3 * v:.2f}' for v in at)}) mm "
                f"(seams further apart than {1e3 * WELD:g} mm are not welded)"
            )
        raise InputError(
            f"{source} is not a closed solid even after repair ({rep.open_edges_before} open edges before, "
            f"{rep.open_edges_after} after){where}; expected a closed surface: export it closed"
        )
    rep.volume_after = float(mesh.volume)
    box = float(np.prod(mesh.extents))
    if not rep.volume_after > 1e-6 * box:  # e.g. loose triangles whose corners missed the weld, each filled shut alone
        shells = len(mesh.split(only_watertight=False))
        raise InputError(
            f"{source}: closed, its surface encloses no volume ({1e9 * rep.volume_after:.3g} mm^3 in a "
            f"{' x '.join(f'{1e3 * e:.1f}' for e in mesh.extents)} mm box, {shells} separate shells): its triangles' "
            f"corners do not meet within the {1e3 * WELD:g} mm weld, or its faces bound no solid; expected a closed "
            "solid: export it closed"
        )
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


def _overfull(mesh: Any) -> int:
    """Edges that more than two faces share."""
    import trimesh

    _, inverse = trimesh.grouping.unique_rows(mesh.edges_sorted)
    return int((np.bincount(inverse) > 2).sum())


def _widest_gap(mesh: Any) -> tuple[float, np.ndarray]:
    """The longest chain of open edges (m; an outline of the surface no weld within :data:`WELD`
    closed) and its middle: where the mesh is open."""
    outline = mesh.outline()
    best, at = 0.0, np.zeros(3)
    for entity in outline.entities:
        points = np.asarray(outline.vertices)[entity.points]
        length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        if length > best:
            best, at = length, points.mean(axis=0)
    return best, at


def _signed_volume(mesh: Any) -> float:
    """Sum of the signed tetrahedra from the vertices' centroid to each face (m^3)."""
    tri = np.asarray(mesh.triangles, dtype=np.float64) - np.asarray(mesh.vertices).mean(axis=0)
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)
