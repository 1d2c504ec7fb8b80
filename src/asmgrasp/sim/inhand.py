"""The in-hand view: a depth camera beside the fixture that sees the held part from below.

After the lift the robot holds the part over an upward-looking camera: the camera sits
``distance`` below the hand's grasp point (the robot places the hand there at its view pose, with
its placement repeatability), and each of its ``pixels`` x ``pixels`` rays (a pinhole of
``fov_deg`` across) is cast into the scene against the part's pieces and the gripper. The fingers
are in the view; the robot knows its fingers' geometry and opening, so the points on them are
masked out (here: the rays whose geom is the gripper's) and kept apart, with the gripper's boxes
where the robot believes them, for the estimate to read the part against the fingers it sees
(:mod:`asmgrasp.perception.hand`). Depth noise: ``depth_std`` along each ray
(the ideal sensor), or the camera's ``sensor``'s model (:mod:`asmgrasp.sim.sensors`: its axial
noise, holes, flying pixels, rounding and calibration error) in its place.

The camera's settings are the cell's (:class:`asmgrasp.cell.InHandCamera`, its ``[inhand]``
table).

Frames: world, z up (the simulator's); the view's points are world points; the hand's pose is the
one the robot's encoders report (its grasp point and yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import InHandCamera
from asmgrasp.cell.sensors import IDEAL
from asmgrasp.sim.sensors import get_sensor
from asmgrasp.types import PinholeCamera

__all__ = ["Boxes", "InHandCamera", "InHandView", "camera_frame", "ray_directions", "render_in_hand"]

#: The geom groups a ray sees: the part's pieces (1) and the gripper (2); not the table, the
#: part's collision proxy or the fixture (:mod:`asmgrasp.sim.scene`).
_SEEN_GROUPS = np.array([0, 1, 1, 0, 0, 0], dtype=np.uint8)
_GRIPPER_GROUP = 2


@dataclass(frozen=True, eq=False)
class Boxes:
    """The gripper's boxes where the robot believes they are: centres (B, 3), rotations (B, 3, 3:
    columns the box's axes in the world) and half sizes (B, 3), m."""

    centres: NDArray[np.float64]
    rotations: NDArray[np.float64]
    halves: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.centres)


@dataclass(frozen=True, eq=False)
class InHandView:
    """What the in-hand camera saw: the part's points (world, m; the fingers masked out), the
    depth image (m along each ray; inf: nothing), where the camera was and the hand's pose."""

    points: NDArray[np.float64]
    depth: NDArray[np.float32]
    camera: NDArray[np.float64]
    hand: NDArray[np.float64]  # x, y, z (grasp point), yaw
    finger_rays: int  # rays that met a finger (masked)
    finger_points: NDArray[np.float64] | None = None  # those rays' points (world, placed as ``points``)
    boxes: Boxes | None = None  # the gripper's boxes where the robot believes them (its model and encoders)


def camera_frame(camera: InHandCamera, yaw: float) -> NDArray[np.float64]:
    """The camera's axes (columns: image x, image y, optical axis) in the world: looking up, turned
    with the hand, leaning by ``tilt_deg`` towards ``azimuth_deg`` from the closing axis."""
    lean = yaw + math.radians(camera.azimuth_deg)
    t = math.radians(camera.tilt_deg)
    axis = np.array([math.cos(lean) * math.sin(t), math.sin(lean) * math.sin(t), math.cos(t)])  # from the camera up to the part
    side = np.array([-math.sin(lean), math.cos(lean), 0.0])
    return np.stack([np.cross(side, axis), side, axis], axis=1)


#: A presented part's bounding box's diagonal spans this share of the view's width.
FILL = 0.8


def presented(camera: InHandCamera, part: Any) -> InHandCamera:
    """The camera as the robot uses it for ``part``: with ``fit``, at the distance where the part's
    bounding box's diagonal spans :data:`FILL` of the field of view (whatever the grasp point, the
    whole part stays in view), but never farther than ``distance`` nor nearer than the sensor's
    range: a small part (a 10 mm peg) is seen with as many points as a gear."""
    if not camera.fit:
        return camera
    from dataclasses import replace

    from asmgrasp.cell.sensors import sensor_range

    lo, hi = np.asarray(part.mesh.vertices).min(0), np.asarray(part.mesh.vertices).max(0)
    diagonal = float(np.linalg.norm(hi - lo))
    fitted = diagonal / FILL / (2 * math.tan(math.radians(camera.fov_deg) / 2))
    near, _ = sensor_range(camera.sensor)
    distance = min(camera.distance, max(fitted, near, 0.03))
    return camera if distance == camera.distance else replace(camera, distance=distance)


