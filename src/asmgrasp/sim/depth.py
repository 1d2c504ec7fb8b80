"""Top-down depth (height) images by ray casting, no OpenGL context.

Rays are cast with ``mj_multiRay`` from one point high above the part through a grid of pixel
centres on the table plane. From 50 m up the rays diverge by at most 2.4 mrad over a 0.24 m
field, so a surface 50 mm above the table is seen at most 0.12 mm off its orthographic position.
Each pixel holds the height (m) of the first surface
of the table (group 0) or part (group 1) along its ray; the gripper and the part's collision proxy
are not seen. Part-centric: the image is centred on the part's geometric centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.config import check_value
from asmgrasp.errors import InputError

_HEIGHT = 50.0  # m, the rays' common origin above the table


@dataclass(frozen=True)
class DepthConfig:
    """Image size and scale: 96 x 96 pixels of 2.5 mm cover 240 mm, the largest parts with the
    open fingers of a grasp at their edge; a grasp-centric patch of 40 pixels spans the 80 mm
    opening plus both fingers (2 x 8 mm) with margin."""

    pixels: int = 96
    pixel_size: float = 0.0025  # m

    def __post_init__(self) -> None:
        if isinstance(self.pixels, bool) or not isinstance(self.pixels, int) or not 8 <= self.pixels <= 512:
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
