"""A plan's poses in the robot's base frame: what a controller executes (docs/robot.md).

The poses come from the plan executed in simulation (:mod:`asmgrasp.planner.execution`: the hand
where the simulator reached, closed and lifted, and the insertion's commanded carry, lower and push
targets), each mapped to the robot's base frame through the cell's frames
(:class:`asmgrasp.cell.frames.Frames`):

* the grasp, its approach and the lift happen on the table: ``base_T_hand = table o world_T_hand``;
* the insertion happens at the fixture: ``base_T_hand = fixture o sim_fixture^-1 o world_T_hand``,
  ``sim_fixture`` being where the simulator puts it (``FIXTURE_ORIGIN`` in the world, or farther
  along x for a fixture long enough to reach the grasp area otherwise: then the JSON's
  ``sim_fixture`` says where), so the real fixture may stand anywhere (the defaults: where the
  simulator puts it, through the table);
* the hand's frame (the simulator's: origin between the pads' centres, y the closing axis, z up)
  becomes the cell's TCP (:func:`tcp_in_hand`), and with a flange-to-TCP transform ``tcp`` (the
  user's ``--tcp``) the flange pose that puts the TCP there: ``base_T_flange = base_T_tcp o tcp^-1``.

The in-hand view (:func:`view_json`) is taken where the lift and hold ended (through the table's
frame, as the lift): the TCP's pose there, the in-hand camera where the simulator puts it (its pose
in the base frame and in the tool's frame) and the part's pose the plan predicts there
(``asmgrasp observe`` registers a real image of it: :mod:`asmgrasp.planner.observe_image`).

A pose is given as a 4 x 4 matrix (rows; child to parent: ``p_base = M p_tool``; metres) and as
``[x, y, z, qx, qy, qz, qw]`` (ROS's order). The part's world pose is an input: the plan's (where it
lay), or a located one (:func:`part_in_world`: a pose in a camera's frame, OpenCV axes, and the
camera's pose in the base frame).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from asmgrasp.cell import Cell, InHandCamera, get_cell
from asmgrasp.cell.frames import QUATERNION_TOLERANCE, Frames, axis_vector
from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import FIXTURE_ORIGIN
from asmgrasp.planner.execution import Execution, Move, execute
from asmgrasp.types import Pose

#: The poses a plan gives a controller, in the order it executes them.
ORDER = ("pre_grasp", "grasp", "lift", "pre_insertion", "insertion")
#: The farthest a flange-to-TCP transform may move the TCP (m): farther is a unit mistaken (mm).
MAX_TCP_OFFSET = 1.0
#: Where the simulator puts an assembly fixture's frame (world): the fixture's default in the cell.
SIM_FIXTURE = Pose(FIXTURE_ORIGIN)
#: What the poses are, in words.
UNITS = "m; matrix: 4 x 4 rows, child to parent (p_base = M p_tool); xyz_quat_xyzw: x, y, z, qx, qy, qz, qw"


def pose_from_values(values: Any, name: str) -> Pose:
    """A pose from 7 numbers x, y, z, qx, qy, qz, qw (the quaternion within 1e-3 of unit norm, then
    normalised: a typed one's rounding) or a 4 x 4 (3 x 4) matrix of rows, checked a rotation
    (:meth:`Pose.from_matrix`); InputError naming ``name``."""
    if isinstance(values, Pose):
        return values
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be x,y,z,qx,qy,qz,qw or a 4 x 4 matrix of rows, got {str(values)[:80]}") from None
    if arr.ndim == 2:
        return Pose.from_matrix(arr, name)
    if arr.shape != (7,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be 7 finite numbers x,y,z,qx,qy,qz,qw or a 4 x 4 matrix, got {str(values)[:80]}")
    norm = float(np.linalg.norm(arr[3:]))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise InputError(
            f"{name}'s quaternion qx,qy,qz,qw is not a rotation: its norm is {norm:.6g}; "
            f"expected 1 (within {QUATERNION_TOLERANCE})"
        )
    q = arr[3:] / norm
    return Pose(tuple(arr[:3]), (q[3], q[0], q[1], q[2]))


def check_tcp(tcp: Any, name: str = "tcp") -> Pose:
    """A flange-to-TCP transform (see :func:`pose_from_values`), its TCP at most
    :data:`MAX_TCP_OFFSET` from the flange."""
    pose = pose_from_values(tcp, name)
    reach = float(np.linalg.norm(pose.position))
    if reach > MAX_TCP_OFFSET:
        raise InputError(
            f"{name} puts the TCP {reach:.4g} m from the flange; expected at most {MAX_TCP_OFFSET:g} m (metres, not mm)"
        )
    return pose


def table_pose(frames: Frames) -> Pose:
    """The table (world) frame in the robot base frame."""
    return pose_from_values(frames.table, "cell.frames.table")


def fixture_pose(frames: Frames, sim_fixture: Pose = SIM_FIXTURE) -> Pose:
    """The fixture's frame in the robot base frame (default: where the simulator puts it,
    ``sim_fixture`` in the world, through the table)."""
    if frames.fixture is None:
        return table_pose(frames).compose(sim_fixture)
    return pose_from_values(frames.fixture, "cell.frames.fixture")


def tcp_in_hand(frames: Frames, gripper: Any) -> Pose:
    """The TCP in the simulator's hand frame: its approach axis along the hand's -z (down, to the
    fingertips), its closing axis along the hand's y, the third completing a right-handed frame; its
    origin at the pads' centres or ``pad_height / 2`` lower (``fingertips``)."""
    a, c = np.asarray(axis_vector(frames.approach_axis)), np.asarray(axis_vector(frames.closing_axis))
    in_tcp = np.column_stack([a, c, np.cross(a, c)])
    in_hand = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], np.cross([0.0, 0.0, -1.0], [0.0, 1.0, 0.0])])
    depth = gripper.pad_height / 2 if frames.tcp_origin == "fingertips" else 0.0
    return Pose.from_rotation(in_hand @ in_tcp.T, [0.0, 0.0, -depth])


