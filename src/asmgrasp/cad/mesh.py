"""A user's CAD mesh as a part: load, repair, find its frame, and decompose into convex pieces.

The simulator, the depth renderer and the planner work on parts made of convex pieces. The steps:

1. **Repair** (:mod:`asmgrasp.parts.repair`): open seams welded, T-junctions split, small holes
   filled by MeshFix, shells written twice dropped; refused, with the numbers, when it stays open
   or closing it changes the volume by more than 1%, and when a vertex is not a finite number.
2. **Insertion frame**: given (x, y, z[, yaw] in the file's coordinates and units), or ``auto``
   (:func:`auto_frame`): a gear's bore axis (the through-hole nearest the centre) on its bottom
   face, a bracket's 90 degree corner on its bottom face with x along the corner's bisector, a
   shape's centre of mass.
3. **Decomposition** (``decompose``):

   * ``slice`` (:mod:`asmgrasp.parts.sections`): layers at the heights of horizontal faces (and at
     most ``max_layer`` apart where faces slope), each layer's cross-sections simplified within
     ``tolerance`` (0.05 mm; holes only grow, so a bore never narrows) and cut exactly into convex
     cells; prisms where the layer's faces are vertical, lofted hulls where they slope (a chamfer
     keeps its slope); consecutive layers whose outlines agree within ``tolerance`` share one cut
     into cells, and each cell's pieces up them become one hull where that strays no more than
     ``tolerance`` (a chamfered tooth is one hull, not three). A 24-tooth gear with a bore and a hub
     is ~110 pieces, the same gear chamfered at both faces ~80, a chamfered nut ~35.
   * ``coacd``: CoACD's approximate convex decomposition (Wei et al., SIGGRAPH 2022), for meshes
     with curved or sloped faces that slices follow badly. It runs on a copy simplified to at most
     :data:`COACD_FACES` faces (PyPI ``fast-simplification``; the copy's distance from the mesh is
     measured and reported, and refused above :data:`COACD_DEVIATION`), in a child process with a
     time budget (``coacd_budget``) and a progress line.
   * ``auto`` (default): slices; CoACD as well only when the slices' top-down height map is more
     than :data:`AUTO_TOLERANCE` (0.05 mm) off the mesh's, or a gear's slices narrow its bore; of
     the two, the one with fewer pieces among those within :data:`AUTO_TOLERANCE` of the closest
     (a gear's must leave its bore open to within :data:`BORE_TOLERANCE`). ``auto`` never starts
     an unbounded CoACD: past its budget the slices are kept and the report says so.

   The height map is what the depth image, the pre-shape and the insertion see of a part, so it is
   the fair measure: a hull that bridges a bore shows in it as much as a terrace does.

Results are cached per file (its bytes) and settings under ``ASMGRASP_CACHE`` (default
``~/.cache/asmgrasp``): the second load of a mesh takes milliseconds.

Required of a mesh (README: "Real parts"): a closed surface once repaired, lying with its bottom
face at its minimum z in the file's frame, 5-300 mm across, in the given ``units``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import AsmgraspError, GeometryError, InputError
from asmgrasp.io import write_atomic
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.files import part_from_json
from asmgrasp.parts.part import Part
from asmgrasp.parts.repair import MAX_CROSSING_VOLUME, check_finite, repair
from asmgrasp.parts.sections import (
    clear_bore,
    height_error,
    levels,
    mesh_heights,
    piece_triangles,
    polygons,
    section,
    slice_mesh,
    sloped_faces,
    triangle_heights,
)
from asmgrasp.parts.solid import Hull, Piece, Prism, TriMesh, union_mesh
from asmgrasp.tasks import task_for
from asmgrasp.types import Pose

# trimesh logs what it could not parse (with a traceback) and carries on; what it gives back is
# checked here, so its log stays out of a user's terminal (no handler: Python's last resort would print it)
logging.getLogger("trimesh").addHandler(logging.NullHandler())


@contextlib.contextmanager
def _trimesh_quiet() -> Any:
    """trimesh's own log muted meanwhile: what it read is checked and refused here, in one line."""
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        logger.setLevel(level)


UNITS = {"m": 1.0, "mm": 0.001}
SIZE_RANGE = (0.005, 0.3)  # m
DECOMPOSE = ("auto", "slice", "coacd")
#: Mean top-down height error (m) within which auto takes the decomposition with fewer pieces, and
#: below which the slices are good enough that auto does not try CoACD.
AUTO_TOLERANCE = 5e-5
#: How far (m) the simplified cross-sections may stray from the mesh's (holes only grow).
SECTION_TOLERANCE = 5e-5
#: The narrowest bore (m) the paper's peg ladder fits: Peg #1 is D - 3.3 mm, and a peg at least 0.5 mm.
MIN_BORE = 0.0038
#: Peg #6's and Peg #1's diametral clearances (m): the decomposition must leave D - 3.3 mm clear
#: (else no peg fits) and should leave D - 0.3 mm.
PEG6_CLEARANCE = 0.0003
PEG1_CLEARANCE = 0.0033
#: How much narrower (m) than the mesh's bore a gear's decomposition may leave it (a third of Peg #6's clearance).
BORE_TOLERANCE = 0.0001
#: The most triangles a mesh may have (a finer mesh is simplified in the CAD tool first): 2 million
#: take over a minute and 2 GB to import.
MAX_FACES = 1_000_000
#: CoACD runs on a copy of the mesh with at most this many faces.
COACD_FACES = 4000
#: The farthest (m) the simplified copy may lie from the mesh (either way), else CoACD is not run.
COACD_DEVIATION = 2e-4
#: Seconds CoACD may take before it is stopped.
COACD_BUDGET = 60.0
#: The angle (rad) within which a bracket's corner counts as 90 degrees for ``auto``.
CORNER_TOLERANCE = math.radians(2.0)
#: Bumped whenever a cached part would come out differently.
CACHE_FORMAT = 6  # 5: slices merged up stacks of layers (MeshSettings.merge_layers); 6: their lofts inset less


