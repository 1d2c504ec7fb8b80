"""The assembly fixtures: peg board (gears), corners (brackets), slots (shapes).

Each fixture is a static solid made of convex prisms, like a part, with named *targets*: the pose
(in the fixture frame: z up, the table top at z = 0) that a part's insertion frame must reach for
the assembly to be complete.

* Peg board (paper section 3.1): 6 vertical pegs of diameter 3, 4, 4.5, 5, 5.5, 6 mm, Peg #1-6; a
  higher ID leaves less clearance in the gear's 6.3 mm hole. Each peg is a 48-gon *inscribed* in
  its nominal circle, so the clearance is never less than nominal (as the hole is never narrower).
* Corners: an inside 90 degree corner formed by two walls; four of them, whose bisectors point
  at 0, 90, 180 and 270 degrees. The walls are 30 mm long from the vertex (a corner, as in the
  paper's Fig. 1, not a tray): fingers near the bracket's corner meet them and spoil the
  insertion, fingers farther along its edges pass beyond their ends. A corner's target frame is at its inside vertex on the table,
  x along the bisector into the open side, which is where the bracket's insertion frame goes.
* Slots: for one shape, 4 pockets of depth 10 mm whose outline is the shape's footprint grown by
  half the clearance on each side (its outer outline: a notch of the shape that the growth closes
  leaves no island post in the pocket); Slot #1-4 = total clearance 9, 6, 4, 3 mm (the problem
  statement's values; the paper's generation section gives 4-10 mm). The clearance is recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import GeometryError, InputError
from asmgrasp.io import write_atomic
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.boundary import TriMesh, union_mesh
from asmgrasp.parts.part import Part, json_bytes, rounded, rounded_array, stl_bytes
from asmgrasp.parts.shape import footprint
from asmgrasp.parts.solid import Piece, Prism, extrude
from asmgrasp.parts.validate import Slab, check_solid
from asmgrasp.types import Pose, wrap_angle

#: Where an assembly fixture's frame stands in the simulated cell (world, m): beside the grasp
#: area, on the same table, far from where the part is grasped.
FIXTURE_ORIGIN = (0.6, 0.0, 0.0)

#: Peg diameters of Peg #1-6, m (paper section 3.1).
PEG_DIAMETERS = (0.003, 0.004, 0.0045, 0.005, 0.0055, 0.006)
#: Total clearance of Slot #1-4, m.
SLOT_CLEARANCES = (0.009, 0.006, 0.004, 0.003)
#: Pocket depth, m.
SLOT_DEPTH = 0.010


@dataclass(frozen=True, eq=False)
class Target:
    """Where a part's insertion frame goes: ``pose`` in the fixture frame."""

    name: str
    pose: Pose
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "pose": rounded(self.pose.to_json()), **rounded(self.info)}


@dataclass(frozen=True, eq=False)
class Fixture:
    """A static assembly fixture (see the module docstring)."""

    name: str
    kind: str
    params: dict[str, Any]
    pieces: tuple[Piece, ...]  # prisms; a user's fixture mesh (asmgrasp tasks import) also hulls
    mesh: TriMesh
    targets: tuple[Target, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "units": "SI: metres, radians",
            "frame": "fixture frame: z up, table top at z=0",
            "params": rounded(self.params),
            "targets": [t.to_json() for t in self.targets],
            "pieces": [rounded_array(p.vertices()) for p in self.pieces],
        }


def _build(
    name: str, kind: str, params: dict[str, Any], pieces: list[Prism], design: list[Slab], targets: list[Target], bodies: int = 1
) -> Fixture:
    mesh = union_mesh(pieces)
    check_solid(pieces, mesh, design, components=bodies)
    return Fixture(name, kind, params, tuple(pieces), mesh, tuple(targets))


#: The paper's clearances of Peg #1-6 in the 6.3 mm hole (m): a bore of diameter D gets pegs of D minus these.
PEG_CLEARANCES = (0.0033, 0.0023, 0.0018, 0.0013, 0.0008, 0.0003)


