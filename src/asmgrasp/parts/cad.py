"""A user's CAD mesh as a part: load, repair, check, and cut into convex prisms.

The simulator, the depth renderer and the planner work on parts made of convex prisms (convex
polygons extruded between two heights). A mesh lying on its bottom face becomes such a part by
slicing: the heights of its horizontal faces split it into layers (with layers of at most
``max_layer`` where faces slope), each layer's cross-section at mid-height is a polygon with holes,
and that polygon is cut exactly into convex pieces. This is exact for 2.5D parts (extrusions,
stacked extrusions: gears and nuts with bores, sheet-metal brackets, plates) and an approximation
by terraces for the rest.

Required of a mesh (README: "Real parts"): a closed surface (watertight after repair), lying with
its bottom face at its minimum z in the file's frame, 5-300 mm across, in the given ``--units``.
Repaired and reported: duplicate vertices merged, degenerate and duplicate faces removed, normals
made consistent, small holes filled.
"""

from __future__ import annotations

import hashlib
import itertools
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import InputError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.part import Part
from asmgrasp.parts.solid import Prism, TriMesh, extrude, union_mesh
from asmgrasp.types import Pose

UNITS = {"m": 1.0, "mm": 0.001}
SIZE_RANGE = (0.005, 0.3)  # m


def load_mesh_part(
    path: Path | str,
    family: str,
    insertion_frame: tuple[float, ...],
    units: str = "m",
    max_layer: float = 0.002,
    bore: float | None = None,
) -> tuple[Part, list[str]]:
    """The part made from the mesh at ``path`` and what was repaired. ``insertion_frame``: x, y, z
    [, yaw] in the mesh file's coordinates and units; ``bore`` (m) a gear's bore diameter (default:
    measured around the insertion frame)."""
    import trimesh

    from asmgrasp.parts.registry import FAMILIES

    if family not in FAMILIES:
        raise InputError(f"unknown family {family!r}; expected one of {', '.join(FAMILIES)}")
    if units not in UNITS:
        raise InputError(f"--units must be mm or m, got {units!r}")
    if len(insertion_frame) not in (3, 4) or not all(np.isfinite(insertion_frame)):
        raise InputError(f"--insertion-frame must be X,Y,Z[,YAW] finite numbers, got {insertion_frame!r}")
    p = Path(path)
    if p.suffix.lower() not in (".stl", ".obj", ".ply"):
        raise InputError(f"a mesh must be .stl, .obj or .ply, got {str(p)!r}")
    try:
        data = p.read_bytes()
        mesh = trimesh.load(p, force="mesh", process=False)
    except Exception as exc:  # unreadable file: trimesh raises many kinds
        raise InputError(f"cannot read mesh {str(p)!r}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{str(p)!r} holds no triangle mesh")
    report: list[str] = []
    scale = UNITS[units]
    mesh.apply_scale(scale)
    report += _repair(mesh)
    if not mesh.is_watertight:
        raise InputError(f"{str(p)!r} is not a closed solid even after repair ({_open_edges(mesh)} open edges); export it closed")
    extent = float(mesh.extents.max())
    if not SIZE_RANGE[0] <= extent <= SIZE_RANGE[1]:
        hint = " (millimetres read as metres? try --units mm)" if extent > SIZE_RANGE[1] and units == "m" else ""
        raise InputError(
            f"{str(p)!r} is {extent * 1e3:.3g} mm across; expected {SIZE_RANGE[0] * 1e3:g}-{SIZE_RANGE[1] * 1e3:g} mm{hint}"
        )
    lo, hi = mesh.bounds
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    mesh.apply_translation(shift)
    pieces, layers = _slice(mesh, max_layer)
    if not pieces:
        raise InputError(f"{str(p)!r}: no cross-section found (is it lying on a face?)")
    solid = union_mesh(pieces)
    frame_xyz = np.asarray(insertion_frame[:3], dtype=float) * scale + shift
    yaw = float(insertion_frame[3]) if len(insertion_frame) == 4 else 0.0
    volume_error = abs(sum(pc.volume for pc in pieces) - float(mesh.volume)) / max(float(mesh.volume), 1e-12)
    report.append(
        f"sliced into {len(layers)} layers, {len(pieces)} convex pieces (volume within {100 * volume_error:.1f}% of the mesh)"
    )
    params: dict[str, Any] = {
        "source": p.name,
        "sha256": hashlib.sha256(data).hexdigest(),
        "units": units,
        "layers": [[round(a, 6), round(b, 6)] for a, b in layers],
        "repairs": report,
        "volume_error": volume_error,
    }
    bottom = _section(mesh, (layers[0][0] + layers[0][1]) / 2)
    if family == "shape":  # the slots follow the shape's outline
        outline = max(bottom.geoms, key=lambda g: g.area) if hasattr(bottom, "geoms") else bottom
        params["footprint"] = [list(map(float, c)) for c in np.asarray(outline.exterior.coords)[:-1]]
    if family == "gear":  # the pegs follow the bore around the insertion frame
        params["bore"] = _bore(bottom, frame_xyz[:2], bore)
        report.append(f"bore {params['bore'] * 1e3:.2f} mm ({'given' if bore else 'measured'}): pegs of D - 3.3 ... D - 0.3 mm")
    frame = Pose.planar(float(frame_xyz[0]), float(frame_xyz[1]), yaw, float(frame_xyz[2]))
    part = Part(family, 0, 0, params, tuple(pieces), solid, frame)
    return part, report


