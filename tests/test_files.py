"""Part files: determinism (byte-identical), load round trip, STL and MJCF."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from asmgrasp.config import from_overrides
from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part, load_part, write_part
from asmgrasp.parts.directory import generate_to_dir
from asmgrasp.parts.part import NOMINAL_DENSITY

REQUIRED_KEYS = {"family", "seed", "index", "params", "insertion_frame", "geometric_center", "volume", "center_of_mass", "pieces"}

# sha256 of the JSON of part 0 of each family under seed 0: pins the generators' behaviour (a
# deliberate change of a generator updates these, and says so in its commit).
GOLDEN_JSON_SHA256 = {
    "bracket": "09aee792de224ba8832193ac0e24c66bc1daf593e4972abe72ff8bc900ea4319",
    "gear": "629a3de154171009a3714bd5f61bb73460f71bc4ab024b779c5a0b1d3f62af30",
    "shape": "6cbbf7ac4b372164f61b264462605dc8e8389a2862ea8009398ddff73b0673ac",
}


def _digests(directory: Path) -> dict[str, str]:
    # the part files (the directory's marker, .asmgrasp, names its kind: the same in both)
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(directory.iterdir()) if p.name != ".asmgrasp"}


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_start_offset_gives_byte_identical_files(tmp_path: Path, family: str) -> None:
    generate_to_dir(family, 6, 11, tmp_path / "all", progress=False)
    generate_to_dir(family, 3, 11, tmp_path / "tail", start=3, progress=False)
    full, tail = _digests(tmp_path / "all"), _digests(tmp_path / "tail")
    assert len(full) == 18 and len(tail) == 9
    for name, digest in tail.items():
        assert full[name] == digest, name


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_same_seed_same_part_other_seed_other_part(family: str) -> None:
    a, b = generate_part(FAMILIES[family], 5, 2), generate_part(FAMILIES[family], 5, 2)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    c = generate_part(FAMILIES[family], 6, 2)
    assert json.dumps(a.to_json()) != json.dumps(c.to_json())


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_golden_json(family: str) -> None:
    digest = hashlib.sha256(json.dumps(generate_part(FAMILIES[family], 0, 0).to_json()).encode()).hexdigest()
    assert digest == GOLDEN_JSON_SHA256[family]


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_files_round_trip_and_keys(tmp_path: Path, family: str) -> None:
    part = generate_part(FAMILIES[family], 2, 9)
    path = write_part(part, tmp_path)
    data = json.loads(path.read_text())
    assert set(data) >= REQUIRED_KEYS
    assert set(data["insertion_frame"]) == {"position", "quaternion"}
    assert data["family"] == family and data["seed"] == 2 and data["index"] == 9
    assert path.name == f"{family}_00009.json"
    loaded = load_part(path)
    assert loaded.to_json() == part.to_json()  # a saved part reloads to the same part
    for a, b in zip(loaded.pieces, part.pieces, strict=True):
        np.testing.assert_allclose(a.polygon, b.polygon, atol=1e-9)
    # the STL is the watertight mesh, in metres
    stl = trimesh.load(tmp_path / f"{family}_00009.stl")
    assert stl.is_watertight
    assert stl.volume == pytest.approx(part.volume, rel=1e-4)
    np.testing.assert_allclose(stl.bounds, np.array(part.bbox), atol=1e-7)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_mjcf_loads_with_the_parts_mass(tmp_path: Path, family: str) -> None:
    part = generate_part(FAMILIES[family], 4, 1)
    write_part(part, tmp_path)
    model = mujoco.MjModel.from_xml_path(str(tmp_path / f"{part.name}.xml"))
    assert model.ngeom == len(part.pieces)
    assert model.nbody == 2 and model.njnt == 1 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    mass = float(model.body_mass[1])
    assert mass == pytest.approx(NOMINAL_DENSITY * part.volume, rel=1e-4)
    # the body's centre of mass is the part's
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.xipos[1], part.center_of_mass, atol=1e-6)


def test_load_part_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        load_part(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="is not JSON"):
        load_part(bad)
    other = tmp_path / "other.json"
    other.write_text('{"a": 1}')
    with pytest.raises(InputError, match="is not a part file"):
        load_part(other)
    with pytest.raises(InputError, match=r"must be a \.json file"):
        load_part(tmp_path / "x.stl")
    part = generate_part(FAMILIES["shape"], 0, 0)
    path = write_part(part, tmp_path)
    data = json.loads(path.read_text())
    data["schema_version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match="schema_version 99 is not supported"):
        load_part(path)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_recorded_config_reproduces_the_part(family: str) -> None:
    fam = FAMILIES[family]
    cfg = from_overrides(fam.config_type, {"walls": [2, 3]} if family == "bracket" else {})
    part = generate_part(fam, 8, 30, cfg)
    recorded = part.to_json()
    again = generate_part(fam, recorded["seed"], recorded["index"], from_overrides(fam.config_type, recorded["config"]))
    assert json.dumps(again.to_json()) == json.dumps(recorded)
