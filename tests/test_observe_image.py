"""The in-hand view from a real image (issue 37): ``asmgrasp observe`` registers a depth image of the
held part as the simulated view does. The data is made here: a plan (``plan --json``), executed in
simulation to the view with the simulated in-hand view (its estimate and the truth kept), and that
view's depth image (the part and the fingers, the simulator's ray cast and noise) written as a
real camera's files: a 16-bit PNG, a BOP ``camera.json`` and the camera's pose in the base frame.
The image's estimate is the simulated view's within 0.1 mm / 0.1 deg and the truth's within the
view's error; the view pose the plan records is where the simulator takes the view; a moved base
frame and a hand held elsewhere give the same estimate; a view without the part is refused with
why; bad input is one line and exit 2."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest
from PIL import Image

from asmgrasp import api
from asmgrasp.cell import default_cell
from asmgrasp.cli import main
from asmgrasp.parts.files import load_part, write_part
from asmgrasp.planner.observe import Observer, displacement_of, prior_pose
from asmgrasp.sim.inhand import InHandView, camera_frame, pinhole, ray_directions, render_in_hand
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.types import Displacement, Pose

#: The cases: a family and the plan's seed (the part: the family's part 0), each a grasp that lifts.
CASES = {"bracket": 1, "gear": 3, "shape": 0}
#: The PNG's depth unit, mm (BOP's depth_scale): 10 um, 0-655 mm.
DEPTH_SCALE_MM = 0.01
#: A made-up base frame: the table's pose in it (x, y, z, qx, qy, qz, qw), turned about a tilted axis.
TURN = (0.31, -0.42, 0.95, *(np.array([0.3, -0.5, 0.4, 0.7]) / np.linalg.norm([0.3, -0.5, 0.4, 0.7])).tolist())


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


class _Seeing(Observer):
    """The simulated view, keeping the trial's result, the part's true pose then and the view of
    the hand with the part taken away (the same rays, noise and placement error: the fingers alone)."""

    def __call__(self, g: Any) -> Displacement:
        out = super().__call__(g)
        self.g, self.truth = g, self.sim.part_pose_now()
        sim, q = self.sim, self.sim.ids.part_qpos
        saved = sim.data.qpos.copy()
        sim.data.qpos[q : q + 3] = [0.0, 0.4, 0.02]  # the part far away on the table
        mujoco.mj_forward(sim.model, sim.data)
        self.empty = render_in_hand(sim, self.in_use, np.random.default_rng([self.seed, 0x1A4D]))
        sim.data.qpos[:] = saved
        mujoco.mj_forward(sim.model, sim.data)
        return out


def z_depth(view: InHandView, cell: Any) -> np.ndarray:
    """The view's depth image as a real camera gives it: the z coordinate along the optical axis
    (m; 0: no measurement), from the simulated ray lengths."""
    cam = cell.inhand
    frame = camera_frame(cam, float(view.hand[3]))
    along = (ray_directions(cam, frame) @ frame)[:, 2]
    length = view.depth.reshape(-1).astype(np.float64)
    return np.where(np.isfinite(length), length * along, 0.0).reshape(cam.pixels, cam.pixels)


def write_png(path: Path, depth: np.ndarray) -> Path:
    """``depth`` (m) as a 16-bit PNG of :data:`DEPTH_SCALE_MM` mm per unit."""
    Image.fromarray(np.round(depth * 1e3 / DEPTH_SCALE_MM).astype(np.uint16)).save(path)
    return path


def camera_files(where: Path, view: InHandView, cell: Any, table: Pose) -> tuple[Path, Path]:
    """The in-hand camera's BOP ``camera.json`` and its pose in the base frame (a JSON 4 x 4):
    where the robot believes it is (the simulated view's points are placed from there too)."""
    k = pinhole(cell.inhand)
    camera = where / "camera.json"
    intrinsics = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height}
    camera.write_text(json.dumps({**intrinsics, "depth_scale": DEPTH_SCALE_MM}))
    in_world = Pose.from_rotation(camera_frame(cell.inhand, float(view.hand[3])), view.camera)
    pose = where / "camera_pose.json"
    pose.write_text(json.dumps({"matrix": table.compose(in_world).matrix().tolist()}))
    return camera, pose


_CASES: dict[str, dict[str, Any]] = {}


