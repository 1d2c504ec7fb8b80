"""Poses a controller can execute (issue 37): ``plan --json``'s ``robot`` poses, in the robot's base
frame, executed in simulation from the JSON alone reach the insertion the internal plan/insert path
reaches; a camera pose and a TCP offset round-trip; a bad ``--tcp`` is refused in one line; a cell's
``[frames]`` moves every pose by exactly its transform; the ROS 2 example turns a plan into
messages."""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asmgrasp import api
from asmgrasp.cell import default_cell, get_cell, load_cell_file
from asmgrasp.cell.frames import Frames
from asmgrasp.cli import main
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.parts.files import load_part, write_part
from asmgrasp.planner.robot import flange_of, hand_of, part_in_world, tcp_of
from asmgrasp.types import Pose

ROOT = Path(__file__).resolve().parents[1]
#: The parts the execution is checked on: a bracket into its corner (carry, lower, push, release) and
#: a gear onto the pegs (carry and lower, one attempt per peg: all six at seed 5, the last missing),
#: at seeds whose plan lifts. The JSON's execution drops the part again where the plan saw it lying;
#: at some seeds (3 and 7 with the paper run's networks) it settles a few microns apart and the lift
#: ends 0.03-0.08 mm off, enough to decide the tightest peg the other way: not a question of frames.
CASES = {"bracket": 1, "gear": 5}
#: A made-up transform: a turn about a tilted axis and a translation (x, y, z, qx, qy, qz, qw).
TURN = (0.31, -0.42, 0.95, *(np.array([0.3, -0.5, 0.4, 0.7]) / np.linalg.norm([0.3, -0.5, 0.4, 0.7])).tolist())
#: A made-up flange-to-TCP transform: 10 cm out along a tilted axis, turned.
TCP_OFFSET = (0.012, -0.021, 0.1034, *(np.array([0.1, 0.2, -0.3, 0.9]) / np.linalg.norm([0.1, 0.2, -0.3, 0.9])).tolist())


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def _plan(part: Path, family: str, *extra: str) -> dict[str, Any]:
    code, out, err = _run(["plan", "--part", str(part), "--family", family, "--seed", str(CASES[family]), "--json", *extra])
    assert code == 0, err[-2000:]
    return dict(json.loads(out.strip().splitlines()[-1]))


@pytest.fixture(scope="module")
def parts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    where = tmp_path_factory.mktemp("parts")
    return {family: write_part(api.generate_part(family, seed=0), where) for family in CASES}