def flange_of(tcp_pose: Pose, tcp: Pose) -> Pose:
    """The flange pose that puts the TCP at ``tcp_pose``, for the flange-to-TCP transform ``tcp``."""
    return tcp_pose.compose(tcp.inverse())


def tcp_of(flange_pose: Pose, tcp: Pose) -> Pose:
    """The TCP pose of the flange at ``flange_pose`` (:func:`flange_of` inverted)."""
    return flange_pose.compose(tcp)


def part_in_world(in_camera: Pose, camera: Pose, frames: Frames) -> Pose:
    """A located part's world pose: ``in_camera`` its pose in a camera's frame (OpenCV axes: x
    right, y down, z forward), ``camera`` the camera's pose in the robot base frame."""
    return table_pose(frames).inverse().compose(camera.compose(in_camera))


def to_base(hand: Pose, through: Pose, tool: Pose, tcp: Pose | None) -> Pose:
    """A simulator hand pose (world) as the robot's TCP pose (``tcp`` None) or flange pose in the
    base frame; ``through`` maps the simulated world to the base (the table's or the fixture's)."""
    at = through.compose(hand).compose(tool)
    return at if tcp is None else flange_of(at, tcp)


def to_hand(pose: Pose, through: Pose, tool: Pose, tcp: Pose | None) -> Pose:
    """:func:`to_base` inverted: the simulator hand pose (world) of a base-frame TCP or flange pose."""
    at = pose if tcp is None else tcp_of(pose, tcp)
    return through.inverse().compose(at).compose(tool.inverse())


def pose_json(pose: Pose) -> dict[str, Any]:
    """A pose as the JSON gives it: its 4 x 4 matrix (rows) and x, y, z, qx, qy, qz, qw."""
    return {"matrix": (pose.matrix() + 0.0).tolist(), "xyz_quat_xyzw": [v + 0.0 for v in pose.xyz_quat_xyzw()]}  # no -0.0


