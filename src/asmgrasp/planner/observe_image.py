"""The in-hand view from a real camera's image: ``asmgrasp observe`` and ``api.observe_image``.

A plan's JSON (``asmgrasp plan --json``) says where the hand holds the part over the in-hand camera
after the lift (``robot.view``: the view pose, the camera where the simulator puts it, the part's
predicted pose there, the fingers' opening). Given the camera's depth image, its intrinsics, its
pose in the robot base frame and where the hand really was (default: the plan's view pose), the
image is taken to points, the part's points kept (within the part's size of its predicted centre,
below the palm, off the fingers: the gripper's boxes at the hand pose and opening, as the simulated
view masks its fingers' rays), and the part's mesh registered to them with the simulated view's
own registration and trust check (:func:`asmgrasp.planner.observe.register`). The registered pose
gives the displacement the insertion corrects by (:func:`~asmgrasp.planner.observe.displacement_at`,
the part taken into the plan's view pose through the hand), and the insertion's poses are executed
again with it (:func:`asmgrasp.planner.execution.execute`); a refused view keeps the prediction.

Frames: the robot base frame (the files' and the answer's); the simulated world (the table's frame,
z up: :func:`asmgrasp.planner.robot.table_pose`), where the registration runs, as the simulated
view's; the camera's OpenCV axes (x right, y down, z forward). SI units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Cell
from asmgrasp.errors import InputError
from asmgrasp.perception.hand import HandFit, fit_hand
from asmgrasp.planner.observe import (
    InHandEstimate,
    ObserveConfig,
    ViewPoints,
    displacement_at,
    estimate_json,
    prior_at,
    register,
)
from asmgrasp.planner.plan_record import PlanRecord
from asmgrasp.planner.robot import pose_from_values, pose_json
from asmgrasp.sim.inhand import Boxes
from asmgrasp.types import Displacement, PinholeCamera, Pose

__all__ = ["ImageConfig", "ImageObservation", "observe_record", "part_points", "read_image"]


@dataclass(frozen=True)
class ImageConfig:
    """Which of the image's points are the part's (m), and the registration (the simulated view's)."""

    finger_margin: float = 0.001  # points this close to a finger's or the palm's box are the gripper's
    reach: float = 0.015  # how far beyond the part's bounding sphere around its predicted centre a point may be
    observe: ObserveConfig = field(default_factory=ObserveConfig)


def gripper_boxes(cell: Cell, opening: float) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The gripper's boxes (centre, half sizes; the simulator's hand frame: y the closing axis, z
    up) with the pads ``opening`` apart, as :mod:`asmgrasp.sim.scene` builds them."""
    g = cell.gripper
    upper = g.finger_length - g.pad_height
    out = []
    for sign in (1.0, -1.0):
        y = sign * (opening / 2 + g.finger_thickness / 2)
        out.append((np.array([0.0, y, 0.0]), np.array([g.pad_width / 2, g.finger_thickness / 2, g.pad_height / 2])))
        centre = np.array([0.0, y + sign * g.finger_recess, g.pad_height / 2 + upper / 2])
        out.append((centre, np.array([g.pad_width / 2, g.finger_thickness / 2, upper / 2])))
    palm = np.asarray(g.palm_half_size, dtype=np.float64)
    out.append((np.array([0.0, 0.0, g.palm_bottom + palm[2]]), palm))
    return out


def part_points(
    world: NDArray[np.float64], hand: Pose, record: PlanRecord, predicted: Pose, cfg: ImageConfig
) -> tuple[NDArray[np.float64], dict[str, int]]:
    """The part's points among an image's ``world`` points: the hand at ``hand`` (world), the part
    predicted at ``predicted``; the others counted (elsewhere: beyond the part's reach from its
    predicted centre; the gripper's: within it, in the gripper's boxes or above the palm's underside)."""
    points, _, counts = _split(world, hand, record, predicted, cfg)
    return points, counts


def _split(
    world: NDArray[np.float64], hand: Pose, record: PlanRecord, predicted: Pose, cfg: ImageConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, int]]:
    """:func:`part_points`, with the points in the gripper's boxes (the fingers and the palm seen:
    what :func:`hand_fit` registers)."""
    part = record.part
    centre = predicted.apply(np.asarray(part.geometric_center))
    near = np.linalg.norm(world - centre, axis=1) <= float(np.linalg.norm(part.size)) / 2 + cfg.reach
    local = hand.inverse().apply(world[near])
    m = cfg.finger_margin
    above = local[:, 2] > record.cell.gripper.palm_bottom - m  # the palm and whatever holds it
    boxed = np.zeros(len(local), dtype=bool)
    for box, half in gripper_boxes(record.cell, record.opening):
        boxed |= np.all(np.abs(local - box) <= half + m, axis=1)
    gripper = above | boxed
    counts = {"part": int((~gripper).sum()), "gripper": int(gripper.sum()), "elsewhere": int((~near).sum())}
    return world[near][~gripper], world[near][boxed], counts


