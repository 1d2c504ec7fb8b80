"""Fixtures: peg sizes, corner geometry, slot outlines and clearances; files load in MuJoCo."""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.parts import fixtures as fx
from asmgrasp.parts.gear import HOLE_DIAMETER
from asmgrasp.parts.shape import footprint
from conftest import examples


def _watertight(f: fx.Fixture) -> trimesh.Trimesh:
    mesh = trimesh.Trimesh(f.mesh.vertices, f.mesh.faces)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume == pytest.approx(sum(p.volume for p in f.pieces), rel=1e-6)
    return mesh


def test_peg_board() -> None:
    board = fx.peg_board()
    _watertight(board)
    assert [t.info["id"] for t in board.targets] == [1, 2, 3, 4, 5, 6]
    diameters = [t.info["diameter"] for t in board.targets]
    assert diameters == [0.003, 0.004, 0.0045, 0.005, 0.0055, 0.006]
    assert all(HOLE_DIAMETER - d > 0 for d in diameters)  # higher ID = less clearance
    for target in board.targets:
        peg = next(
            p for p in board.pieces if shapely.Polygon(p.polygon).contains(shapely.Point(target.pose.position[:2])) and p.z0 > 0
        )
        radius = np.linalg.norm(peg.polygon - np.asarray(target.pose.position[:2]), axis=1)
        # inscribed: never wider than nominal, at most 0.25% narrower across flats
        assert radius.max() <= target.info["diameter"] / 2 + 1e-9
        assert radius.max() * math.cos(math.pi / len(peg.polygon)) >= 0.9975 * target.info["diameter"] / 2
        assert target.pose.position[2] == peg.z0  # target at the peg's foot


def test_corners() -> None:
    c = fx.corners()
    _watertight(c)
    yaws = sorted(round(math.degrees(t.pose.yaw)) % 360 for t in c.targets)
    assert yaws == [0, 90, 180, 270]
    walls = [shapely.Polygon(p.polygon) for p in c.pieces]
    for t in c.targets:
        origin = np.asarray(t.pose.position[:2])
        x = t.pose.rotation_matrix()[:2, 0]
        y = t.pose.rotation_matrix()[:2, 1]
        # the open side is along the bisector: free, and free along both faces just inside
        for d in (x, (x + y) / math.sqrt(2) * 0.999 + x * 0.01, (x - y) / math.sqrt(2) * 0.999 + x * 0.01):
            assert not any(w.contains(shapely.Point(origin + 0.02 * d)) for w in walls)
        # behind each inside face (at +-45 degrees from the bisector) is wall
        for d in ((x + y) / math.sqrt(2), (x - y) / math.sqrt(2)):
            normal_out = -x  # away from the opening
            p = (
                origin
                + 0.02 * d
                + 0.002 * (normal_out - np.dot(normal_out, d) * d) / np.linalg.norm(normal_out - np.dot(normal_out, d) * d)
            )
            assert any(w.contains(shapely.Point(p)) for w in walls)


@given(st.integers(0, 2**31 - 1), st.integers(0, 9999))
@settings(max_examples=examples(25))
def test_slots_follow_the_shape(seed: int, index: int) -> None:
    shape = generate_part(FAMILIES["shape"], seed, index)
    slots = fx.slots(shape)
    _watertight(slots)
    assert [t.info["clearance"] for t in slots.targets] == [0.009, 0.006, 0.004, 0.003]
    frame_pieces = [p for p in slots.pieces if p.z0 > 0]
    assert all(p.height == pytest.approx(fx.SLOT_DEPTH) for p in frame_pieces)
    material = shapely.unary_union([shapely.Polygon(p.polygon) for p in frame_pieces])
    fp = footprint(shape)
    for t in slots.targets:
        c = t.info["clearance"]
        origin = np.asarray(t.info["part_origin"])
        placed = shapely.affinity.translate(fp, origin[0], origin[1])
        # the shape placed at its part origin fits with c/2 all round: the pocket is the footprint
        # grown by c/2 (square corners), no material comes closer than c/2, and none is farther
        # than c/2 from the shape along any side (the pocket is not oversized: same area as the grown outline)
        pocket = shapely.Polygon(
            next(h for h in material.interiors if shapely.Polygon(h).contains(placed.representative_point()))
        )
        # (a notch that the growth closes leaves no island: the pocket is the outer outline)
        grown = shapely.Polygon(placed.buffer(c / 2, join_style="mitre", mitre_limit=10).exterior)
        grid = grown.length * 1e-8  # corners are snapped to the 10 nm grid
        assert pocket.symmetric_difference(grown).area < 2 * grid
        assert placed.buffer(c / 2 - 1e-6).intersection(material).area < 1e-12
        assert pocket.area == pytest.approx(grown.area, abs=grid)
        # the target is the shape's insertion frame when seated on the pocket floor
        np.testing.assert_allclose(t.pose.position, origin + np.asarray(shape.insertion_frame.position), atol=1e-9)


def test_slots_need_a_shape() -> None:
    with pytest.raises(InputError, match="slots are made for shapes, got a 'gear' part"):
        fx.slots(generate_part(FAMILIES["gear"], 0, 0))


def test_fixture_files_load_in_mujoco(tmp_path: Path) -> None:
    made = [fx.peg_board(), fx.corners(), fx.slots(generate_part(FAMILIES["shape"], 0, 3))]
    for f in made:
        fx.write_fixture(f, tmp_path)
        model = mujoco.MjModel.from_xml_path(str(tmp_path / f"{f.name}.xml"))
        assert model.ngeom == len(f.pieces) and model.njnt == 0