@dataclass(frozen=True)
class MeshSettings:
    """How a mesh becomes a part (see the module docstring). Lengths in metres except
    ``insertion_frame``, which is in the file's coordinates and ``units``."""

    family: str
    insertion_frame: tuple[float, ...] | str = "auto"
    units: str = "m"
    max_layer: float = 0.002
    tolerance: float = SECTION_TOLERANCE
    bore: float | None = None
    decompose: str = "auto"
    concavity: float = 0.05
    coacd_budget: float = COACD_BUDGET
    max_faces: int = MAX_FACES
    body: str | int | None = None
    merge_layers: bool = True

    def __post_init__(self) -> None:
        from asmgrasp.parts.registry import FAMILIES

        if self.family not in FAMILIES:
            raise InputError(f"unknown family {self.family!r}; expected one of {', '.join(FAMILIES)}")
        task_for(self.family)  # a family with an assembly task
        if self.bore is not None and not task_for(self.family).part_needs.bore:
            raise InputError(f"--bore is for a part whose task has a bore (a gear); a {self.family}'s task has none")
        if self.units not in UNITS:
            raise InputError(f"--units must be mm or m, got {self.units!r}")
        if self.decompose not in DECOMPOSE:
            raise InputError(f"--decompose must be one of {', '.join(DECOMPOSE)}, got {self.decompose!r}")
        if not (isinstance(self.concavity, float | int) and 0.001 <= self.concavity <= 0.5):
            raise InputError(
                f"--concavity must be 0.001-0.5 (CoACD's threshold, relative to the part's size), got {self.concavity!r}"
            )
        if not (isinstance(self.tolerance, float | int) and 1e-7 <= self.tolerance <= 5e-4):
            raise InputError(f"--tolerance must be 0.0001-0.5 mm, got {self.tolerance * 1e3!r} mm")
        if not (isinstance(self.max_layer, float | int) and 1e-4 <= self.max_layer <= 0.05):
            raise InputError(f"max_layer must be 0.1-50 mm, got {self.max_layer * 1e3!r} mm")
        if not (isinstance(self.coacd_budget, float | int) and 0.1 <= self.coacd_budget <= 3600):
            raise InputError(f"--coacd-budget must be 0.1-3600 s, got {self.coacd_budget!r}")
        if isinstance(self.max_faces, bool) or not (isinstance(self.max_faces, int) and 4 <= self.max_faces <= 50_000_000):
            raise InputError(f"--max-faces must be an integer in [4, 50000000], got {self.max_faces!r}")
        if not isinstance(self.merge_layers, bool):
            raise InputError(f"merge_layers must be True or False, got {self.merge_layers!r}")
        body = self.body
        if not (
            body is None or body == "largest" or (isinstance(body, int) and not isinstance(body, bool) and 1 <= body <= 1000)
        ):
            raise InputError(f"--body must be largest or a body's number 1-1000 (largest first), got {body!r}")
        frame = self.insertion_frame
        if isinstance(frame, str):
            if frame != "auto":
                raise InputError(f"--insertion-frame must be auto or X,Y,Z[,YAW], got {frame!r}")
        elif len(frame) not in (3, 4) or not all(isinstance(v, float | int) and math.isfinite(v) for v in frame):
            raise InputError(f"--insertion-frame must be auto or X,Y,Z[,YAW] finite numbers, got {frame!r}")
        else:
            from asmgrasp import bounds

            limit = bounds.frame_bound(UNITS[self.units])
            bounds.check_vector(tuple(frame[:3]), (limit,) * 3, "--insertion-frame", ("X", "Y", "Z"))
            if len(frame) == 4:
                bounds.ANGLE.check(frame[3], "--insertion-frame YAW")


