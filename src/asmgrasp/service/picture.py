"""The page's depth picture, drawn straight into pixels with numpy and written as a small PNG.

What ``asmgrasp plan --out`` draws with matplotlib (``asmgrasp.sim.render.plan_picture``), without
a figure: on the left the depth image in viridis (dark: the table, yellow: the highest point) with
its colour bar, on the right the contact (blue) and no-go (red) masks; on both the chosen grasp
(red, the gripper's full opening) and the runners-up (orange), and the insertion frame (a cross,
and its x axis 10 mm long). Each depth pixel is ``SCALE`` x ``SCALE`` picture pixels. The same
image frame as the figure's: x to the right, y up, in mm from the part's geometric centre.

Why not the figure: a matplotlib figure of two panels with a colour bar and tight layout took
0.5-1.3 s to draw and save per request (``benchmarks/view_latency.py``'s ``drawing_p50_ms``), more
than the plan; these pixels take a few milliseconds. The figure's titles and axis labels are the
page's caption instead (``legend``), with the depth range it maps.
"""

from __future__ import annotations

import base64
import math
import struct
import zlib
from functools import cache
from typing import Any

import numpy as np

#: Picture pixels per depth pixel (a 96-pixel image becomes 288 x 288 per panel).
SCALE = 3
#: Grey pixels between the panels and around the colour bar.
GAP = 8
#: The colour bar's width (pixels).
BAR = 12
CHOSEN = (214, 39, 40)  # red
RUNNER = (255, 140, 0)  # orange
CONTACT = (44, 127, 184)
NOGO = (214, 48, 31)
BACKGROUND = (255, 255, 255)


@cache
def _viridis() -> np.ndarray:
    """matplotlib's viridis as 256 RGB bytes (the colour map, not pyplot: no figure, no lock)."""
    from matplotlib import colormaps

    return np.round(colormaps["viridis"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def png(rgb: np.ndarray) -> bytes:
    """``rgb`` (H x W x 3 uint8) as a PNG file: 8-bit RGB, no filter, zlib level 1 (flat colours: small anyway)."""
    h, w, _ = rgb.shape
    raw = np.concatenate([np.zeros((h, 1), np.uint8), np.ascontiguousarray(rgb, np.uint8).reshape(h, w * 3)], axis=1)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw.tobytes(), 1)) + chunk(b"IEND", b"")


def depth_pixels(depth: np.ndarray, nothing: tuple[int, int, int] = BACKGROUND) -> np.ndarray:
    """A depth image (m; inf where nothing was seen) as ``SCALE`` x ``SCALE`` blocks of viridis
    from its nearest to its farthest value (H*SCALE x W*SCALE x 3 uint8); ``nothing`` where inf."""
    seen = np.isfinite(depth)
    lo, hi = (float(depth[seen].min()), float(depth[seen].max())) if seen.any() else (0.0, 0.0)
    level = np.zeros(depth.shape, np.intp)
    if hi > lo:
        level[seen] = np.round((depth[seen] - lo) / (hi - lo) * 255).astype(np.intp)
    rgb = _viridis()[level]
    rgb[~seen] = nothing
    return np.repeat(np.repeat(rgb, SCALE, axis=0), SCALE, axis=1)


def _segment(panel: np.ndarray, a: np.ndarray, b: np.ndarray, colour: tuple[int, int, int], width: int) -> None:
    """A line from ``a`` to ``b`` (panel pixels: column, row) ``width`` pixels thick, clipped to the panel."""
    n = max(2, math.ceil(float(np.hypot(*(b - a)))) * 2)
    t = np.linspace(0.0, 1.0, n)[:, None]
    points = a + t * (b - a)
    r = width // 2
    offsets = np.arange(-r, width - r)
    cols = (np.rint(points[:, 0])[:, None, None] + offsets[None, :, None]).astype(int)
    rows = (np.rint(points[:, 1])[:, None, None] + offsets[None, None, :]).astype(int)
    cols, rows = np.broadcast_arrays(cols, rows)
    inside = (cols >= 0) & (cols < panel.shape[1]) & (rows >= 0) & (rows < panel.shape[0])
    panel[rows[inside], cols[inside]] = colour


