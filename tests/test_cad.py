"""A user's CAD mesh as a part: repairs, refusals, exact slicing of 2.5D parts, planning on it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import trimesh

from asmgrasp.cad import load_mesh_part
from asmgrasp.errors import InputError
from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
from asmgrasp.types import Pose


def _ring(tmp: Path, name: str = "ring.stl") -> Path:
    """A gear blank in millimetres: 50 mm across, a 6.3 mm bore, 10 mm thick."""
    mesh = trimesh.creation.annulus(r_min=3.15, r_max=25, height=10, sections=64)
    mesh.apply_translation([0, 0, 5])
    mesh.export(tmp / name)
    return tmp / name


def test_a_ring_with_a_bore_becomes_an_exact_part(tmp_path: Path) -> None:
    part, report = load_mesh_part(_ring(tmp_path), "gear", (0, 0, 0), units="mm")
    assert np.allclose(part.size, [0.05, 0.05, 0.01], atol=1e-4)
    ring = trimesh.load(tmp_path / "ring.stl")
    assert part.volume == pytest.approx(ring.volume * 1e-9, rel=1e-3)
    assert any("merged" in r for r in report) and any("sliced into 1 layers" in r for r in report)
    depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(Pose.planar(0, 0, 0), np.zeros(2))
    n = depth.shape[0]
    assert depth[n // 2, n // 2] == 0.0  # the bore is seen through
    assert depth[n // 2, n // 2 + 6] == pytest.approx(0.01, abs=1e-6)  # 15 mm out: the ring's top


def test_a_plate_with_a_hole_and_a_stepped_part(tmp_path: Path) -> None:
    plate = shapely.Polygon([(0, 0), (60, 0), (60, 40), (0, 40)], [[(20, 15), (30, 15), (30, 25), (20, 25)]])
    trimesh.creation.extrude_polygon(plate, 3).export(tmp_path / "plate.obj")
    part, _ = load_mesh_part(tmp_path / "plate.obj", "bracket", (0, 0, 0), units="mm")
    assert part.volume == pytest.approx((60 * 40 - 100) * 3 * 1e-9, rel=1e-6)
    # millimetres passed as metres: refused with a hint
    with pytest.raises(InputError, match="try --units mm"):
        load_mesh_part(tmp_path / "plate.obj", "bracket", (0, 0, 0), units="m")


def test_broken_meshes_are_repaired_or_refused(tmp_path: Path) -> None:
    ring = trimesh.load(_ring(tmp_path))
    open_mesh = trimesh.Trimesh(ring.vertices, ring.faces[20:], process=False)  # a large hole
    open_mesh.export(tmp_path / "open.stl")
    with pytest.raises(InputError, match=r"needs 4\.\d\d% of its surface made up; expected at most 0\.5%"):
        load_mesh_part(tmp_path / "open.stl", "gear", (0, 0, 0), units="mm")
    flipped = trimesh.Trimesh(ring.vertices, ring.faces[:, ::-1], process=False)  # every normal inwards
    flipped.export(tmp_path / "flipped.stl")
    part, report = load_mesh_part(tmp_path / "flipped.stl", "gear", (0, 0, 0), units="mm")
    assert part.volume > 0 and any("normals" in r or "winding" in r for r in report)
    (tmp_path / "junk.stl").write_bytes(b"not a mesh at all")
    with pytest.raises(InputError):
        load_mesh_part(tmp_path / "junk.stl", "gear", (0, 0, 0), units="mm")
    with pytest.raises(InputError, match="unknown family"):
        load_mesh_part(tmp_path / "ring.stl", "widget", (0, 0, 0), units="mm")


def test_plan_on_a_mesh(tmp_path: Path) -> None:
    ring = _ring(tmp_path)
    cmd = [sys.executable, "-m", "asmgrasp", "plan", "--mesh", str(ring), "--family", "gear", "--insertion-frame", "0,0,0"]
    r = subprocess.run([*cmd, "--pose", "0.01,0,0.3", "--units", "mm", "--json"], capture_output=True, text=True, check=True)
    plan = json.loads(r.stdout)
    assert len(plan["grasp"]) == 4 and 0 <= plan["scores"]["q_g"] <= 1
    assert "sliced into" in r.stderr
    bad = subprocess.run([*cmd, "--pose", "nan,0,0", "--units", "mm"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--pose" in bad.stderr and "Traceback" not in bad.stderr


def test_fixtures_follow_a_users_part(tmp_path: Path) -> None:
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.types import Grasp

    part, _ = load_mesh_part(_ring(tmp_path), "gear", (0, 0, 0), units="mm")
    assert part.params["bore"] == pytest.approx(0.0063, abs=0.0001)  # measured (a 64-gon inscribed in 6.3 mm)
    sim = InsertionSimulator(part)
    pegs = [t.info["diameter"] for t, _ in sim.targets]
    assert pegs == pytest.approx([part.params["bore"] - c for c in (0.0033, 0.0023, 0.0018, 0.0013, 0.0008, 0.0003)])
    r = sim.insert(Grasp(0.0, 0.0, 0.0, 0.0), "true", 0, "exact")  # across the whole 50 mm ring
    assert r.lifted and r.best == 6
    out = r.to_json()
    assert out["hole_mm"] == pytest.approx(part.params["bore"] * 1e3) and out["precision_mm"] == pytest.approx(0.3)
    wide, _ = load_mesh_part(tmp_path / "ring.stl", "gear", (0, 0, 0), units="mm", bore=0.0064)
    assert InsertionSimulator(wide).targets[0][0].info["diameter"] == pytest.approx(0.0031)
    assert InsertionSimulator(wide).hole == 0.0064  # "no peg" scores the user's 6.4 mm bore, not the paper's 6.3
    _, said = load_mesh_part(tmp_path / "ring.stl", "gear", (0, 0, 0), units="mm", bore=0.008)  # the mesh's is 6.3 mm
    assert any("clear, narrower than Peg #6 (7.70 mm)" in r for r in said)
    with pytest.raises(InputError, match=r"leave 6\.30 mm of its 10\.00 mm bore clear .* narrower than Peg #1"):
        load_mesh_part(tmp_path / "ring.stl", "gear", (0, 0, 0), units="mm", bore=0.010)
    with pytest.raises(InputError, match="not inside a bore"):
        load_mesh_part(tmp_path / "ring.stl", "gear", (15, 0, 0), units="mm")
    box = trimesh.creation.box([40, 20, 15])
    box.apply_translation([0, 0, 7.5])
    box.export(tmp_path / "box.ply")
    shape, _ = load_mesh_part(tmp_path / "box.ply", "shape", (0, 0, 7.5), units="mm")
    assert len(InsertionSimulator(shape).targets) == 4  # Slot #1-4 cut around its outline
    cmd = [sys.executable, "-m", "asmgrasp", "sim", "insert", "--mesh", str(tmp_path / "ring.stl"), "--family", "gear"]
    cmd += [
        "--insertion-frame",
        "0,0,0",
        "--units",
        "mm",
        "--grasp=0,0,0,0",
        "--seed",
        "0",
        "--estimate",
        "true",
        "--noise",
        "exact",
    ]
    out = subprocess.run([*cmd, "--json"], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout)["best_peg"] == 6
