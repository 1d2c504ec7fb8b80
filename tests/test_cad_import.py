"""Users' meshes as they come: broken exports closed or refused with numbers, frames found, parts
imported once and used like generated ones."""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from tests import cad_meshes, damaged_meshes

from asmgrasp.cad import load_mesh_part
from asmgrasp.cli import main
from asmgrasp.errors import InputError
from asmgrasp.models.io import Models, load_models
from asmgrasp.parts import generate_part
from asmgrasp.parts.files import load_part
from asmgrasp.parts.part import stl_bytes
from asmgrasp.parts.registry import FAMILIES
from asmgrasp.planner.cascade import Planner
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp

CORNER = (0.0, 0.0, 0.0, math.pi / 4)


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))


def _mesh(path: Path) -> trimesh.Trimesh:
    mesh = trimesh.load(path)
    mesh.merge_vertices()
    return mesh


DAMAGE = {
    "open_seam": lambda m: damaged_meshes.open_seam(m, gap=0.003),  # 3 um apart (the files are in mm)
    "t_junctions": lambda m: damaged_meshes.t_junctions(m, 20),
    "seam_and_t_junctions": lambda m: damaged_meshes.t_junctions(damaged_meshes.open_seam(m, gap=0.002), 10),
    "duplicated_shell": damaged_meshes.duplicated_shell,
    "missing_triangles": lambda m: damaged_meshes.holes(m, 10),
}


@pytest.mark.parametrize("damage", sorted(DAMAGE))
@pytest.mark.parametrize("builder", ["hex_nut", "spur_gear"])
def test_broken_exports_are_closed_and_insert_like_the_clean_mesh(tmp_path: Path, damage: str, builder: str) -> None:
    clean_path = getattr(cad_meshes, builder)(tmp_path / "clean.stl")
    clean, _ = load_mesh_part(clean_path, "gear", "auto", units="mm")
    broken = DAMAGE[damage](_mesh(clean_path))
    broken.export(tmp_path / "broken.stl")
    assert not trimesh.load(tmp_path / "broken.stl", process=False).is_watertight or damage == "duplicated_shell"
    part, report = load_mesh_part(tmp_path / "broken.stl", "gear", "auto", units="mm")
    assert part.params["repair"]["open_edges_after"] == 0
    assert part.volume == pytest.approx(clean.volume, rel=2e-3)
    assert np.allclose(part.insertion_frame.position, clean.insertion_frame.position, atol=1e-5)
    assert part.params["bore"] == pytest.approx(clean.params["bore"], abs=2e-5)
    if damage != "duplicated_shell":
        assert part.params["repair"]["open_edges_before"] > 0 and any("closing it changed the volume" in r for r in report)
    r = InsertionSimulator(part).insert(Grasp(0.0, 0.0, 0.0, 0.0), "true", 1, "default")
    assert r.lifted and r.best == 6
    pose, depth = GraspSimulator(part).table_view(2)  # and it plans, as a part like any other
    assert Planner(_models(), part).plan(depth, pose, "full", np.random.default_rng(2)).best.quality > 0.5


@functools.cache
def _models() -> Models:
    return load_models()


@pytest.mark.parametrize("binary", [True, False])
def test_nan_vertices_are_refused(tmp_path: Path, binary: bool) -> None:
    path = damaged_meshes.nan_vertices(_mesh(cad_meshes.spur_gear(tmp_path / "g.stl")), tmp_path / "nan.stl", binary=binary)
    with pytest.raises(InputError, match=r"has 3 of \d+ vertices that are not finite numbers \(NaN or infinite\)"):
        load_mesh_part(path, "gear", "auto", units="mm")


def test_what_cannot_be_closed_honestly_is_refused_with_numbers(tmp_path: Path) -> None:
    gear = _mesh(cad_meshes.spur_gear(tmp_path / "g.stl"))
    damaged_meshes.open_seam(gear, gap=0.1).export(tmp_path / "wide.stl")  # 0.1 mm apart: no weld, no T-junction
    # refused either way, with its numbers: left open after repair, or closable only by making up surface
    closed = r"not a closed solid even after repair \(174 open edges before, \d+ after\)"
    with pytest.raises(InputError, match=rf"{closed}|closing its 174 open edges needs \d+\.\d\d% of its surface made up"):
        load_mesh_part(tmp_path / "wide.stl", "gear", "auto", units="mm")
    nut = _mesh(cad_meshes.hex_nut(tmp_path / "n.stl"))
    damaged_meshes.open_seam(nut, gap=0.1).export(tmp_path / "nut.stl")  # closable, but only by making up surface
    with pytest.raises(InputError, match=r"needs \d+\.\d\d% of its surface made up; expected at most 0\.5%"):
        load_mesh_part(tmp_path / "nut.stl", "gear", "auto", units="mm")


