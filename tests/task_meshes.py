"""Assemblies as CAD would export them: a part and the fixture it goes into, built by CSG (trimesh on
manifold3d), in millimetres, for ``asmgrasp tasks import FIXTURE_MESH --part PART.json``.

Each :class:`Assembly` is two STL files (unindexed triangles, as CAD exports do), each with its bottom
face at z = 0: the part, centred on its bounding box (x = y = 0), so that the imported part frame is the
file frame, and the fixture, whose mating feature sits off its centre and turned, so that finding it is
not trivial. ``seated`` is the true seated pose of the part's file frame in the fixture file's
coordinates, exact by construction: a round peg in a chamfered blind hole (two clearances), a plate
over two chamfered dowel pins, a chamfered key in a turned slot, a bearing-like ring on a chamfered
shaft and a flat bracket in a three-wall jig. :func:`check_assembly` verifies a pair numerically.

Round features are solids of revolution of 128 sections (polygons phased alike, so a clearance of
0.05 mm survives the tessellation); rectangular ones with chamfers are (unions of) convex hulls.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.affinity
import trimesh

#: Sides of every round feature (pegs, holes, pins, bores, shafts).
SECTIONS = 128


@dataclass(frozen=True)
class Assembly:
    """A part and its fixture as STL files (mm), and how the part sits in the fixture."""

    name: str  # e.g. "peg_0.1"
    family: str  # the part family it is imported as: "shape", "gear" or "bracket"
    part: Path  # the part's STL (mm)
    fixture: Path  # the fixture's STL (mm)
    seated: tuple[float, float, float, float]  # the part's file frame, seated, in the fixture's: x, y, z (mm), yaw (rad)
    clearance: float  # the designed radial (per side) clearance between part and fixture at the seat, mm
    symmetric: bool  # True when the fit does not fix the yaw (a round peg, a ring on a shaft)


def _write(mesh: Any, path: Path) -> Path:
    mesh.export(path)
    return path


def _revolve(profile: Sequence[tuple[float, float]], closed: bool = False) -> Any:
    """A solid of revolution about z of a profile of (radius, z) points: from the axis to the axis, or
    a closed loop off it (a ring)."""
    points = [*profile, profile[0]] if closed else list(profile)
    solid = trimesh.creation.revolve(np.array(points, dtype=float), sections=SECTIONS)
    if solid.volume < 0:
        solid.invert()
    return solid


def _hull(points: Sequence[tuple[float, float, float]]) -> Any:
    return trimesh.convex.convex_hull(np.array(points, dtype=float))


def _rect_stack(half: tuple[float, float], levels: Sequence[tuple[float, float]]) -> Any:
    """The convex hull of rectangles centred on the z axis: ``levels`` are (z, inset) pairs, the
    rectangle at z having half sides ``half`` minus the inset (a negative inset flares it out). A hull:
    the insets must make a convex profile (a chamfer, or a flare, not a straight side then a flare)."""
    hx, hy = half
    corners = [(sx, sy) for sx in (-1, 1) for sy in (-1, 1)]
    return _hull([(sx * (hx - d), sy * (hy - d), z) for z, d in levels for sx, sy in corners])


def _box(size: tuple[float, float, float], centre: tuple[float, float] = (0.0, 0.0), z0: float = 0.0) -> Any:
    box = trimesh.creation.box(list(size))
    box.apply_translation([centre[0], centre[1], z0 + size[2] / 2])
    return box


def _extrude(polygon: Any, height: float, z0: float = 0.0) -> Any:
    solid = trimesh.creation.extrude_polygon(polygon, height)
    solid.apply_translation([0.0, 0.0, z0])
    return solid


def _pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """The 4 x 4 transform: rotate by ``yaw`` about z, then translate by (x, y, z)."""
    matrix = trimesh.transformations.rotation_matrix(yaw, [0.0, 0.0, 1.0])
    matrix[:3, 3] = [x, y, z]
    return matrix


def peg_in_hole(dir: Path, clearance: float) -> Assembly:
    """A round peg (10 mm, 30 mm long, bottom edge chamfered 0.5 mm x 45 degrees; a shape) into a
    blind hole 15 mm deep of ``clearance`` mm DIAMETRAL clearance (the hole is 10 + clearance mm) at
    (6, -4) in a 40 x 40 x 20 mm block, its entrance chamfered 1 mm x 45 degrees. Seated: the peg's
    bottom on the hole's floor. The assembly's ``clearance`` is the radial one, half of this."""
    name, r, length, c = f"peg_{clearance:g}", 5.0, 30.0, 0.5
    peg = _revolve([(0.0, 0.0), (r - c, 0.0), (r, c), (r, length), (0.0, length)])
    at, top, depth, big = (6.0, -4.0), 20.0, 15.0, r + clearance / 2
    floor = top - depth
    cutter = _revolve([(0.0, floor), (big, floor), (big, top - 1.0), (big + 2.0, top + 1.0), (0.0, top + 1.0)])
    cutter.apply_translation([at[0], at[1], 0.0])
    block = _box((40.0, 40.0, top)).difference(cutter)
    return Assembly(
        name=name,
        family="shape",
        part=_write(peg, dir / f"{name}_part.stl"),
        fixture=_write(block, dir / f"{name}_fixture.stl"),
        seated=(at[0], at[1], floor, 0.0),
        clearance=clearance / 2,
        symmetric=True,
    )


def dowel_pins(dir: Path) -> Assembly:
    """A plate 60 x 30 x 5 mm with two through holes of 6.2 mm at x = +-20 mm (a shape) over a base
    80 x 50 x 8 mm carrying two pins of 6 mm, standing 10 mm above it, tops chamfered 0.8 mm x 45
    degrees, 40 mm apart on a line turned by 12 degrees through (4, -2). Seated: the plate's bottom on
    the base's top, its holes on the pins (the fit fixes the yaw but for a half turn)."""
    name, pitch, hole, pin, base_h, c = "dowel_pins", 20.0, 6.2, 6.0, 8.0, 0.8
    plate = shapely.box(-30.0, -15.0, 30.0, 15.0)
    for x in (-pitch, pitch):
        plate = plate.difference(shapely.Point(x, 0.0).buffer(hole / 2, SECTIONS // 4))
    centre, yaw, top = (4.0, -2.0), math.radians(12.0), base_h + 10.0
    base = _box((80.0, 50.0, base_h))
    for side in (-1.0, 1.0):
        post = _revolve([(0.0, 0.0), (pin / 2, 0.0), (pin / 2, top - c), (pin / 2 - c, top), (0.0, top)])
        post.apply_translation([centre[0] + side * pitch * math.cos(yaw), centre[1] + side * pitch * math.sin(yaw), 0.0])
        base = base.union(post)
    return Assembly(
        name=name,
        family="shape",
        part=_write(_extrude(plate, 5.0), dir / f"{name}_part.stl"),
        fixture=_write(base, dir / f"{name}_fixture.stl"),
        seated=(centre[0], centre[1], base_h, yaw),
        clearance=(hole - pin) / 2,
        symmetric=False,
    )


def key_slot(dir: Path) -> Assembly:
    """A rectangular key 20 x 8 x 15 mm, its bottom edges chamfered 0.5 mm x 45 degrees (a shape), into
    a slot 20.4 x 8.4 mm, 10 mm deep, in a block 50 x 30 x 18 mm: the slot's centre at (3, -2), its long
    side turned 20 degrees from x, its entrance chamfered 1 mm x 45 degrees. Seated: the key's bottom on
    the slot's floor (the fit fixes the yaw but for a half turn)."""
    name, c = "key_slot", 0.5
    key = _rect_stack((10.0, 4.0), [(0.0, c), (c, 0.0), (15.0, 0.0)])
    centre, yaw, top, depth = (3.0, -2.0), math.radians(20.0), 18.0, 10.0
    floor = top - depth
    cutter = _rect_stack((10.2, 4.2), [(floor, 0.0), (top, 0.0)])  # a straight slot and a flared mouth: not convex together
    cutter = cutter.union(_rect_stack((10.2, 4.2), [(top - 1.0, 0.0), (top + 1.0, -2.0)]))
    cutter.apply_transform(_pose(centre[0], centre[1], 0.0, yaw))
    block = _box((50.0, 30.0, top)).difference(cutter)
    return Assembly(
        name=name,
        family="shape",
        part=_write(key, dir / f"{name}_part.stl"),
        fixture=_write(block, dir / f"{name}_fixture.stl"),
        seated=(centre[0], centre[1], floor, yaw),
        clearance=0.2,
        symmetric=False,
    )


def ring_shaft(dir: Path) -> Assembly:
    """A bearing-like ring, 30 mm across, a 12.2 mm bore, 8 mm wide, both bore edges chamfered 0.5 mm x
    45 degrees (a gear: the bore is its axis), onto a shaft of 12 mm standing 25 mm above a base 50 x 50
    x 8 mm at (-7, 5), its top chamfered 1 mm x 45 degrees. Seated: the ring's bottom on the base's top."""
    name, bore, width, c = "ring_shaft", 12.2 / 2, 8.0, 0.5
    ring = _revolve([(bore + c, 0.0), (15.0, 0.0), (15.0, width), (bore + c, width), (bore, width - c), (bore, c)], closed=True)
    at, base_h, r = (-7.0, 5.0), 8.0, 6.0
    top = base_h + 25.0
    shaft = _revolve([(0.0, 0.0), (r, 0.0), (r, top - 1.0), (r - 1.0, top), (0.0, top)])
    shaft.apply_translation([at[0], at[1], 0.0])
    base = _box((50.0, 50.0, base_h)).union(shaft)
    return Assembly(
        name=name,
        family="gear",
        part=_write(ring, dir / f"{name}_part.stl"),
        fixture=_write(base, dir / f"{name}_fixture.stl"),
        seated=(at[0], at[1], base_h, 0.0),
        clearance=bore - r,
        symmetric=True,
    )


def bracket_jig(dir: Path, lead_in: float = 0.0) -> Assembly:
    """A flat bracket plate 40 x 30 x 4 mm, its corners rounded 2 mm but the one at (+x, +y) (sharp, 90
    degrees: the bracket family's corner frame), a 5 mm hole at (-8, -4) (a bracket), into a jig: a base
    70 x 60 x 5 mm with walls 5 mm thick and 10 mm high round three sides of a pocket 41 x 31 mm (its -x
    side open), the pocket centred at (4, -3) and turned 10 degrees. Seated: the bracket's bottom on the
    base's top, centred in the pocket (0.5 mm from each wall). ``lead_in`` (mm): the walls' inner top
    edges chamfered that far at 45 degrees (``bracket_jig_lead_in``: 1 mm; the plain jig has none)."""
    name, hx, hy = "bracket_jig" + ("_lead_in" if lead_in else ""), 20.0, 15.0
    plate = shapely.box(-hx, -hy, hx, hy).buffer(-2.0, join_style="mitre").buffer(2.0, quad_segs=16)
    plate = plate.union(shapely.box(hx - 4.0, hy - 4.0, hx, hy))  # the sharp corner
    plate = plate.difference(shapely.Point(-8.0, -4.0).buffer(2.5, SECTIONS // 4))
    centre, yaw, base_h, gap, wall = (4.0, -3.0), math.radians(10.0), 5.0, 0.5, 5.0
    px, py = hx + gap, hy + gap
    walls = shapely.box(-px - wall, -py - wall, px + wall, py + wall).difference(shapely.box(-px - 2 * wall, -py, px, py))
    walls = shapely.affinity.rotate(walls, yaw, origin=(0.0, 0.0), use_radians=True)
    walls = shapely.affinity.translate(walls, *centre)
    jig = _box((70.0, 60.0, base_h)).union(_extrude(walls, base_h + 10.0))  # the walls from z = 0: no coplanar union
    if lead_in:  # a flared mouth over the pocket, open past its open side as the pocket is
        top, reach = base_h + 10.0, 2 * wall + 1.0
        levels = [(top - lead_in - 0.2, 0.2), (top + lead_in, -2 * lead_in)]  # 45 deg, its foot inside the pocket
        mouth = _rect_stack((px + reach / 2, py), levels)
        mouth.apply_translation([-reach / 2, 0.0, 0.0])
        mouth.apply_transform(_pose(centre[0], centre[1], 0.0, yaw))
        jig = jig.difference(mouth)
    return Assembly(
        name=name,
        family="bracket",
        part=_write(_extrude(plate, 4.0), dir / f"{name}_part.stl"),
        fixture=_write(jig, dir / f"{name}_fixture.stl"),
        seated=(centre[0], centre[1], base_h, yaw),
        clearance=gap,
        symmetric=False,
    )


#: The assemblies by name, each built into a given folder.
ASSEMBLIES: dict[str, Callable[[Path], Assembly]] = {
    "peg_0.1": functools.partial(peg_in_hole, clearance=0.1),
    "peg_0.5": functools.partial(peg_in_hole, clearance=0.5),
    "dowel_pins": dowel_pins,
    "key_slot": key_slot,
    "ring_shaft": ring_shaft,
    "bracket_jig": bracket_jig,
}

#: Variants outside the six (the benchmarks' ``--only`` takes them; the main tables leave them out):
#: the jig with a 1 mm x 45 degree lead-in on its walls' inner top edges (docs/assembly.md: what the
#: plain jig's failures in a sloppy world are).
VARIANT_ASSEMBLIES: dict[str, Callable[[Path], Assembly]] = {
    "bracket_jig_lead_in": functools.partial(bracket_jig, lead_in=1.0),
}


def _solid(path: Path) -> Any:
    mesh: Any = trimesh.load(path, force="mesh")
    assert mesh.is_watertight and mesh.is_volume and mesh.volume > 0, f"{path.name} is not a closed solid"
    assert len(mesh.split(only_watertight=False)) == 1, f"{path.name} is not one body"
    return mesh


def _overlap(part: Any, fixture: Any, pose: Sequence[float]) -> float:
    """The volume (mm^3) the part, placed at ``pose`` (x, y, z, yaw), shares with the fixture."""
    placed = part.copy()
    placed.apply_transform(_pose(*pose))
    triangles = placed.intersection(fixture, engine="manifold").triangles  # may be a zero-volume sliver where faces touch
    if not len(triangles):
        return 0.0
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    return abs(float(np.einsum("ij,ij->", a, np.cross(b, c)))) / 6.0  # (trimesh's volume divides by it for the centroid)


def check_assembly(a: Assembly) -> dict[str, float]:
    """Verify an assembly numerically: both files closed single solids, the part centred with its bottom
    at z = 0; seated, the part shares (almost) no volume with the fixture; moved sideways by 1.2 x the
    clearance + 0.05 mm along its own x and its own y, or 0.3 mm down, it does. Returns the volumes (mm^3)."""
    part, fixture = _solid(a.part), _solid(a.fixture)
    (x0, y0, z0), (x1, y1, _) = part.bounds
    assert abs(x0 + x1) < 1e-6 and abs(y0 + y1) < 1e-6 and abs(z0) < 1e-6, f"{a.name}: the part is not centred at z = 0"
    x, y, z, yaw = a.seated
    step = 1.2 * a.clearance + 0.05
    result = {"seated": _overlap(part, fixture, a.seated), "down": _overlap(part, fixture, (x, y, z - 0.3, yaw))}
    for axis, angle in (("x", yaw), ("y", yaw + math.pi / 2)):
        result[f"side_{axis}"] = _overlap(part, fixture, (x + step * math.cos(angle), y + step * math.sin(angle), z, yaw))
    assert result["seated"] < 1e-3, f"{a.name}: seated, the part meets the fixture ({result['seated']:.4g} mm^3)"
    for key in ("down", "side_x", "side_y"):
        assert result[key] > 1e-3, f"{a.name}: moved {key}, the part still clears the fixture"
    return result


# --- fixtures as CAD exports them (issue 38) ----------------------------------------------------------

#: The three shafts' x (mm) on the gear-assembly base plate (y = 0), as the issue gives them.
SHAFTS_X = (-30.25, 20.25, 50.75)


def _gear_outline(tip: float, root: float, teeth: int, bore: float) -> Any:
    """A spur gear's outline (mm): ``teeth`` trapezoidal teeth between the ``root`` and ``tip``
    diameters, a round ``bore`` (polygons phased as the shafts', so the clearance survives them)."""
    points = []
    for k in range(teeth):
        a = 2 * math.pi * k / teeth
        for da, r in ((-0.30, root), (-0.16, tip), (0.16, tip), (0.30, root)):
            t = a + da * 2 * math.pi / teeth
            points.append((r / 2 * math.cos(t), r / 2 * math.sin(t)))
    ring = [
        (bore / 2 * math.cos(2 * math.pi * k / SECTIONS), bore / 2 * math.sin(2 * math.pi * k / SECTIONS))
        for k in range(SECTIONS)
    ]
    return shapely.Polygon(points, [ring[::-1]])


def three_shafts(dir: Path) -> Assembly:
    """The public gear-assembly case of issue 38: a base plate 150 x 75 x 5 mm with three 9.0 mm shafts
    standing 20 mm at x = -30.25, 20.25 and 50.75 mm (y = 0), and a small spur gear (16 trapezoidal teeth,
    22 mm across the tips, 19 mm at the roots), 20 mm tall, with a 10.0 mm bore: 0.5 mm of clearance a
    side (a gear). Seated on the middle shaft (the others: :data:`SHAFTS_X`): its bottom on the plate."""
    name, plate_h, shaft, height = "three_shafts", 5.0, 9.0, 20.0
    gear = _extrude(_gear_outline(22.0, 19.0, 16, 10.0), height)
    base = _box((150.0, 75.0, plate_h))
    for x in SHAFTS_X:
        post = _revolve([(0.0, 0.0), (shaft / 2, 0.0), (shaft / 2, plate_h + height), (0.0, plate_h + height)])
        post.apply_translation([x, 0.0, 0.0])
        base = base.union(post)
    return Assembly(
        name=name,
        family="gear",
        part=_write(gear, dir / f"{name}_part.stl"),
        fixture=_write(base, dir / f"{name}_fixture.stl"),
        seated=(SHAFTS_X[1], 0.0, plate_h, 0.0),
        clearance=(10.0 - shaft) / 2,
        symmetric=True,
    )


def counterbore(dir: Path) -> Assembly:
    """A round puck 16 mm across, 10 mm tall, its bottom edge chamfered 0.5 mm x 45 degrees (a shape),
    into a counterbored through hole at (5, -3) in a block 40 x 40 x 20 mm: a 16.4 mm counterbore 6 mm
    deep over an 8 mm hole. Seated: on the counterbore's step, 14 mm up (a shoulder above the
    hole's floor, the table), not on a floor."""
    name, r, height, c = "counterbore", 8.0, 10.0, 0.5
    puck = _revolve([(0.0, 0.0), (r - c, 0.0), (r, c), (r, height), (0.0, height)])
    at, top, step = (5.0, -3.0), 20.0, 14.0
    cutter = _revolve([(0.0, -1.0), (4.0, -1.0), (4.0, step), (8.2, step), (8.2, top + 1.0), (0.0, top + 1.0)])
    cutter.apply_translation([at[0], at[1], 0.0])
    block = _box((40.0, 40.0, top)).difference(cutter)
    return Assembly(
        name=name,
        family="shape",
        part=_write(puck, dir / f"{name}_part.stl"),
        fixture=_write(block, dir / f"{name}_fixture.stl"),
        seated=(at[0], at[1], step, 0.0),
        clearance=0.2,
        symmetric=True,
    )


def stepped_shaft(dir: Path) -> Assembly:
    """A ring 24 mm across, 8 mm tall, with a 10.2 mm bore (a gear), onto a stepped shaft at (-6, 4) on
    a base 50 x 50 x 8 mm: 14 mm across up to 18 mm, then 10 mm across up to 35 mm, its top chamfered
    1 mm x 45 degrees. Seated: on the shaft's shoulder at 18 mm, not on the base."""
    name, bore = "stepped_shaft", 10.2
    ring = _revolve([(bore / 2, 0.0), (12.0, 0.0), (12.0, 8.0), (bore / 2, 8.0)], closed=True)
    at, base_h, shoulder, top = (-6.0, 4.0), 8.0, 18.0, 35.0
    shaft = _revolve([(0.0, 0.0), (7.0, 0.0), (7.0, shoulder), (5.0, shoulder), (5.0, top - 1.0), (4.0, top), (0.0, top)])
    shaft.apply_translation([at[0], at[1], 0.0])
    base = _box((50.0, 50.0, base_h)).union(shaft)
    return Assembly(
        name=name,
        family="gear",
        part=_write(ring, dir / f"{name}_part.stl"),
        fixture=_write(base, dir / f"{name}_fixture.stl"),
        seated=(at[0], at[1], shoulder, 0.0),
        clearance=(bore - 10.0) / 2,
        symmetric=True,
    )


#: The assemblies of "Fixtures as CAD exports them" (the six above stay as they are).
NEW_ASSEMBLIES: dict[str, Callable[[Path], Assembly]] = {
    "three_shafts": three_shafts,
    "counterbore": counterbore,
    "stepped_shaft": stepped_shaft,
}


def exploded(path: Path, out: Path, split: float = 0.0, seed: int = 0) -> tuple[Path, int]:
    """The mesh at ``path`` as CAD exports of loose triangles write it: every triangle its own three
    vertices (no two faces share one), ``split`` of them (drawn with ``seed``) cut into four at their
    edges' midpoints (their neighbours keep the whole edge: T-junctions), in a shuffled order. Returns
    the file (binary STL, mm) and how many unwelded patches (triangles) it holds."""
    mesh: Any = trimesh.load(path, force="mesh")
    rng = np.random.default_rng(seed)
    tris = np.asarray(mesh.triangles, dtype=float)
    cut = rng.random(len(tris)) < split
    a, b, c = tris[cut, 0], tris[cut, 1], tris[cut, 2]
    ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
    quarters = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))])
    loose = np.concatenate([tris[~cut], quarters])[rng.permutation(int((~cut).sum()) + 4 * int(cut.sum()))]
    flat = trimesh.Trimesh(loose.reshape(-1, 3), np.arange(3 * len(loose)).reshape(-1, 3), process=False)
    return _write(flat, out), len(loose)