@pytest.fixture(scope="module")
def plans(parts: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Each case's ``plan --json``, written to a file as a user would keep it."""
    where = tmp_path_factory.mktemp("plans")
    out = {}
    for family, part in parts.items():
        out[family] = where / f"{family}.json"
        out[family].write_text(json.dumps(_plan(part, family)))
    return out


@pytest.fixture(scope="module")
def planned(parts: dict[str, Path]) -> Any:
    """The bracket's plan through the API, from its part file (the command line's plan)."""
    return api.plan(load_part(parts["bracket"]), seed=CASES["bracket"])


def _executed_from_the_json(plan: dict[str, Any], part_file: Path) -> tuple[np.ndarray, str, float]:
    """The plan's base-frame poses driven in simulation, as a controller would drive them, knowing
    only the JSON (and the part's file): the hand to the grasp, closed, lifted, carried to the last
    target's pre-insertion, lowered (and pushed, released) to its insertion. Returns the part's
    insertion frame at the end (world), the target, and how far the lift ended from the JSON's (m)."""
    from asmgrasp.sim.insert import InsertionSimulator

    robot, cell, part = plan["robot"], get_cell(plan["cell"]["name"]), load_part(part_file)
    x, y, z, qx, qy, qz, qw = robot["part_pose"]["world"]
    lying = Pose((x, y, z), (qw, qx, qy, qz))
    sim = InsertionSimulator(part, cell=cell)
    sim.table_view(0, "exact", at=Pose.planar(x, y, lying.yaw))
    hand = {k: hand_of(robot, robot["poses"][k], cell, at_fixture=False) for k in ("pre_grasp", "grasp", "lift")}
    for h in hand.values():  # a hand the simulator can hold: level, turned about the vertical only
        assert abs(h.rotation_matrix()[2, 2] - 1.0) < 1e-12
    pre, grasp = np.asarray(hand["pre_grasp"].position), np.asarray(hand["grasp"].position)
    assert np.abs(pre[:2] - grasp[:2]).max() < 1e-12 and pre[2] >= grasp[2]  # straight above it
    assert abs(hand["pre_grasp"].yaw - hand["grasp"].yaw) < 1e-12
    sim.hand.reach(sim.part_pose_now(), grasp[0], grasp[1], grasp[2], hand["grasp"].yaw + math.pi / 2)  # y: the closing axis
    sim.hand.close()
    sim.hand.lift_and_hold()
    lift_off = float(np.linalg.norm(sim.hand_pose()[:3] - np.asarray(hand["lift"].position)))
    last = robot["targets"][-1]
    sim.motions.begin_attempt()
    at = None
    for move in last["moves"]:
        h = hand_of(robot, move["pose"], cell, at_fixture=True)
        goal = np.asarray(h.position)
        if move["move"] == "carry":
            sim.motions.carry(goal, h.yaw)
            at = goal
        elif move["move"] == "lower":
            sim.motions.lower(float(goal[2]))
        elif move["move"] == "push":
            assert at is not None
            step = goal[:2] - at[:2]
            sim.motions.push(step / np.linalg.norm(step), float(np.linalg.norm(step)))
        else:
            sim.motions.release()
    return sim.true_frame()[0], last["target"], lift_off


@pytest.mark.parametrize("family", sorted(CASES))
def test_the_json_poses_executed_in_simulation_reach_the_internal_insertion(
    family: str, parts: dict[str, Path], plans: dict[str, Path]
) -> None:
    """Within 0.1 mm (the part's insertion frame), as the issue asks; in fact within microns: the
    poses are the simulator's own, there and back through the frames."""
    plan = json.loads(plans[family].read_text())
    robot = plan["robot"]
    assert robot["frame"] == "base_link" and robot["of"] == "tcp" and robot["order"] == list(robot["poses"])
    assert robot["lifted"] and all(robot["poses"][k] is not None for k in robot["order"])
    # the internal path: the same plan, executed by api.insert without execution noise
    part = load_part(parts[family])
    planned = api.plan(part, seed=CASES[family])
    assert planned.plan.best.grasp.as_array().tolist() == plan["grasp"]
    internal = api.insert(planned, seed=CASES[family], noise="exact")
    final = internal.snapshots.get("released", internal.snapshots["inserted"])
    want = final["part"].apply(np.asarray(part.insertion_frame.position))
    got, target, lift_off = _executed_from_the_json(plan, parts[family])
    assert target == internal.attempts[-1].target
    difference = float(np.linalg.norm(got - want))
    print(f"{family}: the JSON's poses executed reach the internal insertion within {difference * 1e3:.6f} mm")
    assert difference < 1e-4
    assert lift_off < 1e-4
    # the first target's insertion is the top-level one, and it is what the last guarded move commanded
    first = robot["targets"][0]
    guarded = [m for m in first["moves"] if m["move"] in ("lower", "push")]
    assert robot["poses"]["insertion"] == guarded[-1]["pose"] and robot["poses"]["pre_insertion"] == first["moves"][0]["pose"]


def test_a_camera_pose_and_a_tcp_offset_round_trip_exactly(plans: dict[str, Path], planned: Any, tmp_path: Path) -> None:
    from asmgrasp.cli.inputs import parse_transform

    x, y, z, qx, qy, qz, qw = TURN
    camera = Pose((x, y, z), (qw, qx, qy, qz))  # the camera in the base frame (OpenCV axes)
    again = Pose.from_matrix(camera.matrix())
    assert np.abs(again.matrix() - camera.matrix()).max() < 1e-15
    assert np.abs(np.asarray(again.xyz_quat_xyzw()) - np.asarray(TURN)).max() < 1e-15
    frames = Frames(table=(0.1, -0.2, 0.05, 0.0, 0.0, math.sin(0.3), math.cos(0.3)))
    part = Pose.planar(0.02, -0.01, 0.7)  # in the world
    table = Pose((0.1, -0.2, 0.05), (math.cos(0.3), 0.0, 0.0, math.sin(0.3)))
    in_camera = camera.inverse().compose(table).compose(part)  # what a camera would see
    back = part_in_world(in_camera, camera, frames)
    assert np.abs(back.matrix() - part.matrix()).max() < 1e-14
    # the flange-to-TCP transform inverted, inline and from a file of its 4 x 4
    tcp = parse_transform("--tcp", ",".join(repr(v) for v in TCP_OFFSET))
    (tmp_path / "tcp.json").write_text(json.dumps(tcp.matrix().tolist()))
    assert np.abs(parse_transform("--tcp", str(tmp_path / "tcp.json")).matrix() - tcp.matrix()).max() < 1e-15
    for pose in (camera, part, Pose.planar(0.4, 0.1, -2.0, 0.3)):
        assert np.abs(tcp_of(flange_of(pose, tcp), tcp).matrix() - pose.matrix()).max() < 1e-14
        assert np.abs(flange_of(tcp_of(pose, tcp), tcp).matrix() - pose.matrix()).max() < 1e-14
    # a plan's flange poses put the TCP exactly on its TCP poses
    robot = json.loads(plans["bracket"].read_text())["robot"]
    assert api.robot_poses(planned) == robot  # the API's are the command line's
    flange = api.robot_poses(planned, tcp=TCP_OFFSET)
    assert flange["of"] == "flange" and flange["tcp_offset"]["xyz_quat_xyzw"] == pytest.approx(list(TCP_OFFSET), abs=1e-15)
    for key in robot["order"]:
        put = np.asarray(flange["poses"][key]["matrix"]) @ tcp.matrix()
        assert np.abs(put - np.asarray(robot["poses"][key]["matrix"])).max() < 1e-12, key


def test_a_tcp_that_is_not_a_rotation_is_refused_in_one_line(parts: dict[str, Path], tmp_path: Path) -> None:
    scaled = tmp_path / "scaled.json"
    scaled.write_text(json.dumps([[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]]))
    mirrored = tmp_path / "mirrored.json"
    mirrored.write_text(json.dumps({"matrix": [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]]}))
    cases = [
        (str(scaled), "--tcp's rotation block is not a rotation (off orthonormal"),
        (str(mirrored), "--tcp's rotation block is not a rotation (a reflection)"),
        ("0,0,0.1,0,0,0.5,1", "--tcp's quaternion qx,qy,qz,qw is not a rotation: its norm is 1.11803"),
        ("0,0,103.4,0,0,0,1", "--tcp puts the TCP 103.4 m from the flange; expected at most 1 m (metres, not mm)"),
        ("0,0,0.1", "--tcp must be x,y,z,qx,qy,qz,qw"),
    ]
    for given, message in cases:
        code, out, err = _run(["plan", "--part", str(parts["bracket"]), "--family", "bracket", "--json", "--tcp", given])
        lines = [line for line in err.splitlines() if line.strip()]
        assert code == 2 and out == "" and len(lines) == 1 and message in lines[0], (given, err)
    proc = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "plan", "--part", str(parts["bracket"]), "--family", "bracket", "--tcp", str(scaled)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def _matrices(robot: dict[str, Any]) -> list[np.ndarray]:
    poses = [robot["poses"][k]["matrix"] for k in robot["order"]]
    poses += [m["pose"]["matrix"] for t in robot["targets"] for m in t["moves"]]
    return [np.asarray(p) for p in poses]