def load_mesh_part(
    path: Path | str,
    family: str,
    insertion_frame: tuple[float, ...] | str = "auto",
    units: str = "m",
    max_layer: float = 0.002,
    bore: float | None = None,
    decompose: str = "auto",
    concavity: float = 0.05,
    cache_dir: Path | str | None = None,
    name: str | None = None,
    tolerance: float = SECTION_TOLERANCE,
    coacd_budget: float = COACD_BUDGET,
    progress: bool = False,
    max_faces: int = MAX_FACES,
    body: str | int | None = None,
    merge_layers: bool = True,
) -> tuple[Part, list[str]]:
    """The part made from the mesh at ``path`` and what was repaired, where its frame is and how
    it was decomposed. ``insertion_frame``: ``"auto"`` or x, y, z [, yaw] in the mesh file's
    coordinates and units; ``bore`` (m) a gear's bore diameter (default: measured around the
    insertion frame); ``name`` the part's name (default: the file's stem, letters, digits, ``-``
    and ``_`` kept); ``progress``: a progress line on stderr while CoACD runs; the rest: see
    :class:`MeshSettings` and the module docstring. ``max_faces``: a finer mesh is refused;
    ``body``: which of several separate bodies the part is (``"largest"`` or its number, largest
    first; default: a file of several bodies is refused); ``merge_layers``: False slices every
    layer apart, as before layers were merged (for comparing the two)."""
    frame_arg = insertion_frame if isinstance(insertion_frame, str) else tuple(v for v in insertion_frame)
    settings = MeshSettings(
        family, frame_arg, units, max_layer, tolerance, bore, decompose, concavity, coacd_budget, max_faces, body, merge_layers
    )
    p = Path(path)
    if p.suffix.lower() not in (".stl", ".obj", ".ply"):
        raise InputError(f"a mesh must be .stl, .obj or .ply, got {str(p)!r}")
    data = read_mesh_bytes(p)
    part_name = part_name_of(p, name)
    key = _cache_key(data, p.suffix.lower(), settings, part_name)
    cached = _cached_part(key, cache_dir)
    if cached is not None:
        return cached
    part, report = _build_guarded(data, p, settings, part_name, cache_dir, progress)
    _store_part(key, part, report, cache_dir)
    return part, report


def _build_guarded(
    data: bytes, p: Path, settings: MeshSettings, part_name: str, cache_dir: Path | str | None, progress: bool
) -> tuple[Part, list[str]]:
    """:func:`_build` at the one boundary of the mesh libraries (trimesh, shapely, scipy): no
    warning or log of theirs reaches the user, what they choke on is refused as the file's, and
    every refusal names the file."""
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"), _trimesh_quiet():  # what it would say: checked, refused
            warnings.simplefilter("ignore")
            return _build(data, p, settings, part_name, cache_dir, progress)
    except AsmgraspError as exc:
        if str(p) in str(exc) or p.name in str(exc):
            raise
        raise InputError(f"{str(p)!r}: {exc}") from None
    except (ArithmeticError, LookupError, ValueError, TypeError, AttributeError, AssertionError, np.linalg.LinAlgError) as exc:
        raise InputError(f"cannot make a part of mesh {str(p)!r}: {type(exc).__name__}: {_one_line(exc)}") from None


def part_name_of(path: Path | str, name: str | None) -> str:
    """A part's name: ``name`` (1-64 letters, digits, ``-`` and ``_``), or the mesh file's stem with
    anything else replaced by ``_``."""
    if name is not None and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", name):
        raise InputError(f"--name must be 1-64 letters, digits, - and _ (starting with a letter or digit), got {name!r}")
    return name or re.sub(r"[^A-Za-z0-9_-]", "_", Path(path).stem)[:64] or "mesh"


#: The largest mesh file read (bytes): 2 million triangles of binary STL are 100 MB.
MAX_MESH_BYTES = 200 * 2**20


def read_mesh_bytes(p: Path, limit: int = MAX_MESH_BYTES) -> bytes:
    """The bytes of the mesh file ``p``: a regular file (never a pipe or a device, which could
    block or never end) of at most ``limit`` bytes."""
    import stat

    try:
        st = p.stat()
    except OSError as exc:
        raise InputError(f"cannot read mesh {str(p)!r}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"mesh {str(p)!r} is not a regular file (a directory, pipe or device); expected a mesh file")
    if st.st_size > limit:
        raise InputError(f"mesh {str(p)!r} is {st.st_size / 2**20:.0f} MB; expected at most {limit / 2**20:.0f} MB")
    try:
        with open(p, "rb") as fh:
            return fh.read(limit + 1)
    except OSError as exc:
        raise InputError(f"cannot read mesh {str(p)!r}: {exc.strerror or exc}") from None


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:200] + ("..." if len(text) > 200 else "")


