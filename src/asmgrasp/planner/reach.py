"""Where the hand may hold a part that goes down into a user's fixture (issue 38).

A grasp whose fingers (or palm) meet the fixture before the part is seated cannot push it home:
the descent stops on the fixture's top, and the part is dropped from there and must fall in on its
own, which a fit of a few hundredths of a millimetre a side does not allow (measured: on the
0.1 mm peg, 34 of 40 planned grasps held the peg so low that the pads landed on the block with the
peg 1 mm into its hole; the same trials held 11 mm higher seated 35 of 40). :class:`FingerRoom`
says, for grasps in the part frame, whether the hand clears the fixture with the part seated;
:func:`finger_room` keeps one per task, part and gripper.

Pure geometry, no simulation, in the fixture frame: the part as it sits seated (its insertion frame
on the seat, turned to the seat's yaw), the fixture's pieces as a height map (the top of the
highest piece over each cell, 0.5 mm cells), and per grasp the fingers' columns (from the part's
farthest point along the closing axis within the pads' band outwards by the finger's recess and
thickness, the pads' width across) and the palm's rectangle. A grasp clears where the pads' bottom
stands at least :data:`MARGIN` above the fixture under the fingers and the palm's underside above
the fixture under the palm. SI units.
"""

from __future__ import annotations

import math
import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.sim.footprint import Z_TOLERANCE, Footprint
from asmgrasp.types import Pose

if TYPE_CHECKING:
    from asmgrasp.cell import Gripper
    from asmgrasp.parts.fixtures import Fixture, Target
    from asmgrasp.parts.part import Part

#: How far above the fixture the pads' bottom must stand with the part seated, m: the descent runs
#: on past the seat by about this much before it is judged (a seat without a floor).
MARGIN = 0.001
#: Where no grasp clears the fixture, the planner keeps those whose fingers land within this much
#: of the deepest (m): the part is let go lower, already in its opening. Measured (40 paired
#: trials, observed, default cell / a world of 0.5 mm placement error with the spiral): the key
#: 0.93 -> 1.00 / 0.38 -> 1.00, the ring 1.00 -> 1.00 / 0.93 -> 0.90, the pins 0.95 -> 0.93 /
#: 0.68 -> 0.57, the jig 1.00 -> 1.00 / 0.90 -> 0.70 (docs/assembly.md).
DEEPEST = 0.001
#: The height map's cell, m.
CELL = 0.0005
#: Points sampled along and across each finger's column, and across the palm.
FINGER_SAMPLES, PALM_SAMPLES = (4, 3), (6, 6)


