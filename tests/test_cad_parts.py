"""Industrial parts the generator never made (tests/cad_meshes.py): a chamfered hex nut, a spur gear
with a hub, a flat and a bent sheet-metal bracket, a chamfered peg; CoACD's hulls against exact
slices."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from tests import cad_meshes

from asmgrasp.parts.cad import clear_bore, load_mesh_part, mesh_heights
from asmgrasp.parts.part import load_part, write_part
from asmgrasp.parts.solid import Hull, Prism
from asmgrasp.sim.depth import DepthCamera, DepthConfig, PlaneDepthCamera
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp, Pose

CORNER = (0.0, 0.0, 0.0, math.pi / 4)  # the brackets' 90 degree corner at the file's origin, bisector yaw


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))  # never the user's ~/.cache


def test_a_chamfered_nut_keeps_its_bore_where_coacd_would_bridge_it(tmp_path: Path) -> None:
    """Sloped chamfers make the nut not 2.5D, so auto tries CoACD too; its hulls bridge the bore's
    facets by ~1 mm, which would stop the nut pegs short that the real nut takes: slices are chosen."""
    path = cad_meshes.hex_nut(tmp_path / "nut.stl")
    part, report = load_mesh_part(path, "gear", (0, 0, 0), units="mm")
    assert part.params["decomposition"] == "slice" and part.name == "nut"  # a user's part keeps its file's name
    assert any(r.startswith("not chosen: coacd (narrows the bore") for r in report), report
    # layers: the lower chamfer, the straight middle in one piece (vertical faces only), the upper chamfer
    assert [round(b - a, 4) for a, b in part.params["layers"]] == [0.0014, 0.0072, 0.0014]
    assert part.params["bore"] == pytest.approx(0.013, abs=0.0001)  # a 64-gon inscribed in 13 mm
    assert clear_bore(list(part.pieces), np.zeros(2)) == pytest.approx(part.params["bore"], abs=1e-6)
    sim = InsertionSimulator(part)
    assert [t.info["diameter"] for t, _ in sim.targets][-1] == pytest.approx(part.params["bore"] - 0.0003)
    slices = [sim.insert(Grasp(0, 0, 0, a), "true", 1, "default").best for a in (0.0, -math.pi / 2)]
    assert slices == [6, 6]
    # forced, CoACD's hulls really do stop it: the bridge is physics, not just a number
    hulls, report = load_mesh_part(path, "gear", (0, 0, 0), units="mm", decompose="coacd")
    assert all(isinstance(p, Hull) for p in hulls.pieces) and len(hulls.pieces) < 30
    assert any("from the cache" in r for r in report)  # auto already decomposed this mesh with these settings
    assert clear_bore(list(hulls.pieces), np.zeros(2)) < part.params["bore"] - 0.0005
    coacd = [InsertionSimulator(hulls).insert(Grasp(0, 0, 0, a), "true", 1, "default").best for a in (0.0, -math.pi / 2)]
    assert max(coacd) is not None and max(coacd) < 6, coacd


def test_a_spur_gear_with_a_hub_is_sliced_exactly_and_reaches_peg_6(tmp_path: Path) -> None:
    part, report = load_mesh_part(cad_meshes.spur_gear(tmp_path / "gear.stl"), "gear", (0, 0, 0), units="mm")
    assert not any("CoACD" in r for r in report)  # 2.5D: no need to try it
    assert any(r.startswith("chosen: slice (2.5D: exact)") for r in report)
    assert part.params["volume_error"] < 1e-6 and part.params["height_error"]["slice"][0] < 1e-7
    assert part.params["bore"] == pytest.approx(0.008, abs=0.0001)
    assert len(part.params["layers"]) == 2 and part.size[2] == pytest.approx(0.013)  # the ring, then the hub
    depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(Pose.planar(0, 0, 0), np.zeros(2))
    n = depth.shape[0]
    assert depth[n // 2, n // 2] == 0.0 and depth[n // 2, n // 2 + 3] == pytest.approx(0.013, abs=1e-6)  # bore, hub
    r = InsertionSimulator(part).insert(Grasp(0.0, 0.0, 0.0, 0.4), "true", 2, "default")
    assert r.lifted and r.best == 6 and r.to_json()["hole_mm"] == pytest.approx(part.params["bore"] * 1e3)


def test_a_flat_sheet_metal_bracket_goes_into_the_corner(tmp_path: Path) -> None:
    """Rounded corners and two holes; held by its long leg, away from the fixture's walls."""
    part, _ = load_mesh_part(cad_meshes.flat_bracket(tmp_path / "flat.stl"), "bracket", CORNER, units="mm")
    assert part.params["decomposition"] == "slice" and part.params["volume_error"] < 1e-6
    r = InsertionSimulator(part).insert(Grasp(0.015, -0.0125, 0.0, -math.pi / 2), "true", 1, "default")
    assert r.lifted and r.inserted and r.error is not None and r.error < 0.001


