"""Where the hand may hold a part that goes into a user's fixture (asmgrasp.planner.reach): a grasp
whose fingers would land on the fixture before the part is seated is not planned; the random
baseline still draws from every candidate; where no grasp clears, those that take the part deepest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tests.task_meshes import ASSEMBLIES

from asmgrasp.cad.fixture import FixtureSettings, import_task
from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.cell import default_cell
from asmgrasp.models.io import load_models
from asmgrasp.planner.cascade import Planner
from asmgrasp.planner.config import PlanConfig
from asmgrasp.planner.reach import DEEPEST, MARGIN, finger_room
from asmgrasp.planner.run import Planning, reachable
from asmgrasp.planner.spec import PlanOptions
from asmgrasp.sim.sampling import grasp_rows

GRIPPER = default_cell().gripper


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))


def _task(name: str, tmp_path: Path) -> tuple[object, object]:
    a = ASSEMBLIES[name](tmp_path)
    part, _ = load_mesh_part(a.part, a.family, units="mm", name=name.replace(".", "_"), decompose="slice")
    task, _, _ = import_task(a.fixture, part, FixtureSettings(units="mm", decompose="slice"))
    return part, task


def test_fingers_that_would_land_on_the_block_are_told_apart(tmp_path: Path) -> None:
    """The 30 mm peg goes 15 mm into a 20 mm block: held at its middle the pads (their bottom 9 mm
    below the grasp point) meet the block's top with the peg half in; held 11 mm higher they clear."""
    part, task = _task("peg_0.5", tmp_path)
    room = finger_room(task, part, GRIPPER)
    assert room is not None
    centre_z = float(np.asarray(part.geometric_center)[2])  # type: ignore[attr-defined]
    # the block's top stands 15 mm above the seated peg's bottom: the pads' bottom must be 1 mm higher
    needed = 0.015 + MARGIN - centre_z + GRIPPER.pad_height / 2
    rows = np.array([[0.0, 0.0, gz, th] for gz in (needed - 0.002, needed + 0.001) for th in (0.0, 1.0, -1.3)])
    assert room.clear(rows).tolist() == [False] * 3 + [True] * 3
    # the seated part's frame puts its insertion frame on the seat
    seat = task.fixture(part).targets[0].pose  # type: ignore[attr-defined]
    frame = room.seated.apply(np.asarray(part.insertion_frame.position))  # type: ignore[attr-defined]
    assert np.allclose(frame, seat.position, atol=1e-9)


def test_the_planner_ranks_only_grasps_that_clear_and_random_draws_from_all(tmp_path: Path) -> None:
    part, task = _task("peg_0.5", tmp_path)
    planner = Planner(load_models(), part, PlanConfig(candidates=300))  # type: ignore[arg-type]
    run = Planning(planner, PlanOptions(candidates=300), seed=3, task=task)
    room = finger_room(task, part, GRIPPER)
    assert room is not None
    assert 0 < len(run.reachable) < len(run.grasps) == 300
    full, rand = run.plan("full", observed=True), run.plan("random", observed=True)
    assert room.clear(grasp_rows([full.best.grasp]))[0]
    assert rand.best.grasp == run.grasps[0]  # the random baseline: the first of all candidates, as without a task
    # without the view the plan ranks every candidate (a part dropped from above the entrance may fall in)
    unviewed = run.plan("full")
    assert unviewed.candidates == 300 and full.candidates == len(run.reachable)
    observing = Planning(planner, PlanOptions(candidates=300, observe=True), seed=3, task=task)
    assert observing.plan("full").best.grasp == full.best.grasp  # plan --observe: the reachable ones
    assert Planning(planner, PlanOptions(candidates=300), seed=3).reachable is not None  # the family's fixture: all
    assert len(Planning(planner, PlanOptions(candidates=300), seed=3).reachable) == 300


def test_where_no_grasp_clears_the_deepest_are_kept(tmp_path: Path) -> None:
    """The key (15 mm tall) goes 10 mm into its slot: pads 20 mm tall cannot stand clear of the
    block, so the planner keeps the grasps that take the key deepest before the pads land (held
    high: let go already in the slot) and drops those that let it go at the slot's mouth."""
    part, task = _task("key_slot", tmp_path)
    planner = Planner(load_models(), part)  # type: ignore[arg-type]
    grasps = planner.candidates(np.random.default_rng(0), 300)
    room = finger_room(task, part, GRIPPER)
    assert room is not None
    rows = grasp_rows(grasps)
    depth = room.room(rows)
    assert np.array_equal(room.clear(rows), depth >= 0.0)
    assert not room.clear(rows).any()
    kept = reachable(grasps, task, planner)
    assert 0 < len(kept) < len(grasps)
    kept_depth = room.room(grasp_rows(kept))
    assert kept_depth.min() >= depth.max() - DEEPEST - 1e-12
    assert set(map(tuple, grasp_rows(kept))) == {tuple(r) for r, d in zip(rows, depth, strict=True) if d >= depth.max() - DEEPEST}
    # held higher, the pads land later: the room grows with the grasp's height, a millimetre a millimetre
    low, high = np.array([[0.0, 0.0, -0.002, 0.3]]), np.array([[0.0, 0.0, 0.003, 0.3]])
    assert room.room(high)[0] - room.room(low)[0] == pytest.approx(0.005, abs=1e-9)


def test_room_is_the_margin_where_the_pads_just_clear(tmp_path: Path) -> None:
    part, task = _task("peg_0.5", tmp_path)
    room = finger_room(task, part, GRIPPER)
    assert room is not None
    centre_z = float(np.asarray(part.geometric_center)[2])  # type: ignore[attr-defined]
    needed = 0.015 + MARGIN - centre_z + GRIPPER.pad_height / 2
    assert room.room(np.array([[0.0, 0.0, needed + 0.001, 0.0]]))[0] == pytest.approx(0.001, abs=5e-4)
