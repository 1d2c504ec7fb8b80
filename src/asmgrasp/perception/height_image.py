"""A camera's depth image resampled into the height image the networks take (``plan --depth
--networks-see measured``).

The networks see a top-down orthographic height image: 96 x 96 pixels of 2.5 mm centred on the
part, each the height (m) above the table of the first surface seen straight down at its centre,
row 0 at +y, column 0 at -x (:mod:`asmgrasp.sim.depth`; the planner renders it from a pose). Here
the same grid is filled from what a camera measured instead:

* each valid pixel of the depth image becomes a point in the camera frame (its intrinsics,
  distortion removed: :meth:`PinholeCamera.points`), then in the table (world) frame through the
  camera's pose there (the camera's believed pose in the base frame and the cell's table), which
  gives its x, y on the grid;
* its height is its distance above the table plane the locator measured in the same image
  (``table``: n . p + d = 0, n towards the camera) where there is one, else its world z: a depth
  scale or extrinsic error moves the table in the world by millimetres (1 % of 0.5 m is 5 mm)
  but barely moves a point's height above the table seen in the same image;
* a grid pixel takes the median height of the points falling in it (a camera at 0.4-0.7 m puts
  several points in a 2.5 mm pixel: the median is the surface's height without the noise's
  spread, and at an edge it takes the side covering more of the pixel, as the render's centre
  test does); heights below the table are the table (0);
* a pixel no point fell in is filled from its nearest measured neighbour where it is one of a few
  (at most :data:`HOLE_PX` together: a dropout on a surface, a sensor's hole at an edge). A larger
  unseen patch is a shadow: what the camera's line of sight could not reach behind something
  nearer it (the table behind the part, on its side away from the camera; a bracket's base behind
  its flange). It takes the height of the first pixel seen beyond it, walking away from the
  camera over the grid: the surface the shadow falls on, which goes on under it (the table, for
  the part's own shadow), and the table (0) where the walk leaves the grid (out of view). Its
  nearest neighbour would instead grow the occluder by its shadow, a wall that keeps the fingers
  away from the part's far side. A bracket seen from 0.5 m at 27 deg by an ideal camera: the
  mean error over its pixels against the rendered image 2.4 mm (3.0 mm with the shadow left at
  the table). Hidden surfaces are still missed where the shadow's far side is another height (a
  bracket's base ending inside its flange's shadow).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import InputError
from asmgrasp.sim.depth import DepthConfig
from asmgrasp.types import PinholeCamera, Pose

#: The most grid pixels missing together that are filled from their neighbours (else the table).
HOLE_PX = 6


def measured_heights(
    depth: NDArray[np.floating],
    camera: PinholeCamera,
    camera_in_world: Pose,
    centre: NDArray[np.float64],
    table: NDArray[np.float64] | None = None,
    config: DepthConfig | None = None,
) -> NDArray[np.float32]:
    """The height image (m, float32; :data:`DepthConfig` grid, row 0 at +y) centred at ``centre``
    (world x, y, m) of the depth image ``depth`` (z-depth, m; 0 or NaN: none) taken by ``camera``
    at ``camera_in_world`` (the camera frame, OpenCV axes, in the table's world frame), heights
    above the measured ``table`` plane (camera frame; None: the world's z = 0). See the module
    docstring."""
    cfg = config or DepthConfig()
    d = np.asarray(depth, dtype=np.float64)
    if d.shape != (camera.height, camera.width):
        raise InputError(f"the depth image is {d.shape[1]} x {d.shape[0]} px; the camera's is {camera.width} x {camera.height}")
    points, _ = camera.points(d)
    world = points @ camera_in_world.rotation_matrix().T + np.asarray(camera_in_world.position)
    height = world[:, 2] if table is None else _above(points, np.asarray(table, dtype=np.float64))
    n, s = cfg.pixels, cfg.pixel_size
    half = (n - 1) / 2
    col = np.rint((world[:, 0] - centre[0]) / s + half).astype(np.int64)
    row = np.rint(half - (world[:, 1] - centre[1]) / s).astype(np.int64)
    inside = (col >= 0) & (col < n) & (row >= 0) & (row < n) & np.isfinite(height)
    image, seen = _medians(row[inside] * n + col[inside], height[inside], n * n)
    image = np.maximum(image, 0.0).reshape(n, n)
    eye = ((np.asarray(camera_in_world.position[:2]) - centre) / s) * (1.0, -1.0) + half  # the camera over the grid (col, row)
    return _fill(image, seen.reshape(n, n), eye).astype(np.float32)


def _above(points: NDArray[np.float64], table: NDArray[np.float64]) -> NDArray[np.float64]:
    """The points' heights (m) above the plane n . p + d = 0 (camera frame; n, unit, towards the camera)."""
    normal, offset = table[:3], float(table[3])
    norm = float(np.linalg.norm(normal))
    if table.shape != (4,) or not np.isfinite(table).all() or norm < 1e-9:
        raise InputError(f"the table plane must be 4 finite numbers n, d with n nonzero, got {table.tolist()}")
    return (points @ normal + offset) / norm


def _medians(cell: NDArray[np.int64], value: NDArray[np.float64], cells: int) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The median of ``value`` in each of ``cells`` cells (0 where none) and which had any."""
    out = np.zeros(cells)
    seen = np.zeros(cells, dtype=bool)
    if not len(cell):
        return out, seen
    order = np.lexsort((value, cell))
    cell, value = cell[order], value[order]
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    counts = np.diff(np.r_[starts, len(cell)])
    lo, hi = starts + (counts - 1) // 2, starts + counts // 2  # the middle one or two of each run
    out[cell[starts]] = 0.5 * (value[lo] + value[hi])
    seen[cell[starts]] = True
    return out, seen


def _fill(image: NDArray[np.float64], seen: NDArray[np.bool_], eye: NDArray[np.float64]) -> NDArray[np.float64]:
    """Small holes (at most :data:`HOLE_PX` unseen pixels together) take their nearest seen
    pixel's height; larger unseen patches the first seen pixel's beyond them, away from the camera
    (``eye``: its column and row over the grid); the table where none is (see the module docstring)."""
    if seen.all() or not seen.any():
        return image
    from scipy.ndimage import distance_transform_edt, label

    groups, _ = label(~seen)
    sizes = np.bincount(groups.ravel())
    small = (groups > 0) & (sizes[groups] <= HOLE_PX)
    out = image.copy()
    if small.any():
        _, (r, c) = distance_transform_edt(~seen, return_indices=True)
        out = np.where(small, image[r, c], image)
    r, c = np.nonzero((groups > 0) & ~small)
    out[r, c] = _beyond(image, seen, r, c, eye)
    return out


def _beyond(
    image: NDArray[np.float64], seen: NDArray[np.bool_], r: NDArray[np.intp], c: NDArray[np.intp], eye: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The height of the first seen pixel from each of (``r``, ``c``) stepping away from the
    camera over the grid (``eye``: its column and row); the table (0) where the walk leaves the grid."""
    n = image.shape[0]
    away = np.stack([c - eye[0], r - eye[1]], axis=1)
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
    value = np.zeros(len(r))
    todo = np.ones(len(r), dtype=bool)
    for k in range(1, 2 * n):
        if not todo.any():
            break
        cc = np.rint(c + k * away[:, 0]).astype(np.int64)
        rr = np.rint(r + k * away[:, 1]).astype(np.int64)
        todo &= (cc >= 0) & (cc < n) & (rr >= 0) & (rr < n)
        hit = todo.copy()
        hit[todo] = seen[rr[todo], cc[todo]]
        value[hit] = image[rr[hit], cc[hit]]
        todo &= ~hit
    return value