def world_boxes(record: PlanRecord, hand: Pose) -> Boxes:
    """The gripper's boxes (:func:`gripper_boxes`) with the hand at ``hand`` (world)."""
    boxes = gripper_boxes(record.cell, record.opening)
    rot = hand.rotation_matrix()
    return Boxes(
        np.array([hand.apply(c) for c, _ in boxes], dtype=np.float64),
        np.repeat(rot[None], len(boxes), axis=0),
        np.array([h for _, h in boxes], dtype=np.float64),
    )


def hand_fit(
    world: NDArray[np.float64], hand: Pose, record: PlanRecord, predicted: Pose, cfg: ImageConfig
) -> tuple[NDArray[np.float64], dict[str, int], HandFit | None]:
    """The part's points, read against the fingers the image sees (as the simulated view,
    :func:`asmgrasp.planner.observe.against_hand`): the gripper's points registered to its boxes
    at ``hand``, the image's points moved by the fit, and split again there. Without
    ``cfg.observe.hand``: :func:`part_points` as they are, no fit."""
    points, fingers, counts = _split(world, hand, record, predicted, cfg)
    if not cfg.observe.hand:
        return points, counts, None
    fit = fit_hand(fingers, world_boxes(record, hand))
    if not fit.used:
        return points, counts, fit
    points, _, counts = _split(world + fit.shift, hand, record, predicted, cfg)
    return points, counts, fit


@dataclass(frozen=True, eq=False)
class ImageObservation:
    """What a real in-hand image said: the estimate (the check's verdict and numbers), the image's
    points (``counts``), the displacement predicted and observed, the part's poses and the hand's
    (base frame), and the insertion's poses predicted and corrected (the plan's ``robot`` entries)."""

    estimate: InHandEstimate
    counts: dict[str, int]
    predicted: Displacement
    observed: Displacement | None
    hand: dict[str, Any]  # the TCP's (or flange's) pose at the view (base; pose_json), as given or the plan's
    predicted_part: Pose  # base, at ``hand``
    observed_part: Pose | None  # base, at ``hand``
    corrected: dict[str, Any]
    planned: dict[str, Any]
    robot: dict[str, Any] = field(repr=False)
    seconds: dict[str, float] = field(default_factory=dict)
    fingers: HandFit | None = None  # the gripper seen in the image, registered (None: not asked)

    @property
    def displacement(self) -> Displacement:
        """What the insertion is corrected by: the observed displacement, else (refused) the prediction."""
        return self.observed if self.observed is not None else self.predicted

    def to_json(self) -> dict[str, Any]:
        return {
            **estimate_json(self.estimate),
            "points": {**self.counts, "registered": self.estimate.points},
            "displacement": {
                "predicted": self.predicted.as_array().tolist(),
                "observed": None if self.observed is None else self.observed.as_array().tolist(),
                "corrected_by": "view" if self.observed is not None else "prediction (the view was refused)",
            },
            "hand_pose": self.hand,
            "fingers": None if self.fingers is None else self.fingers.to_json(),
            "part_pose": {
                "predicted": pose_json(self.predicted_part),
                "observed": None if self.observed_part is None else pose_json(self.observed_part),
            },
            "insertion": {"corrected": self.corrected, "predicted": self.planned},
            "frame": self.robot["frame"],
            "of": self.robot["of"],
            "seconds": self.seconds,
            "units": (
                "m, rad; displacement: dx, dy, dz (world-aligned), dtheta; poses: the base frame (matrix: 4 x 4 rows, "
                "xyz_quat_xyzw); hand_pose and insertion: the TCP's or, with the plan's --tcp, the flange's; fingers: "
                "shift_mm the image's points moved by (the table's frame, z up) to put the seen fingers on the gripper's boxes"
            ),
        }


def _insertion(robot: dict[str, Any]) -> dict[str, Any]:
    """The insertion's entries of a ``robot`` JSON: the pre-insertion, the insertion, the target and every target's moves."""
    poses = robot["poses"]
    return {
        "pre_insertion": poses["pre_insertion"],
        "insertion": poses["insertion"],
        "target": robot["target"],
        "targets": robot["targets"],
    }


