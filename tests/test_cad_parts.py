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

from asmgrasp.cad import clear_bore, load_mesh_part, mesh_heights
from asmgrasp.parts.files import load_part, write_part
from asmgrasp.parts.solid import Hull, Prism
from asmgrasp.sim.depth import DepthCamera, DepthConfig, PlaneDepthCamera
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp, Pose

CORNER = (0.0, 0.0, 0.0, math.pi / 4)  # the brackets' 90 degree corner at the file's origin, bisector yaw


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))  # never the user's ~/.cache


def test_a_chamfered_nut_is_few_faithful_pieces_that_keep_its_bore(tmp_path: Path) -> None:
    """Sloped chamfers: lofted hulls in the chamfer layers, each sector's column from the bottom
    chamfer to the top one merged into one hull (it is convex); the 64-gon bore simplified outwards
    (never narrower); slices close enough that auto never starts CoACD."""
    path = cad_meshes.hex_nut(tmp_path / "nut.stl")
    part, report = load_mesh_part(path, "gear", (0, 0, 0), units="mm")
    assert part.params["decomposition"] == "slice" and part.name == "nut"  # a user's part keeps its file's name
    assert not any("CoACD" in r for r in report), report
    assert len(part.pieces) <= 40 and part.params["height_error"]["slice"][0] <= 1e-4
    assert all(isinstance(p, Hull) for p in part.pieces)  # one hull per column: chamfer, straight middle, chamfer
    layered, _ = load_mesh_part(path, "gear", (0, 0, 0), units="mm", merge_layers=False)
    assert {type(p) for p in layered.pieces} == {Prism, Hull} and len(layered.pieces) >= 2.9 * len(part.pieces)
    assert sum(p.volume for p in part.pieces) == pytest.approx(sum(p.volume for p in layered.pieces), rel=2e-3)
    # layers: the lower chamfer, the straight middle in one piece (vertical faces only), the upper chamfer
    assert [round(b - a, 4) for a, b in part.params["layers"]] == [0.0014, 0.0072, 0.0014]
    assert part.params["bore"] == pytest.approx(0.013, abs=0.0001)  # a 64-gon inscribed in 13 mm
    clear = clear_bore(list(part.pieces), np.zeros(2))
    assert part.params["bore"] - 1e-6 <= clear <= part.params["bore"] + 1e-4
    sim = InsertionSimulator(part)
    assert [t.info["diameter"] for t, _ in sim.targets][-1] == pytest.approx(part.params["bore"] - 0.0003)
    slices = [sim.insert(Grasp(0, 0, 0, a), "true", 1, "default").best for a in (0.0, -math.pi / 2)]
    assert slices == [6, 6]
    # forced, CoACD's hulls bridge the bore's facets and really do stop it: the bridge is physics
    hulls, report = load_mesh_part(path, "gear", (0, 0, 0), units="mm", decompose="coacd")
    assert all(isinstance(p, Hull) for p in hulls.pieces) and len(hulls.pieces) < 30
    assert any(r.startswith("chosen: coacd (narrows the bore") for r in report)
    assert clear_bore(list(hulls.pieces), np.zeros(2)) < part.params["bore"] - 0.0005
    coacd = [InsertionSimulator(hulls).insert(Grasp(0, 0, 0, a), "true", 1, "default").best for a in (0.0, -math.pi / 2)]
    assert max(coacd) is not None and max(coacd) < 6, coacd


