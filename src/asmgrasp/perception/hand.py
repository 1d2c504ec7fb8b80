"""The hand seen in the same image as the part: where the fingers really are relative to the camera.

An in-hand view from a camera beside the fixture measures the part relative to the camera. The
robot places its hand at the view pose with its placement error (repeatability), so a part pose
read against the commanded hand carries that error, drawn anew at every view, and the insertion
adds its own: in a cell whose placement error is 0.5 mm, the part read against the commanded hand
is 0.61 mm off (median; ``benchmarks/hand_reference.py``, docs/inhand.md), and 0.01 mm read against
the fingers. The fingers are in the same image and the robot knows their geometry and
opening (its model and encoders): registering them gives where the hand really is relative to the
camera, and the part read relative to the fingers no longer carries the view pose's error.

The gripper is a set of boxes (the simulated Franka Hand's palm, pads and fingers). The fit is a
translation (the placement error; the view pose's yaw is the wrist's, measured by its encoder):
point to plane on the nearest face of the nearest box, truncated, iterated. Only the directions
the finger points pin down are corrected (the normal matrix's eigenvalues against
``min_share``): a view that sees only the pads' bottoms corrects z alone.

Frames: world (z up), m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from asmgrasp.sim.inhand import Boxes

Array = NDArray[np.float64]


@dataclass(frozen=True)
class HandFit:
    """The hand's registration: ``shift`` (3, m) moves the view's points (and its camera) to where
    the fingers say they are; ``pinned`` how many directions the finger points pin down (0-3);
    ``points`` and ``inliers`` (share within ``inlier_m`` after the fit)."""

    shift: Array
    pinned: int
    points: int
    inliers: float

    @property
    def used(self) -> bool:
        return self.pinned > 0

    def to_json(self) -> dict[str, object]:
        return {
            "shift_mm": [round(float(v) * 1e3, 4) for v in self.shift],
            "pinned": self.pinned,
            "points": self.points,
            "inliers": round(self.inliers, 4),
        }


@dataclass(frozen=True)
class HandConfig:
    """The fit's settings (m)."""

    min_points: int = 40  # fewer finger points in view: no fit (the view as the commanded hand says)
    trunc_m: float = 0.003  # a point farther than this from every box is not the gripper's (the part, a flying pixel)
    inlier_m: float = 0.0008
    # A direction is pinned where the points' normals along it weigh at least this many points
    # (the normal matrix's eigenvalue): at 0.2 mm of depth noise, 5 give about 0.1 mm.
    min_weight: float = 5.0
    max_shift_m: float = 0.005  # a fit farther than this is not the placement error: refused
    steps: int = 8


def nearest_faces(points: Array, boxes: Boxes) -> tuple[Array, Array]:
    """For each point, the signed distance along the normal of the nearest box face (point minus
    face, outward positive) and that normal (world): the face's rectangle's nearest point decides
    which face is nearest."""
    n = len(points)
    best = np.full(n, np.inf)
    signed = np.zeros(n)
    normal = np.zeros((n, 3))
    for c, r, h in zip(boxes.centres, boxes.rotations, boxes.halves, strict=True):
        q = (points - c) @ r  # box frame
        for axis in range(3):
            for sign in (1.0, -1.0):
                on = np.clip(q, -h, h)
                on[:, axis] = sign * h[axis]
                gap = np.linalg.norm(q - on, axis=1)
                closer = gap < best
                best[closer] = gap[closer]
                signed[closer] = sign * (q[closer, axis] - sign * h[axis])
                normal[closer] = sign * r[:, axis]
    return signed, normal


def fit_hand(finger_points: Array, boxes: Boxes, cfg: HandConfig = HandConfig()) -> HandFit:
    """The translation that puts ``finger_points`` (world, as the robot places them from its believed
    camera) on the gripper's ``boxes``: point to plane, truncated at ``trunc_m``; the directions the
    points do not pin down are left at zero. No fit (a zero shift, ``pinned`` 0) where fewer than
    ``min_points`` are in view or the fit moves farther than ``max_shift_m``."""
    pts = np.asarray(finger_points, dtype=np.float64).reshape(-1, 3)
    zero = HandFit(np.zeros(3), 0, len(pts), float("nan"))
    if len(pts) < cfg.min_points or len(boxes) == 0:
        return zero
    shift = np.zeros(3)
    basis = np.zeros((3, 0))
    for _ in range(cfg.steps):
        d, nrm = nearest_faces(pts + shift, boxes)
        keep = np.abs(d) < cfg.trunc_m
        if keep.sum() < cfg.min_points:
            return zero
        a = nrm[keep].T @ nrm[keep]
        b = -(nrm[keep] * d[keep, None]).sum(0)
        w, v = np.linalg.eigh(a)
        pinned = w >= cfg.min_weight
        basis = v[:, pinned]
        if basis.shape[1] == 0:
            return zero
        step = basis @ ((basis.T @ b) / w[pinned])
        shift = shift + step
        if np.linalg.norm(step) < 1e-6:
            break
    if np.linalg.norm(shift) > cfg.max_shift_m:
        return zero
    d, _ = nearest_faces(pts + shift, boxes)
    return HandFit(shift, basis.shape[1], len(pts), float(np.mean(np.abs(d) < cfg.inlier_m)))


def hidden_by(points: Array, camera: Array, boxes: Boxes, lift: float = 0.0005) -> NDArray[np.bool_]:
    """Which of ``points`` (world, m) a box of ``boxes`` (the gripper's, where the robot believes
    it) stands between and ``camera``: the segment from each point, ``lift`` m towards the camera
    (off a face the point touches), to the camera crosses a box (the slab test in each box's frame)."""
    out = np.zeros(len(points), dtype=bool)
    ray = camera - points
    length = np.linalg.norm(ray, axis=1, keepdims=True)
    start = points + ray / np.maximum(length, 1e-12) * lift
    for centre, rotation, half in zip(boxes.centres, boxes.rotations, boxes.halves, strict=True):
        a = (start - centre) @ rotation  # the segment's ends in the box's frame
        b = (camera - centre) @ rotation
        with np.errstate(divide="ignore", invalid="ignore"):  # along an axis the segment does not move: +-inf
            t1, t2 = (-half - a) / (b - a), (half - a) / (b - a)
        near, far = np.fmin(t1, t2).max(axis=1), np.fmax(t1, t2).min(axis=1)
        out |= (near <= far) & (far >= 0.0) & (near <= 1.0)
    return out


def in_frustum(points: Array, camera: Array, frame: Array, half_tan: float) -> NDArray[np.bool_]:
    """Which of ``points`` (world, m) lie in the field of view of a pinhole camera at ``camera``
    whose axes are ``frame``'s columns (image x, image y, the optical axis; world) and whose image
    spans ``half_tan`` (the tangent of half its field of view) either way of the axis."""
    local = (points - camera) @ frame
    z = local[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return (z > 0) & (np.abs(local[:, 0]) <= half_tan * z) & (np.abs(local[:, 1]) <= half_tan * z)