def _build(
    data: bytes, p: Path, settings: MeshSettings, part_name: str, cache_dir: Path | str | None, progress: bool
) -> tuple[Part, list[str]]:
    needs = task_for(settings.family).part_needs  # what the part's task needs of it
    mesh = _read(data, p, settings.max_faces)
    scale = UNITS[settings.units]
    mesh.apply_scale(scale)
    mesh, fixed = repair(mesh, repr(str(p)), settings.body)
    report = fixed.notes or ["nothing to repair"]
    extent = float(mesh.extents.max())
    if not SIZE_RANGE[0] <= extent <= SIZE_RANGE[1]:
        hint = " (millimetres read as metres? try --units mm)" if extent > SIZE_RANGE[1] and settings.units == "m" else ""
        raise InputError(
            f"{str(p)!r} is {extent * 1e3:.3g} mm across; expected {SIZE_RANGE[0] * 1e3:g}-{SIZE_RANGE[1] * 1e3:g} mm{hint}"
        )
    lo, hi = mesh.bounds
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    mesh.apply_translation(shift)
    boundaries = levels(mesh, settings.max_layer, max(settings.tolerance, 1e-5))
    if len(boundaries) < 2:
        raise InputError(f"{str(p)!r} is {float(mesh.extents[2]) * 1e6:.3g} um thick: no layer to slice; expected a solid part")
    sections = [(section(mesh, (a + b) / 2), b - a) for a, b in itertools.pairwise(boundaries)]
    shadow = shapely.union_all([g for g, _ in sections]).buffer(0)
    _check_crossing(p, mesh, _enclosed(mesh, boundaries, [g for g, _ in sections]))
    if shadow.is_empty:
        raise InputError(f"{str(p)!r}: no cross-section found (is it lying on a face?)")
    if settings.insertion_frame == "auto":
        frame_xyz, yaw, how = auto_frame(mesh, needs.frame, shadow)
        given = False
    else:
        values = tuple(float(v) for v in settings.insertion_frame)
        frame_xyz, yaw, how = np.asarray(values[:3]) * scale + shift, (values[3] if len(values) == 4 else 0.0), "given"
        given = True
    in_file = (frame_xyz - shift) / scale
    report.append(
        f"insertion frame ({how}): {', '.join(f'{v:.6g}' for v in in_file)} {settings.units} in the file, yaw {yaw:.4f} rad"
    )
    bottom = section(mesh, (boundaries[0] + boundaries[1]) / 2)  # the lowest layer's cross-section
    hole = _bore(bottom, frame_xyz[:2], settings.bore, given) if needs.bore else None
    pieces, chosen, layers, errors = _decompose(mesh, boundaries, settings, hole, frame_xyz, report, cache_dir, progress)
    solid = TriMesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64))
    if chosen == "slice" and all(isinstance(pc, Prism) for pc in pieces):
        # unless a slab overhangs the one below (an undercut, a bottom chamfer): union_mesh builds terraced solids only
        with contextlib.suppress(GeometryError):
            solid = union_mesh([pc for pc in pieces if isinstance(pc, Prism)])
    volume_error = abs(sum(pc.volume for pc in pieces) - float(mesh.volume)) / max(float(mesh.volume), 1e-12)
    if chosen == "slice":
        report.append(
            f"sliced into {len(layers)} layers, {len(pieces)} convex pieces (volume within {100 * volume_error:.2f}% of the mesh)"
        )
    else:
        report.append(f"{len(pieces)} CoACD hulls (volume within {100 * volume_error:.2f}% of the mesh)")
    params: dict[str, Any] = {
        "name": part_name,
        "source": p.name,
        "sha256": hashlib.sha256(data).hexdigest(),
        "units": settings.units,
        "layers": [[round(a, 6), round(b, 6)] for a, b in layers],
        "decomposition": chosen,
        "tolerance": settings.tolerance,
        "height_error": {k: [round(v[0], 9), round(v[1], 9)] for k, v in errors.items()},
        "repair": fixed.to_json(),
        "repairs": report,
        "volume_error": volume_error,
        "insertion_frame_source": "given" if given else "auto",
    }
    if chosen == "coacd":
        params["concavity"] = float(settings.concavity)
    if needs.outline:  # the slots follow the shape's outline: its widest extent over all layers
        outline = max(polygons(shadow), key=lambda g: g.area)
        outline = shapely.Polygon(outline.exterior).simplify(1e-6)  # the union's slivers and collinear points
        params["footprint"] = [list(map(float, c)) for c in np.asarray(outline.exterior.coords)[:-1]]
    if hole is not None:  # the pegs follow the bore around the insertion frame
        params["bore"], params["clear_bore"] = hole, _open_bore(pieces, frame_xyz, hole, p, settings, report)
    frame = Pose.planar(float(frame_xyz[0]), float(frame_xyz[1]), float(yaw), float(frame_xyz[2]))
    return Part(settings.family, 0, 0, params, tuple(pieces), solid, frame), report


def face_count_hint(data: bytes, suffix: str) -> int:
    """How many faces the file's bytes say it holds, read without parsing the mesh (a binary STL's
    count, a PLY header's, OBJ ``f`` lines, ASCII STL facets); 0 when it does not say."""
    import struct

    if suffix == ".stl" and len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * count:
            return int(count)
        return data.count(b"facet normal") if data[:5].lower() == b"solid" else 0
    if suffix == ".ply":
        head = data[: data.find(b"end_header")] if b"end_header" in data[:65536] else b""
        found = re.search(rb"element\s+face\s+(\d+)", head)
        return int(found.group(1)) if found else 0
    if suffix == ".obj":
        return data.count(b"\nf ") + int(data.startswith(b"f "))
    return 0