def test_a_spur_gear_with_a_hub_is_few_pieces_and_reaches_peg_6(tmp_path: Path) -> None:
    part, report = load_mesh_part(cad_meshes.spur_gear(tmp_path / "gear.stl"), "gear", (0, 0, 0), units="mm")
    assert not any("CoACD" in r for r in report)  # 2.5D: no need to try it
    assert any(r.startswith("chosen: slice (2.5D") for r in report)
    assert len(part.pieces) <= 150 and all(isinstance(p, Prism) for p in part.pieces)  # 313 without the simplification
    assert part.params["volume_error"] < 0.005 and part.params["height_error"]["slice"][0] < 5e-5
    assert part.params["bore"] == pytest.approx(0.008, abs=0.0001)
    assert clear_bore(list(part.pieces), np.zeros(2)) >= part.params["bore"] - 1e-6
    assert len(part.params["layers"]) == 2 and part.size[2] == pytest.approx(0.013)  # the ring, then the hub
    depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(Pose.planar(0, 0, 0), np.zeros(2))
    n = depth.shape[0]
    assert depth[n // 2, n // 2] == 0.0 and depth[n // 2, n // 2 + 3] == pytest.approx(0.013, abs=1e-6)  # bore, hub
    r = InsertionSimulator(part).insert(Grasp(0.0, 0.0, 0.0, 0.4), "true", 2, "default")
    assert r.lifted and r.best == 6 and r.to_json()["hole_mm"] == pytest.approx(part.params["bore"] * 1e3)


def test_a_flat_sheet_metal_bracket_goes_into_the_corner(tmp_path: Path) -> None:
    """Rounded corners and two holes; held by its long leg, away from the fixture's walls."""
    part, _ = load_mesh_part(cad_meshes.flat_bracket(tmp_path / "flat.stl"), "bracket", CORNER, units="mm")
    assert part.params["decomposition"] == "slice" and part.params["volume_error"] < 0.005 and len(part.pieces) < 100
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
    off = np.abs(flat - truth)[seen]
    assert seen.sum() > 100 and off.mean() < 5e-5 and (off > 5e-4).mean() < 0.02  # hulls are within CoACD's 0.06 mm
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
    # auto: the bend's lofted layers are within 0.05 mm of the mesh from above, so CoACD is not tried
    auto, report = load_mesh_part(tmp_path / "bent.stl", "bracket", CORNER, units="mm")
    assert auto.params["decomposition"] == "slice" and not any("CoACD" in r for r in report)
    assert auto.params["height_error"]["slice"][0] < 5e-5 and any(isinstance(p, Hull) for p in auto.pieces)


def test_a_chamfered_peg_is_one_hull_and_goes_into_slot_4(tmp_path: Path) -> None:
    """A convex part with a sloped chamfer: CoACD's one hull is exact where slices make terraces."""
    part, _ = load_mesh_part(cad_meshes.chamfered_peg(tmp_path / "peg.stl"), "shape", (0, 0, 15), units="mm")
    assert part.params["decomposition"] == "coacd" and len(part.pieces) == 1
    assert part.params["height_error"]["coacd"][0] < 1e-6 < part.params["height_error"]["slice"][0]
    assert len(part.params["footprint"]) == 64  # the slots follow its outline: the 64-gon, cleaned of the union's slivers
    r = InsertionSimulator(part).insert(Grasp(0.0, 0.0, 0.005, 0.0), "true", 1, "default")
    assert r.lifted and r.best == 4


def test_a_damaged_cache_entry_is_decomposed_again(tmp_path: Path) -> None:
    path = cad_meshes.chamfered_peg(tmp_path / "peg.stl")
    first, _ = load_mesh_part(path, "shape", (0, 0, 15), units="mm", decompose="coacd")
    (entry,) = (tmp_path / "cache" / "coacd").glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:40])  # a truncated zip
    for made in (tmp_path / "cache" / "parts").glob("*.npz"):
        made.unlink()  # the whole part is cached too: without it, the hulls are read again
    again, report = load_mesh_part(path, "shape", (0, 0, 15), units="mm", decompose="coacd")
    assert any("the cached entry was damaged: decomposed again" in r for r in report), report
    assert [p.points.tolist() for p in again.pieces] == [p.points.tolist() for p in first.pieces]  # CoACD's seed is fixed
    for made in (tmp_path / "cache" / "parts").glob("*.npz"):
        made.unlink()
    _, report = load_mesh_part(path, "shape", (0, 0, 15), units="mm", decompose="coacd")
    assert any("CoACD" in r and "from the cache" in r for r in report)  # and rewritten


def test_slices_follow_a_curved_side_whatever_its_size(tmp_path: Path) -> None:
    """A cylinder lying on its side is sloped from bottom to top: always cut into <= 2 mm layers,
    also for diameters whose height does not round to a whole micrometre."""
    import trimesh

    for diameter in (12.0, 12.2469134, 12.2473134):
        rod = trimesh.creation.cylinder(radius=diameter / 2, height=40.0, sections=48)
        rod.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
        rod.apply_translation([0.0, 0.0, diameter / 2])
        rod.export(tmp_path / "rod.stl")
        part, _ = load_mesh_part(tmp_path / "rod.stl", "shape", (0, 0, diameter / 2), units="mm", decompose="slice")
        layers = part.params["layers"]
        assert len(layers) == math.ceil(part.size[2] / 0.002 - 1e-9) and max(b - a for a, b in layers) <= 0.002 + 1e-9


def test_a_bore_too_narrow_for_the_peg_ladder_and_a_mesh_too_thin_are_refused(tmp_path: Path) -> None:
    import trimesh

    from asmgrasp.errors import InputError

    ring = trimesh.creation.annulus(r_min=1.5, r_max=20, height=8, sections=48)
    ring.apply_translation([0, 0, 4])
    ring.export(tmp_path / "ring.stl")
    with pytest.raises(InputError, match=r"bore measures 2\.9\d mm; the peg ladder needs 3\.8-100 mm"):
        load_mesh_part(tmp_path / "ring.stl", "gear", (0, 0, 0), units="mm")
    with pytest.raises(InputError, match=r"--bore must be 3\.8-100 mm"):
        load_mesh_part(tmp_path / "ring.stl", "gear", (0, 0, 0), units="mm", bore=0.003)
    foil = trimesh.creation.box([20, 20, 0.004])
    foil.apply_translation([0, 0, 0.002])
    foil.export(tmp_path / "foil.stl")
    with pytest.raises(InputError, match="um thick: no layer to slice"):
        load_mesh_part(tmp_path / "foil.stl", "shape", (0, 0, 0), units="mm")


