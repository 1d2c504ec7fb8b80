"""The four sections of a robot cell, each a frozen dataclass checked on creation.

* :class:`Gripper`: a parallel jaw (two fingers, always): its stroke, finger and pad geometry, the
  grip force it commands and the closing speed, the pads' friction on the part (a range: the cell's
  unknown), its palm and mass. ``patch_span`` follows from it: what the networks see of a grasp.
* :class:`Robot`: the arm's errors where it executes a grasp and where it places the hand for an
  insertion (standard deviations), and the most it pushes (its guarded moves).
* :class:`Perception`: the pose estimate's error (``exact``, ``gaussian`` with sigmas, ``uniform``
  within bounds as the paper's real-robot pipeline) and the depth image's per-pixel noise.
* :class:`Material`: the part's density (a range, or one value for a known material), the table's
  friction, and the contact time constant of the part's surfaces (MuJoCo's solref: stiffness).
* :class:`InHandCamera`: the depth camera beside the fixture that sees the part once it is in the
  hand (issue 28's ``observed``): where it is, its image and its noise. Optional in a file: a cell
  without an ``[inhand]`` table has the default camera.

Units are SI throughout (metres, radians, newtons, kilograms, seconds). Frames: the gripper's as in
:mod:`asmgrasp.sim.scene` (the grasp point between the pads' centres, y along the closing axis).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any

from asmgrasp.cell.sensors import IDEAL, check_sensor, sensor_range
from asmgrasp.config import check_range, check_value, is_integer_in
from asmgrasp.errors import ConfigError

#: What a patch spans beyond the opening and both fingers (m): the margin the networks see outside them.
PATCH_MARGIN = 0.004
#: Pose-error models of a pose estimate.
POSE_ERRORS = ("exact", "gaussian", "uniform")


def check_name(owner: str, key: str, value: object) -> str:
    """``value`` if it is a name (a non-empty string of at most 80 characters); ConfigError naming ``owner.key`` otherwise."""
    if not isinstance(value, str) or not value.strip() or len(value) > 80:
        raise ConfigError(f"{owner}.{key} must be a non-empty string of at most 80 characters, got {value!r}")
    return value


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper (m, N, kg, m/s).

    Attributes:
        name: the product, as a person names it.
        max_opening: the distance between the pads' inner faces when fully open (twice a finger's stroke).
        finger_thickness: each finger's thickness along the closing axis.
        finger_length: from the palm's underside to the pads' bottom.
        finger_recess: how far the finger above the pad stands back from the part (a tall part touches the pad only).
        pad_width: across the closing axis.
        pad_height: along the finger (the pad is the finger's bottom ``pad_height``).
        palm_half_size: the palm's half sizes (x across the closing axis, y along it, z).
        grip_force: commanded per pad, N (the simulated force: more than ~10 N at a 2 ms step
            sinks pads into thin walls; docs/notes.md).
        closing_speed: each finger's free closing speed, m/s.
        pad_friction: the pads' sliding friction on the part, a [min, max] range drawn per trial.
        hand_mass: kg.
        fingers: always 2 (a parallel jaw).
    """

    name: str
    max_opening: float
    finger_thickness: float
    finger_length: float
    finger_recess: float
    pad_width: float
    pad_height: float
    palm_half_size: tuple[float, float, float]
    grip_force: float
    closing_speed: float
    pad_friction: tuple[float, float]
    hand_mass: float
    fingers: int = 2

    def __post_init__(self) -> None:
        own = "cell.gripper"
        check_name(own, "name", self.name)
        if not is_integer_in(self.fingers, 2, 2):  # 2.0 is refused as pixels = 96.5 is: a count is an integer
            raise ConfigError(f"{own}.fingers must be 2 (a parallel-jaw gripper), got {self.fingers!r}")
        check_value(own, "max_opening", self.max_opening, 0.01, 0.30)
        check_value(own, "finger_thickness", self.finger_thickness, 0.002, 0.05)
        check_value(own, "pad_width", self.pad_width, 0.002, 0.06)
        check_value(own, "pad_height", self.pad_height, 0.002, 0.08)
        check_value(own, "finger_length", self.finger_length, self.pad_height + 0.005, 0.30)
        check_value(own, "finger_recess", self.finger_recess, 0.0, 0.02)
        palm = self.palm_half_size
        if not isinstance(palm, (tuple, list)) or len(palm) != 3:
            raise ConfigError(f"{own}.palm_half_size must be 3 half sizes [x, y, z] in m, got {palm!r}")
        for axis, value in zip("xyz", palm, strict=True):
            check_value(own, f"palm_half_size.{axis}", value, 0.005, 0.3)
        if self.max_opening < self.pad_width:  # every parallel jaw opens wider than its pads: a unit or a stroke mistaken
            raise ConfigError(
                f"{own}.max_opening = {self.max_opening} m is smaller than the pads (pad_width {self.pad_width} m): "
                "expected the distance between the open pads, not one finger's stroke"
            )
        reach = self.max_opening / 2 + self.finger_recess + self.finger_thickness
        if palm[1] < reach:
            raise ConfigError(
                f"{own}.palm_half_size.y = {palm[1]} is smaller than the open fingers' reach {reach:.4g} m "
                "(half the opening, the recess and a finger): the fingers must slide under the palm"
            )
        if self.pad_width > 2 * palm[0] + 1e-12:
            raise ConfigError(f"{own}.pad_width = {self.pad_width} is wider than the palm (2 x {palm[0]} m)")
        check_value(own, "grip_force", self.grip_force, 0.5, 500.0)
        check_value(own, "closing_speed", self.closing_speed, 0.005, 1.0)
        check_range(own, "pad_friction", self.pad_friction, 0.05, 3.0)
        check_value(own, "hand_mass", self.hand_mass, 0.25, 20.0)

    @property
    def stroke(self) -> float:
        """One finger's travel from fully open to closed, m."""
        return self.max_opening / 2

    @property
    def palm_bottom(self) -> float:
        """The palm's underside above the grasp point (the pads' centres), m."""
        return self.finger_length - self.pad_height / 2

    @property
    def patch_span(self) -> float:
        """The side of the networks' grasp-centric patch, m: the opening, both fingers and a margin
        (rounded to the millimetre; the Franka Hand's 80 mm opening gives 0.1 m, the paper's)."""
        return round(self.max_opening + 2 * self.finger_thickness + PATCH_MARGIN, 3)

    def geometry(self) -> dict[str, Any]:
        """The gripper's shape (m): what decides which grasps fit and what the networks learnt."""
        return {k: v for k, v in jsonable(self).items() if k in GEOMETRY}

    def digest(self) -> str:
        """The digest of :meth:`geometry`: networks trained for one gripper geometry are refused for another."""
        return digest_of(self.geometry())