def _enclosed(mesh: Any, boundaries: list[float], middles: list[Any]) -> float:
    """The volume (m^3) the mesh's cross-sections enclose (their union, layer by layer): Simpson's
    rule over each layer (exact where a section's area is quadratic in height: prisms, cones,
    spheres), its ends taken a hair inside the layer."""
    total = 0.0
    for (a, b), mid in zip(itertools.pairwise(boundaries), middles, strict=True):
        eps = 1e-4 * (b - a)
        ends = float(section(mesh, a + eps).area) + float(section(mesh, b - eps).area)
        total += (b - a) * (ends + 4.0 * float(mid.area)) / 6.0
    return total


def _check_crossing(p: Path, mesh: Any, enclosed: float) -> None:
    """Refuse a surface that crosses itself: what its cross-sections enclose (``enclosed``, m^3)
    differs from the volume it bounds by more than :data:`MAX_CROSSING_VOLUME`."""
    differs = abs(enclosed - float(mesh.volume)) / max(float(mesh.volume), 1e-12)
    if differs > MAX_CROSSING_VOLUME:
        raise InputError(
            f"{str(p)!r} intersects itself: the solid its cross-sections enclose ({1e9 * enclosed:.5g} mm^3) differs from "
            f"the volume its surface bounds ({1e9 * float(mesh.volume):.5g} mm^3) by {100 * differs:.1f}%; expected one "
            "closed solid whose surface does not cross itself: union the overlapping bodies in the CAD tool"
        )


def _open_bore(pieces: Any, frame_xyz: np.ndarray, hole: float, p: Path, settings: MeshSettings, report: list[str]) -> float:
    """The diameter (m) the pieces leave clear around the insertion frame, refused when narrower
    than Peg #1 (D - 3.3 mm: no peg of the ladder would fit), noted when narrower than Peg #6 (the
    pieces then stop pegs the real bore takes: CoACD's hulls bridging a bore's facets do)."""
    kept = clear_bore(list(pieces), frame_xyz[:2])
    if kept < hole - PEG1_CLEARANCE:
        raise InputError(
            f"{str(p)!r}: the gear's collision pieces leave {kept * 1e3:.2f} mm of its {hole * 1e3:.2f} mm bore clear around "
            f"the insertion frame, narrower than Peg #1 ({(hole - PEG1_CLEARANCE) * 1e3:.2f} mm): no peg would fit; "
            "expected the bore open: check --insertion-frame and --bore, or try --decompose slice"
        )
    if kept < hole - PEG6_CLEARANCE:
        report.append(
            f"warning: the pieces leave the bore {kept * 1e3:.2f} mm clear, narrower than Peg #6 "
            f"({(hole - PEG6_CLEARANCE) * 1e3:.2f} mm): the simulation stops pegs the real bore takes"
        )
    report.append(
        f"bore {hole * 1e3:.2f} mm ({'given' if settings.bore else 'measured'}; the pieces leave {kept * 1e3:.2f} mm clear): "
        "pegs of D - 3.3 ... D - 0.3 mm"
    )
    return kept


def _read(data: bytes, p: Path, max_faces: int) -> Any:
    """The mesh in the file's bytes (trimesh, not processed), refused when it holds no triangles
    or a coordinate that is not a finite number, or more faces than ``max_faces`` (counted before
    it is parsed where the file says how many)."""
    import trimesh

    hint = face_count_hint(data, p.suffix.lower())
    check_encoding(data, p)
    if hint > max_faces:
        raise InputError(
            f"{str(p)!r} has {hint:,} faces; expected at most {max_faces:,} (--max-faces): simplify it in the CAD tool"
        )

    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"), _trimesh_quiet():  # NaNs, overflows: refused below
            warnings.simplefilter("ignore", RuntimeWarning)
            mesh = trimesh.load(io.BytesIO(data), file_type=p.suffix.lower()[1:], force="mesh", process=False)
            if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces):
                check_finite(mesh, repr(str(p)))
    except InputError:
        raise
    except Exception as exc:  # unreadable file: trimesh raises many kinds
        raise InputError(f"cannot read mesh {str(p)!r}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{str(p)!r} holds no triangle mesh")
    check_faces(mesh, repr(str(p)), max_faces)
    if p.suffix.lower() == ".ply" and hint and len(mesh.faces) < hint:
        raise InputError(f"{str(p)!r}: its header says {hint} faces but it holds {len(mesh.faces)}: the file is cut short")
    return mesh


def check_encoding(data: bytes, p: Path) -> None:
    """What trimesh reads past: a PLY of another format version than 1.0, an OBJ face that names
    vertex 0 (OBJ counts from 1; negative counts back from the last)."""
    suffix = p.suffix.lower()
    if suffix == ".ply" and data[:3] == b"ply":
        head = data[: min(len(data), 65536)].split(b"end_header")[0]
        found = re.search(rb"^format\s+(\S+)\s+(\S+)", head, re.M)
        if found and found.group(2) != b"1.0":
            raise InputError(f"{str(p)!r} is a PLY of format version {found.group(2).decode(errors='replace')!r}; expected 1.0")
    if suffix == ".obj":
        for line in data.splitlines():
            if line[:2] == b"f " and any(t.split(b"/")[0] == b"0" for t in line.split()[1:]):
                face = line[:60].decode(errors="replace")
                raise InputError(f"{str(p)!r}: a face names vertex 0 ({face!r}); OBJ counts vertices from 1")


