"""A seat entered from the side (issue 38): a square bar lying on the table pushed level into a
socket in a wall, the hand turned only about the vertical; a seat at an angle refused with the
reason; the verification and the in-hand view run through the same attempt."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.errors import InputError
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.fixtures import Fixture
from asmgrasp.parts.solid import Prism
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.tasks.assembly import AssemblyTask, check_axis, part_key, seat_target, thresholds_for
from asmgrasp.types import Displacement, Grasp

#: The bar (mm): 40 long along x, 10 x 10 across; the socket 10.6 x 10.6 (0.3 mm a side), 15 deep.
BAR, SIDE, GAP, DEPTH = 40.0, 10.0, 0.3, 15.0
#: The wall's face at x = -20 mm (the socket opens towards -x), 60 mm wide, 45 tall; the socket's
#: floor 15 mm above the table (the fingers holding the bar reach below its bottom: they stay above the table).
FACE, WIDTH, TALL, FLOOR = -20.0, 60.0, 45.0, 15.0


def _box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> Prism:
    return Prism(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) * 1e-3, z0 * 1e-3, z1 * 1e-3)


def wall() -> tuple[tuple[Prism, ...], trimesh.Trimesh]:
    """A wall with a square socket level, :data:`FLOOR` above the table (the bar slides in on its
    floor lying as it lay on the table): the pieces (m) and the mesh."""
    h, back = SIDE + 2 * GAP, FACE + DEPTH
    y0, y1 = -h / 2, h / 2
    z0, z1 = FLOOR, FLOOR + SIDE + GAP
    pieces = (
        _box(FACE, back + 10, -WIDTH / 2, y0, 0.0, TALL),  # beside the socket
        _box(FACE, back + 10, y1, WIDTH / 2, 0.0, TALL),
        _box(FACE, back + 10, y0, y1, z1, TALL),  # above it
        _box(FACE, back + 10, y0, y1, 0.0, z0),  # below it
        _box(back, back + 10, y0, y1, z0, z1),  # its end
    )
    meshes = []
    for p in pieces:
        (xa, ya), (xb, yb) = p.polygon.min(0), p.polygon.max(0)
        box = trimesh.creation.box([xb - xa, yb - ya, p.z1 - p.z0])
        box.apply_translation([(xa + xb) / 2, (ya + yb) / 2, (p.z0 + p.z1) / 2])
        meshes.append(box)
    return pieces, trimesh.util.concatenate(meshes)


def side_task(part: object) -> AssemblyTask:
    """The task: the bar's insertion frame (its +x end's centre) at the socket's end, going in along +x."""
    pieces, mesh = wall()
    f = part.insertion_frame  # type: ignore[attr-defined]
    seat = {
        "frame": [(FACE + DEPTH) * 1e-3, 0.0, FLOOR * 1e-3 + float(f.position[2]), 0.0],
        "depth": DEPTH * 1e-3,
        "clearance": GAP * 1e-3,
        "capture": GAP * 1e-3,
        "axis": [1.0, 0.0, 0.0],
    }
    fixture = Fixture(
        "wall", "assembly", {}, pieces, TriMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), (seat_target(seat),)
    )
    spec = {"name": "wall_socket", "family": "shape", "thresholds": list(thresholds_for(GAP * 1e-3)), "success": {}, "seat": seat}
    return AssemblyTask(spec, fixture, part_key(part))  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def bar(tmp_path_factory: pytest.TempPathFactory) -> object:
    path = tmp_path_factory.mktemp("bar") / "bar.stl"
    trimesh.creation.box([BAR, SIDE, SIDE]).export(path)
    part, _ = load_mesh_part(path, "shape", insertion_frame=(BAR / 2, 0.0, 0.0, 0.0), units="mm", decompose="slice")
    return part