def read_image(
    depth: str | Path | NDArray[Any],
    camera: str | Path | PinholeCamera | None,
    depth_scale: float | None = None,
    topic: str | None = None,
) -> tuple[NDArray[np.float32], PinholeCamera, str]:
    """The in-hand camera's depth image (m; 0: no measurement) and intrinsics, read and checked as
    ``asmgrasp locate`` reads them (:mod:`asmgrasp.perception.files`: a 16-bit PNG times its depth
    scale, ``.npy`` / ``.npz`` in metres, a ROS bag; BOP's ``camera.json``, a ``CameraInfo`` YAML,
    ``fx,fy,cx,cy`` inline with the image's size; an image of another size than its camera's
    refused), and where the depth came from."""
    from asmgrasp.perception.files import CameraFile, check_depth, read_camera, read_depth

    cam_file: CameraFile | None = None
    if isinstance(camera, PinholeCamera):
        cam_file = CameraFile(camera, None, "given")
    elif camera is not None:
        size = None
        if isinstance(depth, np.ndarray) and depth.ndim == 2:
            size = (int(depth.shape[1]), int(depth.shape[0]))
        elif "," in str(camera) and not Path(str(camera)).exists():  # fx,fy,cx,cy: the image's size is the depth file's
            first = read_depth(Path(str(depth)), depth_scale=depth_scale, topic=topic).depth
            size = (int(first.shape[1]), int(first.shape[0])) if np.ndim(first) >= 2 else None
        cam_file = read_camera(camera, image_size=size)
    if isinstance(depth, np.ndarray):
        image, source, cam = check_depth(np.asarray(depth, dtype=np.float32), cam_file), "an array (m)", None
    else:
        read = read_depth(depth, camera=cam_file, depth_scale=depth_scale, topic=topic)
        image, source, cam = check_depth(read, cam_file), read.source, read.camera
    chosen = cam_file.camera if cam_file is not None else cam
    if chosen is None:
        raise InputError("no camera: give --camera (camera.json, a CameraInfo YAML or fx,fy,cx,cy) or a bag with a CameraInfo")
    return image, chosen, source


def _world_points(depth: NDArray[np.float32], camera: PinholeCamera, in_world: Pose) -> NDArray[np.float64]:
    """The depth image's points (world), its camera at ``in_world``."""
    pts, _ = camera.points(depth)
    return in_world.apply(pts)


def _not_in_view(counts: dict[str, int], depth: NDArray[np.float32], camera: PinholeCamera, in_world: Pose, centre: Any) -> str:
    """Why no point of the image is the part's, in one line."""
    c = in_world.inverse().apply(centre)
    if c[2] <= 0:
        where = "behind the camera"
    else:
        u, v = camera.project(c)
        inside = 0 <= u < camera.width and 0 <= v < camera.height
        where = f"at pixel ({u:.0f}, {v:.0f}){'' if inside else ', outside the image'}, {c[2] * 1e3:.0f} mm deep"
    median = float(np.median(depth[depth > 0]))
    return (
        f"no point of the depth image is the part's: {counts['gripper']} on the gripper, {counts['elsewhere']} farther than "
        f"the part reaches from where the plan predicts it ({where}; the image's median depth {median * 1e3:.0f} mm); "
        "expected the held part in view: are --camera-pose (the camera in the base frame), --hand-pose (where the hand "
        "was) and the depth scale right?"
    )


def observe_record(
    record: PlanRecord,
    depth: NDArray[np.float32],
    camera: PinholeCamera,
    camera_pose: Any,
    hand_pose: Any = None,
    config: ImageConfig | None = None,
) -> ImageObservation:
    """The in-hand view of ``record``'s plan from a real image: ``depth`` (m, height x width; 0: no
    measurement; checked against ``camera`` by the caller), ``camera_pose`` the camera's pose in the
    base frame (a :class:`Pose`, x, y, z, qx, qy, qz, qw or a 4 x 4), ``hand_pose`` the TCP's (or
    flange's, as the plan's ``robot.of``) pose in the base frame when the image was taken (default:
    the plan's view pose). InputError where no point of the image is the part's."""
    cfg = config or ImageConfig()
    t0 = time.perf_counter()
    table = record.table
    cam_world = table.inverse().compose(pose_from_values(camera_pose, "the camera pose"))
    view_hand = record.view_hand
    given = None if hand_pose is None else pose_from_values(hand_pose, "the hand pose")
    hand_given = view_hand if given is None else record.hand_of(given)
    prior = prior_at(record.part, record.settled, record.reached, record.held, record.estimate)
    moved = None if hand_pose is None else hand_given.compose(view_hand.inverse())  # the plan's view pose to the hand's
    prior_here = prior if moved is None else moved.compose(prior)
    points, counts, fit = hand_fit(_world_points(depth, camera, cam_world), hand_given, record, prior_here, cfg)
    if counts["part"] == 0:
        raise InputError(_not_in_view(counts, depth, camera, cam_world, prior_here.apply(record.part.geometric_center)))
    shift = np.zeros(3) if fit is None else fit.shift
    seen = register(record.part, ViewPoints(points, np.asarray(cam_world.position) + shift), prior_here, cfg.observe)
    t1 = time.perf_counter()
    observed = None
    if seen.pose is not None:
        at_view = seen.pose if moved is None else moved.inverse().compose(seen.pose)
        observed = displacement_at(record.part, record.settled, record.reached, record.held, at_view)
    planned = _insertion(record.robot)
    corrected = planned if observed is None else _insertion(record.execute(observed))
    return ImageObservation(
        seen,
        counts,
        record.estimate,
        observed,
        record.robot["view"]["pose"] if given is None else pose_json(given),
        table.compose(prior_here),
        None if seen.pose is None else table.compose(seen.pose),
        corrected,
        planned,
        record.robot,
        {"registration": t1 - t0, "execution": time.perf_counter() - t1},
        fit,
    )
