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


def _floats(name: str, values: ArrayLike, n: int) -> tuple[float, ...]:
    """``values`` as ``n`` finite floats; :func:`_finite`'s checks and messages, without NumPy for
    what a pose is mostly built from (a tuple, a list or a 1-D float array of n numbers)."""
    if isinstance(values, np.ndarray) and values.shape == (n,) and values.dtype == np.float64:
        out = tuple(values.tolist())
    elif (
        isinstance(values, (tuple, list))
        and len(values) == n
        and all(type(v) in (float, int) or isinstance(v, np.floating) for v in values)
    ):
        out = tuple(float(v) for v in values)
    else:
        return tuple(_finite(name, values, (n,)).tolist())
    if not all(math.isfinite(v) for v in out):
        raise InputError(f"{name} must be finite, got {list(out)}")
    return out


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
        pos = _floats("pose position", self.position, 3)
        quat = _floats("pose quaternion", self.quaternion, 4)
        q = np.array(quat)
        # np.linalg.norm's own sum (a dot); a component so huge that it overflows has norm inf
        norm = math.sqrt(float(q.dot(q))) if max(map(abs, quat)) < 1e150 else math.inf
        if abs(norm - 1.0) > 1e-6:
            raise InputError(f"pose quaternion must have unit norm, got norm {norm:.6g}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "quaternion", tuple(v / norm for v in quat))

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

    def matrix(self) -> Array:
        """The 4 x 4 homogeneous transform (child to parent)."""
        out = np.eye(4)
        out[:3, :3], out[:3, 3] = self.rotation_matrix(), self.position
        return out

    @classmethod
    def from_matrix(cls, matrix: ArrayLike, name: str = "pose") -> Pose:
        """The pose of a 4 x 4 homogeneous transform (or a 3 x 4 one); InputError naming ``name``
        when it is not a rigid motion (a rotation block that is not orthonormal with determinant
        +1 within 1e-6, a last row other than 0, 0, 0, 1, a value that is not finite)."""
        m = _finite(name, matrix, np.shape(matrix) if np.ndim(matrix) == 2 and np.shape(matrix) in ((4, 4), (3, 4)) else (4, 4))
        if m.shape == (4, 4) and not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
            raise InputError(f"{name}'s last row must be 0, 0, 0, 1, got {m[3].tolist()}")
        rot = m[:3, :3]
        error = float(np.abs(rot @ rot.T - np.eye(3)).max())
        if error > 1e-6 or np.linalg.det(rot) < 0:
            why = "a reflection" if np.linalg.det(rot) < 0 else f"off orthonormal by {error:.2g}"
            raise InputError(
                f"{name}'s rotation block is not a rotation ({why}); expected an orthonormal 3 x 3 of determinant +1"
            )
        u, _, vt = np.linalg.svd(rot)  # the nearest rotation: the file's rounding removed
        return cls.from_rotation(u @ vt, m[:3, 3])

    @classmethod
    def from_rotation(cls, rotation: ArrayLike, position: ArrayLike) -> Pose:
        """The pose of a 3 x 3 rotation matrix and a position (m)."""
        r = np.asarray(rotation, dtype=np.float64)
        trace = float(np.trace(r))  # Shepperd's method: the largest of w, x, y, z first
        if trace > max(r[0, 0], r[1, 1], r[2, 2]):
            w = math.sqrt(max(1.0 + trace, 0.0)) / 2.0
            q = (w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w), (r[1, 0] - r[0, 1]) / (4 * w))
        else:
            i = int(np.argmax(np.diag(r)))
            j, k = (i + 1) % 3, (i + 2) % 3
            v = math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 0.0)) / 2.0
            xyz = [0.0, 0.0, 0.0]
            xyz[i], xyz[j], xyz[k] = v, (r[j, i] + r[i, j]) / (4 * v), (r[k, i] + r[i, k]) / (4 * v)
            q = ((r[k, j] - r[j, k]) / (4 * v), *xyz)
        quat = np.asarray(q, dtype=np.float64)
        quat = quat / np.linalg.norm(quat) * (1.0 if quat[0] >= 0 else -1.0)
        return cls(tuple(float(v) for v in np.asarray(position, dtype=np.float64)), tuple(float(v) for v in quat))  # type: ignore[arg-type]

    def inverse(self) -> Pose:
        """The inverse transform (parent to child)."""
        rot = self.rotation_matrix().T
        return Pose.from_rotation(rot, -rot @ np.asarray(self.position))

    def compose(self, other: Pose) -> Pose:
        """``self`` after ``other``: maps ``other``'s child frame to ``self``'s parent frame."""
        return Pose.from_rotation(self.rotation_matrix() @ other.rotation_matrix(), self.apply(other.position))

    def xyz_quat_xyzw(self) -> list[float]:
        """x, y, z (m) and the quaternion in ROS's order x, y, z, w."""
        w, x, y, z = self.quaternion
        return [*self.position, x, y, z, w]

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