def test_a_bar_pushed_level_into_a_wall_socket_seats_and_one_aimed_beside_it_does_not(bar: object) -> None:
    task = side_task(bar)
    sim = InsertionSimulator(bar, task=task)  # type: ignore[arg-type]
    grasp = Grasp(-0.012, 0.0, 0.0, -math.pi / 2)  # across the bar, 12 mm behind its middle: the fingers stay out of the socket
    right = sim.insert(grasp, "true", 3)
    assert right.lifted and right.inserted, right.reason
    data = right.to_json()
    assert data["seated"] is True and data["lateral_error_mm"] < GAP, data
    assert not right.attempts[0].gripper_hit and not right.attempts[0].crashed
    beside = sim.insert(grasp, _beside(right, 0.004), 3)  # aimed 4 mm beside the socket: stopped on the wall's face
    assert beside.inserted and beside.to_json()["seated"] is False
    held_in_front = sim.insert(Grasp(0.0, 0.0, 0.0, -math.pi / 2), "true", 3)  # fingers 10 mm from the end: they meet the wall
    assert held_in_front.attempts[0].gripper_hit and held_in_front.to_json()["seated"] is False


def _beside(result: object, dy: float) -> Displacement:
    d = result.displacement.as_array()  # type: ignore[attr-defined]
    return Displacement(d[0], d[1] + dy, d[2], d[3])


def test_a_seat_at_an_angle_or_upwards_is_refused_with_the_reason() -> None:
    assert check_axis([0, 0, -2]) == (0.0, 0.0, -1.0) and check_axis([0, 3, 0]) == (0.0, 1.0, 0.0)
    for axis, word in (([1, 0, -1], "45 deg"), ([0, 0, 1], "180 deg"), ([0, 0, 0], "not all zero"), ([math.nan, 0, 1], "finite")):
        with pytest.raises(InputError, match=word):
            check_axis(axis)
    with pytest.raises(InputError, match="enters a seat from above or level"):
        seat_target({"frame": [0, 0, 0, 0], "depth": 0.01, "clearance": 0.0001, "axis": [1, 0, -1]})


def test_the_in_hand_view_and_the_verification_go_in_sideways_too(bar: object) -> None:
    from asmgrasp import api
    from asmgrasp.planner.observe import Observer

    task = side_task(bar)
    sim = InsertionSimulator(bar, task=task)  # type: ignore[arg-type]
    grasp = Grasp(-0.012, 0.0, 0.0, -math.pi / 2)
    truth = sim.insert(grasp, "true", 3).displacement
    observer = Observer(sim, bar, Displacement(truth.dx + 0.002, truth.dy - 0.002, truth.dz, truth.dtheta), 3)  # a 2.8 mm prior
    seen = sim.insert(grasp, observer, 3)
    assert observer.last is not None and observer.last.reason == "ok"
    error = seen.estimate.as_array()[:3] - seen.displacement.as_array()[:3]
    assert float(np.linalg.norm(error)) < 0.0003  # the view corrected the 2.8 mm the prior was off, to 0.3 mm
    assert seen.to_json()["lateral_error_mm"] < 0.5
    planned = api.plan(bar, task=task, seed=3, verify=2, verify_draws=2, verify_workers=1)  # type: ignore[arg-type]
    assert planned.plan.verification is not None and planned.plan.verification["checked"] == 2


def test_a_task_whose_seat_the_hand_cannot_enter_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A task directory whose seat goes in at 45 deg: every verb refuses it in one line, with the reason."""
    import json

    from tests.task_meshes import ASSEMBLIES

    from asmgrasp.cli import main

    a = ASSEMBLIES["peg_0.5"](tmp_path)
    assert main(["parts", "import", str(a.part), "--family", "shape", "--units", "mm", "--out", str(tmp_path / "p")]) == 0
    part = str(next((tmp_path / "p").glob("*.json")))
    assert main(["tasks", "import", str(a.fixture), "--units", "mm", "--part", part, "--out", str(tmp_path / "t")]) == 0
    spec = json.loads((tmp_path / "t" / "task.json").read_text())
    spec["seat"]["axis"] = [1.0, 0.0, -1.0]
    from asmgrasp.tasks.directory import task_digest

    spec["digest"] = task_digest(spec)  # a task written so on purpose (by a script), not one damaged since
    (tmp_path / "t" / "task.json").write_text(json.dumps(spec))
    capsys.readouterr()
    assert main(["plan", "--task", str(tmp_path / "t"), "--out", str(tmp_path / "plan.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "45 deg from straight down" in err[0] and not (tmp_path / "plan.png").exists()


# --- the same socket imported from its mesh: tasks import --axis ---------------------------------------


def wall_stl(path: Path) -> Path:
    """The wall of :func:`wall` as one solid in an STL file, in mm (its pieces are in m)."""
    pieces, _ = wall()
    boxes = []
    for p in pieces:
        (xa, ya), (xb, yb) = p.polygon.min(0) * 1e3, p.polygon.max(0) * 1e3
        box = trimesh.creation.box([xb - xa, yb - ya, (p.z1 - p.z0) * 1e3])
        box.apply_translation([(xa + xb) / 2, (ya + yb) / 2, (p.z0 + p.z1) * 1e3 / 2])
        boxes.append(box)
    trimesh.boolean.union(boxes, engine="manifold").export(path)
    return path


@pytest.fixture(scope="module")
def files(bar: object, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wall's STL and the bar's part file."""
    from asmgrasp.parts.files import write_part

    root = tmp_path_factory.mktemp("imported")
    wall_stl(root / "wall.stl")
    write_part(bar, root).rename(root / "bar_part.json")  # type: ignore[arg-type]
    return root