def _case(family: str, where: Path) -> dict[str, Any]:
    """A family's case, made once: its part file, ``plan --json``, the plan through the API, the
    simulated view (its estimate, the truth) and the view's files."""
    if family in _CASES:
        return _CASES[family]
    d = where / family
    d.mkdir()
    part_file = write_part(api.generate_part(family, seed=0), d)
    code, out, err = _run(["plan", "--part", str(part_file), "--seed", str(CASES[family]), "--json"])
    assert code == 0, err[-2000:]
    (d / "plan.json").write_text(out)
    plan = json.loads(out)
    part = load_part(part_file)
    planned = api.plan(part, seed=CASES[family])
    assert planned.plan.best.grasp.as_array().tolist() == plan["grasp"]  # the command line's plan
    sim = InsertionSimulator(part, cell=planned.planner.cell)
    seeing = _Seeing(sim, part, planned.plan.estimate, seed=0)
    at = Pose.planar(*planned.pose.position[:2], planned.pose.yaw)  # as the plan's execution drops it
    result = sim.insert(planned.plan.best.grasp, seeing, 0, "exact", at=at)
    assert seeing.view is not None and seeing.last is not None and seeing.last.reason == "ok", seeing.last
    cell = planned.planner.cell
    camera, camera_pose = camera_files(d, seeing.view, cell, Pose((0.0, 0.0, 0.0)))
    case = {
        "dir": d,
        "part_file": part_file,
        "plan_file": d / "plan.json",
        "plan": plan,
        "planned": planned,
        "seeing": seeing,
        "estimate": result.estimate,
        "truth": displacement_of(part, seeing.g, None, seeing.truth),
        "depth": write_png(d / "depth.png", z_depth(seeing.view, cell)),
        "camera": camera,
        "camera_pose": camera_pose,
    }
    _CASES[family] = case
    return case