def _move_json(move: Move, base: Any) -> dict[str, Any]:
    return {"move": move.kind, "pose": pose_json(base(move.hand)), "force": move.force}


def camera_in_hand(camera: InHandCamera) -> Pose:
    """The in-hand camera's pose (OpenCV axes: x right, y down, z along its view) in the
    simulator's hand frame at the view, as :mod:`asmgrasp.sim.inhand` puts it: ``distance`` below
    the grasp point along its axis, which leans ``tilt_deg`` towards ``azimuth_deg``."""
    from asmgrasp.sim.inhand import camera_frame

    frame = camera_frame(camera, 0.0)
    return Pose.from_rotation(frame, -camera.distance * frame[:, 2])


def view_json(done: Execution, cell: Cell, table: Pose, tool: Pose, tcp: Pose | None) -> dict[str, Any] | None:
    """The in-hand view of an executed plan in the base frame (None when nothing was lifted): the
    TCP's (or flange's) pose there (the end of the hold), the in-hand camera where the simulator
    puts it and its pose in the tool's frame (so that a camera standing elsewhere gives the view
    pose: ``camera o camera_in_tool^-1``), the fingers' opening, and the part's pose the plan
    predicts there (where it lay, moved with the hand and by the predicted displacement)."""
    if done.view_part is None:
        return None
    from asmgrasp.sim.inhand import pinhole

    at = to_base(done.lift, table, tool, tcp)
    inhand = done.view_camera or cell.inhand  # as it is presented this part (a small part nearer)
    camera = table.compose(done.lift).compose(camera_in_hand(inhand))
    return {
        "pose": pose_json(at),
        "camera": pose_json(camera),
        "camera_in_tool": pose_json(at.inverse().compose(camera)),
        "intrinsics": pinhole(inhand).to_json(),
        "camera_settings": {"distance": inhand.distance, "tilt_deg": inhand.tilt_deg, "azimuth_deg": inhand.azimuth_deg},
        "opening": done.view_opening,
        "part": pose_json(table.compose(done.view_part)),
        "predicted_displacement": None if done.estimate is None else done.estimate.as_array().tolist(),
        "frame": (
            "pose: the hand where the lift and hold ended, the part held over the in-hand camera; camera: OpenCV axes "
            "(x right, y down, z forward); part: the part frame as the plan predicts it there; opening: m between the pads"
        ),
    }