def _import(files: Path, out: Path, *extra: str) -> int:
    from asmgrasp.cli import main

    part = str(files / "bar_part.json")
    args = ["tasks", "import", str(files / "wall.stl"), "--units", "mm", "--part", part, "--decompose", "slice"]
    return main([*args, "--out", str(out), *extra])


#: The seat's end and the bar's middle height in the wall's file (mm): the frame side_task builds.
GIVEN = f"{FACE + DEPTH:g},0,{FLOOR + SIDE / 2:g}"


@pytest.mark.parametrize("how", ["given", "found"])
def test_tasks_import_along_an_axis_makes_the_hand_built_side_seat(bar: object, files: Path, tmp_path: Path, how: str) -> None:
    """``tasks import --axis +x``, at ``--frame`` or found along the axis: the seat side_task builds
    by hand (its frame, its axis, the fit), in a task directory every verb's loader accepts."""
    import json

    from asmgrasp.tasks.assembly import load_task

    extra = ["--frame", GIVEN] if how == "given" else []
    assert _import(files, tmp_path / "t", "--axis", "+x", *extra) == 0
    spec = json.loads((tmp_path / "t" / "task.json").read_text())
    seat, want = spec["seat"], side_task(bar).spec["seat"]
    origin = np.asarray(spec["fixture"]["origin_in_frame"])
    for frame in (np.asarray(seat["frame_in_file"][:3]) * 1e-3, np.asarray(seat["frame"][:3]) - origin):
        assert np.allclose(frame, want["frame"][:3], atol=1e-5), (frame, want["frame"])
    assert abs(math.degrees(math.remainder(seat["frame"][3] - want["frame"][3], 2 * math.pi))) < 0.01
    assert seat["axis"] == [1.0, 0.0, 0.0] and seat["how"] == ("given" if how == "given" else "auto: along the axis")
    assert abs(seat["clearance"] * 1e3 - GAP) < 0.02 and abs(seat["depth"] * 1e3 - DEPTH) < 0.05
    task = load_task(tmp_path / "t")  # the digests and the seat's checks pass
    assert task.fixture(bar).targets[0].info["axis"] == (1.0, 0.0, 0.0)  # type: ignore[arg-type]


def test_the_imported_side_task_seats_the_bar_and_not_one_aimed_beside_it(files: Path, tmp_path: Path) -> None:
    from asmgrasp.tasks.assembly import load_task, task_part

    assert _import(files, tmp_path / "t", "--axis", "+x", "--frame", GIVEN) == 0
    task, part = load_task(tmp_path / "t"), task_part(tmp_path / "t")
    sim = InsertionSimulator(part, task=task)
    grasp = Grasp(-0.012, 0.0, 0.0, -math.pi / 2)  # as the hand-built task's test holds it
    right = sim.insert(grasp, "true", 3)
    assert right.inserted and right.to_json()["seated"] is True, right.reason
    beside = sim.insert(grasp, _beside(right, 0.003), 3)  # 3 mm across the socket: stopped on the wall's face
    assert beside.inserted and beside.to_json()["seated"] is False
    # another part (evaluate --parts-dir) is not fitted to a side seat: refused naming why
    from asmgrasp.parts import FAMILIES, generate_part

    with pytest.raises(InputError, match=r"is entered from the side: only the part it was imported for fits it"):
        task.fixture(generate_part(FAMILIES["shape"], 0, 0))