def check_faces(mesh: Any, source: str, max_faces: int) -> None:
    """Refuse faces that are not triangles of the file's own vertices, and more than ``max_faces`` of them."""
    faces = np.asarray(mesh.faces)
    nv = len(mesh.vertices)
    if len(faces) > max_faces:
        raise InputError(
            f"{source} has {len(faces):,} triangles; expected at most {max_faces:,} (--max-faces): simplify it in the CAD tool"
        )
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise InputError(f"{source}: its faces are not triangles of vertex indices (shape {faces.shape}, {faces.dtype})")
    bad = np.flatnonzero((faces < 0).any(axis=1) | (faces >= nv).any(axis=1))
    if len(bad):
        k = int(bad[0])
        raise InputError(
            f"{source}: {len(bad)} of {len(faces)} faces refer to vertices it does not have (face {k}: {faces[k].tolist()}; "
            f"the file has {nv} vertices, 0-{nv - 1})"
        )


def _decompose(
    mesh: Any,
    boundaries: list[float],
    settings: MeshSettings,
    hole: float | None,
    frame_xyz: np.ndarray,
    report: list[str],
    cache_dir: Path | str | None,
    progress: bool,
) -> tuple[list[Piece], str, list[tuple[float, float]], dict[str, tuple[float, float]]]:
    """The chosen decomposition: its pieces, name and layers, and every tried one's height error."""
    options: dict[str, tuple[list[Piece], list[tuple[float, float]]]] = {}
    errors: dict[str, tuple[float, float]] = {}
    narrowed: dict[str, float] = {}

    def measure(way: str) -> None:
        errors[way] = height_error(mesh, options[way][0])
        if hole is not None and settings.bore is None:
            clear = clear_bore(options[way][0], frame_xyz[:2])
            if hole - clear > BORE_TOLERANCE:
                narrowed[way] = clear

    if settings.decompose in ("auto", "slice"):
        sliced, layers, _ = slice_mesh(mesh, boundaries, settings.tolerance, settings.merge_layers)
        if sliced:
            options["slice"] = (sliced, layers)
            measure("slice")
    want_coacd = settings.decompose == "coacd" or (
        settings.decompose == "auto" and ("slice" not in options or errors["slice"][0] > AUTO_TOLERANCE or "slice" in narrowed)
    )
    if want_coacd:
        try:
            hulls, note = _coacd(mesh, settings, cache_dir, progress)
        except InputError as exc:
            if settings.decompose == "coacd" or "slice" not in options:
                raise
            report.append(f"not chosen: coacd ({exc}; the slices kept)")
        else:
            report.append(note)
            options["coacd"] = (list[Piece](hulls), [])
            measure("coacd")
    if not options:
        raise InputError("no cross-section found (is the mesh lying on a face?)")
    allowed = [k for k in options if k not in narrowed] or list(options)
    # the fewest pieces among those as close to the mesh as the closest (within AUTO_TOLERANCE): the
    # simulation's cost grows with the pieces, and a few hundredths of a millimetre change no outcome
    best = min(errors[k][0] for k in allowed)
    chosen = min((k for k in allowed if errors[k][0] <= best + AUTO_TOLERANCE), key=lambda k: (len(options[k][0]), k != "slice"))
    exact = not sloped_faces(mesh).any()
    for way, (mean, worst) in errors.items():
        why = " (2.5D: exact but for the simplification)" if way == "slice" and exact else ""
        if way in narrowed:
            why += f" (narrows the bore to {narrowed[way] * 1e3:.2f} mm)"
        report.append(
            f"{'chosen' if way == chosen else 'not chosen'}: {way}{why}, {len(options[way][0])} convex pieces, "
            f"top-down height error {mean * 1e3:.3f} mm mean, {100 * worst:.1f}% of pixels off by > 0.1 mm"
        )
    pieces, layers = options[chosen]
    return pieces, chosen, layers, errors


# --- the insertion frame ------------------------------------------------------------------------