@pytest.fixture(scope="module")
def where(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("observe_image")


def _observe(case: dict[str, Any], *extra: str, plan: Path | None = None, depth: Path | None = None) -> dict[str, Any]:
    argv = ["observe", "--plan", str(plan or case["plan_file"]), "--depth", str(depth or case["depth"])]
    code, out, err = _run([*argv, "--camera", str(case["camera"]), "--camera-pose", str(case["camera_pose"]), "--json", *extra])
    assert code == 0, err[-2000:]
    return dict(json.loads(out))


def _apart(a: Any, b: Any) -> tuple[float, float]:
    """The distance of two displacements' translations (mm) and of their turns (deg)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return float(np.linalg.norm(d[:3]) * 1e3), abs(math.degrees(math.remainder(float(d[3]), 2 * math.pi)))


@pytest.mark.parametrize("family", list(CASES))
def test_the_real_image_gives_the_simulated_views_estimate(family: str, where: Path) -> None:
    case = _case(family, where)
    seen = _observe(case)
    assert seen["view"] == "ok" and seen["trusted"], seen["view"]
    assert seen["rms_mm"] < 0.7 and seen["inliers"] >= 0.85 and seen["spread_mm"] > 0
    observed = seen["displacement"]["observed"]
    mm, deg = _apart(observed, case["estimate"].as_array())
    assert mm < 0.1 and deg < 0.1, (mm, deg)  # the simulated view's estimate, the same trial
    mm, deg = _apart(observed, case["truth"].as_array())
    assert mm < 0.2 and deg < 0.2, (mm, deg)  # the truth, within the view's error (docs/inhand.md)
    assert seen["displacement"]["predicted"] == case["plan"]["predicted_displacement"]
    assert seen["displacement"]["corrected_by"] == "view"
    # the part's points: about the simulated view's, the fingers' taken out by the gripper's geometry
    assert abs(seen["points"]["part"] - len(case["seeing"].view.points)) <= 0.05 * len(case["seeing"].view.points)
    assert seen["points"]["gripper"] + seen["points"]["elsewhere"] >= case["seeing"].view.finger_rays
    # the corrected insertion is the plan's execution with the simulated view's estimate (within its agreement)
    from asmgrasp.planner.execution import execute
    from asmgrasp.planner.robot import robot_json

    planned = case["planned"]
    cell = planned.planner.cell
    done = execute(planned.part, planned.plan.best.grasp, case["estimate"], planned.pose, cell=cell)
    expected = robot_json(done, cell)["poses"]
    corrected, predicted = seen["insertion"]["corrected"], seen["insertion"]["predicted"]
    for key in ("pre_insertion", "insertion"):
        a, b = np.asarray(corrected[key]["matrix"]), np.asarray(expected[key]["matrix"])
        assert np.abs(a[:3, 3] - b[:3, 3]).max() < 2e-4, key
        assert predicted[key] == case["plan"]["robot"]["poses"][key]
    assert seen["part_pose"]["observed"] is not None and seen["hand_pose"] == case["plan"]["robot"]["view"]["pose"]


def test_the_plan_records_where_the_simulator_takes_the_view(where: Path) -> None:
    case = _case("bracket", where)
    view, robot = case["plan"]["robot"]["view"], case["plan"]["robot"]
    seeing, cell = case["seeing"], case["planned"].planner.cell
    assert view["pose"] == robot["poses"]["lift"]  # the hand where the lift and hold ended
    hand = np.asarray(view["pose"]["matrix"])
    camera = np.asarray(view["camera"]["matrix"])
    assert np.abs(camera[:3, 3] - seeing.view.camera).max() < 1e-12  # the simulated camera, where the robot believes it
    assert np.abs(camera[:3, :3] - camera_frame(cell.inhand, float(seeing.view.hand[3]))).max() < 1e-12
    assert np.abs(hand @ np.asarray(view["camera_in_tool"]["matrix"]) - camera).max() < 1e-12
    assert np.linalg.norm(camera[:3, 3] - hand[:3, 3]) == pytest.approx(cell.inhand.distance, abs=1e-12)
    assert view["intrinsics"] == pinhole(cell.inhand).to_json()
    part = case["planned"].part
    believed = prior_pose(part, seeing.g, None, case["planned"].plan.estimate)  # where the plan predicts the part
    assert np.abs(np.asarray(view["part"]["matrix"]) - believed.matrix()).max() < 1e-12
    assert view["predicted_displacement"] == case["plan"]["predicted_displacement"]
    assert case["plan"]["inputs"]["part_file"] == str(case["part_file"].resolve())


def test_a_moved_base_frame_and_a_hand_held_elsewhere_give_the_same_estimate(where: Path, tmp_path: Path) -> None:
    case = _case("bracket", where)
    first = _observe(case)["displacement"]["observed"]
    # the base frame elsewhere: the plan made in a cell whose table stands at TURN, the camera's pose through it
    cell_file = tmp_path / "moved.toml"
    text = default_cell().to_toml().replace('name = "franka_hand"', 'name = "moved"')
    cell_file.write_text(text + "\n[frames]\ntable = [" + ", ".join(repr(v) for v in TURN) + "]\n")
    code, out, err = _run(
        ["plan", "--part", str(case["part_file"]), "--seed", str(CASES["bracket"]), "--cell", str(cell_file), "--json"]
    )
    assert code == 0, err[-2000:]
    (tmp_path / "plan.json").write_text(out)
    x, y, z, qx, qy, qz, qw = TURN
    moved = dict(case, camera_pose=tmp_path / "camera_pose.json", plan_file=tmp_path / "plan.json")
    camera_files(tmp_path, case["seeing"].view, default_cell(), Pose((x, y, z), (qw, qx, qy, qz)))
    seen = _observe(moved)
    mm, deg = _apart(seen["displacement"]["observed"], first)
    assert mm < 1e-4 and deg < 1e-4, (mm, deg)
    # the hand held 30 cm away, turned 40 deg: the camera's pose moves with it, the estimate does not
    view = Pose.from_matrix(case["plan"]["robot"]["view"]["pose"]["matrix"])
    hand = Pose.planar(0.3, -0.2, math.radians(40.0), 0.05).compose(view)
    camera = Pose.from_matrix(json.loads(case["camera_pose"].read_text())["matrix"])
    elsewhere = tmp_path / "elsewhere.json"
    elsewhere.write_text(json.dumps({"matrix": hand.compose(view.inverse()).compose(camera).matrix().tolist()}))
    hand_file = tmp_path / "hand.json"
    hand_file.write_text(json.dumps({"matrix": hand.matrix().tolist()}))
    seen = _observe(dict(case, camera_pose=elsewhere), "--hand-pose", str(hand_file))
    mm, deg = _apart(seen["displacement"]["observed"], first)
    assert mm < 1e-4 and deg < 1e-4, (mm, deg)
    observed_part = Pose.from_matrix(seen["part_pose"]["observed"]["matrix"])
    assert np.linalg.norm(np.asarray(observed_part.position) - np.asarray(view.position)) > 0.25  # seen where the hand was


def test_a_camera_placed_off_is_read_against_the_fingers_it_sees(where: Path, tmp_path: Path) -> None:
    """The camera's pose given 0.8 mm off where it was (a hand placed at the view pose with that
    error, or a calibration so far off): every point of the image moves with it, the fingers seen
    are registered to the gripper's boxes, and the estimate is the one from the true pose."""
    case = _case("gear", where)
    first = _observe(case)
    off = np.array([0.0005, -0.0004, 0.0005])
    matrix = np.asarray(json.loads(case["camera_pose"].read_text())["matrix"])
    matrix[:3, 3] += off
    moved = tmp_path / "camera_pose_off.json"
    moved.write_text(json.dumps({"matrix": matrix.tolist()}))
    seen = _observe(dict(case, camera_pose=moved))
    assert seen["view"] == "ok", seen["view"]
    assert seen["fingers"]["pinned"] == 3, seen["fingers"]
    np.testing.assert_allclose(
        np.asarray(seen["fingers"]["shift_mm"]) * 1e-3, -off + np.asarray(first["fingers"]["shift_mm"]) * 1e-3, atol=5e-5
    )
    mm, deg = _apart(seen["displacement"]["observed"], first["displacement"]["observed"])
    assert mm < 0.05 and deg < 0.05, (mm, deg)


