"""Industrial parts as CAD would export them, built by CSG (trimesh on manifold3d), in millimetres.

Public CAD sets cannot be fetched here, so the tests build parts with their properties: a chamfered
hex nut (sloped faces, a bore), a spur gear with a hub and a bore (2.5D, stacked extrusions), a flat
sheet-metal bracket with holes and rounded corners (2.5D), a bent sheet-metal angle with a bend
radius (curved faces: not 2.5D), and a peg with a chamfered top (a shape for the slots). Each is
written as STL (unindexed triangles, as CAD exports do) with its bottom face at z = 0.

For the closed-loop benchmark (``benchmarks/cad_closed_loop.py``) also: a spur gear chamfered at both
faces (sloped tips; :func:`fine_gear` is one of ~50,000 faces), a plate with a through hole that may
sit off its centre (a gear for the peg board) and a rectangular peg with a chamfered top (a shape).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import trimesh


def _write(mesh: Any, path: Path) -> Path:
    mesh.export(path)
    return path


def _extrude(polygon: Any, height: float, z0: float = 0.0) -> Any:
    solid = trimesh.creation.extrude_polygon(polygon, height)
    solid.apply_translation([0.0, 0.0, z0])
    return solid


def hex_nut(path: Path, across_flats: float = 19.0, thickness: float = 10.0, bore: float = 13.0) -> Path:
    """An M12-like nut: a hexagon chamfered at both ends by a 30 degree cone that meets each face
    in a circle of 0.9 x the width across flats, and a through bore."""
    r = across_flats / math.sqrt(3.0)  # the hexagon's corner radius
    nut = trimesh.creation.cylinder(radius=r, height=thickness, sections=6)
    nut.apply_translation([0.0, 0.0, thickness / 2])
    face, t30 = 0.45 * across_flats, math.tan(math.radians(30.0))
    big = 60.0  # the cones' base radius: r(z) = face + |z - face's z| / tan 30
    for top in (True, False):
        cone = trimesh.creation.cone(radius=big, height=big * t30, sections=128)  # apex up at z = big * t30
        if top:
            cone.apply_translation([0.0, 0.0, thickness + face * t30 - big * t30])
        else:
            cone.apply_transform(trimesh.transformations.rotation_matrix(math.pi, [1, 0, 0]))  # apex down at z = -big * t30
            cone.apply_translation([0.0, 0.0, -face * t30 + big * t30])
        nut = nut.intersection(cone)
    hole = trimesh.creation.cylinder(radius=bore / 2, height=3 * thickness, sections=64)
    hole.apply_translation([0.0, 0.0, thickness / 2])
    return _write(nut.difference(hole), path)


def spur_gear(path: Path, teeth: int = 24, module: float = 2.0, width: float = 8.0, bore: float = 8.0, hub: float = 5.0) -> Path:
    """A spur gear: an involute-flanked tooth ring (pitch diameter teeth x module), a hub of
    half the root diameter standing ``hub`` mm above it, and a through bore."""
    rp, ra, rf = teeth * module / 2, teeth * module / 2 + module, teeth * module / 2 - 1.25 * module
    rb = rp * math.cos(math.radians(20.0))

    def involute(r: float) -> float:  # the involute's polar angle at radius r (from the base circle)
        a = math.sqrt(max(r * r - rb * rb, 0.0)) / rb
        return a - math.atan(a)

    half = math.pi / (2 * teeth) + involute(rp)  # half the tooth's angle at the base circle
    outline = []
    for k in range(teeth):
        c = 2 * math.pi * k / teeth
        radii = np.linspace(max(rb, rf), ra, 6)
        flank = [(r, half - involute(r)) for r in radii]
        for r, a in [(rf, half + 0.25 * math.pi / teeth), *flank]:
            outline.append((r * math.cos(c - a), r * math.sin(c - a)))
        for r, a in [*flank[::-1], (rf, half + 0.25 * math.pi / teeth)]:
            outline.append((r * math.cos(c + a), r * math.sin(c + a)))
    ring = shapely.Polygon(outline).buffer(0)
    hole = shapely.Point(0, 0).buffer(bore / 2, 32)
    gear = _extrude(ring.difference(hole), width)
    boss = _extrude(shapely.Point(0, 0).buffer(rf / 2, 48).difference(hole), hub, width)
    return _write(gear.union(boss), path)


def flat_bracket(path: Path, legs: tuple[float, float] = (60.0, 45.0), width: float = 20.0, thickness: float = 3.0) -> Path:
    """A stamped L-shaped sheet-metal bracket lying flat: legs along +x and +y from the corner at
    the origin, outer corners rounded, a 6.5 mm hole near each end."""
    lx, ly = legs
    plate = shapely.box(0, 0, lx, width).union(shapely.box(0, 0, width, ly))
    plate = plate.buffer(-3.0, join_style="round").buffer(3.0, join_style="round")  # rounded corners (and the inner one)
    plate = plate.union(shapely.box(0, 0, 6, 6))  # but the 90 degree corner the task uses stays sharp
    for cx, cy in ((lx - 10, width / 2), (width / 2, ly - 10)):
        plate = plate.difference(shapely.Point(cx, cy).buffer(3.25, 32))
    return _write(_extrude(plate, thickness), path)


def bent_angle(
    path: Path, flat: float = 40.0, rise: float = 25.0, width: float = 30.0, thickness: float = 2.0, radius: float = 3.0
) -> Path:
    """A bent sheet-metal angle: a flat flange along +x on the table, bent up through 90 degrees
    about an inner radius ``radius`` into a vertical flange at x = 0, with a hole in the flat one."""
    r_in, r_out = radius, radius + thickness
    # the bend: a quarter tube about the y axis, centred at (r_out, y, r_out)
    tube = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=width, sections=48)
    tube.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    tube.apply_translation([r_out, width / 2, r_out])
    quarter = trimesh.creation.box([r_out, width + 2, r_out])
    quarter.apply_translation([r_out / 2, width / 2, r_out / 2])
    bend = tube.intersection(quarter)
    base = trimesh.creation.box([flat - r_out, width, thickness])
    base.apply_translation([r_out + (flat - r_out) / 2, width / 2, thickness / 2])
    wall = trimesh.creation.box([thickness, width, rise - r_out])
    wall.apply_translation([thickness / 2, width / 2, r_out + (rise - r_out) / 2])
    part = base.union(bend).union(wall)
    hole = trimesh.creation.cylinder(radius=3.25, height=10, sections=32)
    hole.apply_translation([flat - 12, width / 2, 0])
    return _write(part.difference(hole), path)


def chamfered_peg(path: Path, diameter: float = 20.0, height: float = 30.0, chamfer: float = 1.5) -> Path:
    """A standing cylindrical peg (a dowel, a locating pin) with a 45 degree chamfer round its top
    edge: a shape for the slots, not 2.5D."""
    body = trimesh.creation.cylinder(radius=diameter / 2, height=height, sections=64)
    body.apply_translation([0.0, 0.0, height / 2])
    big = 60.0  # a 45 degree cone, apex up, meeting the top face in a circle `chamfer` in from the edge
    cone = trimesh.creation.cone(radius=big, height=big, sections=128)
    cone.apply_translation([0.0, 0.0, height + diameter / 2 - chamfer - big])
    return _write(body.intersection(cone), path)


# --- more industrial parts, for the closed-loop benchmark (benchmarks/cad_closed_loop.py) -------


def _gear_outline(teeth: int, module: float, flank_points: int) -> Any:
    """A spur gear's tooth ring outline (20 degree involute flanks, ``flank_points`` points per
    flank, root radius 1.25 modules below the pitch circle), as a shapely polygon about the origin."""
    rp, ra, rf = teeth * module / 2, teeth * module / 2 + module, teeth * module / 2 - 1.25 * module
    rb = rp * math.cos(math.radians(20.0))

    def involute(r: float) -> float:
        a = math.sqrt(max(r * r - rb * rb, 0.0)) / rb
        return a - math.atan(a)

    half = math.pi / (2 * teeth) + involute(rp)
    outline = []
    for k in range(teeth):
        c = 2 * math.pi * k / teeth
        flank = [(r, half - involute(r)) for r in np.linspace(max(rb, rf), ra, flank_points)]
        for r, a in [(rf, half + 0.25 * math.pi / teeth), *flank]:
            outline.append((r * math.cos(c - a), r * math.sin(c - a)))
        for r, a in [*flank[::-1], (rf, half + 0.25 * math.pi / teeth)]:
            outline.append((r * math.cos(c + a), r * math.sin(c + a)))
    return shapely.Polygon(outline).buffer(0)


def chamfered_gear(
    path: Path,
    teeth: int = 24,
    module: float = 2.0,
    width: float = 8.0,
    bore: float = 8.0,
    chamfer: float = 0.6,
    sections: int = 6,
) -> Path:
    """A plain spur gear (no hub: a tooth ring of pitch diameter teeth x module with involute
    flanks) whose teeth are chamfered at 45 degrees at both faces: the ring is intersected with two
    cones that meet the top and bottom faces in a circle ``chamfer`` mm inside the tip circle, so the
    tips' faces slope (not 2.5D). A through bore of ``bore`` mm. ``sections`` sets the tessellation:
    points per involute flank; the bore gets 8 x ``sections`` sides (at least 32) and the cones
    ``teeth`` x 4 x ``sections`` (at least 128). Insertion frame: on the bore's axis on the bottom face,
    (0, 0, 0) in the file."""
    ra = teeth * module / 2 + module
    ring = _gear_outline(teeth, module, max(2, sections))
    hole = shapely.Point(0, 0).buffer(bore / 2, max(8, 2 * sections))  # quad_segs per quarter: 8 x sections sides
    gear = _extrude(ring.difference(hole), width)
    big = width + ra + 5.0  # the cones' base radius (45 degrees: as tall as wide)
    n = max(128, teeth * 4 * sections)
    top = trimesh.creation.cone(radius=big, height=big, sections=n)  # r(z) = apex - z, apex at width + ra - chamfer
    top.apply_translation([0.0, 0.0, width + ra - chamfer - big])
    bottom = trimesh.creation.cone(radius=big, height=big, sections=n)
    bottom.apply_transform(trimesh.transformations.rotation_matrix(math.pi, [1, 0, 0]))  # apex down at -big
    bottom.apply_translation([0.0, 0.0, big - (ra - chamfer)])  # apex at -(ra - chamfer): r(0) = ra - chamfer
    return _write(gear.intersection(top).intersection(bottom), path)


#: The tessellation of :func:`fine_gear` (points per flank), chosen for ~50,000 faces (49,968).
FINE_SECTIONS = 75


def fine_gear(path: Path) -> Path:
    """A finely tessellated chamfered spur gear as a CAD export at high resolution: 29 teeth of
    module 2 (62 mm tip diameter), 10 mm wide, a 12 mm bore, 0.8 mm chamfers; 49,968 faces (about
    10 s to build). Insertion frame: on the bore's axis on the bottom face, (0, 0, 0) in the file."""
    return chamfered_gear(path, teeth=29, module=2.0, width=10.0, bore=12.0, chamfer=0.8, sections=FINE_SECTIONS)