AUTO = {  # builder, its keyword arguments, family, the frame it was built with (file mm), a shift of the file (mm)
    "nut": ("hex_nut", {}, "gear", (0.0, 0.0, 0.0)),
    "gear": ("spur_gear", {}, "gear", (0.0, 0.0, 0.0)),
    "plate": ("plate_with_hole", {"hole_at": (8.0, 4.0)}, "gear", (8.0, 4.0, 0.0)),
    "flat": ("flat_bracket", {}, "bracket", CORNER),
    "bent": ("bent_angle", {}, "bracket", CORNER),
    "peg": ("chamfered_peg", {}, "shape", None),
    "key": ("rect_peg", {}, "shape", None),
}


@pytest.mark.parametrize("name", sorted(AUTO))
def test_auto_finds_the_frame_each_test_part_was_built_with(tmp_path: Path, name: str) -> None:
    builder, kwargs, family, built = AUTO[name]
    mesh = _mesh(getattr(cad_meshes, builder)(tmp_path / "a.stl", **kwargs))
    shift = np.array([-31.0, 12.5, 0.0])  # the file's origin is nowhere near the part: found all the same
    mesh.apply_translation(shift)
    mesh.export(tmp_path / "moved.stl")
    if built is None:  # a shape's frame is its centre of mass
        com = mesh.center_mass
        built = (float(com[0]), float(com[1]), float(com[2]))
    else:
        built = (built[0] + shift[0], built[1] + shift[1], *built[2:])
    auto, report = load_mesh_part(tmp_path / "moved.stl", family, "auto", units="mm")
    given, _ = load_mesh_part(tmp_path / "moved.stl", family, built, units="mm")
    assert np.linalg.norm(np.subtract(auto.insertion_frame.position, given.insertion_frame.position)) < 2e-4
    assert abs(math.remainder(auto.insertion_frame.yaw - given.insertion_frame.yaw, 2 * math.pi)) < math.radians(1.0)
    assert auto.params["insertion_frame_source"] == "auto" and any(r.startswith("insertion frame (auto:") for r in report)


@pytest.mark.parametrize("family", ["gear", "shape"])
def test_auto_finds_the_frame_of_generated_parts(tmp_path: Path, family: str) -> None:
    """A gear's hole axis and a shape's centre of mass, from the mesh alone (a bracket's plate may
    have several 90 degree corners, so which one the generator used is not in its mesh)."""
    for index in range(3):
        part = generate_part(FAMILIES[family], 5, index)
        (tmp_path / "p.stl").write_bytes(stl_bytes(part.mesh, part.name))
        auto, _ = load_mesh_part(tmp_path / "p.stl", family, "auto")
        assert np.linalg.norm(np.subtract(auto.insertion_frame.position, part.insertion_frame.position)) < 2e-4


def test_a_part_is_cached_per_file_and_settings(tmp_path: Path) -> None:
    path = cad_meshes.hex_nut(tmp_path / "nut.stl")
    first, _ = load_mesh_part(path, "gear", "auto", units="mm")
    again, report = load_mesh_part(path, "gear", "auto", units="mm")
    assert report[-1].startswith("from the cache")
    assert len(again.pieces) == len(first.pieces)  # as the part file keeps them: to 1 nm
    assert all(a.volume == pytest.approx(b.volume, rel=1e-5) for a, b in zip(again.pieces, first.pieces, strict=True))
    assert np.allclose(again.insertion_frame.position, first.insertion_frame.position, atol=1e-9)
    assert again.params["decomposition"] == first.params["decomposition"]
    assert again.params["bore"] == pytest.approx(first.params["bore"], abs=1e-9)
    _, other = load_mesh_part(path, "gear", "auto", units="mm", tolerance=2e-5)  # other settings: built anew
    assert not other[-1].startswith("from the cache")
    layered, other = load_mesh_part(path, "gear", "auto", units="mm", merge_layers=False)  # the layers apart: its own entry
    assert not other[-1].startswith("from the cache") and len(layered.pieces) > len(first.pieces)