def auto_frame(mesh: Any, rule: str, shadow: Any) -> tuple[np.ndarray, float, str]:
    """The insertion frame (part frame, m; yaw, rad) a task uses (``rule``: its
    :attr:`~asmgrasp.tasks.PartNeeds.frame`), found on the placed, repaired mesh, and how:
    "bore", a gear's bore axis (the centre of the largest circle inside the through-hole, a hole of
    its top-down ``shadow``, nearest the part's centre) on its bottom face; "corner", a bracket's
    90 degree corner of its shadow's outline (of those within :data:`CORNER_TOLERANCE`, the one
    whose two sides are longest) on its bottom face, x along the corner's bisector into the part;
    "mass", a shape's centre of mass (uniform density)."""
    if rule == "mass":
        com = np.asarray(mesh.center_mass, dtype=np.float64)
        return com, 0.0, "auto: the centre of mass"
    if rule == "bore":
        found = []
        for poly in polygons(shadow):
            for ring in poly.interiors:
                circle = shapely.maximum_inscribed_circle(shapely.Polygon(ring), 1e-7)
                centre = np.asarray(circle.coords[0])
                found.append((float(np.linalg.norm(centre)), -circle.length, centre))
        if not found:
            raise InputError(
                "found no through-hole for the gear's bore (its top-down outline has no hole); give --insertion-frame X,Y,Z"
            )
        _, radius, centre = min(found, key=lambda f: (round(f[0], 6), f[1]))
        return (
            np.array([centre[0], centre[1], 0.0]),
            0.0,
            f"auto: the axis of the through-hole nearest the centre, {-2e3 * radius:.2f} mm wide",
        )
    outline = max(polygons(shadow), key=lambda g: g.area)
    ring = g2.ccw(np.asarray(shapely.Polygon(outline.exterior).simplify(1e-5).exterior.coords)[:-1])
    angles = g2.interior_angles(ring)
    sides = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)  # side k runs from vertex k to k + 1
    corners = np.flatnonzero(np.abs(angles - math.pi / 2) <= CORNER_TOLERANCE)
    if not len(corners):
        raise InputError("found no 90 degree corner on the bracket's outline (seen from above); give --insertion-frame X,Y,Z,YAW")
    k = int(max(corners, key=lambda c: (round(min(sides[c], sides[c - 1]), 6), sides[c] + sides[c - 1])))
    into = (ring[(k + 1) % len(ring)] - ring[k]) / sides[k]
    back = (ring[k - 1] - ring[k]) / sides[k - 1]
    bisector = into + back
    yaw = math.atan2(bisector[1], bisector[0])
    shorter = 1e3 * min(sides[k], sides[k - 1])
    return (
        np.array([ring[k][0], ring[k][1], 0.0]),
        yaw,
        f"auto: the 90 degree corner with the longest sides ({shorter:.1f} mm and longer; {len(corners)} such corners)",
    )


def _bore(bottom: Any, frame_xy: np.ndarray, given: float | None, explicit_frame: bool = True) -> float:
    """The bore's diameter (m): given, or that of the largest circle around the insertion frame
    inside the hole that holds it."""
    lo, hi = MIN_BORE, 0.1
    if given is not None:
        if not (math.isfinite(given) and lo <= given <= hi):
            raise InputError(f"--bore must be {lo * 1e3:g}-{hi * 1e3:g} mm (Peg #1 is D - 3.3 mm), got {given * 1e3:g} mm")
        return float(given)
    point = shapely.Point(float(frame_xy[0]), float(frame_xy[1]))
    for poly in polygons(bottom):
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
        "the gear's insertion frame is not inside a bore of its bottom layer; put it on the bore's axis "
        f"({'or use --insertion-frame auto, ' if explicit_frame else ''}or give --bore)"
    )


# --- CoACD, bounded ---------------------------------------------------------------------------