def _bore(bottom: Any, frame_xy: np.ndarray, given: float | None) -> float:
    """The bore's diameter (m): given, or that of the largest circle around the insertion frame
    inside the hole that holds it."""
    if given is not None:
        if not 0.001 <= given <= 0.1:
            raise InputError(f"--bore must be 1-100 mm, got {given * 1e3:g} mm")
        return float(given)
    point = shapely.Point(float(frame_xy[0]), float(frame_xy[1]))
    polys = list(bottom.geoms) if hasattr(bottom, "geoms") else [bottom]
    for poly in polys:
        for hole in poly.interiors:
            ring = shapely.Polygon(hole)
            if ring.contains(point):
                return 2.0 * float(ring.exterior.distance(point))
    raise InputError(
        "the gear's insertion frame is not inside a bore of its bottom layer; put it on the bore's axis or give --bore"
    )


def _open_edges(mesh: Any) -> int:
    import trimesh

    edges = trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)
    return len(edges)


def _repair(mesh: Any) -> list[str]:
    """Merge vertices, drop degenerate/duplicate faces, fix normals, fill holes; say what changed."""
    import trimesh

    done = []
    v0, f0 = len(mesh.vertices), len(mesh.faces)
    mesh.merge_vertices()
    if len(mesh.vertices) < v0:
        done.append(f"merged {v0 - len(mesh.vertices)} duplicate vertices")
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < f0:
        done.append(f"removed {f0 - len(mesh.faces)} degenerate or duplicate faces")
    if not mesh.is_watertight:
        before = _open_edges(mesh)
        trimesh.repair.fill_holes(mesh)
        after = _open_edges(mesh)
        if after < before:
            done.append(f"filled holes: {before - after} open edges closed")
    winding = mesh.is_winding_consistent
    inside_out = mesh.is_watertight and winding and mesh.volume < 0
    trimesh.repair.fix_normals(mesh)
    if not winding:
        done.append("made the faces' winding consistent")
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
    if inside_out:
        done.append("turned the normals outwards (they pointed in)")
    return done or ["nothing to repair"]


def _levels(mesh: Any, max_layer: float) -> list[float]:
    normals = mesh.face_normals
    z = mesh.triangles[:, :, 2]
    flat = np.abs(normals[:, 2]) > 0.999
    levels = set(np.round(z[flat].mean(axis=1), 6).tolist()) | {0.0, round(float(z.max()), 6)}
    sloped = (np.abs(normals[:, 2]) > 1e-3) & ~flat
    out = sorted(levels)
    result = [out[0]]
    for a, b in itertools.pairwise(out):
        spans = sloped & (z.max(axis=1) > a + 1e-9) & (z.min(axis=1) < b - 1e-9)
        steps = max(1, int(np.ceil((b - a) / max_layer))) if spans.any() else 1
        result += [a + (b - a) * k / steps for k in range(1, steps + 1)]
    return [v for i, v in enumerate(result) if i == 0 or v - result[i - 1] > 1e-5]


def _section(mesh: Any, z: float) -> Any:
    """The cross-section at height ``z`` as shapely polygons with holes (world x, y)."""
    path = mesh.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
    if path is None:
        return shapely.Polygon()
    flat, _ = path.to_2D(to_2D=np.eye(4))  # keep x and y as they are
    region: Any = shapely.Polygon()
    for ring in flat.polygons_closed:  # filled closed loops; even-odd: nested loops alternate solid, hole
        if ring is not None and not ring.is_empty:
            region = region.symmetric_difference(ring.buffer(0))
    return region.buffer(0)


def _slice(mesh: Any, max_layer: float) -> tuple[list[Prism], list[tuple[float, float]]]:
    levels = _levels(mesh, max_layer)
    pieces: list[Prism] = []
    layers = []
    for z0, z1 in itertools.pairwise(levels):
        region = _section(mesh, (z0 + z1) / 2)
        polys = [region] if region.geom_type == "Polygon" else list(getattr(region, "geoms", []))
        q0, q1 = float(g2.quantize(np.array(z0))), float(g2.quantize(np.array(z1)))
        added = False
        for poly in polys:
            if poly.is_empty or poly.area < 1e-9:
                continue
            poly = shapely.simplify(poly, 1e-6)  # collinear points of tessellated arcs
            outer = g2.ccw(g2.quantize(np.asarray(poly.exterior.coords)[:-1]))
            holes = [g2.quantize(np.asarray(h.coords)[:-1])[::-1] for h in poly.interiors]
            pieces += extrude(outer, holes or None, q0, q1)
            added = True
        if added:
            layers.append((q0, q1))
    return pieces, layers


__all__ = ["TriMesh", "load_mesh_part"]
