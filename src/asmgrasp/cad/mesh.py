"""A user's CAD mesh as a part: load, repair, find its frame, and decompose into convex pieces.

The simulator, the depth renderer and the planner work on parts made of convex pieces. The steps
(this module runs them; each lives in its own module):

1. **Read** (:mod:`asmgrasp.cad.load`) and **repair** (:mod:`asmgrasp.cad.repair`): open seams
   welded, T-junctions split, small holes filled by MeshFix, shells written twice dropped;
   refused, with the numbers, when it stays open or closing it changes the volume by more than
   1%, when a vertex is not a finite number, and when the surface crosses itself
   (:mod:`asmgrasp.cad.crossing`).
2. **Insertion frame**: given (x, y, z[, yaw] in the file's coordinates and units), or ``auto``
   (:func:`~asmgrasp.cad.frame.auto_frame`): a gear's bore axis (the through-hole nearest the
   centre) on its bottom face, a bracket's 90 degree corner on its bottom face with x along the
   corner's bisector, a shape's centre of mass. A gear's bore: :mod:`asmgrasp.cad.bore`.
3. **Decomposition** (``decompose``; the choice: :mod:`asmgrasp.cad.decompose`):

   * ``slice`` (:mod:`asmgrasp.parts.slicing`): layers at the heights of horizontal faces (and at
     most ``max_layer`` apart where faces slope), each layer's cross-sections simplified within
     ``tolerance`` (0.05 mm; holes only grow, so a bore never narrows) and cut exactly into convex
     cells; prisms where the layer's faces are vertical, lofted hulls where they slope (a chamfer
     keeps its slope); consecutive layers whose outlines agree within ``tolerance`` share one cut
     into cells, and each cell's pieces up them become one hull where that strays no more than
     ``tolerance`` (a chamfered tooth is one hull, not three); a round bore the regular polygon of
     the fewest sides within ``tolerance``. A 24-tooth gear with a bore and a hub is ~90 pieces, the
     same gear chamfered at both faces ~80, a chamfered nut ~35, a 32-tooth CAD gear with root
     fillets, a hub and chamfers ~140 (issue 40).
   * ``coacd`` (:mod:`asmgrasp.cad.coacd`): CoACD's approximate convex decomposition (Wei et al.,
     SIGGRAPH 2022), for meshes with curved or sloped faces that slices follow badly. It runs on a
     copy simplified to at most :data:`~asmgrasp.cad.coacd.COACD_FACES` faces (PyPI
     ``fast-simplification``; the copy's distance from the mesh is measured and reported, and
     refused above :data:`~asmgrasp.cad.coacd.COACD_DEVIATION`), in a child process with a time
     budget (``coacd_budget``) and a progress line.
   * ``auto`` (default): slices; CoACD as well only when the slices' top-down height map is more
     than :data:`~asmgrasp.cad.decompose.AUTO_TOLERANCE` (0.05 mm) off the mesh's, or a gear's
     slices narrow its bore; of the two, the one with fewer pieces among those within
     ``AUTO_TOLERANCE`` of the closest (a gear's must leave its bore open to within
     :data:`~asmgrasp.cad.bore.BORE_TOLERANCE`). ``auto`` never starts an unbounded CoACD: past
     its budget the slices are kept and the report says so.

   The height map (:mod:`asmgrasp.parts.heights`) is what the depth image, the pre-shape and the
   insertion see of a part, so it is the fair measure: a hull that bridges a bore shows in it as
   much as a terrace does.

Results are cached per file (its bytes) and settings under ``ASMGRASP_CACHE`` (default
``~/.cache/asmgrasp``; :mod:`asmgrasp.cad.cache`): the second load of a mesh takes milliseconds.

Required of a mesh (README: "Real parts"): a closed surface once repaired, lying with its bottom
face at its minimum z in the file's frame, 5-300 mm across, in the given ``units``.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from asmgrasp.cad.bore import measure_bore, open_bore
from asmgrasp.cad.cache import cache_key, cached_part, store_part
from asmgrasp.cad.crossing import check_crossing, enclosed_volume
from asmgrasp.cad.decompose import choose_decomposition
from asmgrasp.cad.frame import auto_frame
from asmgrasp.cad.load import check_size, part_name_of, read_mesh, read_mesh_bytes, trimesh_quiet
from asmgrasp.cad.repair import repair
from asmgrasp.cad.settings import COACD_BUDGET, MAX_FACES, SECTION_TOLERANCE, UNITS, MeshSettings
from asmgrasp.errors import AsmgraspError, GeometryError, InputError
from asmgrasp.parts.boundary import TriMesh, union_mesh
from asmgrasp.parts.part import Part
from asmgrasp.parts.sections import levels, polygons, section
from asmgrasp.parts.solid import Prism
from asmgrasp.tasks import task_for
from asmgrasp.types import Pose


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
    key = cache_key(data, p.suffix.lower(), settings, part_name)
    cached = cached_part(key, cache_dir)
    if cached is not None:
        return cached
    part, report = _build_guarded(data, p, settings, part_name, cache_dir, progress)
    store_part(key, part, report, cache_dir)
    return part, report


def _build_guarded(
    data: bytes, p: Path, settings: MeshSettings, part_name: str, cache_dir: Path | str | None, progress: bool
) -> tuple[Part, list[str]]:
    """:func:`_build` at the one boundary of the mesh libraries (trimesh, shapely, scipy): no
    warning or log of theirs reaches the user, what they choke on is refused as the file's, and
    every refusal names the file."""
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"), trimesh_quiet():  # what it would say: checked, refused
            warnings.simplefilter("ignore")
            return _build(data, p, settings, part_name, cache_dir, progress)
    except AsmgraspError as exc:
        if str(p) in str(exc) or p.name in str(exc):
            raise
        raise InputError(f"{str(p)!r}: {exc}") from None
    except (ArithmeticError, LookupError, ValueError, TypeError, AttributeError, AssertionError, np.linalg.LinAlgError) as exc:
        raise InputError(f"cannot make a part of mesh {str(p)!r}: {type(exc).__name__}: {_one_line(exc)}") from None


def _narrowest(shadow: Any, bottom: Any, frame_xy: np.ndarray) -> Any:
    """Where to measure a gear's bore: the shadow (all layers' cross-sections together) where its
    hole holds the insertion frame: a bore through, at its narrowest (a chamfered bore's bottom
    layer is the chamfer's width, wider than the bore; issue 40); else the bottom layer's."""
    point = shapely.Point(float(frame_xy[0]), float(frame_xy[1]))
    through = any(shapely.Polygon(h).contains(point) for poly in polygons(shadow) for h in poly.interiors)
    return shadow if through else bottom


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text[:200] + ("..." if len(text) > 200 else "")


def _build(
    data: bytes, p: Path, settings: MeshSettings, part_name: str, cache_dir: Path | str | None, progress: bool
) -> tuple[Part, list[str]]:
    needs = task_for(settings.family).part_needs  # what the part's task needs of it
    mesh = read_mesh(data, p, settings.max_faces)
    scale = UNITS[settings.units]
    mesh.apply_scale(scale)
    mesh, fixed = repair(mesh, repr(str(p)), settings.body)
    report = fixed.notes or ["nothing to repair"]
    check_size(mesh, p, settings.units)
    lo, hi = mesh.bounds
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    mesh.apply_translation(shift)
    boundaries = levels(mesh, settings.max_layer, max(settings.tolerance, 1e-5))
    if len(boundaries) < 2:
        raise InputError(f"{str(p)!r} is {float(mesh.extents[2]) * 1e6:.3g} um thick: no layer to slice; expected a solid part")
    sections = [(section(mesh, (a + b) / 2), b - a) for a, b in itertools.pairwise(boundaries)]
    shadow = shapely.union_all([g for g, _ in sections]).buffer(0)
    check_crossing(p, mesh, enclosed_volume(mesh, boundaries, [g for g, _ in sections]))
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
    hole = measure_bore(_narrowest(shadow, bottom, frame_xyz[:2]), frame_xyz[:2], settings.bore, given) if needs.bore else None
    pieces, chosen, layers, errors = choose_decomposition(
        mesh, boundaries, settings, hole, frame_xyz, report, cache_dir, progress
    )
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
        params["bore"], params["clear_bore"] = hole, open_bore(pieces, frame_xyz, hole, p, settings, report)
    frame = Pose.planar(float(frame_xyz[0]), float(frame_xyz[1]), float(yaw), float(frame_xyz[2]))
    return Part(settings.family, 0, 0, params, tuple(pieces), solid, frame), report


__all__ = ["load_mesh_part"]