def test_a_cell_with_a_moved_table_moves_every_pose_by_exactly_that_transform(
    parts: dict[str, Path], plans: dict[str, Path], planned: Any, tmp_path: Path
) -> None:
    cell_file = tmp_path / "moved.toml"
    table = "[" + ", ".join(repr(v) for v in TURN) + "]"
    text = default_cell().to_toml().replace('name = "franka_hand"', 'name = "moved"')
    cell_file.write_text(text + f"\n[frames]\ntable = {table}\n")
    moved_cell = load_cell_file(cell_file)
    assert moved_cell.digest() != default_cell().digest() and moved_cell.frames.table == TURN
    moved = _plan(parts["bracket"], "bracket", "--cell", str(cell_file))["robot"]
    robot = json.loads(plans["bracket"].read_text())["robot"]
    x, y, z, qx, qy, qz, qw = TURN
    transform = Pose((x, y, z), (qw, qx, qy, qz)).matrix()
    for here, there in zip(_matrices(robot), _matrices(moved), strict=True):
        assert np.abs(transform @ here - there).max() < 1e-12
    assert moved["frames"]["fixture"] == pytest.approx(
        Pose((x, y, z), (qw, qx, qy, qz)).compose(Pose((0.6, 0.0, 0.0))).xyz_quat_xyzw(), abs=1e-15
    )
    # a fixture that stands elsewhere moves the insertion's poses only
    there = default_cell().with_values(frames={"fixture": [0.2, 0.5, 0.1, 0.0, 0.0, 1.0, 0.0]})
    shifted = api.robot_poses(planned, cell=there)
    assert shifted["poses"]["grasp"] == robot["poses"]["grasp"] and shifted["poses"]["lift"] == robot["poses"]["lift"]
    turn = Pose((0.2, 0.5, 0.1), (0.0, 0.0, 0.0, 1.0)).compose(Pose((-0.6, 0.0, 0.0))).matrix()
    for key in ("pre_insertion", "insertion"):
        here, there = np.asarray(robot["poses"][key]["matrix"]), np.asarray(shifted["poses"][key]["matrix"])
        assert np.abs(turn @ here - there).max() < 1e-12


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"table": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]}, "cell.frames.table's quaternion [qx, qy, qz, qw] must have unit norm"),
        ({"table": [0.0, 0.0, 0.0, 1.0]}, "cell.frames.table must be 7 numbers [x, y, z, qx, qy, qz, qw]"),
        ({"fixture": [600.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]}, "cell.frames.fixture.x = 600.0 is out of range"),
        ({"closing_axis": "-z"}, "cell.frames.closing_axis '-z' must be perpendicular to approach_axis 'z'"),
        ({"approach_axis": "down"}, "cell.frames.approach_axis must be one of x, y, z, -x, -y, -z"),
        ({"tcp_origin": "flange"}, "cell.frames.tcp_origin must be one of pads, fingertips"),
        ({"camera": [0.0] * 7}, "cell.frames has no key 'camera'"),
    ],
)
def test_a_bad_frames_value_is_refused_in_one_line_naming_the_key(values: dict[str, Any], message: str) -> None:
    data = default_cell().to_json()
    data["frames"] = values
    from asmgrasp.cell import cell_from_dict

    with pytest.raises(ConfigError) as err:
        cell_from_dict(data)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_tool_frame_follows_the_cells_convention() -> None:
    """The default TCP is the hand turned half a turn about its y (z down onto the part, y the
    closing axis); another convention maps its named axes onto the same directions."""
    from asmgrasp.planner.robot import tcp_in_hand

    g = default_cell().gripper
    assert np.abs(tcp_in_hand(Frames(), g).matrix() - np.diag([-1.0, 1.0, -1.0, 1.0])).max() < 1e-15
    other = tcp_in_hand(Frames(approach_axis="x", closing_axis="-z", tcp_origin="fingertips"), g)
    r = other.rotation_matrix()
    assert np.abs(r @ [1.0, 0.0, 0.0] - [0.0, 0.0, -1.0]).max() < 1e-15  # TCP x: down, the approach
    assert np.abs(r @ [0.0, 0.0, -1.0] - [0.0, 1.0, 0.0]).max() < 1e-15  # TCP -z: the closing axis
    assert abs(np.linalg.det(r) - 1.0) < 1e-12 and other.position == (0.0, 0.0, -g.pad_height / 2)


