"""A part located in a camera's image, as the planner takes it: its pose on the table.

The locator answers the pose of the mesh file's own coordinates in the camera frame
(:mod:`asmgrasp.perception.locate`); the planner plans a part lying on its bottom face (its part
frame's z up, that face on the table) at a planar pose (x, y, yaw). :func:`on_table` maps one to
the other through the camera's pose in the robot's base frame and the cell's frames (the table in
the base frame), and refuses, in one line with the tilt, a part that does not lie so. A part with
a symmetry (the locator's: turns of the mesh that leave it as it is) located upside down, a gear
flipped, is the same part lying on its bottom face in a symmetric equivalent of the pose: that one
is taken, and said (:meth:`OnTable.to_json`).

The networks then see the part (``networks_see``, :data:`NETWORKS_SEE`): ``rendered``, the height
image rendered from the located pose (the paper's route, :func:`asmgrasp.planner.run.look`), or
``measured``, the camera's own depth image resampled onto the same grid
(:func:`asmgrasp.perception.height_image.measured_heights`). docs/sensors.md compares them.

The part frame of a mesh imported by ``parts import`` is the file's coordinates (times its units)
moved so that the bounding box's centre is over the origin and its bottom at z = 0
(:func:`part_offset`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from asmgrasp.errors import InputError
from asmgrasp.planner.robot import part_in_world, pose_from_values, table_pose
from asmgrasp.planner.run import Planned
from asmgrasp.types import Pose

#: A located part tilted more than this from lying on its bottom face is refused (deg).
MAX_TILT_DEG = 5.0
#: ... or lying this far above or below the table (m).
MAX_LIFT = 0.005
#: What the networks may see of a located part: the image rendered from its pose, or the camera's.
NETWORKS_SEE = ("rendered", "measured")


def part_offset(mesh_vertices: Any) -> np.ndarray:
    """Where ``parts import`` puts a mesh's coordinates (m): the translation taking the file's
    coordinates to the part frame (the bounding box's centre over the origin, its bottom at z = 0)."""
    v = np.asarray(mesh_vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    return np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])


@dataclass(frozen=True)
class OnTable:
    """Where a located part lies on the table: its planar ``pose`` (world), the mesh file's pose in
    the camera frame it was taken from (``in_camera``, 4 x 4: the located one or a symmetric
    equivalent), which equivalent (``equivalent``: its index in the symmetry's elements; None: the
    located pose itself) and how far the located pose was tilted from lying on its bottom face."""

    pose: Pose
    in_camera: np.ndarray
    equivalent: int | None
    tilt_deg: float

    def to_json(self) -> dict[str, Any]:
        said = (
            "as located"
            if self.equivalent is None
            else f"its symmetric equivalent #{self.equivalent} (the located pose is upside down)"
        )
        return {
            "table_pose": {"x": self.pose.position[0], "y": self.pose.position[1], "yaw": self.pose.yaw},
            "lying": said,
            "symmetry_element": self.equivalent,
            "tilt_as_located_deg": round(self.tilt_deg, 3),
        }


def _lying(in_camera: np.ndarray, camera_pose: Pose, frames: Any, offset: Any) -> tuple[Pose, float, float]:
    """The part frame's world pose, its tilt from the vertical (deg) and its bottom's height (m)."""
    mesh_in_camera = Pose.from_matrix(in_camera, "the located pose")
    part_in_mesh = Pose(tuple(-float(v) for v in np.asarray(offset, dtype=np.float64)))  # type: ignore[arg-type]
    world = part_in_world(mesh_in_camera.compose(part_in_mesh), camera_pose, frames)
    up = world.rotation_matrix()[:, 2]
    return world, math.degrees(math.acos(max(-1.0, min(1.0, float(up[2]))))), float(world.position[2])