def test_coacd_is_stopped_at_its_budget(tmp_path: Path) -> None:
    bent = cad_meshes.bent_angle(tmp_path / "bent.stl")
    with pytest.raises(InputError, match=r"CoACD did not finish within its budget of 0\.1 s on \d+ faces"):
        load_mesh_part(bent, "bracket", CORNER, units="mm", decompose="coacd", coacd_budget=0.1)
    # auto tries CoACD on the peg (its slices are 0.19 mm off from above) and keeps the slices past the budget
    peg = cad_meshes.chamfered_peg(tmp_path / "peg.stl")
    part, report = load_mesh_part(peg, "shape", "auto", units="mm", coacd_budget=0.1)
    assert part.params["decomposition"] == "slice"
    assert any(r.startswith("not chosen: coacd (CoACD did not finish within its budget") for r in report)


def test_parts_import_writes_a_part_that_every_verb_takes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mesh = _mesh(cad_meshes.spur_gear(tmp_path / "g.stl", bore=10.0))
    mesh.apply_translation([-30.0, 0.0, 5.0])  # off the origin and above the table in the file
    mesh.export(tmp_path / "gear22.stl")
    # an explicit frame with a negative coordinate, no "=" needed
    assert main(["parts", "import", str(tmp_path / "gear22.stl"), "--family", "gear", "--units", "mm",
                 "--insertion-frame", "-30,0,5", "--out", str(tmp_path / "parts")]) == 0  # fmt: skip
    out = capsys.readouterr()
    assert "gear22: a gear of" in out.out and "insertion frame (given): -30, 0, 5 mm in the file" in out.err
    for suffix in (".json", ".stl", ".xml"):
        assert (tmp_path / "parts" / f"gear22{suffix}").is_file()
    part = load_part(tmp_path / "parts" / "gear22.json")
    assert part.params["repair"]["open_edges_after"] == 0 and part.params["bore"] == pytest.approx(0.01, abs=1e-4)
    assert main(["plan", "--part", str(tmp_path / "parts" / "gear22.json"), "--family", "gear", "--json",
                 "--candidates", "200"]) == 0  # fmt: skip
    plan = json.loads(capsys.readouterr().out)
    assert plan["part"] == "gear22" and len(plan["grasp"]) == 4
    assert main(["sim", "insert", "--part", str(tmp_path / "parts" / "gear22.json"), "--grasp", "0,0,0,0", "--seed", "1",
                 "--estimate", "true", "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out)["best_peg"] == 6
    # auto finds the same frame; plan --mesh takes it too, and a negative --pose without "="
    assert main(["plan", "--mesh", str(tmp_path / "gear22.stl"), "--family", "gear", "--units", "mm", "--pose",
                 "-0.01,0.02,0.3", "--candidates", "200", "--json"]) == 0  # fmt: skip
    captured = capsys.readouterr()
    assert "insertion frame (auto: the axis of the through-hole nearest the centre, 10.00 mm wide): -30, " in captured.err
    # and the paired evaluation runs on the user's parts
    ev = ["evaluate", "--family", "gear", "--parts-dir", str(tmp_path / "parts"), "--trials", "1", "--candidates", "50"]
    assert main([*ev, "--oracle-candidates", "2", "--workers", "1", "--no-progress", "--out", str(tmp_path / "ev")]) == 0
    metrics = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert metrics["config"]["parts_dir"] == str(tmp_path / "parts") and metrics["variants"]["full"]["n"] == 1


def test_fine_facets_become_few_pieces_without_coacd(tmp_path: Path) -> None:
    """A chamfered gear tessellated as a high-resolution export (several thousand faces, every
    flank and the bore in fine facets): sliced into a few hundred pieces (not thousands), within
    0.05 mm of the mesh from above, the bore left open, CoACD never started; and it plans."""
    path = cad_meshes.chamfered_gear(tmp_path / "fine.stl", sections=20)
    faces = len(trimesh.load(path).faces)
    part, report = load_mesh_part(path, "gear", "auto", units="mm")
    assert faces > 10_000 and len(part.pieces) < 300, (faces, len(part.pieces))
    assert not any("CoACD" in r for r in report) and part.params["height_error"]["slice"][0] < 5e-5
    assert part.params["clear_bore"] >= part.params["bore"] - 1e-6
    pose, depth = GraspSimulator(part).table_view(3)
    plan = Planner(_models(), part).plan(depth, pose, "full", np.random.default_rng(3))
    assert plan.best.quality > 0.5 and plan.best.insertion is not None