def _marks(panel: np.ndarray, to_px: Any, grasps: list[tuple[np.ndarray, float]], reach_mm: float, frame: Any) -> None:
    """The grasps (the first the chosen one) and the insertion frame on one panel."""
    for k, (mid, yaw) in reversed(list(enumerate(grasps))):  # the chosen one drawn last: on top
        axis = np.array([math.cos(yaw), math.sin(yaw)]) * reach_mm
        colour, width = (CHOSEN, 3) if k == 0 else (RUNNER, 1)
        _segment(panel, to_px(mid - axis), to_px(mid + axis), colour, width)
    (fx, fy), heading, mark = frame
    centre = to_px(np.array([fx, fy]))
    for d in (np.array([1.0, 1.0]), np.array([1.0, -1.0])):  # the cross, 8 pixels across
        _segment(panel, centre - 4 * d, centre + 4 * d, mark, 2)
    tip = to_px(np.array([fx + 10 * math.cos(heading), fy + 10 * math.sin(heading)]))
    _segment(panel, centre, tip, mark, 1)
    back = (centre - tip) / max(1e-9, float(np.hypot(*(centre - tip))))
    for turn in (0.5, -0.5):  # the arrow's head, 5 pixels
        c, s = math.cos(turn), math.sin(turn)
        _segment(panel, tip, tip + 5 * np.array([c * back[0] - s * back[1], s * back[0] + c * back[1]]), mark, 1)


def draw(
    depth: np.ndarray,
    contact: np.ndarray,
    nogo: np.ndarray,
    grasps: list[tuple[np.ndarray, float]],
    reach_mm: float,
    frame_mm: tuple[float, float],
    heading: float,
    pixel_mm: float,
) -> np.ndarray:
    """The picture's pixels (H x W x 3 uint8): ``depth`` (m) and the masks, with ``grasps`` (their
    midpoints in mm from the image centre and closing-axis yaws; the first the chosen one) spanning
    ``reach_mm`` each way, and the insertion frame at ``frame_mm`` with its x axis at ``heading`` (rad)."""
    n = depth.shape[0]
    half = n * pixel_mm / 2

    def to_px(xy: np.ndarray) -> np.ndarray:  # mm -> (column, row) in a panel; row 0 at y = +half
        return np.array([(xy[0] + half) / pixel_mm * SCALE, (half - xy[1]) / pixel_mm * SCALE])

    left = depth_pixels(depth)
    right = np.full((n, n, 3), BACKGROUND, np.uint8)
    right[contact], right[nogo] = CONTACT, NOGO
    right = np.repeat(np.repeat(right, SCALE, axis=0), SCALE, axis=1)
    _marks(left, to_px, grasps, reach_mm, (frame_mm, heading, (255, 255, 255)))
    _marks(right, to_px, grasps, reach_mm, (frame_mm, heading, (0, 0, 0)))
    side = n * SCALE
    bar = np.repeat(_viridis()[::-1][np.linspace(0, 255, side).astype(np.intp)][:, None, :], BAR, axis=1)
    grey = np.full((side, GAP, 3), 235, np.uint8)
    return np.concatenate([left, grey[:, : GAP // 2], bar, grey, right], axis=1)


def picture(part: Any, depth: np.ndarray, pose: Any, plan: Any, reach_m: float, pixel_size: float) -> tuple[str, dict[str, Any]]:
    """The picture of ``plan`` on ``depth`` (``pixel_size`` m per pixel) as a PNG ``data:`` URL, and
    its legend (what the page writes under it: the panels, the colours and the depth range, mm)."""
    from asmgrasp.tasks import masks

    centre = pose.apply(np.asarray(part.geometric_center))
    frame = pose.apply(np.asarray(part.insertion_frame.position))[:2] - centre[:2]
    contact, nogo = masks(depth, frame, pixel_size)
    rot = pose.rotation_matrix()
    yaw0 = math.atan2(rot[1, 0], rot[0, 0])
    grasps = []
    for s in (plan.best, *plan.runners_up):
        g = s.grasp
        grasps.append(((rot @ np.array([g.gx, g.gy, g.gz]))[:2] * 1e3, yaw0 + g.gtheta))
    frame_mm = (float(frame[0] * 1e3), float(frame[1] * 1e3))
    rgb = draw(depth, contact, nogo, grasps, reach_m * 1e3, frame_mm, yaw0 + part.insertion_frame.yaw, pixel_size * 1e3)
    half = depth.shape[0] * pixel_size / 2 * 1e3
    legend = {
        "depth_mm": [round(float(depth.min()) * 1e3, 2), round(float(depth.max()) * 1e3, 2)],
        "extent_mm": [-half, half],
        "left": "depth image (viridis: dark the lowest, yellow the highest; the bar between the panels): "
        "the plan (red) and the runners-up (orange)",
        "right": "contact (blue) and no-go (red) masks; insertion frame (x, its x axis)",
        "frame": "x to the right, y up, mm from the part's geometric centre",
    }
    return "data:image/png;base64," + base64.b64encode(png(rgb)).decode("ascii"), legend
