"""Top-down depth (height) images by ray casting, no OpenGL context.

Rays are cast with ``mj_multiRay`` from one point high above the part through a grid of pixel
centres on the table plane. From 50 m up the rays diverge by at most 2.4 mrad over a 0.24 m
field, so a surface 50 mm above the table is seen at most 0.12 mm off its orthographic position.
Each pixel holds the height (m) of the first surface
of the table (group 0) or part (group 1) along its ray; the gripper and the part's collision proxy
are not seen. Part-centric: the image is centred on the part's geometric centre.
"""

from __future__ import annotations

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
        self._vec_flat = self._vec.ravel().copy()
        self._groups = np.array([1, 1, 0, 0, 0, 0], dtype=np.uint8)
        self._geomid = np.zeros(n * n, dtype=np.int32)
        self._dist = np.zeros(n * n, dtype=np.float64)

    def render(
        self, data: mujoco.MjData, centre: NDArray[np.float64], noise_std: float = 0.0, seed: int = 0
    ) -> NDArray[np.float32]:
        """Heights (m) on the grid centred at ``centre`` (world x, y)."""
        n = self.config.pixels
        origin = np.array([centre[0], centre[1], _HEIGHT])
        mujoco.mj_multiRay(
            self.model, data, origin, self._vec_flat, self._groups, 1, -1, self._geomid, self._dist, None, n * n, 2 * _HEIGHT
        )
        height = np.where(self._dist >= 0, _HEIGHT + self._dist * self._vec[:, 2], 0.0)
        if noise_std > 0:
            height = height + np.random.default_rng(seed).normal(0.0, noise_std, height.shape)
        return height.reshape(n, n).astype(np.float32)