@dataclass(frozen=True)
class PinholeCamera:
    """A depth camera's intrinsics in OpenCV's convention: the camera frame has x right, y down and
    z forward (the viewing direction); pixel (u, v) = (column, row), the centre of pixel (0, 0) at
    (0, 0); ``fx``, ``fy``, ``cx``, ``cy`` in pixels; ``distortion`` OpenCV's (k1, k2, p1, p2[, k3])
    of the plumb-bob model (zeros: none). Depth is the z coordinate in the camera frame (m), not
    the ray's length."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        k = _finite("camera intrinsics fx, fy, cx, cy", [self.fx, self.fy, self.cx, self.cy], (4,))
        if k[0] <= 0 or k[1] <= 0:
            raise InputError(f"camera focal lengths must be positive pixels, got fx={k[0]:g}, fy={k[1]:g}")
        for name, v in (("width", self.width), ("height", self.height)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or not 1 <= int(v) <= 20000:
                raise InputError(f"camera {name} must be a whole number of pixels in [1, 20000], got {v!r}")
        dist = _finite("camera distortion", list(self.distortion), (len(self.distortion),)) if self.distortion else np.zeros(0)
        if len(dist) not in (0, 4, 5, 8):
            raise InputError(
                f"camera distortion must be 4, 5 or 8 coefficients (OpenCV's k1, k2, p1, p2[, k3...]), got {len(dist)}"
            )
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "distortion", tuple(float(v) for v in dist))
        if any(self.distortion):
            self._check_invertible()

    def _check_invertible(self) -> None:
        """Every pixel must undistort to a ray that distorts back onto it (a real lens's model does;
        coefficients of 1e9 do not, and would turn the image into NaNs)."""
        u, v = np.meshgrid(np.linspace(0, self.width - 1, 9), np.linspace(0, self.height - 1, 9))
        with np.errstate(all="ignore"):
            rays = self.rays(u.ravel(), v.ravel())
            back = self.project(rays)
        miss = np.hypot(back[:, 0] - u.ravel(), back[:, 1] - v.ravel())
        bad = ~np.isfinite(miss) | (miss > 0.5)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(
                f"camera distortion {list(self.distortion)} cannot be undone over the {self.width} x {self.height} image: "
                f"pixel ({u.ravel()[i]:.0f}, {v.ravel()[i]:.0f}) does not map back onto itself; expected a lens's "
                "plumb-bob coefficients (OpenCV's k1, k2, p1, p2[, k3]; a real lens's are well under 10)"
            )

    @property
    def matrix(self) -> Array:
        """K, 3 x 3."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points: ArrayLike) -> Array:
        """Camera-frame points (..., 3), m, to pixel coordinates (..., 2) (u, v), distortion applied."""
        p = np.asarray(points, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = p[..., 0] / p[..., 2], p[..., 1] / p[..., 2]
        x, y = self._distort(x, y)
        return np.stack([self.fx * x + self.cx, self.fy * y + self.cy], axis=-1)

    def rays(self, u: ArrayLike, v: ArrayLike) -> Array:
        """The normalised image coordinates (x/z, y/z, 1) of pixels (u, v), distortion removed."""
        x = (np.asarray(u, dtype=np.float64) - self.cx) / self.fx
        y = (np.asarray(v, dtype=np.float64) - self.cy) / self.fy
        if any(self.distortion):
            x, y = self._undistort(x, y)
        return np.stack([x, y, np.ones_like(x)], axis=-1)

    def points(self, depth: ArrayLike) -> tuple[Array, NDArray[np.bool_]]:
        """The camera-frame points (m) of a depth image (height x width, m; 0, NaN or inf: no
        measurement) and the mask of the pixels they come from (row-major order)."""
        d = np.asarray(depth, dtype=np.float64)
        valid = np.isfinite(d) & (d > 0)
        v, u = np.nonzero(valid)
        return self.rays(u, v) * d[valid][:, None], valid

    def _distort(self, x: Array, y: Array) -> tuple[Array, Array]:
        if not any(self.distortion):
            return x, y
        k = (*self.distortion, 0.0, 0.0, 0.0, 0.0)[:8]
        r2 = x * x + y * y
        radial = (1 + k[0] * r2 + k[1] * r2**2 + k[4] * r2**3) / (1 + k[5] * r2 + k[6] * r2**2 + k[7] * r2**3)
        xd = x * radial + 2 * k[2] * x * y + k[3] * (r2 + 2 * x * x)
        yd = y * radial + k[2] * (r2 + 2 * y * y) + 2 * k[3] * x * y
        return xd, yd

    def _undistort(self, xd: Array, yd: Array) -> tuple[Array, Array]:
        x, y = xd.copy(), yd.copy()
        for _ in range(20):  # fixed-point iteration, as OpenCV's undistortPoints
            px, py = self._distort(x, y)
            x, y = x + (xd - px), y + (yd - py)
        return x, y

    def to_json(self) -> dict[str, Any]:
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "distortion": list(self.distortion),
        }