def test_a_bent_angle_as_hulls_renders_simulates_and_round_trips(tmp_path: Path) -> None:
    """The bend's curved faces: CoACD's hulls (forced) through everything prisms go through."""
    part, report = load_mesh_part(cad_meshes.bent_angle(tmp_path / "bent.stl"), "bracket", CORNER, units="mm", decompose="coacd")
    assert all(isinstance(p, Hull) for p in part.pieces)
    assert part.params["volume_error"] < 0.05 and part.params["height_error"]["coacd"][0] < 2e-4
    assert np.allclose(part.size, [0.04, 0.03, 0.025], atol=5e-4)
    # the renderer's half-spaces against the mesh's own height map and against MuJoCo's rays (tilted)
    sim = GraspSimulator(part)
    cfg = sim.config.depth
    truth = mesh_heights(
        part.mesh, cfg.pixels, cfg.pixel_size, (float(part.geometric_center[0]), float(part.geometric_center[1]))
    )
    flat = PlaneDepthCamera(part.pieces, cfg).render(Pose.planar(0, 0, 0), np.asarray(part.geometric_center)[:2])
    seen = (flat > 0) | (truth > 0)
    assert np.median(np.abs(flat - truth)[seen]) < 1e-4
    tilt, axis = 0.3, np.array([0.6, 0.8])
    pose = Pose((0.004, -0.003, 0.02), (math.cos(tilt / 2), *(math.sin(tilt / 2) * axis), 0.0))
    centre = pose.apply(np.asarray(part.geometric_center))[:2]
    planes = PlaneDepthCamera(part.pieces, cfg).render(pose, centre)
    q = sim.ids.part_qpos
    sim.data.qpos[q : q + 3], sim.data.qpos[q + 3 : q + 7] = pose.position, pose.quaternion
    mujoco.mj_forward(sim.model, sim.data)
    rays = DepthCamera(sim.model, cfg).render(sim.data, centre)
    seen = (planes > 0) | (rays > 0)
    assert seen.sum() > 100 and (np.abs(planes - rays) > 0.0005).sum() <= 0.03 * seen.sum()
    # a grasp across the flat flange lifts it, and it goes into the corner
    r = InsertionSimulator(part).insert(Grasp(0.0, 0.0, 0.0, 0.0), "true", 1, "default")
    assert r.lifted and r.inserted
    # the part file keeps the hulls
    (tmp_path / "parts").mkdir()
    back = load_part(write_part(part, tmp_path / "parts"))
    assert [type(p) for p in back.pieces] == [Hull] * len(part.pieces)
    assert back.volume == pytest.approx(part.volume, rel=1e-6)
    # auto compares both and says so: the slices are a little closer to the mesh (0.03 against 0.06 mm
    # mean height error, both far below a pixel), the hulls are 7 pieces against 44: the hulls win
    auto, report = load_mesh_part(tmp_path / "bent.stl", "bracket", CORNER, units="mm")
    assert sum(r.startswith(("chosen:", "not chosen:")) for r in report) == 2
    slice_error, hull_error = auto.params["height_error"]["slice"][0], auto.params["height_error"]["coacd"][0]
    assert slice_error < hull_error < slice_error + 5e-5
    assert auto.params["decomposition"] == "coacd" and not any(isinstance(p, Prism) for p in auto.pieces)


def test_a_chamfered_peg_is_one_hull_and_goes_into_slot_4(tmp_path: Path) -> None:
    """A convex part with a sloped chamfer: CoACD's one hull is exact where slices make terraces."""
    part, _ = load_mesh_part(cad_meshes.chamfered_peg(tmp_path / "peg.stl"), "shape", (0, 0, 15), units="mm")
    assert part.params["decomposition"] == "coacd" and len(part.pieces) == 1
    assert part.params["height_error"]["coacd"][0] < 1e-6 < part.params["height_error"]["slice"][0]
    assert len(part.params["footprint"]) == 64  # the slots follow its outline: the 64-gon, cleaned of the union's slivers
    r = InsertionSimulator(part).insert(Grasp(0.0, 0.0, 0.005, 0.0), "true", 1, "default")
    assert r.lifted and r.best == 4


def test_the_decomposition_options_are_checked(tmp_path: Path) -> None:
    from asmgrasp.errors import InputError

    path = cad_meshes.flat_bracket(tmp_path / "flat.stl")
    with pytest.raises(InputError, match="--decompose must be one of auto, slice, coacd"):
        load_mesh_part(path, "bracket", CORNER, units="mm", decompose="vhacd")
    with pytest.raises(InputError, match="--concavity"):
        load_mesh_part(path, "bracket", CORNER, units="mm", decompose="coacd", concavity=0.0)
