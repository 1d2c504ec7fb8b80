"""A user's CAD mesh as a part: load, repair, check, and decompose into convex pieces.

The simulator, the depth renderer and the planner work on parts made of convex pieces. Two
decompositions (``decompose``):

* ``slice``: the heights of the mesh's horizontal faces split it into layers (with layers of at
  most ``max_layer`` where faces slope), each layer's cross-section at mid-height is a polygon with
  holes, and that polygon is cut exactly into convex prisms. Exact for 2.5D parts (every face
  horizontal or vertical: extrusions and stacked extrusions such as gears and nuts with bores,
  flat sheet-metal brackets, plates); terraces elsewhere (a chamfer becomes steps).
* ``coacd``: CoACD's approximate convex decomposition (Wei et al., SIGGRAPH 2022) into convex
  hulls, for meshes with sloped or curved faces (chamfers, bends, fillets): their surfaces keep
  their slope, at the price of hulls that bridge concavities by up to ``concavity`` (CoACD's
  threshold, relative to the part's size). The result is cached per mesh hash and parameters
  (``ASMGRASP_CACHE``, default ``~/.cache/asmgrasp``), since it takes seconds.
* ``auto`` (default): ``slice`` when the mesh is 2.5D (exact); otherwise both, measured by the
  mean difference of their top-down height maps from the mesh's own (both reported): of those
  within ``AUTO_TOLERANCE`` (0.05 mm) of the closest, the one with fewer pieces (it simulates
  faster). The height map is what the depth image, the pre-shape and the insertion see of a part,
  so it is the fair measure: a hull that bridges a bore shows in it as much as a terrace does. A
  gear's decomposition must also leave its bore open to within ``BORE_TOLERANCE`` (CoACD's hulls
  bridge the facets of a bore: `benchmarks/cad_parts.py` shows the pegs then stop short).

Required of a mesh (README: "Real parts"): a closed surface (watertight after repair), lying with
its bottom face at its minimum z in the file's frame, 5-300 mm across, in the given ``--units``.
Repaired and reported: duplicate vertices merged, degenerate and duplicate faces removed, normals
made consistent, small holes filled.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import itertools
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import GeometryError, InputError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.part import Part, write_atomic
from asmgrasp.parts.solid import Hull, Piece, Prism, TriMesh, extrude, union_mesh
from asmgrasp.types import Pose

UNITS = {"m": 1.0, "mm": 0.001}
SIZE_RANGE = (0.005, 0.3)  # m
DECOMPOSE = ("auto", "slice", "coacd")
#: (triangle, pixel) pairs per chunk of a height map (each pair holds ~20 float64 temporaries).
_PAIRS = 200_000
#: Mean top-down height error (m) within which auto takes the decomposition with fewer pieces.
AUTO_TOLERANCE = 5e-5
#: The narrowest bore (m) the paper's peg ladder fits: Peg #1 is D - 3.3 mm, and a peg at least 0.5 mm.
MIN_BORE = 0.0038
#: How much narrower (m) than the mesh's bore a gear's decomposition may leave it (a third of Peg #6's clearance).
BORE_TOLERANCE = 0.0001
#: A face is horizontal (vertical) when the vertical part of its unit normal is above (below) this (below 1 - it).
_LEVEL = 1e-3


def load_mesh_part(
    path: Path | str,
    family: str,
    insertion_frame: tuple[float, ...],
    units: str = "m",
    max_layer: float = 0.002,
    bore: float | None = None,
    decompose: str = "auto",
    concavity: float = 0.05,
    cache_dir: Path | str | None = None,
    name: str | None = None,
) -> tuple[Part, list[str]]:
    """The part made from the mesh at ``path`` and what was repaired and how it was decomposed.
    ``insertion_frame``: x, y, z [, yaw] in the mesh file's coordinates and units; ``bore`` (m) a
    gear's bore diameter (default: measured around the insertion frame); ``decompose``, ``concavity``
    and ``cache_dir``: see the module docstring; ``name`` the part's name (default: the file's stem,
    letters, digits, ``-`` and ``_`` kept)."""
    import trimesh

    from asmgrasp.parts.registry import FAMILIES

    if family not in FAMILIES:
        raise InputError(f"unknown family {family!r}; expected one of {', '.join(FAMILIES)}")
    if units not in UNITS:
        raise InputError(f"--units must be mm or m, got {units!r}")
    if decompose not in DECOMPOSE:
        raise InputError(f"--decompose must be one of {', '.join(DECOMPOSE)}, got {decompose!r}")
    if not (isinstance(concavity, float | int) and 0.001 <= concavity <= 0.5):
        raise InputError(f"--concavity must be 0.001-0.5 (CoACD's threshold, relative to the part's size), got {concavity!r}")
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
    frame_xyz = np.asarray(insertion_frame[:3], dtype=float) * scale + shift
    levels = _levels(mesh, max_layer)
    if len(levels) < 2:
        raise InputError(f"{str(p)!r} is {float(mesh.extents[2]) * 1e6:.3g} um thick: no layer to slice; expected a solid part")
    bottom = _section(mesh, (levels[0] + levels[1]) / 2)  # the lowest layer's cross-section
    hole = _bore(bottom, frame_xyz[:2], bore) if family == "gear" else None
    level = np.abs(mesh.face_normals[:, 2])
    terraced = bool(np.all((level > 1 - _LEVEL) | (level < _LEVEL)))  # 2.5D: slicing is exact
    options: dict[str, tuple[list[Piece], list[tuple[float, float]]]] = {}
    if decompose in ("auto", "slice"):
        sliced, layers = _slice(mesh, levels)
        if sliced:
            options["slice"] = (list(sliced), layers)
    if decompose == "coacd" or (decompose == "auto" and not terraced):
        hulls, note = _coacd(mesh, float(concavity), cache_dir)
        report.append(note)
        options["coacd"] = (list(hulls), [])
    if not options:
        raise InputError(f"{str(p)!r}: no cross-section found (is it lying on a face?)")
    errors = {way: _height_error(mesh, pieces) for way, (pieces, _) in options.items()}
    # a gear's decomposition must keep its bore open: Peg #6 has 0.3 mm of clearance
    narrowed = {}
    if hole is not None and bore is None:
        clear = {k: clear_bore(v[0], frame_xyz[:2]) for k, v in options.items()}
        narrowed = {k: hole - clear[k] > BORE_TOLERANCE for k in options}
    allowed = [k for k in options if not narrowed.get(k, False)] or list(options)
    # the fewest pieces among those as close to the mesh as the closest (within AUTO_TOLERANCE): the
    # simulation's cost grows with the pieces, and a few hundredths of a millimetre change no outcome
    best = min(errors[k][0] for k in allowed)
    chosen = min((k for k in allowed if errors[k][0] <= best + AUTO_TOLERANCE), key=lambda k: (len(options[k][0]), k != "slice"))
    pieces, layers = options[chosen]
    for way, (mean, worst) in errors.items():
        why = " (2.5D: exact)" if way == "slice" and terraced else ""
        if narrowed.get(way):
            why += f" (narrows the bore to {clear[way] * 1e3:.2f} mm)"
        report.append(
            f"{'chosen' if way == chosen else 'not chosen'}: {way}{why}, {len(options[way][0])} convex pieces, "
            f"top-down height error {mean * 1e3:.3f} mm mean, {100 * worst:.1f}% of pixels off by > 0.1 mm"
        )
    solid = _trimesh(mesh)  # the repaired mesh itself; for slices, the exact union of the prisms where it exists
    if chosen == "slice":
        # unless a slab overhangs the one below (an undercut, a bottom chamfer): union_mesh builds terraced solids only
        with contextlib.suppress(GeometryError):
            solid = union_mesh([pc for pc in pieces if isinstance(pc, Prism)])
    yaw = float(insertion_frame[3]) if len(insertion_frame) == 4 else 0.0
    volume_error = abs(sum(pc.volume for pc in pieces) - float(mesh.volume)) / max(float(mesh.volume), 1e-12)
    if chosen == "slice":
        report.append(
            f"sliced into {len(layers)} layers, {len(pieces)} convex pieces (volume within {100 * volume_error:.1f}% of the mesh)"
        )
    else:
        report.append(f"{len(pieces)} CoACD hulls (volume within {100 * volume_error:.1f}% of the mesh)")
    params: dict[str, Any] = {
        "name": re.sub(r"[^A-Za-z0-9_-]", "_", name if name is not None else p.stem)[:64] or "mesh",
        "source": p.name,
        "sha256": hashlib.sha256(data).hexdigest(),
        "units": units,
        "layers": [[round(a, 6), round(b, 6)] for a, b in layers],
        "decomposition": chosen,
        "height_error": {k: [round(v[0], 9), round(v[1], 9)] for k, v in errors.items()},
        "repairs": report,
        "volume_error": volume_error,
    }
    if chosen == "coacd":
        params["concavity"] = float(concavity)
    if family == "shape":  # the slots follow the shape's outline: its widest extent over all layers
        shadow = shapely.unary_union([_section(mesh, (a + b) / 2) for a, b in itertools.pairwise(levels)]).buffer(0)
        outline = max(shadow.geoms, key=lambda g: g.area) if hasattr(shadow, "geoms") else shadow
        outline = shapely.Polygon(outline.exterior).simplify(1e-6)  # the union's slivers and collinear points
        params["footprint"] = [list(map(float, c)) for c in np.asarray(outline.exterior.coords)[:-1]]
    if family == "gear":  # the pegs follow the bore around the insertion frame
        params["bore"] = hole
        report.append(f"bore {params['bore'] * 1e3:.2f} mm ({'given' if bore else 'measured'}): pegs of D - 3.3 ... D - 0.3 mm")
    frame = Pose.planar(float(frame_xyz[0]), float(frame_xyz[1]), yaw, float(frame_xyz[2]))
    part = Part(family, 0, 0, params, tuple(pieces), solid, frame)
    return part, report


def _bore(bottom: Any, frame_xy: np.ndarray, given: float | None) -> float:
    """The bore's diameter (m): given, or that of the largest circle around the insertion frame
    inside the hole that holds it."""
    lo, hi = MIN_BORE, 0.1
    if given is not None:
        if not (math.isfinite(given) and lo <= given <= hi):
            raise InputError(f"--bore must be {lo * 1e3:g}-{hi * 1e3:g} mm (Peg #1 is D - 3.3 mm), got {given * 1e3:g} mm")
        return float(given)
    point = shapely.Point(float(frame_xy[0]), float(frame_xy[1]))
    polys = list(bottom.geoms) if hasattr(bottom, "geoms") else [bottom]
    for poly in polys:
        for hole in poly.interiors:
            ring = shapely.Polygon(hole)
            if ring.contains(point):
                found = 2.0 * float(ring.exterior.distance(point))
                if not lo <= found <= hi:
                    raise InputError(
                        f"the gear's bore measures {found * 1e3:.2f} mm; the peg ladder needs {lo * 1e3:g}-{hi * 1e3:g} mm "
                        "(Peg #1 is D - 3.3 mm): give --bore if the insertion frame is not on the bore's axis"
                    )
                return found
    raise InputError(
        "the gear's insertion frame is not inside a bore of its bottom layer; put it on the bore's axis or give --bore"
    )


def _trimesh(mesh: Any) -> TriMesh:
    return TriMesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))


def cache_root(cache_dir: Path | str | None = None) -> Path:
    """Where decompositions are cached: ``cache_dir``, else ``$ASMGRASP_CACHE``, else ``~/.cache/asmgrasp``."""
    if cache_dir is not None:
        return Path(cache_dir)
    if os.environ.get("ASMGRASP_CACHE"):
        return Path(os.environ["ASMGRASP_CACHE"])
    try:
        return Path.home() / ".cache" / "asmgrasp"
    except RuntimeError:  # no home directory (a container user without a passwd entry)
        import tempfile

        return Path(tempfile.gettempdir()) / "asmgrasp-cache"


def _coacd(mesh: Any, concavity: float, cache_dir: Path | str | None) -> tuple[list[Hull], str]:
    """CoACD's hulls of the mesh (part frame), from the cache when the same mesh (bytes of its
    vertices and faces after repair and placement) was decomposed with the same settings."""
    from importlib.metadata import PackageNotFoundError, version

    import coacd

    try:
        release = version("coacd")
    except PackageNotFoundError:
        release = str(getattr(coacd, "__version__", "unknown"))
    settings = {"threshold": concavity, "seed": 0, "version": release}
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    digest.update(json.dumps(settings, sort_keys=True).encode())
    path = cache_root(cache_dir) / "coacd" / f"{digest.hexdigest()}.npz"
    damaged = ""
    if path.exists():
        try:
            with np.load(path) as npz:
                cached = [Hull(npz[k]) for k in sorted(npz.files)]
            if cached:
                return cached, f"CoACD (threshold {concavity:g}): from the cache {path}"
            damaged = " (the cached entry was empty: decomposed again)"
        except Exception:  # any damage (a truncated zip, bad arrays): decompose again and rewrite
            damaged = " (the cached entry was damaged: decomposed again)"
    coacd.set_log_level("error")
    found = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), threshold=concavity, seed=0)
    hulls = []
    for verts, _faces in found:
        try:
            hulls.append(Hull(np.asarray(verts, dtype=np.float64)))
        except GeometryError:
            continue  # a sliver with no volume
    if not hulls:
        raise InputError("CoACD found no convex piece with a volume in the mesh")
    buf = io.BytesIO()
    arrays: dict[str, Any] = {f"h{k:04d}": h.points for k, h in enumerate(hulls)}
    np.savez(buf, **arrays)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, buf.getvalue())
        note = f"CoACD (threshold {concavity:g}): {len(hulls)} hulls, cached in {path}{damaged}"
    except OSError as exc:
        note = f"CoACD (threshold {concavity:g}): {len(hulls)} hulls (not cached: {exc}){damaged}"
    return hulls, note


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


def _height_error(mesh: Any, pieces: list[Piece]) -> tuple[float, float]:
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
    from asmgrasp.parts import geometry2d as geo

    return 2.0 * min(geo.distance_to_convex(axis_xy, pc.polygon) for pc in pieces)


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
    """Layer boundaries: the heights of horizontal faces and the ends of the height ranges that
    sloped faces cover; those ranges are cut into layers of at most ``max_layer``, the rest
    (vertical faces only between two levels) stays one layer however tall."""
    normals = mesh.face_normals
    z = mesh.triangles[:, :, 2]
    flat = np.abs(normals[:, 2]) > 1 - _LEVEL
    sloped = (np.abs(normals[:, 2]) > _LEVEL) & ~flat
    spans: list[list[float]] = []  # the union of the sloped faces' height ranges
    for lo, hi in sorted(zip(z[sloped].min(axis=1).tolist(), z[sloped].max(axis=1).tolist(), strict=True)):
        if spans and lo <= spans[-1][1] + 1e-9:
            spans[-1][1] = max(spans[-1][1], hi)
        else:
            spans.append([lo, hi])
    top = round(float(z.max()), 6)
    marks = {0.0, top} | set(np.round(z[flat].mean(axis=1), 6).tolist()) | {round(v, 6) for span in spans for v in span}
    out = sorted(v for v in marks if 0.0 <= v <= top)
    result = [out[0]]
    for a, b in itertools.pairwise(out):
        inside = any(lo - 1e-6 <= a and b <= hi + 1e-6 for lo, hi in spans)  # the marks are rounded to 1 um
        steps = max(1, int(np.ceil((b - a) / max_layer - 1e-9))) if inside else 1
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


def _slice(mesh: Any, levels: list[float]) -> tuple[list[Prism], list[tuple[float, float]]]:
    """The prisms of each layer between consecutive ``levels`` (see :func:`_levels`), and the layers."""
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
