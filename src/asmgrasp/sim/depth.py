"""Top-down depth (height) images without an OpenGL context.

Two renderers of the same image: each pixel holds the height (m) above the table of the first
surface seen straight down at its centre; part-centric (centred on the part's geometric centre).

* ``planes`` (default): exact and orthographic, from the half-spaces of the part's convex pieces.
  A vertical line meets a convex piece {p : n_i . p <= d_i} from z_lo = max over downward faces
  to z_hi = min over upward faces of (d_i - n_x x - n_y y) / n_z, if z_lo <= z_hi and every
  vertical face holds; the pixel's height is the largest z_hi over the pieces, or the table's 0.
  Any pose, tilted or not; vectorised over (piece, pixel) pairs within each piece's bounds.
* ``rays``: MuJoCo's ``mj_multiRay`` over the scene, to check the first: rays from one point
  50 m above the part through the pixel centres on the table plane (they diverge by at most
  2.4 mrad over 0.24 m, so a surface 50 mm up is seen at most 0.12 mm off its orthographic
  position); they see the table (group 0) and the part (group 1), not the gripper or the proxy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.config import check_value, is_integer_in
from asmgrasp.errors import InputError
from asmgrasp.parts.solid import Piece, Prism
from asmgrasp.types import PIXEL_SIZE, Pose

_HEIGHT = 50.0  # m, the rays' common origin above the table


@dataclass(frozen=True)
class DepthConfig:
    """Image size and scale: 96 x 96 pixels of 2.5 mm cover 240 mm, the largest parts with the
    open fingers of a grasp at their edge; a grasp-centric patch of 40 pixels spans the 80 mm
    opening plus both fingers (2 x 8 mm) with margin."""

    pixels: int = 96
    pixel_size: float = PIXEL_SIZE  # m
    method: str = "planes"  # or "rays"

    def __post_init__(self) -> None:
        if self.method not in ("planes", "rays"):
            raise InputError(f"DepthConfig.method must be 'planes' or 'rays', got {self.method!r}")
        if not is_integer_in(self.pixels, 8, 512):
            raise InputError(f"DepthConfig.pixels must be an integer in [8, 512], got {self.pixels!r}")
        check_value("DepthConfig", "pixel_size", self.pixel_size, 1e-4, 0.02)


class DepthCamera:
    """Renders height images of a scene (row 0 at +y, column 0 at -x: an image seen from above)."""

    def __init__(self, model: mujoco.MjModel, config: DepthConfig) -> None:
        self.model = model
        self.config = config
        n, s = config.pixels, config.pixel_size
        coords = (np.arange(n) - (n - 1) / 2) * s
        xs, ys = np.meshgrid(coords, coords[::-1])  # row 0 at +y
        # ray directions from the common origin: fixed, so computed once
        vec = np.column_stack([xs.ravel(), ys.ravel(), np.full(n * n, -_HEIGHT)])
        self._vec = vec / np.linalg.norm(vec, axis=1, keepdims=True)
        self._all = np.arange(n * n)
        self._groups = np.array([0, 1, 0, 0, 0, 0], dtype=np.uint8)  # the part only: a miss sees the table (z = 0)
        self._geomid = np.zeros(n * n, dtype=np.int32)
        self._dist = np.zeros(n * n, dtype=np.float64)

    def render(
        self,
        data: mujoco.MjData,
        centre: NDArray[np.float64],
        noise_std: float = 0.0,
        seed: int = 0,
        bounds: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]:
        """Heights (m) on the grid centred at ``centre`` (world x, y).

        ``bounds`` (xmin, ymin, xmax, ymax, zmax), world, m: the box holding everything above the
        table; only the pixels that can see into it are cast (with a margin of a pixel plus the
        rays' divergence), the others see the flat table at height 0."""
        n, s = self.config.pixels, self.config.pixel_size
        origin = np.array([centre[0], centre[1], _HEIGHT])
        if bounds is None:
            idx = self._all
        else:
            grow = _HEIGHT / (_HEIGHT - min(float(bounds[4]), 0.5 * _HEIGHT))  # a ray's spread above the table
            margin = s
            half = (n - 1) / 2
            lo_x = (grow * (bounds[0] - centre[0]) - margin) / s + half
            hi_x = (grow * (bounds[2] - centre[0]) + margin) / s + half
            lo_r = half - (grow * (bounds[3] - centre[1]) + margin) / s  # row 0 at +y
            hi_r = half - (grow * (bounds[1] - centre[1]) - margin) / s
            cols = np.arange(max(0, math.floor(lo_x)), min(n, math.ceil(hi_x) + 1))
            rows = np.arange(max(0, math.floor(lo_r)), min(n, math.ceil(hi_r) + 1))
            idx = (rows[:, None] * n + cols[None, :]).ravel()
        height = np.zeros(n * n)
        k = len(idx)
        if k:
            vec = self._vec[idx]
            mujoco.mj_multiRay(
                self.model, data, origin, vec.ravel(), self._groups, 1, -1, self._geomid[:k], self._dist[:k], None, k, 2 * _HEIGHT
            )
            dist = self._dist[:k]
            height[idx] = np.where(dist >= 0, _HEIGHT + dist * vec[:, 2], 0.0)
        if noise_std > 0:
            height = height + np.random.default_rng(seed).normal(0.0, noise_std, height.shape)
        return height.reshape(n, n).astype(np.float32)


class PlaneDepthCamera:
    """The exact orthographic renderer (see the module docstring) for one part's convex prisms.

    A part lying (nearly) flat, its z axis within ``FLAT_TILT`` of the vertical, takes a faster
    path: each piece is seen as its top face, filled row by row between the rows' crossings of the
    top polygon's edges, at the height of the top face's plane (the sides it would show are
    ``FLAT_TILT`` x its height wide: micrometres). Otherwise every pixel within a piece's bounds is
    tested against all its faces."""

    def __init__(self, pieces: Sequence[Piece], config: DepthConfig) -> None:
        self.config = config
        self._planes = _planes(pieces)
        prisms = [p for p in pieces if isinstance(p, Prism)]
        hulls = [p for p in pieces if not isinstance(p, Prism)]
        # general hulls (CoACD's) show sloped tops: on the flat path they take the general test
        self._hull_planes = _planes(hulls) if hulls else None
        edges = max((len(p.polygon) for p in prisms), default=3)
        top = np.zeros((len(prisms), edges + 1, 2))  # closed rings, padded by repeating the first vertex
        for k, piece in enumerate(prisms):
            m = len(piece.polygon)
            top[k, :m] = piece.polygon
            top[k, m:] = piece.polygon[0]
        self._ring = top
        self._z1 = np.array([p.z1 for p in prisms])

    def render(self, pose: Pose, centre: NDArray[np.float64], noise_std: float = 0.0, seed: int = 0) -> NDArray[np.float32]:
        """Heights (m) on the grid centred at ``centre`` (world x, y) of the part at ``pose``."""
        n = self.config.pixels
        rot = pose.rotation_matrix()
        shift = np.asarray(pose.position)
        height = np.zeros(n * n)
        if rot[2, 2] >= math.cos(FLAT_TILT):
            if len(self._z1):
                self._render_flat(height, rot, shift, centre)
            if self._hull_planes is not None:
                self._render_group(height, rot, shift, centre, *self._hull_planes)
        else:
            self._render_group(height, rot, shift, centre, *self._planes)
        if noise_std > 0:
            height = height + np.random.default_rng(seed).normal(0.0, noise_std, height.shape)
        return height.reshape(n, n).astype(np.float32)

    def _render_flat(
        self, height: NDArray[np.float64], rot: NDArray[np.float64], shift: NDArray[np.float64], centre: NDArray[np.float64]
    ) -> None:
        n, s = self.config.pixels, self.config.pixel_size
        half = (n - 1) / 2
        # the top faces in the world: the ring's x-y, and the plane n . p = d through each top
        ring = self._ring @ rot[:2, :2].T + (rot[:2, 2] * self._z1[:, None])[:, None, :] + shift[:2]
        normal = rot[:, 2]
        d = self._z1 + normal @ shift  # n_w . (R (x, y, z1) + t) = z1 + n_w . t
        y_lo, y_hi = ring[:, :, 1].min(axis=1), ring[:, :, 1].max(axis=1)
        r0 = np.clip(np.ceil(half - (y_hi - centre[1]) / s), 0, n).astype(np.int64)
        r1 = np.clip(np.floor(half - (y_lo - centre[1]) / s), -1, n - 1).astype(np.int64)
        rows = np.maximum(r1 - r0 + 1, 0)
        total = int(rows.sum())
        if not total:
            return
        piece = np.repeat(np.arange(len(rows)), rows)
        row = r0[piece] + np.arange(total) - np.repeat(np.cumsum(rows) - rows, rows)
        y = centre[1] - (row - half) * s
        a, b = ring[piece, :-1], ring[piece, 1:]  # (pairs, edges, 2)
        ay, by = a[:, :, 1], b[:, :, 1]
        crossing = (ay - y[:, None]) * (by - y[:, None]) <= 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (y[:, None] - ay) / (by - ay)
            x = a[:, :, 0] + t * (b[:, :, 0] - a[:, :, 0])
        ok = crossing & np.isfinite(x)
        x_l = np.where(ok, x, np.inf).min(axis=1)
        x_r = np.where(ok, x, -np.inf).max(axis=1)
        c0 = np.clip(np.ceil((x_l - centre[0]) / s + half), 0, n).astype(np.int64, copy=False)
        c1 = np.clip(np.floor((x_r - centre[0]) / s + half), -1, n - 1).astype(np.int64, copy=False)
        cols = np.maximum(c1 - c0 + 1, 0)
        pixels = int(cols.sum())
        if not pixels:
            return
        pair = np.repeat(np.arange(total), cols)
        col = c0[pair] + np.arange(pixels) - np.repeat(np.cumsum(cols) - cols, cols)
        k = piece[pair]
        px = centre[0] + (col - half) * s
        py = y[pair]
        z = (d[k] - normal[0] * px - normal[1] * py) / normal[2]
        np.maximum.at(height, row[pair] * n + col, z)

    def _render_group(
        self,
        height: NDArray[np.float64],
        rot: NDArray[np.float64],
        shift: NDArray[np.float64],
        centre: NDArray[np.float64],
        normals: NDArray[np.float64],
        offsets: NDArray[np.float64],
        vertices: NDArray[np.float64],
        starts: NDArray[np.intp],
    ) -> None:
        n, s = self.config.pixels, self.config.pixel_size
        half = (n - 1) / 2
        normals = normals @ rot.T  # world frame: n_w = R n, d_w = d + n_w . t
        offsets = offsets + normals @ shift
        world = vertices @ rot.T + shift
        lo = np.minimum.reduceat(world[:, :2], starts)
        hi = np.maximum.reduceat(world[:, :2], starts)
        # pixel ranges (inclusive) whose centres fall within each piece's bounds
        c0 = np.clip(np.ceil((lo[:, 0] - centre[0]) / s + half), 0, n).astype(np.int64)
        c1 = np.clip(np.floor((hi[:, 0] - centre[0]) / s + half), -1, n - 1).astype(np.int64)
        r0 = np.clip(np.ceil(half - (hi[:, 1] - centre[1]) / s), 0, n).astype(np.int64)
        r1 = np.clip(np.floor(half - (lo[:, 1] - centre[1]) / s), -1, n - 1).astype(np.int64)
        ncol = np.maximum(c1 - c0 + 1, 0)
        counts = ncol * np.maximum(r1 - r0 + 1, 0)
        total = int(counts.sum())
        if not total:
            return
        piece = np.repeat(np.arange(len(counts)), counts)
        local = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        col = c0[piece] + local % ncol[piece]
        row = r0[piece] + local // ncol[piece]
        x = centre[0] + (col - half) * s
        y = centre[1] - (row - half) * s
        nrm = normals[piece]
        value = offsets[piece] - nrm[:, :, 0] * x[:, None] - nrm[:, :, 1] * y[:, None]
        nz = nrm[:, :, 2]
        up, down = nz > _FLAT, nz < -_FLAT
        with np.errstate(divide="ignore", invalid="ignore"):
            z = value / nz
        z_hi = np.where(up, z, np.where(down | (value >= 0.0), np.inf, -np.inf)).min(axis=1)
        z_lo = np.where(down, z, -np.inf).max(axis=1)
        np.maximum.at(height, row * n + col, np.where(z_hi >= z_lo, z_hi, -np.inf))


def _planes(
    pieces: Sequence[Piece],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """The pieces' faces as half-spaces n . p <= d (part frame), padded with 0 . p <= 1; their
    vertices and where each piece's vertices start."""
    spaces = [p.halfspaces() for p in pieces]
    faces = max(len(d) for _, d in spaces)
    normals = np.zeros((len(pieces), faces, 3))
    offsets = np.ones((len(pieces), faces))
    for k, (nrm, d) in enumerate(spaces):
        normals[k, : len(d)] = nrm
        offsets[k, : len(d)] = d
    corners = [p.vertices() for p in pieces]
    vertices = np.concatenate(corners)
    starts = np.cumsum([0] + [len(v) for v in corners])[:-1].astype(np.intp)
    return normals, offsets, vertices, starts


#: The largest tilt (rad) at which the flat path is taken.
FLAT_TILT = 1e-3

#: Faces whose normal's vertical component is below this are vertical (their plane test is x-y only).
_FLAT = 1e-9