def _coacd(mesh: Any, settings: MeshSettings, cache_dir: Path | str | None, progress: bool) -> tuple[list[Hull], str]:
    """CoACD's hulls of the mesh (part frame), decomposed from a copy with at most
    :data:`COACD_FACES` faces in a child process stopped after ``settings.coacd_budget`` seconds;
    from the cache when the same mesh was decomposed with the same settings."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        release = version("coacd")
    except PackageNotFoundError:
        release = "unknown"
    concavity = float(settings.concavity)
    recipe = {"threshold": concavity, "seed": 0, "version": release, "faces": COACD_FACES}
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    digest.update(json.dumps(recipe, sort_keys=True).encode())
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
    copy, simplified = _simplified(mesh)
    found = _run_coacd(copy, concavity, float(settings.coacd_budget), progress)
    hulls = []
    for verts in found:
        try:
            hulls.append(Hull(np.asarray(verts, dtype=np.float64)))
        except GeometryError:
            continue  # a sliver with no volume
    if not hulls:
        raise InputError("CoACD found no convex piece with a volume in the mesh")
    buf = io.BytesIO()
    arrays: dict[str, Any] = {f"h{k:04d}": h.points for k, h in enumerate(hulls)}
    np.savez(buf, **arrays)
    note = f"CoACD (threshold {concavity:g}) on {simplified}: {len(hulls)} hulls"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, buf.getvalue())
        note += f", cached in {path}{damaged}"
    except OSError as exc:
        note += f" (not cached: {exc.strerror or exc}){damaged}"
    return hulls, note


def _simplified(mesh: Any) -> tuple[Any, str]:
    """The mesh, or a copy simplified to :data:`COACD_FACES` faces (quadric edge collapse) when it
    has more; and words for which. Refused when the copy strays more than :data:`COACD_DEVIATION`."""
    import trimesh

    if len(mesh.faces) <= COACD_FACES:
        return mesh, f"the mesh ({len(mesh.faces)} faces)"
    import fast_simplification

    points, faces = fast_simplification.simplify(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), target_count=COACD_FACES
    )
    copy = trimesh.Trimesh(points, faces, process=True)
    apart = max(surface_distance(mesh.vertices, copy), surface_distance(copy.vertices, mesh))
    if apart > COACD_DEVIATION:
        raise InputError(
            f"simplified to {len(copy.faces)} faces for CoACD, the mesh moves by up to {apart * 1e3:.3f} mm; expected at most "
            f"{COACD_DEVIATION * 1e3:g} mm"
        )
    return copy, f"a copy simplified from {len(mesh.faces)} to {len(copy.faces)} faces (within {apart * 1e3:.3f} mm)"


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


def _run_coacd(mesh: Any, concavity: float, budget: float, progress: bool) -> list[np.ndarray]:
    """CoACD's hulls' vertices, computed in a child process that is stopped after ``budget`` seconds."""
    from tqdm import tqdm

    with tempfile.TemporaryDirectory(prefix="asmgrasp_coacd_") as tmp:
        src, dst = Path(tmp) / "mesh.npz", Path(tmp) / "hulls.npz"
        np.savez(src, vertices=np.asarray(mesh.vertices, dtype=np.float64), faces=np.asarray(mesh.faces, dtype=np.int64))
        cmd = [sys.executable, "-m", "asmgrasp.parts.coacd_worker", str(src), str(dst), repr(concavity)]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        bar = tqdm(
            total=math.ceil(budget),
            desc=f"CoACD on {len(mesh.faces)} faces",
            unit="s",
            bar_format="{desc}: {n}/{total} s of its budget",
            disable=not progress,
            file=sys.stderr,
        )
        try:
            while proc.poll() is None:
                elapsed = time.monotonic() - t0
                if elapsed > budget:
                    proc.kill()
                    proc.wait()
                    raise InputError(
                        f"CoACD did not finish within its budget of {budget:g} s on {len(mesh.faces)} faces; "
                        "expected it to: raise --coacd-budget or use --decompose slice"
                    )
                if int(elapsed) > bar.n:  # one redraw a second
                    bar.update(min(int(elapsed), bar.total) - bar.n)
                time.sleep(0.1)
        finally:
            bar.close()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        errors = proc.stderr.read().decode(errors="replace").strip() if proc.stderr else ""
        if proc.returncode != 0 or not dst.exists():
            last = errors.splitlines()[-1] if errors else f"exit status {proc.returncode}"
            raise InputError(f"CoACD failed on the mesh: {last}")
        with np.load(dst) as npz:
            return [npz[k] for k in sorted(npz.files)]


# --- the cache ------------------------------------------------------------------------------------


def cache_root(cache_dir: Path | str | None = None) -> Path:
    """Where decompositions are cached: ``cache_dir``, else ``$ASMGRASP_CACHE``, else ``~/.cache/asmgrasp``."""
    if cache_dir is not None:
        return Path(cache_dir)
    if os.environ.get("ASMGRASP_CACHE"):
        return Path(os.environ["ASMGRASP_CACHE"])
    try:
        return Path.home() / ".cache" / "asmgrasp"
    except RuntimeError:  # no home directory (a container user without a passwd entry)
        return Path(tempfile.gettempdir()) / "asmgrasp-cache"


def _cache_key(data: bytes, suffix: str, settings: MeshSettings, name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        release = version("asmgrasp")
    except PackageNotFoundError:
        release = "unknown"
    digest = hashlib.sha256(data)
    recipe = {"settings": asdict(settings), "suffix": suffix, "name": name, "format": CACHE_FORMAT, "version": release}
    digest.update(json.dumps(recipe, sort_keys=True, default=str).encode())
    return digest.hexdigest()


def _cached_part(key: str, cache_dir: Path | str | None) -> tuple[Part, list[str]] | None:
    path = cache_root(cache_dir) / "parts" / f"{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path) as npz:
            data = json.loads(bytes(npz["part"]).decode("utf-8"))
            report = list(json.loads(bytes(npz["report"]).decode("utf-8")))
            mesh = TriMesh(np.asarray(npz["vertices"], dtype=np.float64), np.asarray(npz["faces"], dtype=np.int64))
        part = part_from_json(data, mesh)
    except Exception:  # a damaged entry: build the part again (and rewrite it)
        return None
    return part, [*report, f"from the cache {path}"]


def _store_part(key: str, part: Part, report: list[str], cache_dir: Path | str | None) -> None:
    buf = io.BytesIO()
    np.savez(
        buf,
        part=np.frombuffer(json.dumps(part.to_json()).encode("utf-8"), dtype=np.uint8),
        report=np.frombuffer(json.dumps(report).encode("utf-8"), dtype=np.uint8),
        vertices=part.mesh.vertices,
        faces=part.mesh.faces,
    )
    path = cache_root(cache_dir) / "parts" / f"{key}.npz"
    with contextlib.suppress(OSError):  # a read-only cache only costs time
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, buf.getvalue())


__all__ = [
    "MeshSettings",
    "TriMesh",
    "auto_frame",
    "clear_bore",
    "load_mesh_part",
    "mesh_heights",
    "piece_triangles",
    "triangle_heights",
]