def peg_board(
    spacing: float = 0.08, peg_height: float = 0.030, base_thickness: float = 0.010, diameters: tuple[float, ...] = PEG_DIAMETERS
) -> Fixture:
    """Six pegs in a row along x, ``spacing`` apart (room for an 70 mm gear on each); ``diameters``
    Peg #1-6 (default the paper's, for its 6.3 mm hole)."""
    if len(diameters) != len(PEG_DIAMETERS) or not all(0.0005 <= d <= 0.1 for d in diameters):
        raise InputError(f"peg diameters must be {len(PEG_DIAMETERS)} values of 0.5-100 mm, got {diameters!r}")
    n = len(diameters)
    length = spacing * n
    base = g2.quantize(
        np.array([[-length / 2, -spacing / 2], [length / 2, -spacing / 2], [length / 2, spacing / 2], [-length / 2, spacing / 2]])
    )
    pieces = extrude(base, None, 0.0, base_thickness)
    design = [Slab(shapely.Polygon(base), 0.0, base_thickness)]
    targets = []
    for k, d in enumerate(diameters):
        x = (k - (n - 1) / 2) * spacing
        ring = g2.quantize(g2.regular_polygon(48, d / 2 - g2.QUANTUM, center=(x, 0.0)))  # grid-safe
        pieces.append(Prism(ring, base_thickness, base_thickness + peg_height))
        design.append(Slab(shapely.Polygon(ring), base_thickness, base_thickness + peg_height))
        targets.append(
            Target(
                f"peg_{k + 1}", Pose((x, 0.0, base_thickness)), {"id": k + 1, "diameter": d, "top": base_thickness + peg_height}
            )
        )
    params = {
        "spacing": spacing,
        "peg_height": peg_height,
        "base_thickness": base_thickness,
        "peg_diameters": list(diameters),
    }
    return _build("peg_board", "pegs", params, pieces, design, targets)


