"""Issue 40: a CAD gear with a hub, a bore and 32 chamfered teeth, as CAD exports it (over 20,000
unwelded triangles), imports as light as the tests' gears: at most 150 pieces, its volume within the
import's tolerance, its bore open and its hub kept, and it lifts in a grasp trial."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh
from scipy.spatial import ConvexHull
from tests.cad_meshes import BORE, HUB, HUB_HEIGHT, MODULE, RIM, TEETH, hub_gear, tooth_ring

from asmgrasp.cad import load_mesh_part
from asmgrasp.parts.solid import Hull, Prism
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp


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
    """At most 150 pieces (171 before issue 40: a 32-sided bore and a sliver per root arc; 139
    with each tooth three cells, its root fillets two sides each; 108 with a side each), the
    volume within the import's 0.5%, the bore measured at its narrowest (not at its chamfer) and
    left open, the hub standing, and a centred grasp across the rim lifts it."""
    part, report = load_mesh_part(gear_file, "gear", "auto", units="mm", cache_dir=tmp_path / "cache")
    assert part.params["decomposition"] == "slice", report
    assert len(part.pieces) <= 120, len(part.pieces)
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


def test_a_finer_cad_gear_of_40_teeth_is_within_150_pieces_that_tile_it(tmp_path: Path) -> None:
    """The same gear with 40 teeth of module 1 (42 mm across the tips): 164 pieces while each root
    fillet kept two sides (three cells a tooth) and the bore cost a ring of pieces in the rim and
    another in the hub. Within 150 now: the bore's pieces run up through both (a sleeve,
    asmgrasp.parts.sleeves), a piece or so per side of the bore. The pieces tile the gear: no point of the
    rim or the hub in two pieces, none farther than 0.1 mm inside its outline in none."""
    mesh = hub_gear(tmp_path / "hub_gear_40.stl", teeth=40, module=1.0)
    part, report = load_mesh_part(mesh, "gear", "auto", units="mm", cache_dir=tmp_path / "cache")
    assert part.params["decomposition"] == "slice", report
    assert len(part.pieces) <= 150, len(part.pieces)
    assert part.params["volume_error"] < 0.005
    assert part.params["bore"] == pytest.approx(BORE * 1e-3, abs=1e-4)
    assert not any(r.startswith("warning") for r in report), report
    tall = [p for p in part.pieces if p.z0 == 0.0 and p.z1 == pytest.approx((RIM + HUB_HEIGHT) * 1e-3)]
    assert 20 <= len(tall) <= 24, len(tall)  # the 8 mm bore within 0.05 mm: 20 sides, the sleeve's cells
    bore = shapely.Point(0, 0).buffer(BORE / 2, 256)
    rim = tooth_ring(40, 40, 1.0).difference(bore)
    hub = shapely.Point(0, 0).buffer(HUB / 2, 256).difference(bore)
    planes = [ConvexHull(p.vertices()).equations for p in part.pieces]
    rng = np.random.default_rng(40)
    for shape, z in ((rim, 5.0), (hub, 14.0)):
        xy = rng.uniform(-21.0, 21.0, (20_000, 2))  # mm, about the bore's axis
        inside = shapely.contains_xy(shape, xy[:, 0], xy[:, 1])
        deep = inside & (shapely.distance(shape.boundary, shapely.points(xy)) > 0.1)
        at = np.column_stack([xy * 1e-3 + part.geometric_center[:2], np.full(len(xy), z * 1e-3)])
        count = sum(np.all(at @ e[:, :3].T + e[:, 3] <= 1e-9, axis=1).astype(int) for e in planes)
        assert not np.any(count > 1) and np.all(count[deep] == 1), (z, int((count > 1).sum()), int((count[deep] == 0).sum()))


def _inside(piece: Hull | Prism, point: np.ndarray) -> bool:
    """Whether ``point`` (m, the part's frame) lies inside the convex ``piece``."""
    if not piece.z0 - 1e-9 <= point[2] <= piece.z1 + 1e-9:
        return False
    planes = ConvexHull(piece.vertices()).equations  # outward normals and offsets
    return bool(np.all(planes[:, :3] @ point + planes[:, 3] <= 1e-9))
