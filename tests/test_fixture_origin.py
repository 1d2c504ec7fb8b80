"""Where the simulator stands an assembly fixture (:func:`asmgrasp.sim.scene.fixture_origin`): at
``FIXTURE_ORIGIN``, or farther along x where a long part's row of slots would otherwise reach into
the grasp area. Before, the 4 slots of a 225 mm shape (a generated shape of a novel seed) stood
from x = 0.09 m, the part dropped at trial 1001 settled into them (too deep a contact: an invalid
trial), and every insertion and verification of it failed while its grasp trial alone held: the
insertion's grasp trial is now the grasp trial's, bit for bit, as the insertion promises."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asmgrasp.cell import default_cell
from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.parts.fixtures import FIXTURE_ORIGIN, slots
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import EVAL_SEED_BASE
from asmgrasp.planner.execution import execute
from asmgrasp.planner.robot import hand_of, robot_json
from asmgrasp.sim.config import SimConfig
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.scene import FIXTURE_GAP, fixture_origin
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Displacement, Grasp, Pose


@pytest.fixture(scope="module")
def long_shape() -> Part:
    part = generate_part(FAMILIES["shape"], EVAL_SEED_BASE + 557, 1)
    assert part.bbox[1][0] - part.bbox[0][0] > 0.2  # 225 mm long: four such pockets side by side
    return part


def test_a_long_shapes_slots_stand_clear_and_its_insertion_begins_with_its_grasp_trial(long_shape: Part) -> None:
    sim = InsertionSimulator(long_shape)
    origin = sim.scene.fixture_origin
    assert origin[0] > FIXTURE_ORIGIN[0] + 0.1 and origin[1:] == FIXTURE_ORIGIN[1:]
    # the fixture's nearest point keeps the gap from the part and the open hand anywhere the part may lie
    gripper = sim.gripper
    verts = np.asarray(long_shape.mesh.vertices) - np.asarray(long_shape.geometric_center)
    hand = max(gripper.stroke + gripper.finger_recess + gripper.finger_thickness, math.hypot(*gripper.palm_half_size[:2]))
    reach = math.sqrt(2) * SimConfig().placement_range + float(np.hypot(verts[:, 0], verts[:, 1]).max()) + hand
    near = origin[0] + min(float(p.vertices()[:, 0].min()) for p in sim.fixture.pieces)
    assert near == pytest.approx(reach + FIXTURE_GAP, abs=1e-12)
    grasp = Grasp(0.0, 0.0, 0.0, -math.pi / 2)
    alone, inserted = GraspSimulator(long_shape).run(grasp, 1001), sim.insert(grasp, "true", 1001)
    assert alone.valid and inserted.grasp.valid and inserted.grasp.reason == "ok"
    assert np.array_equal(alone.depth, inserted.grasp.depth) and alone.steps == inserted.grasp.steps
    assert alone.displacement == inserted.grasp.displacement and alone.lifted == inserted.grasp.lifted


@pytest.mark.parametrize("family", ["bracket", "gear", "shape"])
def test_the_fixtures_of_ordinary_parts_stand_where_they_always_stood(family: str) -> None:
    for index in (0, 2, 3):
        sim = InsertionSimulator(generate_part(FAMILIES[family], EVAL_SEED_BASE + 557, index))
        assert sim.scene.fixture_origin == FIXTURE_ORIGIN
    assert fixture_origin(sim.part, None, sim.gripper, 0.02) == FIXTURE_ORIGIN  # no fixture: the grasp trial's scene


def test_a_fixture_the_table_cannot_hold_is_refused_in_one_line(long_shape: Part) -> None:
    refused = r"fixture 'slots_shape_00001' is \d+ mm long .* off the table, which ends at x = 1.700 m"
    with pytest.raises(InputError, match=refused):
        fixture_origin(long_shape, slots(long_shape), default_cell().gripper, placement_range=0.5)


def test_the_robot_poses_say_where_the_simulator_stood_a_moved_fixture(long_shape: Part) -> None:
    pose = Pose.planar(0.0, 0.0, 0.0)
    done = execute(long_shape, Grasp(0.0, 0.0, 0.0, -math.pi / 2), Displacement.zero(), pose, cell=default_cell())
    robot = robot_json(done, default_cell())
    assert robot["sim_fixture"]["xyz_quat_xyzw"][:3] == pytest.approx(list(done.fixture_origin), abs=1e-15)
    # the insertion's poses go through it: a fixture frame given in the cell moves them by exactly that
    there = default_cell().with_values(frames={"fixture": [0.2, 0.5, 0.1, 0.0, 0.0, 1.0, 0.0]})
    shifted = robot_json(done, there)
    assert done.targets, "the grasp lifted the part and tried its slots"
    for target, moves in zip(shifted["targets"], done.targets, strict=True):
        for given, move in zip(target["moves"], moves.moves, strict=True):
            back = hand_of(shifted, given["pose"], there, at_fixture=True)
            assert np.allclose(back.matrix(), move.hand.matrix(), atol=1e-12)
    # an ordinary part's JSON is as it was: no such key
    small = generate_part(FAMILIES["shape"], EVAL_SEED_BASE + 557, 0)
    plain = execute(small, Grasp(0.0, 0.0, 0.0, -math.pi / 2), Displacement.zero(), pose, cell=default_cell())
    assert "sim_fixture" not in robot_json(plain, default_cell())