class FingerRoom:
    """Whether grasps of ``part`` (part frame rows gx, gy, gz, gtheta) keep ``gripper``'s fingers and
    palm clear of ``fixture`` with the part seated on ``target`` (entered from above)."""

    def __init__(self, fixture: Fixture, target: Target, part: Part, gripper: Gripper) -> None:
        self.gripper, self.part = gripper, part
        frame = part.insertion_frame
        yaw = target.pose.yaw - frame.yaw
        c, s = math.cos(yaw), math.sin(yaw)
        fx, fy, fz = (float(v) for v in frame.position)
        tx, ty, tz = (float(v) for v in target.pose.position)
        # the part frame's pose (fixture frame) that puts its insertion frame on the seat
        self.seated = Pose.planar(tx - (c * fx - s * fy), ty - (s * fx + c * fy), yaw, tz - fz)
        self.footprint = Footprint(part, gripper)
        self.centre = np.asarray(part.geometric_center, dtype=np.float64)
        reach = float(np.abs(np.asarray(part.bbox)).max()) + gripper.stroke + gripper.finger_recess + gripper.finger_thickness
        reach = max(reach, float(np.hypot(*gripper.palm_half_size[:2]))) + 0.005
        self._height_map(fixture, np.asarray(self.seated.position[:2]), reach + float(np.abs(part.bbox).max()))

    def _height_map(self, fixture: Fixture, middle: NDArray[np.float64], half: float) -> None:
        """The top of the highest fixture piece over each cell of the square of ``half`` around
        ``middle`` (fixture frame, m; 0, the table, where no piece stands)."""
        n = math.ceil(2 * half / CELL) + 1
        self.origin = middle - half
        xs = self.origin[0] + CELL * np.arange(n)
        ys = self.origin[1] + CELL * np.arange(n)
        px, py = np.meshgrid(xs, ys, indexing="ij")
        heights = np.zeros((n, n))
        for piece in fixture.pieces:
            top = float(piece.z1)
            hull = np.asarray(piece.polygon, dtype=np.float64)  # the piece's x-y outline, convex
            if (np.roll(hull[:, 0], -1) - hull[:, 0]) @ (np.roll(hull[:, 1], -1) + hull[:, 1]) > 0:
                hull = hull[::-1]  # clockwise: turned, so that inside is on the left of every edge
            lo, hi = hull.min(0), hull.max(0)
            i0, i1 = np.searchsorted(xs, lo[0]), np.searchsorted(xs, hi[0], side="right")
            j0, j1 = np.searchsorted(ys, lo[1]), np.searchsorted(ys, hi[1], side="right")
            if i1 <= i0 or j1 <= j0:
                continue
            sx, sy = px[i0:i1, j0:j1], py[i0:i1, j0:j1]
            inside = np.ones(sx.shape, dtype=bool)
            for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):  # counter-clockwise: inside is on the left
                inside &= (b[0] - a[0]) * (sy - a[1]) - (b[1] - a[1]) * (sx - a[0]) >= -1e-9
            block = heights[i0:i1, j0:j1]
            block[inside] = np.maximum(block[inside], top)
        self.heights, self.size = heights, n

    def floor_under(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """The fixture's top under each of ``points`` (..., 2; fixture frame, m)."""
        ij = np.rint((points - self.origin) / CELL).astype(np.int64)
        ok = np.all((ij >= 0) & (ij < self.size), axis=-1)
        ij = np.clip(ij, 0, self.size - 1)
        return np.where(ok, self.heights[ij[..., 0], ij[..., 1]], 0.0)

    def clear(self, rows: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Per grasp row (gx, gy, gz, gtheta; part frame, from the geometric centre): whether the
        fingers and the palm stay :data:`MARGIN` clear of the fixture with the part seated."""
        return self.room(rows) >= 0.0

    def room(self, rows: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per grasp row: how far (m) the fingers and the palm stand above :data:`MARGIN` over the
        fixture with the part seated; negative: the hand lands on the fixture that far short of the
        seat (the part is let go there)."""
        g, seated = self.gripper, self.seated
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
        grasp = seated.apply(rows[:, :3] + self.centre)  # the grasp points, fixture frame
        axis = seated.yaw + rows[:, 3]
        u = np.stack([np.cos(axis), np.sin(axis)], axis=1)[:, None, None, :]
        v = np.stack([-np.sin(axis), np.cos(axis)], axis=1)[:, None, None, :]
        pad_bottom = grasp[:, 2] - g.pad_height / 2
        far = self.farthest(grasp[:, :2], pad_bottom, axis)
        at = grasp[:, None, None, :2]
        across = np.linspace(-g.pad_width / 2, g.pad_width / 2, FINGER_SAMPLES[1])[None, None, :, None]
        out = np.linspace(0.0, g.finger_recess + g.finger_thickness, FINGER_SAMPLES[0])[None, :, None, None]
        floor = np.zeros(len(rows))
        for sign in (1.0, -1.0):
            along = sign * (far[:, None, None, None] + out)
            pts = at + along * u + across * v
            floor = np.maximum(floor, self.floor_under(pts).reshape(len(rows), -1).max(axis=1))
        pu = np.linspace(-g.palm_half_size[1], g.palm_half_size[1], PALM_SAMPLES[0])[None, :, None, None]
        pv = np.linspace(-g.palm_half_size[0], g.palm_half_size[0], PALM_SAMPLES[1])[None, None, :, None]
        palm_floor = self.floor_under(at + pu * u + pv * v).reshape(len(rows), -1).max(axis=1)
        return np.minimum(pad_bottom - floor, grasp[:, 2] + g.palm_bottom - palm_floor) - MARGIN

    def farthest(
        self, xy: NDArray[np.float64], pad_bottom: NDArray[np.float64], axis: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """:meth:`asmgrasp.sim.footprint.Footprint.farthest` of the seated part for many grasps at
        once: per grasp (fixture frame xy, the pads' bottom, the closing axis's yaw) the farthest
        point of the part along the closing axis within the pads' band (pieces reaching above the
        pads' bottom), m; 0 where there is none."""
        fp, seated = self.footprint, self.seated
        rot = seated.rotation_matrix()[:2, :2]
        a = (fp.edge_a @ rot.T + np.asarray(seated.position[:2]))[None] - xy[:, None]  # (N, E, 2)
        b = (fp.edge_b @ rot.T + np.asarray(seated.position[:2]))[None] - xy[:, None]
        ud = np.stack([np.cos(axis), np.sin(axis)], axis=1)[:, None]
        vd = np.stack([-np.sin(axis), np.cos(axis)], axis=1)[:, None]
        ua, va, ub, vb = (a * ud).sum(-1), (a * vd).sum(-1), (b * ud).sum(-1), (b * vd).sum(-1)
        hw = self.gripper.pad_width / 2 + Z_TOLERANCE
        values, masks = [ua], [np.abs(va) <= hw]
        for line in (hw, -hw):
            cross = (va - line) * (vb - line) < 0
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(cross, (line - va) / np.where(cross, vb - va, 1.0), 0.0)
            values.append(ua + t * (ub - ua))
            masks.append(cross)
        starts = np.flatnonzero(np.r_[True, np.diff(fp.edge_piece) != 0])  # each piece's first edge
        lo = np.full((len(xy), fp.count), np.inf)
        hi = np.full((len(xy), fp.count), -np.inf)
        for val, mask in zip(values, masks, strict=True):
            lo = np.minimum(lo, np.minimum.reduceat(np.where(mask, val, np.inf), starts, axis=1))
            hi = np.maximum(hi, np.maximum.reduceat(np.where(mask, val, -np.inf), starts, axis=1))
        tall = ((fp.piece_top + seated.position[2])[None] > pad_bottom[:, None]) & (lo <= hi)
        reach = np.where(tall, np.maximum(np.abs(np.where(tall, lo, 0.0)), np.abs(np.where(tall, hi, 0.0))), 0.0)
        return np.asarray(reach.max(axis=1))


_ROOMS: weakref.WeakKeyDictionary[Any, dict[tuple[str, str], FingerRoom | None]] = weakref.WeakKeyDictionary()


def finger_room(task: Any, part: Part, gripper: Gripper) -> FingerRoom | None:
    """The :class:`FingerRoom` of ``part`` in ``task``'s seat (kept per task, part and gripper);
    None where the task does not say where it is seated from above (the built-in fixtures, a
    seat entered from the side)."""
    if not hasattr(task, "seat_from_above"):
        return None
    from asmgrasp.tasks.assembly import part_key

    kept = _ROOMS.setdefault(task, {})
    key = (repr(part_key(part)), gripper.digest())
    if key not in kept:
        seat = task.seat_from_above(part)
        kept[key] = None if seat is None else FingerRoom(seat[0], seat[1], part, gripper)
    return kept[key]