def corners(
    spacing: float = 0.30, wall_length: float = 0.030, wall_thickness: float = 0.010, wall_height: float = 0.020
) -> Fixture:
    """Four inside corners, bisectors at 0/90/180/270 degrees, on a square ``spacing`` apart."""
    pieces: list[Prism] = []
    design: list[Slab] = []
    targets = []
    for k in range(4):
        yaw = wrap_angle(k * math.pi / 2)
        origin = np.array([(k % 2 - 0.5) * spacing, (k // 2 - 0.5) * spacing])
        # In a frame turned by yaw - 45 deg the inside faces run along +X and -Y from the vertex and
        # the opening is X > 0, Y < 0; wall 1 reaches back over wall 2's end so the two share a face
        # (the vertex (0, 0) is kept on wall 1 so both hold that face's exact corners).
        wall1 = np.array(
            [
                [-wall_thickness, 0.0],
                [0.0, 0.0],
                [wall_length, 0.0],
                [wall_length, wall_thickness],
                [-wall_thickness, wall_thickness],
            ]
        )
        wall2 = np.array([[-wall_thickness, -wall_length], [0.0, -wall_length], [0.0, 0.0], [-wall_thickness, 0.0]])
        c, s = math.cos(yaw + math.pi / 4), math.sin(yaw + math.pi / 4)
        rot = np.array([[c, -s], [s, c]])
        for wall in (wall1, wall2):
            ring = g2.quantize(wall @ rot.T + origin)
            pieces.append(Prism(ring, 0.0, wall_height))
            design.append(Slab(shapely.Polygon(ring), 0.0, wall_height))
        targets.append(Target(f"corner_{k}", Pose.planar(float(origin[0]), float(origin[1]), yaw), {"id": k, "yaw": yaw}))
    params = {"spacing": spacing, "wall_length": wall_length, "wall_thickness": wall_thickness, "wall_height": wall_height}
    return _build("corners", "corners", params, pieces, design, targets, bodies=4)


def slots(shape: Part, margin: float = 0.015, floor: float = 0.005) -> Fixture:
    """A block with the 4 pockets of ``shape`` (Slot #1-4), side by side along x: any part with a
    shape's footprint (``params["footprint"]``; a shape, or a family drawn by the shape generator)."""
    if shape.family != "shape" and "footprint" not in shape.params:
        raise InputError(f"slots are made for shapes, got a {shape.family!r} part ({shape.name}) without a footprint")
    fp = footprint(shape)
    grown = [fp.buffer(c / 2, join_style="mitre", mitre_limit=10.0) for c in SLOT_CLEARANCES]
    lo = np.min([g.bounds[:2] for g in grown], axis=0)
    hi = np.max([g.bounds[2:] for g in grown], axis=0)
    cell = hi - lo + margin
    n = len(SLOT_CLEARANCES)
    block_lo = np.array([-n * cell[0] / 2 - margin / 2, -cell[1] / 2 - margin / 2])
    block_hi = -block_lo
    block = g2.quantize(np.array([block_lo, [block_hi[0], block_lo[1]], block_hi, [block_lo[0], block_hi[1]]]))
    holes, targets = [], []
    for k, (c, g) in enumerate(zip(SLOT_CLEARANCES, grown, strict=True)):
        offset = g2.quantize(np.array([(k - (n - 1) / 2) * cell[0], 0.0]))
        ring = g2.quantize(g2.ccw(np.asarray(g.exterior.coords)[:-1]) + offset)
        holes.append(ring)
        p = np.asarray(shape.insertion_frame.position)
        targets.append(
            Target(
                f"slot_{k + 1}",
                Pose((float(offset[0] + p[0]), float(offset[1] + p[1]), floor + float(p[2]))),
                {"id": k + 1, "clearance": c, "part_origin": [float(offset[0]), float(offset[1]), floor]},
            )
        )
    pieces = extrude(block, None, 0.0, floor) + extrude(block, holes, floor, floor + SLOT_DEPTH)
    frame = shapely.Polygon(block, [h[::-1] for h in holes])
    design = [Slab(shapely.Polygon(block), 0.0, floor), Slab(frame, floor, floor + SLOT_DEPTH)]
    params = {
        "shape": shape.name,
        "clearances": list(SLOT_CLEARANCES),
        "depth": SLOT_DEPTH,
        "floor": floor,
        "margin": margin,
        "note": "clearance = total (both sides); the paper's generation section gives 4-10 mm",
    }
    return _build(f"slots_{shape.name}", "slots", params, pieces, design, targets)


def write_fixture(fixture: Fixture, out_dir: Path) -> Path:
    """Write ``<name>.stl``, ``<name>.xml`` (a static body) and, last, ``<name>.json``."""
    from asmgrasp.parts.mjcf import body_mjcf

    out = Path(out_dir)
    write_atomic(out / f"{fixture.name}.stl", stl_bytes(fixture.mesh, fixture.name))
    xml = body_mjcf(fixture.name, fixture.pieces, free=False, rgba="0.35 0.45 0.35 1")
    write_atomic(out / f"{fixture.name}.xml", xml.encode("utf-8"))
    path = out / f"{fixture.name}.json"
    write_atomic(path, json_bytes(fixture.to_json()))
    return path


def fixture_from_json(data: dict[str, Any], targets: tuple[Target, ...], mesh: TriMesh | None = None) -> Fixture:
    """A fixture from its JSON object (:meth:`Fixture.to_json`: its pieces' vertices) with
    ``targets``; its mesh is ``mesh`` or the union of its pieces' corners (a user's fixture
    imported from a mesh keeps its mesh in its own STL)."""
    from asmgrasp.parts.solid import piece_from_vertices

    try:
        pieces = tuple(piece_from_vertices(np.asarray(v, dtype=np.float64)) for v in data["pieces"])
        name, kind, params = str(data["name"]), str(data["kind"]), dict(data.get("params", {}))
    except (KeyError, TypeError, ValueError, GeometryError) as exc:
        raise InputError(f"a fixture file is damaged: {type(exc).__name__} {exc}") from None
    if not pieces:
        raise InputError(f"fixture {name!r} has no pieces")
    return Fixture(
        name, kind, params, pieces, mesh if mesh is not None else union_mesh([p for p in pieces if isinstance(p, Prism)]), targets
    )