@dataclass(frozen=True)
class Robot:
    """The arm's errors (standard deviations, m and rad) and pushes (N).

    Attributes:
        name: the arm, as a person names it.
        grasp_xy_std, grasp_z_std, grasp_yaw_std: where the hand reaches a grasp (each horizontal
            axis, height, yaw): the error of the whole pipeline from image to grasp, not the arm's
            repeatability alone.
        place_xy_std, place_z_std, place_yaw_std: where it places the hand for an insertion after
            carrying the part there (the arm's repeatability).
        push_xy: the most it pushes the hand sideways, N (an insertion's push).
        push_z: the most it pushes along z, N (a guarded move).
    """

    name: str
    grasp_xy_std: float
    grasp_z_std: float
    grasp_yaw_std: float
    place_xy_std: float
    place_z_std: float
    place_yaw_std: float
    push_xy: float = 40.0
    push_z: float = 40.0

    def __post_init__(self) -> None:
        own = "cell.robot"
        check_name(own, "name", self.name)
        for key in ("grasp_xy_std", "grasp_z_std", "place_xy_std", "place_z_std"):
            check_value(own, key, getattr(self, key), 0.0, 0.02)
        for key in ("grasp_yaw_std", "place_yaw_std"):
            check_value(own, key, getattr(self, key), 0.0, 0.5)
        check_value(own, "push_xy", self.push_xy, 1.0, 500.0)
        check_value(own, "push_z", self.push_z, 1.0, 500.0)


@dataclass(frozen=True)
class Perception:
    """The pose estimate's error model and the depth image's noise (m, rad).

    Attributes:
        pose_error: ``exact`` (the planner sees the true pose), ``gaussian`` (x, y each with std
            ``pose_xy``, yaw with std ``pose_yaw``) or ``uniform`` (within ``pose_xy`` of the true
            position, uniform over the disc, and ``pose_yaw`` of its yaw: the paper's real robot).
        pose_xy, pose_yaw: the sigmas or the bounds (0 with ``exact``).
        depth_std: the depth image's per-pixel noise, m (0: exact): the ideal sensor's.
        sensor: the table camera's depth sensor, a preset's name (``asmgrasp/cells/sensors/``:
            ``ideal``, today's, adds nothing; another's noise model takes the place of ``depth_std``;
            docs/sensors.md).
    """

    pose_error: str = "exact"
    pose_xy: float = 0.0
    pose_yaw: float = 0.0
    depth_std: float = 0.0
    sensor: str = IDEAL

    def __post_init__(self) -> None:
        own = "cell.perception"
        check_sensor(own, self.sensor)
        if self.pose_error not in POSE_ERRORS:
            raise ConfigError(f"{own}.pose_error must be one of {', '.join(POSE_ERRORS)}, got {self.pose_error!r}")
        check_value(own, "pose_xy", self.pose_xy, 0.0, 0.05)
        check_value(own, "pose_yaw", self.pose_yaw, 0.0, 0.5)
        check_value(own, "depth_std", self.depth_std, 0.0, 0.02)
        if self.pose_error == "exact" and (self.pose_xy or self.pose_yaw):
            raise ConfigError(
                f"{own}.pose_xy and pose_yaw must be 0 with pose_error 'exact', got {self.pose_xy}, {self.pose_yaw}"
            )
        if self.pose_error != "exact" and not (self.pose_xy or self.pose_yaw):
            raise ConfigError(f"{own}.pose_error {self.pose_error!r} needs pose_xy or pose_yaw above 0")