def plate_with_hole(
    path: Path,
    size: tuple[float, float] = (40.0, 30.0),
    thickness: float = 5.0,
    hole: float = 10.0,
    hole_at: tuple[float, float] = (0.0, 0.0),
) -> Path:
    """A rectangular plate (a washer plate, a flange) with a round through hole, a gear-family part
    for the peg board (the hole is its bore; 2.5D). The plate is centred on the origin; the hole's
    centre is at ``hole_at`` (mm), so it may be off the bounding box's centre. Insertion frame: on the
    hole's axis on the bottom face, (hole_at[0], hole_at[1], 0) in the file."""
    sx, sy = size
    plate = shapely.box(-sx / 2, -sy / 2, sx / 2, sy / 2).difference(shapely.Point(*hole_at).buffer(hole / 2, 16))
    return _write(_extrude(plate, thickness), path)


def rect_peg(path: Path, size: tuple[float, float] = (16.0, 10.0), height: float = 25.0, chamfer: float = 1.0) -> Path:
    """A rectangular peg (a key, a locating block) standing on its end, its four top edges chamfered
    at 45 degrees by ``chamfer`` mm (sloped faces: not 2.5D): a shape for the slots. Centred on the
    origin, bottom at z = 0. Insertion frame: its centre of mass, (0, 0, ~height / 2) in the file
    (``trimesh.load(path).center_mass``)."""
    sx, sy = size
    body = trimesh.creation.box([sx, sy, height])
    body.apply_translation([0.0, 0.0, height / 2])
    c = chamfer
    corners = [(x, y) for x in (-1, 1) for y in (-1, 1)]
    points = [(x * sx / 2, y * sy / 2, 0.0) for x, y in corners]
    points += [(x * sx / 2, y * sy / 2, height - c) for x, y in corners]
    points += [(x * (sx / 2 - c), y * (sy / 2 - c), height) for x, y in corners]
    cap = trimesh.convex.convex_hull(np.array(points))  # the chamfered box as a hull
    return _write(body.intersection(cap), path)