def ray_directions(camera: InHandCamera, frame: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit ray directions of the pinhole (world)."""
    half = math.tan(math.radians(camera.fov_deg) / 2)
    u = (np.arange(camera.pixels) + 0.5) / camera.pixels * 2 - 1
    x, y = np.meshgrid(u * half, u * half, indexing="xy")
    d = np.stack([x, y, np.ones_like(x)], axis=-1).reshape(-1, 3) @ frame.T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def render_in_hand(sim: Any, camera: InHandCamera, rng: np.random.Generator) -> InHandView:
    """The view of the part held in ``sim`` (a :class:`asmgrasp.sim.trial.GraspSimulator` after the
    lift) from ``camera``, with depth noise and the view pose's placement error drawn from ``rng``
    (the robot's ``place_xy_std``, ``place_z_std``: the camera is where the robot believes it is)."""
    m, d = sim.model, sim.data
    hand = np.asarray(sim.hand_pose(), dtype=float)
    robot = sim.cell.robot
    offset = rng.normal(0.0, [robot.place_xy_std, robot.place_xy_std, robot.place_z_std])
    frame = camera_frame(camera, float(hand[3]))
    believed = hand[:3] - camera.distance * frame[:, 2]  # where the robot puts the camera, aimed at the grasp point
    origin = believed + offset  # where it is relative to the hand really
    dirs = ray_directions(camera, frame)
    if camera.sensor != IDEAL:
        return _sensed_view(sim, camera, rng, frame, believed, origin, dirs, hand)
    n = len(dirs)
    geomid = np.full(n, -1, dtype=np.int32)
    dist = np.full(n, -1.0)
    mujoco.mj_multiRay(m, d, origin, dirs.ravel(), _SEEN_GROUPS, False, -1, geomid, dist, None, n, 2.0)
    hit = geomid >= 0
    depth = np.where(hit, dist + rng.normal(0.0, camera.depth_std, n), np.inf)
    finger = hit & (m.geom_group[np.maximum(geomid, 0)] == _GRIPPER_GROUP)
    part = hit & ~finger
    points = believed + dirs[part] * depth[part, None]  # the robot's frame: its believed camera pose
    image = depth.reshape(camera.pixels, camera.pixels).astype(np.float32)
    fingers = believed + dirs[finger] * depth[finger, None]
    return InHandView(points, image, believed, hand, int(finger.sum()), fingers, gripper_boxes(sim))


def gripper_boxes(sim: Any) -> Boxes:
    """The gripper's box geoms (palm, pads, fingers) as the robot's model and encoders place them:
    in the simulator the hand is where the robot believes it (the view pose's error is the camera's
    offset, :func:`render_in_hand`), so its geoms' poses are the belief."""
    m, d = sim.model, sim.data
    ids = [i for i in range(m.ngeom) if m.geom_group[i] == _GRIPPER_GROUP and m.geom_type[i] == mujoco.mjtGeom.mjGEOM_BOX]
    return Boxes(
        np.array(d.geom_xpos[ids], dtype=np.float64).reshape(-1, 3),
        np.array(d.geom_xmat[ids], dtype=np.float64).reshape(-1, 3, 3),
        np.array(m.geom_size[ids], dtype=np.float64).reshape(-1, 3),
    )


def pinhole(camera: InHandCamera) -> PinholeCamera:
    """The in-hand camera's intrinsics (its square image of ``pixels`` rays ``fov_deg`` across, each
    through a pixel's centre)."""
    f = camera.pixels / 2 / math.tan(math.radians(camera.fov_deg) / 2)
    c = (camera.pixels - 1) / 2
    return PinholeCamera(f, f, c, c, camera.pixels, camera.pixels)


def _sensed_view(
    sim: Any,
    camera: InHandCamera,
    rng: np.random.Generator,
    frame: NDArray[np.float64],
    believed: NDArray[np.float64],
    origin: NDArray[np.float64],
    dirs: NDArray[np.float64],
    hand: NDArray[np.float64],
) -> InHandView:
    """The view through the camera's sensor (:mod:`asmgrasp.sim.sensors`) in place of ``depth_std``:
    the rays leave from where the camera really is (its calibration error on top of the placement
    error), its z-depth takes the sensor's noise, holes and rounding, and the points are placed from
    where the robot believes the camera is, as the ideal view's."""
    m, d = sim.model, sim.data
    sensor = get_sensor(camera.sensor)
    calibration = sensor.calibration("inhand")
    error = calibration.error()
    true_frame = frame @ error.rotation_matrix()  # the camera's axes as they really are
    local = dirs @ frame  # each ray in the camera frame (x, y, z: z along the optical axis)
    n = len(dirs)
    geomid = np.full(n, -1, dtype=np.int32)
    dist = np.full(n, -1.0)
    normal = np.zeros(3 * n)
    start = origin + frame @ np.asarray(error.position)
    mujoco.mj_multiRay(m, d, start, (local @ true_frame.T).ravel(), _SEEN_GROUPS, False, -1, geomid, dist, normal, n, 2.0)
    hit = geomid >= 0
    shape = (camera.pixels, camera.pixels)
    z = np.where(hit, dist * local[:, 2], 0.0).reshape(shape)
    normals = np.where(hit[:, None], normal.reshape(-1, 3) @ true_frame, 0.0).reshape(*shape, 3)
    sensed = sensor.apply(z, pinhole(camera), normals, rng, calibration).ravel()
    depth = np.where(sensed > 0, sensed / local[:, 2], np.inf)  # back along each ray
    finger = hit & (m.geom_group[np.maximum(geomid, 0)] == _GRIPPER_GROUP)
    part = hit & ~finger & np.isfinite(depth)
    points = believed + dirs[part] * depth[part, None]
    image = depth.reshape(shape).astype(np.float32)
    seen = finger & np.isfinite(depth)
    fingers = believed + dirs[seen] * depth[seen, None]
    return InHandView(points, image, believed, hand, int(finger.sum()), fingers, gripper_boxes(sim))