def test_a_view_that_cannot_be_trusted_is_refused_and_says_why(where: Path, tmp_path: Path) -> None:
    case = _case("bracket", where)
    seeing, cell = case["seeing"], case["planned"].planner.cell
    full, fingers = z_depth(seeing.view, cell), z_depth(seeing.empty, cell)
    part = (full > 0) & ~np.isclose(full, fingers)  # the pixels on the part
    assert part.sum() > 500 and (fingers > 0).sum() > 500
    few = np.where(part, 0.0, full)
    keep = np.flatnonzero(part)[:: max(1, part.sum() // 40)][:40]
    few.reshape(-1)[keep] = full.reshape(-1)[keep]  # 40 of the part's pixels left
    seen = _observe(case, depth=write_png(tmp_path / "few.png", few))
    assert not seen["trusted"] and seen["view"] == "40 points of the part in view (at least 80)", seen["view"]
    assert seen["displacement"]["observed"] is None and seen["displacement"]["corrected_by"].startswith("prediction")
    assert seen["insertion"]["corrected"] == seen["insertion"]["predicted"]  # the prediction kept, as the simulated view does
    rough = np.where(part, full + np.random.default_rng(0).normal(0.0, 0.0015, full.shape), full)  # 1.5 mm of noise
    seen = _observe(case, depth=write_png(tmp_path / "rough.png", rough))
    assert not seen["trusted"] and seen["view"].startswith("the registered mesh explains"), seen["view"]
    assert seen["rms_mm"] is not None and seen["inliers"] is not None
    argv = ["observe", "--plan", str(case["plan_file"]), "--depth", str(tmp_path / "few.png"), "--camera", str(case["camera"])]
    code, out, _ = _run([*argv, "--camera-pose", str(case["camera_pose"])])
    assert code == 0 and "refused: 40 points of the part in view" in out and "corrected by the prediction" in out


def _bad_inputs(case: dict[str, Any], d: Path) -> dict[str, tuple[list[str], str]]:
    """Each bad input: the arguments that change and what the one line says."""
    fingers = write_png(d / "fingers.png", z_depth(case["seeing"].empty, case["planned"].planner.cell))
    Image.fromarray(np.full((90, 96), 15000, dtype=np.uint16)).save(d / "small.png")
    scaled = np.eye(4)
    scaled[:3, :3] *= 1.01
    (d / "scaled.json").write_text(json.dumps({"matrix": scaled.tolist()}))
    (d / "other.json").write_text(json.dumps({"hello": 1}))
    (d / "text.json").write_text("not json")
    old = json.loads(case["plan_file"].read_text())
    del old["robot"]["view"]
    (d / "old.json").write_text(json.dumps(old))
    return {
        "another size": (["--depth", str(d / "small.png")], "is 96x90 pixels (width x height) but its camera's image is 96x96"),
        "no part in view": (["--depth", str(fingers)], "no point of the depth image is the part's"),
        "camera pose not a rotation": (
            ["--camera-pose", str(d / "scaled.json")],
            "--camera-pose's rotation block is not a rotation",
        ),
        "hand pose not a rotation": (
            ["--hand-pose", "0,0,0.5,0,0,0,2"],
            "--hand-pose's quaternion qx,qy,qz,qw is not a rotation",
        ),
        "not a plan": (["--plan", str(d / "other.json")], "not a plan: expected asmgrasp plan --json's object"),
        "not JSON": (["--plan", str(d / "text.json")], "is not JSON"),
        "a plan without its view": (["--plan", str(d / "old.json")], "the plan has no in-hand view pose"),
    }


def test_bad_input_is_one_line_and_exit_2_and_nothing_written(where: Path, tmp_path: Path) -> None:
    case = _case("bracket", where)
    for name, (change, message) in _bad_inputs(case, tmp_path).items():
        given = {
            "--plan": str(case["plan_file"]),
            "--depth": str(case["depth"]),
            "--camera": str(case["camera"]),
            "--camera-pose": str(case["camera_pose"]),
        }
        given.update(dict(zip(change[::2], change[1::2], strict=True)))
        before = sorted(p.name for p in tmp_path.iterdir())
        code, out, err = _run(["observe", *(v for kv in given.items() for v in kv), "--json"])
        assert code == 2 and out == "", (name, code, out)
        assert len(err.strip().splitlines()) == 1 and message in err, (name, err)
        assert sorted(p.name for p in tmp_path.iterdir()) == before, name


def test_the_api_gives_the_command_lines_answer(where: Path) -> None:
    case = _case("gear", where)
    seen = _observe(case)
    camera = Pose.from_matrix(json.loads(case["camera_pose"].read_text())["matrix"])
    from_planned = api.observe_image(case["planned"], str(case["depth"]), str(case["camera"]), camera)
    from_json = api.observe_image(case["plan"], str(case["depth"]), str(case["camera"]), camera.xyz_quat_xyzw())
    for answer in (from_planned, from_json):
        assert answer.estimate.reason == "ok" and answer.observed is not None
        assert np.abs(answer.observed.as_array() - np.asarray(seen["displacement"]["observed"])).max() < 1e-9
    answer = from_json.to_json()["insertion"]
    for which in ("corrected", "predicted"):  # the camera pose as x, y, z, quaternion: the same within rounding
        for key in ("pre_insertion", "insertion"):
            a, b = np.asarray(answer[which][key]["matrix"]), np.asarray(seen["insertion"][which][key]["matrix"])
            assert np.abs(a - b).max() < 1e-6, (which, key)


def test_the_plan_records_what_reloads_its_part(where: Path, tmp_path: Path) -> None:
    """A plan of a mesh reloads the mesh with its options (the same part, by digest); a part file
    changed since the plan was made is refused in one line."""
    import trimesh

    from asmgrasp.planner.plan_record import part_digest, plan_record

    part = api.generate_part("bracket", seed=0)
    trimesh.Trimesh(part.mesh.vertices * 1e3, part.mesh.faces).export(tmp_path / "bracket.stl")
    code, out, err = _run(["plan", "--mesh", str(tmp_path / "bracket.stl"), "--family", "bracket", "--units", "mm", "--json"])
    assert code == 0, err[-2000:]
    plan = json.loads(out.strip().splitlines()[-1])
    inputs = plan["inputs"]
    assert inputs["mesh"] == str((tmp_path / "bracket.stl").resolve()) and inputs["mesh_options"]["units"] == "mm"
    record = plan_record(plan)
    assert part_digest(record.part) == inputs["digest"] and record.part.name == plan["part"] == "bracket"
    case = _case("bracket", where)
    changed = tmp_path / "changed"
    changed.mkdir()
    moved = write_part(api.generate_part("bracket", seed=0, index=1), changed)
    stale = json.loads(case["plan_file"].read_text())
    stale["inputs"]["part_file"] = str(moved)
    (tmp_path / "stale.json").write_text(json.dumps(stale))
    argv = ["observe", "--plan", str(tmp_path / "stale.json"), "--depth", str(case["depth"]), "--camera", str(case["camera"])]
    code, out, err = _run([*argv, "--camera-pose", str(case["camera_pose"])])
    assert code == 2 and out == "" and "has changed since the plan was made" in err and len(err.strip().splitlines()) == 1