#: The gear's shape (mm): 32 teeth of this module (tip diameter 17 modules = 39.95 mm), the rim and
#: web this wide, a hub of this diameter standing this far above them, the bore, the chamfers.
TEETH, MODULE, RIM, HUB, HUB_HEIGHT, BORE, CHAMFER = 32, 1.175, 10.0, 20.0, 8.0, 8.0, 0.5


def tooth_ring(flank_points: int = 40, teeth: int = TEETH, module: float = MODULE) -> shapely.Polygon:
    """The teeth's outline as CAD draws it (mm): 20 degree involute flanks of ``flank_points``
    points, the root circle's arcs between them, root fillets of 0.3 modules and tip edges rounded
    0.1 mm, each arc of many points."""
    ra, rf = teeth * module / 2 + module, teeth * module / 2 - 1.25 * module
    flanks = _gear_outline(teeth, module, flank_points)
    root = shapely.Point(0, 0).buffer(rf, 4 * teeth)  # the root circle, 16 points per tooth
    tips = shapely.Point(0, 0).buffer(ra, 4 * teeth)
    ring = shapely.union_all([flanks, root]).intersection(tips)
    fillet = 0.3 * module
    ring = ring.buffer(fillet, 6).buffer(-fillet, 6)  # concave corners rounded: the root fillets
    return ring.buffer(-0.1, 3).buffer(0.1, 3)  # convex ones: the tips' edges