@pytest.mark.parametrize(
    ("extra", "word"),
    [
        (["--axis", "+x", "--frame", f"{FACE + DEPTH:g},0,{FLOOR + SIDE / 2 + 0.2:g}"], "frame at Z = 20: give that Z"),
        (["--axis", "+x", "--frame", f"{FACE + DEPTH:g},3,{FLOOR + SIDE / 2:g}"], "overlaps the fixture there by"),
        (["--axis", "+x", "--frame", f"{FACE + DEPTH:g},0,-1"], "below the table"),
        (["--axis", "+x", "--frame", f"{FACE - 30:g},0,{FLOOR + SIDE / 2:g}"], "meets no fixture"),
        (["--axis", "+x", "--frame", f"0,{WIDTH / 2 + 10:g},{SIDE / 2:g}"], "not beside the fixture"),
        (["--axis=-x"], "found no socket along --axis -x"),  # a value with a dash joined by = (argparse)
        (["--axis", "+x", "--depth", "16"], "found no socket along --axis +x"),
        (["--axis", "0,0,1"], "180 deg from straight down"),
    ],
)
def test_a_side_seat_the_hand_cannot_take_is_refused_in_one_line(
    files: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], word: str
) -> None:
    """A frame hanging above the socket's floor, in its wall, below the table, in front of the wall or
    beside it; a socket looked for the wrong way or deeper than it is; an upward axis: exit 2, one line."""
    capsys.readouterr()
    assert _import(files, tmp_path / "t", *extra) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and word in err[0], err
    assert not (tmp_path / "t").exists()


def test_a_round_shaft_lying_flat_is_found_in_its_bore_and_simulated_in_pieces_cut_across_the_axis(tmp_path: Path) -> None:
    """A 10 mm shaft 40 long lying along y, its insertion frame at its -y end turned to face -y, into
    a 10.6 mm bore 20 deep entered along -y: found, resting on the bore's floor, 0.3 mm a side; the
    fixture's pieces cut across the axis keep the bore round (cut down the vertical they step it)."""
    import json

    from asmgrasp.parts.files import write_part
    from asmgrasp.tasks.assembly import load_task
    from asmgrasp.tasks.side import simulated_clearance

    turn = trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0])
    shaft = trimesh.creation.cylinder(radius=5.0, height=40.0, sections=64, transform=turn)
    shaft.export(tmp_path / "shaft.stl")
    part, _ = load_mesh_part(
        tmp_path / "shaft.stl", "shape", insertion_frame=(0.0, -20.0, 0.0, -math.pi / 2), units="mm", decompose="slice"
    )
    block = trimesh.creation.box([50.0, 30.0, 40.0])
    block.apply_translation([0.0, -15.0, 20.0])  # its face at y = 0
    bore = trimesh.creation.cylinder(radius=5.3, height=22.0, sections=64, transform=turn)
    bore.apply_translation([3.0, -9.0, 17.3])  # 20 deep, its floor 12 mm above the table
    block.difference(bore).export(tmp_path / "block.stl")
    from asmgrasp.cli import main

    args = ["tasks", "import", str(tmp_path / "block.stl"), "--units", "mm", "--part", str(write_part(part, tmp_path))]
    assert main([*args, "--axis=-y", "--out", str(tmp_path / "t")]) == 0
    seat = json.loads((tmp_path / "t" / "task.json").read_text())["seat"]
    assert np.allclose(seat["frame_in_file"][:3], [3.0, -20.0, 17.0], atol=0.01) and seat["axis"] == [0.0, -1.0, 0.0]
    assert abs(seat["frame"][3] - 3 * math.pi / 2) < 1e-6 and abs(seat["part_pose"][3]) < 1e-6  # the shaft as it lay
    assert abs(seat["clearance"] * 1e3 - 0.3) < 0.02 and abs(seat["depth"] * 1e3 - 20.0) < 0.05
    task = load_task(tmp_path / "t")
    assert simulated_clearance(list(task.fixture(part).pieces), part, task.spec) > 0.00028
    top_down = load_mesh_part(tmp_path / "block.stl", "shape", insertion_frame=(0.0, 0.0, 0.0), units="mm", decompose="slice")[0]
    assert simulated_clearance(list(top_down.pieces), part, task.spec) < 0  # stepped: the shaft would catch on them
