"""Fixtures as CAD exports them (issue 38): a fixture of loose triangles welded before its seat is
found, every mating feature listed and one chosen (``tasks features``, ``tasks import --feature``
and ``--near``), the gear onto one of three shafts, and a seat on a shoulder found without ``--depth``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh
from tests.task_meshes import ASSEMBLIES, NEW_ASSEMBLIES, SHAFTS_X, VARIANT_ASSEMBLIES, Assembly, check_assembly, exploded

from asmgrasp.cad.fixture import FixtureSettings, feature_rows, import_task
from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.cad.repair import repair
from asmgrasp.cli import main
from asmgrasp.errors import InputError
from asmgrasp.parts.files import write_part

#: The mating frame's distance from the construction's truth (mm) that the issue asks for.
FRAME_MM = 0.01


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))


def _part(a: Assembly) -> object:
    part, _ = load_mesh_part(a.part, a.family, units="mm", name=a.name.replace(".", "_"), decompose="slice")
    return part


def _truth(a: Assembly, part: object, at: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """Where the part's insertion frame is, seated at ``at`` (default the assembly's seat), in the fixture file (mm)."""
    x, y, z, yaw = a.seated if at is None else at
    p = np.asarray(part.insertion_frame.position) * 1e3  # type: ignore[attr-defined]
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * p[0] - s * p[1], y + s * p[0] + c * p[1], z + p[2]])


def _frame(fixture: Path, part: object, **settings: object) -> tuple[np.ndarray, dict]:
    _, spec, _ = import_task(fixture, part, FixtureSettings(units="mm", decompose="slice", **settings))  # type: ignore[arg-type]
    return np.asarray(spec["seat"]["frame_in_file"][:3]), spec


@pytest.mark.parametrize("name", sorted({**NEW_ASSEMBLIES, **VARIANT_ASSEMBLIES}))
def test_the_new_assemblies_are_what_they_say(tmp_path: Path, name: str) -> None:
    volumes = check_assembly({**NEW_ASSEMBLIES, **VARIANT_ASSEMBLIES}[name](tmp_path))
    assert volumes["seated"] < 1e-3 and min(volumes["down"], volumes["side_x"], volumes["side_y"]) > 1e-3


def test_the_gear_goes_onto_the_shaft_chosen_and_three_equal_fits_are_listed(tmp_path: Path) -> None:
    a = NEW_ASSEMBLIES["three_shafts"](tmp_path)
    part = _part(a)
    with pytest.raises(InputError) as refused:  # three shafts fit it alike: named, not one taken silently
        import_task(a.fixture, part, FixtureSettings(units="mm", decompose="slice"))
    message = str(refused.value)
    assert "fits 3 features" in message and "--feature N" in message and "\n" not in message
    for x in SHAFTS_X:
        assert f"shaft 8.95 mm across at ({x:.2f}, 0.00) mm" in message
    rows, _ = feature_rows(a.fixture, FixtureSettings(units="mm", decompose="slice"), part)  # type: ignore[arg-type]
    shafts = [r for r in rows if r["kind"] == "shaft"]
    assert sorted(r["centre_mm"][0] for r in shafts) == pytest.approx(sorted(SHAFTS_X), abs=1e-3)
    assert all(r["fits"] and r["clearance_mm"] == pytest.approx(0.5, abs=0.01) and r["height_mm"] == 20.0 for r in shafts)
    pattern = next(r for r in rows if r["kind"] == "pins")  # the three as one pattern: a one-bore gear cannot take it
    assert pattern["bosses"] == 3 and not pattern["fits"]
    middle = next(r["index"] for r in shafts if abs(r["centre_mm"][0] - SHAFTS_X[1]) < 1e-3)
    frame, spec = _frame(a.fixture, part, feature=middle)
    assert np.abs(frame - _truth(a, part)).max() < FRAME_MM
    assert spec["feature"]["label"] == "shaft" and spec["seat"]["clearance"] == pytest.approx(0.5e-3, abs=1e-5)
    for x in SHAFTS_X:  # --near: a point beside the shaft, in the file's units
        frame, _ = _frame(a.fixture, part, near=(x + 2.0, -1.5))
        assert np.abs(frame - _truth(a, part, (x, 0.0, 5.0, 0.0))).max() < FRAME_MM


def test_a_feature_that_does_not_exist_or_conflicts_is_refused(tmp_path: Path) -> None:
    a = NEW_ASSEMBLIES["three_shafts"](tmp_path)
    part = _part(a)
    with pytest.raises(InputError, match=r"--feature 9: .* has 4 mating feature\(s\), 1-4"):
        import_task(a.fixture, part, FixtureSettings(units="mm", decompose="slice", feature=9))
    with pytest.raises(InputError, match="give one"):
        FixtureSettings(feature=2, near=(0.0, 0.0))
    with pytest.raises(InputError, match="choose the feature of --frame auto"):
        FixtureSettings(frame=(0.0, 0.0, 5.0), feature=2)
    with pytest.raises(InputError, match="--feature must be"):
        FixtureSettings(feature=0)
    with pytest.raises(
        InputError, match=r"cannot fit .*: 3 pins .* does not take it \(its holes do not match those bosses"
    ):  # the pattern: one bore, 3 shafts
        import_task(a.fixture, part, FixtureSettings(units="mm", decompose="slice", feature=1))


@pytest.mark.parametrize("name", ["counterbore", "stepped_shaft"])
def test_a_seat_on_a_shoulder_is_found_without_depth(tmp_path: Path, name: str) -> None:
    a = NEW_ASSEMBLIES[name](tmp_path)
    part = _part(a)
    frame, spec = _frame(a.fixture, part)
    assert np.abs(frame - _truth(a, part)).max() < FRAME_MM
    assert spec["feature"]["shoulder"] and "its shoulder at" in spec["feature"]["description"]
    assert spec["seat"]["clearance"] == pytest.approx(a.clearance * 1e-3, abs=2e-5)
    rows, _ = feature_rows(a.fixture, FixtureSettings(units="mm", decompose="slice"), part)  # type: ignore[arg-type]
    (row,) = rows
    assert row["rests_on"] == "shoulder" and row["rests_at_mm"] == pytest.approx(a.seated[2], abs=1e-3)
    assert [s["z_mm"] for s in row["shoulders"]] == pytest.approx([a.seated[2]], abs=1e-3)


def test_the_seats_of_the_six_are_unchanged_by_the_new_features(tmp_path: Path) -> None:
    """Every pin of the dowel pins seats the plate where the pattern does: one seat, not a choice."""
    a = ASSEMBLIES["dowel_pins"](tmp_path)
    part = _part(a)
    frame, spec = _frame(a.fixture, part)
    assert np.abs(frame - _truth(a, part)).max() < 1e-3 and spec["feature"]["label"] == "pins"


@pytest.mark.parametrize("name, split", [("ring_shaft", 0.0), ("ring_shaft", 0.3), ("peg_0.5", 0.3)])
def test_a_fixture_of_loose_triangles_imports_to_its_welded_original(tmp_path: Path, name: str, split: float) -> None:
    a = ASSEMBLIES[name](tmp_path)
    part = _part(a)
    loose, patches = exploded(a.fixture, tmp_path / "loose.stl", split=split, seed=3)
    assert patches >= 500
    raw = trimesh.load(loose, force="mesh", process=False)
    assert len(raw.vertices) == 3 * len(raw.faces)  # no face shares a vertex with another
    welded, spec_welded = _frame(a.fixture, part)
    frame, spec = _frame(loose, part)
    assert np.abs(frame - welded).max() < FRAME_MM
    assert spec["seat"]["clearance"] == pytest.approx(spec_welded["seat"]["clearance"], abs=1e-5)
    notes = " ".join(spec["report"])
    assert "merged" in notes and ("split" in notes) == (split > 0)


def test_loose_triangles_that_do_not_meet_are_refused_naming_the_problem(tmp_path: Path) -> None:
    """Corners 30 um apart (beyond the weld) would each be filled shut alone: a surface with no
    volume, refused as such (not as a volume change of 1e300 %)."""
    a = ASSEMBLIES["ring_shaft"](tmp_path)
    tris = np.asarray(trimesh.load(a.fixture, force="mesh").triangles) * 1e-3
    tris += np.random.default_rng(0).uniform(-3e-5, 3e-5, tris.shape)
    mesh = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(tris.size // 3).reshape(-1, 3), process=False)
    with pytest.raises(InputError) as refused:
        repair(mesh, "'loose.stl'")
    message = str(refused.value)
    assert "encloses no volume" in message and "separate shells" in message and "within the 0.01 mm weld" in message
    assert "%" not in message


def test_the_features_command_lists_and_the_import_takes_a_number(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = NEW_ASSEMBLIES["three_shafts"](tmp_path)
    (tmp_path / "parts").mkdir()
    write_part(_part(a), tmp_path / "parts")
    part_file = str(next((tmp_path / "parts").glob("*.json")))
    assert main(["tasks", "features", str(a.fixture), "--units", "mm", "--part", part_file, "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["features"]
    assert [r["index"] for r in listed] == [1, 2, 3, 4] and sum(r["fits"] for r in listed) == 3
    assert main(["tasks", "features", str(a.fixture), "--units", "mm"]) == 0
    out = capsys.readouterr().out
    assert "4 mating feature(s)" in out and "shaft  at (20.25, 0.00)" in out
    args = ["tasks", "import", str(a.fixture), "--units", "mm", "--part", part_file, "--decompose", "slice"]
    assert main([*args, "--out", str(tmp_path / "none")]) == 2
    assert "fits 3 features" in capsys.readouterr().err and not (tmp_path / "none").exists()
    assert main([*args, "--near", "20,0", "--out", str(tmp_path / "task")]) == 0
    spec = json.loads((tmp_path / "task" / "task.json").read_text())
    assert spec["seat"]["frame_in_file"][0] == pytest.approx(SHAFTS_X[1], abs=FRAME_MM)
