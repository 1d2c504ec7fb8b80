"""Issue 40: a CAD gear with a hub, a bore and 32 chamfered teeth, as CAD exports it (over 20,000
unwelded triangles), imports as light as the tests' gears: at most 150 pieces, its volume within the
import's tolerance, its bore open and its hub kept, and it lifts in a grasp trial."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from scipy.spatial import ConvexHull
from tests import cad_meshes

from asmgrasp.cad import load_mesh_part
from asmgrasp.parts.solid import Hull, Prism
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp

#: The gear's shape (mm): 32 teeth of this module (tip diameter 17 modules = 39.95 mm), the rim and
#: web this wide, a hub of this diameter standing this far above them, the bore, the chamfers.
TEETH, MODULE, RIM, HUB, HUB_HEIGHT, BORE, CHAMFER = 32, 1.175, 10.0, 20.0, 8.0, 8.0, 0.5


def tooth_ring(flank_points: int = 40) -> shapely.Polygon:
    """The teeth's outline as CAD draws it (mm): 20 degree involute flanks of ``flank_points``
    points, the root circle's arcs between them, root fillets of 0.3 modules and tip edges rounded
    0.1 mm, each arc of many points."""
    ra, rf = TEETH * MODULE / 2 + MODULE, TEETH * MODULE / 2 - 1.25 * MODULE
    flanks = cad_meshes._gear_outline(TEETH, MODULE, flank_points)
    root = shapely.Point(0, 0).buffer(rf, 4 * TEETH)  # the root circle, 16 points per tooth
    tips = shapely.Point(0, 0).buffer(ra, 4 * TEETH)
    ring = shapely.union_all([flanks, root]).intersection(tips)
    fillet = 0.3 * MODULE
    ring = ring.buffer(fillet, 6).buffer(-fillet, 6)  # concave corners rounded: the root fillets
    return ring.buffer(-0.1, 3).buffer(0.1, 3)  # convex ones: the tips' edges


def hub_gear(path: Path, flank_points: int = 40, chamfer: float = CHAMFER) -> Path:
    """A spur gear as an industrial CAD export: 32 involute teeth (``flank_points`` points per
    flank), a 10 mm rim and web, a 20 mm hub standing 8 mm above them on one side, an 8 mm bore
    through; the teeth chamfered at 45 degrees at both faces (0.5 mm), the hub's top edge and the
    bore's two ends chamfered 0.5 mm. Written as STL, each triangle its own three vertices (as CAD
    exports do), with its bottom face at z = 0; 20,000+ faces. Insertion frame: (0, 0, 0)."""
    ra = TEETH * MODULE / 2 + MODULE
    ring = tooth_ring(flank_points)
    n = TEETH * 8 * 4  # the round parts' sides: as fine as the teeth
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


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))  # never the user's ~/.cache


@pytest.fixture(scope="module")
def gear_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return hub_gear(tmp_path_factory.mktemp("hub_gear") / "hub_gear.stl")


def test_the_builder_makes_a_cad_gear_with_a_hub(gear_file: Path) -> None:
    """What the issue asks for: 20,000+ unwelded faces, 40 mm across the tips, 18 mm tall, one
    closed body with one hole through (genus 1: the bore)."""
    mesh = trimesh.load(gear_file, process=False)
    assert len(mesh.faces) >= 20_000 and len(mesh.vertices) == 3 * len(mesh.faces)
    assert np.allclose(mesh.extents, [2 * (TEETH * MODULE / 2 + MODULE)] * 2 + [RIM + HUB_HEIGHT], atol=0.1)
    welded = trimesh.load(gear_file)
    assert welded.is_watertight and welded.euler_number == 0


def test_a_cad_gear_with_a_hub_is_few_faithful_pieces_that_keep_its_bore_and_hub(tmp_path: Path, gear_file: Path) -> None:
    """At most 150 pieces (171 before issue 40: a 32-sided bore and a sliver per root arc), the
    volume within the import's 0.5%, the bore measured at its narrowest (not at its chamfer) and
    left open, the hub standing, and a centred grasp across the rim lifts it."""
    part, report = load_mesh_part(gear_file, "gear", "auto", units="mm", cache_dir=tmp_path / "cache")
    assert part.params["decomposition"] == "slice", report
    assert len(part.pieces) <= 150, len(part.pieces)
    assert part.params["volume_error"] < 0.005
    assert {type(p) for p in part.pieces} <= {Hull, Prism}
    assert part.params["bore"] == pytest.approx(BORE * 1e-3, abs=1e-4)  # the bore, not its 9 mm chamfer
    assert part.params["clear_bore"] >= part.params["bore"] - 1e-4
    assert not any(r.startswith("warning") for r in report), report
    frame = np.asarray(part.insertion_frame.position)
    for z in np.linspace(0.0005, (RIM + HUB_HEIGHT - 0.5) * 1e-3, 9):  # the axis is in no piece, all the way up
        assert not any(_inside(p, np.array([frame[0], frame[1], z])) for p in part.pieces), z
    for r, z in ((7e-3, 15e-3), (15e-3, 5e-3), (19e-3, 5e-3)):  # the hub, the web, a tooth (x axis: through a tooth)
        point = frame + np.array([r, 0.0, 0.0]) + np.array([0.0, 0.0, z])
        assert any(_inside(p, point) for p in part.pieces), (r, z)
    assert part.size[2] == pytest.approx((RIM + HUB_HEIGHT) * 1e-3, abs=1e-5)
    result = GraspSimulator(part).run(Grasp(0.0, 0.0, 0.0, 0.0), 1, "default")
    assert result.valid and result.lifted, result.reason


def _inside(piece: Hull | Prism, point: np.ndarray) -> bool:
    """Whether ``point`` (m, the part's frame) lies inside the convex ``piece``."""
    if not piece.z0 - 1e-9 <= point[2] <= piece.z1 + 1e-9:
        return False
    planes = ConvexHull(piece.vertices()).equations  # outward normals and offsets
    return bool(np.all(planes[:, :3] @ point + planes[:, 3] <= 1e-9))