def robot_json(done: Execution, cell: Cell, tcp: Pose | None = None) -> dict[str, Any]:
    """The JSON of an executed plan's poses in ``cell``'s base frame (see the module docstring)."""
    frames = cell.frames
    tool = tcp_in_hand(frames, cell.gripper)
    sim_fixture = Pose(done.fixture_origin)
    table, fixture = table_pose(frames), fixture_pose(frames, sim_fixture)
    at_fixture = fixture.compose(sim_fixture.inverse())

    def on_table(hand: Pose) -> Pose:
        return to_base(hand, table, tool, tcp)

    def at_target(hand: Pose) -> Pose:
        return to_base(hand, at_fixture, tool, tcp)

    first = done.targets[0] if done.targets else None
    poses = {
        "pre_grasp": pose_json(on_table(done.pre_grasp)),
        "grasp": pose_json(on_table(done.grasp)),
        "lift": pose_json(on_table(done.lift)),
        "pre_insertion": None if first is None else pose_json(at_target(first.pre_insertion)),
        "insertion": None if first is None else pose_json(at_target(first.insertion)),
    }
    where = {**pose_json(sim_fixture), "frame": "the simulated fixture in the world"}
    moved = {} if sim_fixture == SIM_FIXTURE else {"sim_fixture": where}  # said only where it is not FIXTURE_ORIGIN
    return {
        **moved,
        "frame": frames.base_frame,
        "of": "flange" if tcp is not None else "tcp",
        "tcp_offset": None if tcp is None else {**pose_json(tcp), "frame": "flange to TCP"},
        "tool_frame": {
            "approach_axis": frames.approach_axis,
            "closing_axis": frames.closing_axis,
            "tcp_origin": frames.tcp_origin,
            "text": frames.tool_text(),
        },
        "order": list(ORDER),
        "poses": poses,
        "reached": pose_json(on_table(done.reached)),
        "target": None if first is None else first.target,
        "gripper": {
            "approach": done.approach,
            "pre_grasp_opening": done.pre_grasp_opening,
            "closed_opening": done.closed_opening,
            "max_opening": cell.gripper.max_opening,
            "grip_force": cell.gripper.grip_force,
            "units": "m between the pads' inner faces; N per pad",
        },
        "targets": [
            {"target": t.target, "id": t.id, "success": t.success, "moves": [_move_json(m, at_target) for m in t.moves]}
            for t in done.targets
        ],
        "lifted": done.lifted,
        "view": view_json(done, cell, table, tool, tcp),
        "part_pose": {
            "world": done.part_pose.xyz_quat_xyzw(),
            "base": table.compose(done.part_pose).xyz_quat_xyzw(),
            "settled_world": done.settled.xyz_quat_xyzw(),
            "frame": "the part frame in the world (table) and base frames; executed lying at its x, y and yaw",
        },
        "frames": {"table": table.xyz_quat_xyzw(), "fixture": fixture.xyz_quat_xyzw()},
        "source": (
            "the plan executed in simulation (noise exact): the hand's commanded grasp (reached: where it stood when "
            "the close began; a guarded approach stops at the first contact), where it lifted, the insertion's commanded "
            "carry, lower and push; the first target the task attempts (targets: each one)"
        ),
        "units": UNITS,
    }


def robot_poses(
    planned: Any, *, cell: Cell | str | None = None, tcp: Any = None, part_pose: Pose | None = None, task: Any = None
) -> dict[str, Any]:
    """``planned``'s (:class:`asmgrasp.planner.run.Planned`) pre-grasp, grasp, lift, pre-insertion
    and insertion in the robot's base frame of ``cell`` (default: the plan's), of the TCP or, with
    ``tcp`` (a flange-to-TCP transform: a :class:`Pose`, x, y, z, qx, qy, qz, qw or a 4 x 4), of the
    flange; the part lying at the world ``part_pose`` (default: where it was planned), inserted into
    ``task``'s assembly (default: the part's task's fixture)."""
    the_cell = planned.planner.cell if cell is None else get_cell(cell)
    offset = None if tcp is None else check_tcp(tcp)
    where = planned.pose if part_pose is None else part_pose
    done = execute(planned.part, planned.plan.best.grasp, planned.plan.estimate, where, cell=the_cell, task=task)
    return robot_json(done, the_cell, offset)


def hand_of(robot: dict[str, Any], given: dict[str, Any], cell: Cell, *, at_fixture: bool) -> Pose:
    """The simulator hand pose (world) of one base-frame pose of a plan JSON's ``robot`` (its
    ``matrix``): :func:`robot_json` inverted through ``cell``'s frames, a flange pose through the
    JSON's own ``tcp_offset``; ``at_fixture``: an insertion's pose (through the fixture's frame),
    else the grasp's (through the table's)."""
    frames = cell.frames
    offset = robot.get("tcp_offset")
    tcp = None if offset is None else Pose.from_matrix(offset["matrix"], "tcp_offset")
    moved = robot.get("sim_fixture")
    sim_fixture = SIM_FIXTURE if moved is None else Pose.from_matrix(moved["matrix"], "sim_fixture")
    through = fixture_pose(frames, sim_fixture).compose(sim_fixture.inverse()) if at_fixture else table_pose(frames)
    return to_hand(Pose.from_matrix(given["matrix"], "pose"), through, tcp_in_hand(frames, cell.gripper), tcp)