def on_table(
    in_camera: np.ndarray, camera_pose: Pose, frames: Any, offset: Any = (0.0, 0.0, 0.0), symmetry: Any = None
) -> OnTable:
    """Where the part whose mesh file's coordinates the camera sees at ``in_camera`` (4 x 4) lies
    on the table, the camera at ``camera_pose`` in the robot base frame, ``offset`` the
    file-to-part-frame translation (:func:`part_offset`; zero for a part file's own mesh). Where the
    located pose does not lie on its bottom face but one of ``symmetry``'s equivalents of it does
    (``symmetry.elements``: 4 x 4 turns in the mesh file's frame, the identity first), the most
    nearly upright of those. InputError, with the tilt, where none lies on its bottom face."""
    world, tilt, z = _lying(in_camera, camera_pose, frames, offset)
    if tilt <= MAX_TILT_DEG and abs(z) <= MAX_LIFT:
        return OnTable(_planar(world), np.asarray(in_camera, dtype=np.float64), None, tilt)
    elements = [] if symmetry is None else list(symmetry.elements)[1:]
    fits = []
    for k, e in enumerate(elements, start=1):
        other = np.asarray(in_camera, dtype=np.float64) @ e
        w, t, h = _lying(other, camera_pose, frames, offset)
        if t <= MAX_TILT_DEG and abs(h) <= MAX_LIFT:
            fits.append((t, k, w, other))
    if fits:
        t, k, w, other = min(fits, key=lambda f: f[0])
        return OnTable(_planar(w), other, k, tilt)
    also = f", nor does any of its {len(elements)} symmetric equivalents" if elements else ""
    if tilt > MAX_TILT_DEG:
        raise InputError(
            f"the located part is tilted {tilt:.1f} deg from lying on its bottom face (at most {MAX_TILT_DEG:g} deg){also}: "
            "the planner plans a part resting on its bottom face; is --camera-pose the camera's pose in the robot base frame?"
        )
    raise InputError(
        f"the located part's bottom is {z * 1e3:+.1f} mm from the table (at most {MAX_LIFT * 1e3:g} mm){also}: "
        "is --camera-pose right, and the cell's [frames] table where the table is?"
    )


def _planar(world: Pose) -> Pose:
    return Pose.planar(float(world.position[0]), float(world.position[1]), world.yaw)


def table_pose_of(
    in_camera: np.ndarray, camera_pose: Pose, frames: Any, offset: Any = (0.0, 0.0, 0.0), symmetry: Any = None
) -> Pose:
    """The planar pose (x, y, yaw on the table) of :func:`on_table`."""
    return on_table(in_camera, camera_pose, frames, offset, symmetry).pose


def measured_view(
    part: Any, pose: Pose, depth: Any, camera: Any, camera_pose: Pose, frames: Any, table: Any = None
) -> np.ndarray:
    """The networks' height image of ``part`` lying at ``pose`` made from the camera's ``depth``
    image (m; ``camera`` its intrinsics, at ``camera_pose`` in the base frame): the grid the
    renderer's, centred where the rendered image is (the part's geometric centre at ``pose``),
    heights above the locator's ``table`` plane (camera frame; None: the cell's table)."""
    from asmgrasp.perception.height_image import measured_heights

    centre = np.asarray(pose.apply(np.asarray(part.geometric_center)))[:2]
    camera_in_world = table_pose(frames).inverse().compose(camera_pose)
    return measured_heights(np.asarray(depth), camera, camera_in_world, centre, None if table is None else np.asarray(table))


@dataclass(frozen=True)
class LocatedPlanned(Planned):
    """A plan on a located part: :class:`Planned` and where the part was taken to lie and what the
    networks saw (its JSON's ``located_on_table``)."""

    located: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {**super().to_json(), "located_on_table": self.located}


def plan_seen(
    part: Any,
    located: Any,
    camera_pose: Any,
    models: Any,
    cell: Any,
    options: Any,
    *,
    mesh_offset: Any = (0.0, 0.0, 0.0),
    networks_see: str = "rendered",
    depth: Any = None,
    camera: Any = None,
    task: Any = None,
    seed: int = 0,
    simulator: Any = None,
) -> LocatedPlanned:
    """The plan on a located part (``asmgrasp.api.plan_located``'s, with its arguments), through
    :func:`asmgrasp.planner.run.plan` on the pose :func:`on_table` gives and the image
    ``networks_see`` names."""
    from asmgrasp.planner.run import look, plan

    if networks_see not in NETWORKS_SEE:
        raise InputError(f"networks_see must be one of {', '.join(NETWORKS_SEE)}, got {networks_see!r}")
    pose = getattr(located, "pose", located)
    if pose is None or not getattr(located, "trusted", True):
        raise InputError(f"the part was not located where it can be trusted: {getattr(located, 'reason', 'no pose')}")
    if task is not None and task.family != part.family:
        raise InputError(f"the task {task.name!r} assembles {task.family}s; the part is a {part.family}")
    at = pose_from_values(camera_pose, "the camera pose")
    where = on_table(np.asarray(pose), at, cell.frames, mesh_offset, getattr(located, "symmetry", None))
    if networks_see == "measured":
        if depth is None or camera is None:
            raise InputError("networks_see 'measured' needs the camera's depth image and its intrinsics (depth=, camera=)")
        image = measured_view(part, where.pose, depth, camera, at, cell.frames, getattr(located, "table", None))
    else:
        image = look(part, cell, pose=where.pose)[1]
    seen = (where.pose, image)
    planned = plan(part, options, models=models, cell=cell, task=task, seed=seed, pose=where.pose, seen=seen, simulator=simulator)
    said = {**where.to_json(), "networks_see": networks_see}
    return LocatedPlanned(**{f.name: getattr(planned, f.name) for f in fields(planned)}, located=said)
