"""The central types every stage speaks: a pose, a grasp and a displacement.

Units are SI throughout: metres, radians. Frames:

* **world**: z up, the table top at z = 0 (defined by the simulator).
* **part frame**: fixed to a part. z up when the part rests on its bottom face, the bottom face at
  z = 0, and the x-y origin at the centre of the part's axis-aligned bounding box, so the part's
  *geometric centre* (the bounding-box centre) is at (0, 0, height / 2). Every coordinate a part
  file stores is in this frame.
* **insertion frame**: a frame on the part that an assembly task brings to its target (the gear's
  shaft-hole axis, the bracket's 90 degree corner, the shape's centre of mass); stored as a
  :class:`Pose` in the part frame.

A part :class:`~asmgrasp.parts.part.Part` is defined with its family in :mod:`asmgrasp.parts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from asmgrasp.errors import InputError

Array = NDArray[np.float64]

#: The depth image's pixel, m (96 x 96 pixels of 2.5 mm: :class:`asmgrasp.sim.depth.DepthConfig`);
#: the networks read patches of it at this scale.
PIXEL_SIZE = 0.0025


def wrap_angle(angle: float) -> float:
    """Wrap an angle in radians to (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)  # in [-pi, pi]
    return math.pi if wrapped == -math.pi else wrapped


def wrap_half_turn(angle: float) -> float:
    """Wrap an angle in radians to [-pi/2, pi/2): a parallel-jaw grasp is symmetric under a half turn."""
    wrapped = math.remainder(angle, math.pi)  # in [-pi/2, pi/2]
    return -math.pi / 2.0 if wrapped == math.pi / 2.0 else wrapped


def turn_z(angle: float) -> Array:
    """The rotation by ``angle`` (rad) about the vertical, 3 x 3."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _finite(name: str, values: ArrayLike, shape: tuple[int, ...]) -> Array:
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"{name} must be {shape[0]} finite numbers, got {str(values)[:80]}") from None
    if arr.shape != shape:
        raise InputError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position in metres and a unit quaternion (w, x, y, z).

    A pose maps coordinates in its child frame to its parent frame: ``p_parent = R p_child + t``.
    Which frames those are is stated where a pose is stored (e.g. an insertion frame is a pose in
    the part frame).
    """

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        pos = _finite("pose position", self.position, (3,))
        quat = _finite("pose quaternion", self.quaternion, (4,))
        with np.errstate(all="ignore"):  # a huge component: refused below, not warned of
            norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > 1e-6:
            raise InputError(f"pose quaternion must have unit norm, got norm {norm:.6g}")
        object.__setattr__(self, "position", tuple(float(v) for v in pos))
        object.__setattr__(self, "quaternion", tuple(float(v) for v in quat / norm))

    @classmethod
    def planar(cls, x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
        """A pose translated by (x, y, z) metres and rotated by ``yaw`` radians about z."""
        return cls((x, y, z), (math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)))

    @property
    def yaw(self) -> float:
        """Rotation about z in radians, in (-pi, pi] (exact for planar poses)."""
        w, x, y, z = self.quaternion
        return wrap_angle(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))

    def rotation_matrix(self) -> Array:
        """The 3x3 rotation matrix of the quaternion."""
        w, x, y, z = self.quaternion
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )

    def apply(self, points: ArrayLike) -> Array:
        """Map points of shape (..., 3) from the child frame to the parent frame."""
        pts = np.asarray(points, dtype=np.float64)
        return pts @ self.rotation_matrix().T + np.asarray(self.position)

    def to_json(self) -> dict[str, list[float]]:
        return {"position": list(self.position), "quaternion": list(self.quaternion)}

    @classmethod
    def from_json(cls, data: object) -> Pose:
        if not isinstance(data, dict) or "position" not in data or "quaternion" not in data:
            raise InputError(f"a pose must be an object with 'position' and 'quaternion', got {data!r}")
        return cls(tuple(data["position"]), tuple(data["quaternion"]))


@dataclass(frozen=True)
class Grasp:
    """A top-down parallel-jaw grasp, in the part frame relative to the part's geometric centre.

    Attributes:
        gx, gy, gz: position of the grasp centre (midpoint between the finger pads), metres,
            relative to the geometric centre, along the part frame's axes.
        gtheta: yaw of the closing axis (the line from one pad to the other) about the part
            frame's z axis, radians, in [-pi/2, pi/2). A parallel-jaw grasp is the same grasp
            after a half turn, hence the half-open range (paper section 3.2).
    """

    gx: float
    gy: float
    gz: float
    gtheta: float

    def __post_init__(self) -> None:
        values = _finite("grasp (gx, gy, gz, gtheta)", [self.gx, self.gy, self.gz, self.gtheta], (4,))
        if not -math.pi / 2.0 <= values[3] < math.pi / 2.0:
            raise InputError(f"grasp gtheta must be in [-pi/2, pi/2), got {float(values[3])!r}; use Grasp.wrapped()")

    @classmethod
    def wrapped(cls, gx: float, gy: float, gz: float, gtheta: float) -> Grasp:
        """A grasp with ``gtheta`` wrapped into [-pi/2, pi/2)."""
        return cls(gx, gy, gz, wrap_half_turn(gtheta))

    def as_array(self) -> Array:
        return np.array([self.gx, self.gy, self.gz, self.gtheta])


@dataclass(frozen=True)
class Displacement:
    """The in-hand displacement a grasp causes (paper section 3.2): the change of the part's pose
    relative to the gripper from reaching the grasp pose to the end of the lift, expressed in
    world-aligned axes.

    Attributes:
        dx, dy, dz: translation, metres.
        dtheta: rotation about the vertical axis, radians, in (-pi, pi].
    """

    dx: float
    dy: float
    dz: float
    dtheta: float

    def __post_init__(self) -> None:
        values = _finite("displacement (dx, dy, dz, dtheta)", [self.dx, self.dy, self.dz, self.dtheta], (4,))
        if not -math.pi < values[3] <= math.pi:
            raise InputError(f"displacement dtheta must be in (-pi, pi], got {float(values[3])!r}")

    @classmethod
    def zero(cls) -> Displacement:
        return cls(0.0, 0.0, 0.0, 0.0)

    @classmethod
    def of_row(cls, row: Any) -> Displacement:
        """A predicted displacement from a row dx, dy, dz (m), dtheta (rad; wrapped into (-pi, pi]),
        as a network or an estimate gives it (a sequence, an array or a tensor)."""
        values = [float(v) for v in row]
        if len(values) != 4:
            raise InputError(f"a displacement row is dx, dy, dz, dtheta, got {len(values)} values")
        return cls(values[0], values[1], values[2], wrap_angle(values[3]))

    def as_array(self) -> Array:
        return np.array([self.dx, self.dy, self.dz, self.dtheta])

    def text(self, digits: int = 1) -> str:
        """For people: ``"dx, dy, dz mm, dtheta deg"`` with ``digits`` decimals."""
        k = digits
        return f"{self.dx * 1e3:.{k}f}, {self.dy * 1e3:.{k}f}, {self.dz * 1e3:.{k}f} mm, {math.degrees(self.dtheta):.{k}f} deg"