def test_the_default_frames_are_todays_and_leave_the_digest_unchanged(planned: Any) -> None:
    cell = default_cell()
    assert cell.frames == Frames() and "frames" not in cell.to_json()
    written = cell.with_values(frames={"table": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "base_frame": "base_link"})
    assert written.digest() == cell.digest()
    on_its_side = Pose((0.0, 0.0, 0.0), (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0))
    with pytest.raises(InputError, match=r"leans 90.0 deg from lying on its bottom face"):
        api.robot_poses(planned, part_pose=on_its_side)


def test_the_ros2_example_turns_a_plan_into_messages(plans: dict[str, Path]) -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "ros2_messages.py"), str(plans["bracket"])],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout)
    robot = json.loads(plans["bracket"].read_text())["robot"]
    steps = [m["name"] for m in out["messages"]]
    assert steps[:7] == ["open", "pre_grasp", "grasp", "close", "lift", "pre_insertion", "lower"], steps
    assert "release" in steps
    poses = [m for m in out["messages"] if m["type"] == "geometry_msgs/msg/PoseStamped"]
    assert all(m["msg"]["header"]["frame_id"] == robot["frame"] for m in poses)
    grasp = next(m for m in poses if m["name"] == "grasp")["msg"]["pose"]
    x, y, z, qx, qy, qz, qw = robot["poses"]["grasp"]["xyz_quat_xyzw"]
    assert grasp == {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}
    close = next(m for m in out["messages"] if m["name"] == "close")["msg"]
    assert close["command"]["max_effort"] == robot["gripper"]["grip_force"]


def test_the_tool_frame_figure_draws(tmp_path: Path) -> None:
    out = tmp_path / "tool_frame.png"
    script = ROOT / "examples" / "tool_frame_figure.py"
    proc = subprocess.run([sys.executable, str(script), "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