def hub_gear(path: Path, flank_points: int = 40, chamfer: float = CHAMFER, teeth: int = TEETH, module: float = MODULE) -> Path:
    """A spur gear as an industrial CAD export: 32 involute teeth (``teeth`` of ``module``;
    ``flank_points`` points per flank), a 10 mm rim and web, a 20 mm hub standing 8 mm above them
    on one side, an 8 mm bore through; the teeth chamfered at 45 degrees at both faces (0.5 mm),
    the hub's top edge and the bore's two ends chamfered 0.5 mm. Written as STL, each triangle its
    own three vertices (as CAD exports do), with its bottom face at z = 0; 20,000+ faces.
    Insertion frame: (0, 0, 0)."""
    ra = teeth * module / 2 + module
    ring = tooth_ring(flank_points, teeth, module)
    n = teeth * 8 * 4  # the round parts' sides: as fine as the teeth
    gear = trimesh.creation.extrude_polygon(ring, RIM)
    big = RIM + ra + 5.0  # the tooth chamfers' cones (45 degrees: as tall as wide)
    top = trimesh.creation.cone(radius=big, height=big, sections=n)
    top.apply_translation([0.0, 0.0, RIM + ra - chamfer - big])
    bottom = trimesh.creation.cone(radius=big, height=big, sections=n)
    bottom.apply_transform(trimesh.transformations.rotation_matrix(math.pi, [1, 0, 0]))
    bottom.apply_translation([0.0, 0.0, big - (ra - chamfer)])
    if chamfer > 0:
        gear = gear.intersection(top).intersection(bottom)
    # the hub and the bore, solids of revolution of their (radius, height) profiles: the hub from
    # inside the rim up, its top edge chamfered; the bore through, both its ends chamfered
    top_z, c = RIM + HUB_HEIGHT, max(chamfer, 1e-3)
    hub = [(0.0, RIM - 1.0), (HUB / 2, RIM - 1.0), (HUB / 2, top_z - c), (HUB / 2 - c, top_z), (0.0, top_z)]
    gear = gear.union(trimesh.creation.revolve(hub, sections=n))
    r = BORE / 2
    bore = [(0.0, -1.0), (r + c + 1.0, -1.0), (r, c), (r, top_z - c), (r + c + 1.0, top_z + 1.0), (0.0, top_z + 1.0)]
    gear = gear.difference(trimesh.creation.revolve(bore, sections=n // 2))
    gear.unmerge_vertices()  # unwelded: each triangle its own vertices
    gear.export(path)
    return path
