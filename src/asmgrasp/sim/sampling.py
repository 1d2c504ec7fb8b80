"""Random grasp candidates as in the paper (section 3.3.2), without the simulator.

A grasp is (gx, gy, gz, gtheta): its centre from the part's geometric centre in the part frame (m)
and the yaw of its closing axis (rad, in [-pi/2, pi/2)). The planner draws a thousand of them per
plan as one array; :func:`sample_grasps` gives the same draws as :class:`asmgrasp.types.Grasp`\\ s.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from asmgrasp.config import is_integer_in
from asmgrasp.errors import InputError
from asmgrasp.parts.part import Part
from asmgrasp.types import Grasp


def sample_grasp_array(part: Part, count: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """(count, 4) random grasps: the centre uniform in the part's bounding box, gtheta uniform in
    [-pi/2, pi/2) (not antipodal, so displacement estimates stay unbiased). One row of draws per
    grasp: the first k grasps do not depend on ``count``."""
    if not is_integer_in(count, 0):
        raise InputError(f"count must be a non-negative integer, got {count!r}")
    lo, hi = part.bbox
    u = rng.random((count, 4))
    out = np.empty((count, 4))
    out[:, :3] = lo + u[:, :3] * (hi - lo) - np.asarray(part.geometric_center)
    out[:, 3] = -math.pi / 2 + u[:, 3] * math.pi
    return out


def sample_grasps(part: Part, count: int, rng: np.random.Generator) -> list[Grasp]:
    """The grasps of :func:`sample_grasp_array` (the same draws) as checked :class:`Grasp`\\ s."""
    return grasps_of(sample_grasp_array(part, count, rng))


def grasps_of(rows: NDArray[np.float64]) -> list[Grasp]:
    """(N, 4) grasp rows as :class:`Grasp`\\ s."""
    return [grasp_of(r) for r in rows]


def grasp_of(row: NDArray[np.float64]) -> Grasp:
    """One grasp row (gx, gy, gz, gtheta) as a :class:`Grasp`."""
    return Grasp(float(row[0]), float(row[1]), float(row[2]), float(row[3]))


def grasp_rows(grasps: list[Grasp] | NDArray[np.float64]) -> NDArray[np.float64]:
    """Grasps as an (N, 4) float64 array (an array is checked for its shape and finiteness)."""
    if isinstance(grasps, np.ndarray):
        if grasps.ndim != 2 or grasps.shape[1] != 4:
            raise InputError(f"grasps must be an (N, 4) array of gx, gy, gz, gtheta, got shape {grasps.shape}")
        if not np.all(np.isfinite(grasps)):
            raise InputError("grasps must be finite")
        return np.asarray(grasps, dtype=np.float64)
    return np.array([g.as_array() for g in grasps], dtype=np.float64).reshape(-1, 4)