def test_the_decomposition_options_are_checked(tmp_path: Path) -> None:
    from asmgrasp.errors import InputError

    path = cad_meshes.flat_bracket(tmp_path / "flat.stl")
    with pytest.raises(InputError, match="--decompose must be one of auto, slice, coacd"):
        load_mesh_part(path, "bracket", CORNER, units="mm", decompose="vhacd")
    with pytest.raises(InputError, match="--concavity"):
        load_mesh_part(path, "bracket", CORNER, units="mm", decompose="coacd", concavity=0.0)


def _loft(bottom: np.ndarray, top: np.ndarray, z0: float, z1: float) -> Hull:
    return Hull(
        np.concatenate([np.column_stack([bottom, np.full(len(bottom), z0)]), np.column_stack([top, np.full(len(top), z1)])])
    )


def test_a_larger_nut_merges_too(tmp_path: Path) -> None:
    """24 mm across flats: its 30 degree chamfers move the corners 0.06 mm over 2% of their 1.8 mm
    layers, so the lofts take their end sections within a quarter of the tolerance when merging."""
    path = cad_meshes.hex_nut(tmp_path / "nut24.stl", across_flats=24.0, thickness=13.0, bore=16.0)
    part, _ = load_mesh_part(path, "gear", (0, 0, 0), units="mm")
    assert len(part.params["layers"]) == 3 and len(part.pieces) <= 40
    assert part.params["height_error"]["slice"][0] < 5e-5 and part.params["clear_bore"] >= part.params["bore"] - 1e-6


def test_a_column_merges_where_its_hull_is_its_union_and_not_across_a_waist_or_a_gap() -> None:
    """merge_column: a chamfered column (convex) becomes one hull of the same volume; a waist
    deeper than the tolerance, or a layer missing between two pieces, keeps them apart."""
    from asmgrasp.parts.slicing import hull_excess, merge_column

    square = np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.01], [0.0, 0.01]])
    inset = square * 0.9 + 0.0005  # 0.5 mm in on every side
    chamfered = [_loft(inset, square, 0.0, 0.0005), Prism(square, 0.0005, 0.0095), _loft(square, inset, 0.0095, 0.01)]
    (one,) = merge_column(chamfered, 5e-5)
    assert isinstance(one, Hull) and one.volume == pytest.approx(sum(p.volume for p in chamfered), rel=1e-9)
    assert hull_excess(one, chamfered) < 1e-9
    waist = [_loft(square, inset, 0.0, 0.002), _loft(inset, square, 0.002, 0.004)]  # an hourglass, 0.5 mm in
    assert len(merge_column(waist, 5e-5)) == 2
    shallow = square * 0.996 + 0.00002  # a waist of 20 um: within the tolerance
    assert len(merge_column([_loft(square, shallow, 0.0, 0.002), _loft(shallow, square, 0.002, 0.004)], 5e-5)) == 1
    apart = [Prism(square, 0.0, 0.002), Prism(square, 0.003, 0.005)]  # nothing in the cell over 2-3 mm
    assert len(merge_column(apart, 5e-5)) == 2
    stacked = merge_column([Prism(square, 0.0, 0.002), Prism(square, 0.002, 0.005)], 5e-5)
    assert len(stacked) == 1 and isinstance(stacked[0], Prism) and (stacked[0].z0, stacked[0].z1) == (0.0, 0.005)


def test_a_chamfered_gear_is_one_hull_per_tooth_column_with_its_bore_kept(tmp_path: Path) -> None:
    """The 24-tooth gear chamfered at both faces: three layers (chamfer, straight, chamfer) whose
    shadows agree, so each cell is one hull up the whole width: a third of the pieces of slicing
    every layer apart, the same bore left clear, a top-down height error as small."""
    path = cad_meshes.chamfered_gear(tmp_path / "chamfered.stl")
    part, _ = load_mesh_part(path, "gear", (0, 0, 0), units="mm")
    layered, _ = load_mesh_part(path, "gear", (0, 0, 0), units="mm", merge_layers=False)
    assert part.params["decomposition"] == layered.params["decomposition"] == "slice"
    assert len(part.params["layers"]) == 3 and len(part.pieces) <= 90 and 3 * len(part.pieces) <= len(layered.pieces)
    assert part.params["clear_bore"] == pytest.approx(layered.params["clear_bore"], abs=1e-7)
    assert part.params["clear_bore"] >= part.params["bore"] - 1e-6
    error, before = part.params["height_error"]["slice"][0], layered.params["height_error"]["slice"][0]
    assert before < 1.5e-5 and error < 2.5e-5  # both within half of what auto allows before it tries CoACD
    assert part.params["volume_error"] <= layered.params["volume_error"] + 1e-3
    # each up the whole width, but where a straightened cove (sections.straighten_coves) moved a
    # cell's corner off the chamfer layers' outline so far that the hull would stray: 2 of 72 cells
    whole = [p for p in part.pieces if p.z0 == 0.0 and p.z1 == pytest.approx(0.008)]
    assert len(part.pieces) - len(whole) <= 4, len(part.pieces) - len(whole)