@dataclass(frozen=True)
class Material:
    """The part's material and the surfaces it meets.

    Attributes:
        name: the material, or what is known of it.
        density: kg/m^3, a [min, max] range drawn per trial ([d, d]: a known material).
        table_friction: the part's sliding friction on the table, a [min, max] range.
        contact_solref: the contact time constant (s, MuJoCo's solref): larger is softer; at least
            twice the simulator's 2 ms step (docs/notes.md).
    """

    name: str
    density: tuple[float, float]
    table_friction: tuple[float, float]
    contact_solref: float = 0.004

    def __post_init__(self) -> None:
        own = "cell.material"
        check_name(own, "name", self.name)
        check_range(own, "density", self.density, 100.0, 25000.0)
        check_range(own, "table_friction", self.table_friction, 0.05, 3.0)
        check_value(own, "contact_solref", self.contact_solref, 0.004, 0.1)


@dataclass(frozen=True)
class InHandCamera:
    """An upward-looking depth camera beside the fixture that sees the held part after the lift
    (m, degrees, s; :mod:`asmgrasp.sim.inhand` renders its view).

    Attributes:
        distance: the camera's distance from the hand's grasp point at the view pose, m.
        pixels: rays per side of the square image.
        fov_deg: the image's full field of view, degrees.
        depth_std: the depth noise along each ray, m (a structured-light camera at 15 cm: ~0.2 mm).
        view_s: the extra robot motion to the view pose and the exposure, s (the cost per insertion).
        tilt_deg: the camera's axis from the vertical (0: straight below the grasp point; at an
            angle it sees a side of the part too), aimed at the grasp point.
        azimuth_deg: the side it leans to, from the hand's closing axis (45: between the fingers'
            closing axis and its normal; 90: across the fingers).
        sensor: its depth sensor, a preset's name (``ideal``, today's: ``depth_std`` alone; another's
            noise model takes the place of ``depth_std``, and ``distance`` must lie in its range).
        fit: the robot presents a small part closer, so that it fills the view as a large one does
            (:func:`asmgrasp.sim.inhand.presented`: at most ``distance``, never nearer than the
            sensor's range); false: always at ``distance``.
    """

    distance: float = 0.15
    pixels: int = 96
    fov_deg: float = 50.0
    depth_std: float = 0.0002
    view_s: float = 0.5
    tilt_deg: float = 45.0  # leaning: 0.11 mm RMS against 2.4 mm straight from below (docs/inhand.md)
    azimuth_deg: float = 45.0
    sensor: str = IDEAL
    fit: bool = True

    def __post_init__(self) -> None:
        own = "cell.inhand"
        check_sensor(own, self.sensor)
        if not isinstance(self.fit, bool):
            raise ConfigError(f"{own}.fit must be true or false, got {self.fit!r}")
        check_value(own, "distance", self.distance, 0.03, 1.0)
        check_value(own, "fov_deg", self.fov_deg, 5.0, 150.0)
        check_value(own, "depth_std", self.depth_std, 0.0, 0.01)
        check_value(own, "view_s", self.view_s, 0.0, 60.0)
        check_value(own, "tilt_deg", self.tilt_deg, 0.0, 80.0)
        check_value(own, "azimuth_deg", self.azimuth_deg, -360.0, 360.0)
        if not is_integer_in(self.pixels, 8, 512):
            raise ConfigError(f"{own}.pixels must be an integer in [8, 512], got {self.pixels!r}")
        near, far = sensor_range(self.sensor)
        if not near <= self.distance <= far:
            raise ConfigError(f"{own}.distance = {self.distance} m is outside sensor {self.sensor!r}'s range {near}-{far} m")


#: The gripper's values that make its shape (:meth:`Gripper.geometry`).
GEOMETRY = ("max_opening", "finger_thickness", "finger_length", "finger_recess", "pad_width", "pad_height", "palm_half_size")


def jsonable(obj: Any) -> dict[str, Any]:
    """A section (a dataclass) as the JSON object a record holds (tuples as lists)."""
    return dict(json.loads(json.dumps(dataclasses.asdict(obj))))


def digest_of(data: Any) -> str:
    """The 16 hex digits of the SHA-256 of ``data``'s JSON (keys sorted): a section's or a cell's digest."""
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
