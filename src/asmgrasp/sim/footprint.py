"""The part's footprint under the hand (:class:`Footprint`): where its pieces lie across a closing
axis, for the pre-shape's opening and the height at which a descending hand first lands on it.

Pure geometry, no simulation: the pieces' outlines (convex polygons in the part frame) are turned to
the part's pose and clipped to the band the pads (or the palm) sweep across the closing axis.
Positions along the closing axis are from the grasp point (m); heights are world z (m).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Gripper
from asmgrasp.parts.part import Part
from asmgrasp.types import Pose

#: Part heights within this of a pad's bottom count as under it, and the pads' sweep is this much
#: wider than the pads (the settled pose's tilt and contact depths are a fraction of this), m.
Z_TOLERANCE = 0.001


class Footprint:
    """The footprint of ``part``'s pieces (their outlines' edges and tops, part frame) against the
    pads, fingers and palm of ``gripper``."""

    def __init__(self, part: Part, gripper: Gripper) -> None:
        self.gripper = gripper
        self.count = len(part.pieces)
        starts, ends, index = [], [], []
        for k, piece in enumerate(part.pieces):
            starts.append(piece.polygon)
            ends.append(np.roll(piece.polygon, -1, axis=0))
            index.append(np.full(len(piece.polygon), k))
        self.edge_a = np.concatenate(starts)  # each edge's start, part frame (m)
        self.edge_b = np.concatenate(ends)  # ... and its end
        self.edge_piece = np.concatenate(index)  # the piece it bounds
        self.piece_top = np.array([p.z1 for p in part.pieces])  # each piece's top, part frame (m)

    def band(
        self, pose: Pose, x: float, y: float, axis_yaw: float, half_width: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int_]]:
        """The part's footprint clipped to the band of ``half_width`` across the closing axis through
        (x, y): the clipped pieces' vertices as positions along the closing axis (m, from the grasp
        point) and the index of their piece. Exact for convex pieces: a clipped convex polygon's
        vertices are its vertices inside the band and its edges' crossings of the band's sides."""
        rot = pose.rotation_matrix()[:2, :2]
        shift = np.asarray(pose.position[:2]) - np.array([x, y])
        a = self.edge_a @ rot.T + shift
        b = self.edge_b @ rot.T + shift
        u_dir = np.array([math.cos(axis_yaw), math.sin(axis_yaw)])
        v_dir = np.array([-u_dir[1], u_dir[0]])
        ua, va, ub, vb = a @ u_dir, a @ v_dir, b @ u_dir, b @ v_dir
        inside = np.abs(va) <= half_width
        us, pieces = [ua[inside]], [self.edge_piece[inside]]
        for line in (half_width, -half_width):
            cross = (va - line) * (vb - line) < 0
            t = (line - va[cross]) / (vb[cross] - va[cross])
            us.append(ua[cross] + t * (ub[cross] - ua[cross]))
            pieces.append(self.edge_piece[cross])
        return np.concatenate(us), np.concatenate(pieces)

    def farthest(self, pose: Pose, x: float, y: float, pad_bottom: float, axis_yaw: float, within: float = math.inf) -> float:
        """The farthest point (m, along the closing axis from the grasp point) of the part's
        footprint within the pads' sweep (the pad width plus ``Z_TOLERANCE`` across the closing
        axis; pieces reaching above ``pad_bottom``; points at most ``within`` from the grasp point
        along the closing axis, i.e. between pads standing there), for a grasp at (x, y) with
        closing axis ``axis_yaw`` on the part at ``pose``; 0 when there is none."""
        u, piece = self.band(pose, x, y, axis_yaw, self.gripper.pad_width / 2 + Z_TOLERANCE)
        count = self.count
        lo, hi = np.full(count, np.inf), np.full(count, -np.inf)
        np.minimum.at(lo, piece, u)  # a clipped convex piece spans an interval along the closing axis
        np.maximum.at(hi, piece, u)
        lo, hi = np.maximum(lo, -within), np.minimum(hi, within)  # its part between pads at +-within
        tall = (self.piece_top + pose.position[2] > pad_bottom) & (lo <= hi)
        return float(np.maximum(np.abs(lo[tall]), np.abs(hi[tall])).max()) if np.any(tall) else 0.0

    def landing(self, pose: Pose, x: float, y: float, axis_yaw: float) -> float:
        """The highest the pads' bottom can be when the fully open hand, descending at (x, y), first
        touches the part (m, world; -inf when nothing is below it): the top of the highest piece
        under a pad or an upper finger, or under the palm less the palm's height above the pads.
        An upper bound: the descent runs on from a clearance above it to the real contact."""
        pose_z = pose.position[2]
        best = -math.inf
        u, piece = self.band(pose, x, y, axis_yaw, self.gripper.pad_width / 2 + Z_TOLERANCE)
        if u.size:
            lo = np.full(self.count, np.inf)
            hi = np.full(self.count, -np.inf)
            np.minimum.at(lo, piece, u)
            np.maximum.at(hi, piece, u)
            g = self.gripper
            inner = g.stroke - Z_TOLERANCE
            outer = g.stroke + g.finger_recess + g.finger_thickness + Z_TOLERANCE
            under = ((hi >= inner) & (lo <= outer)) | ((lo <= -inner) & (hi >= -outer))
            if np.any(under):
                best = float(self.piece_top[under].max()) + pose_z
        palm_x, palm_y, _ = self.gripper.palm_half_size
        u, piece = self.band(pose, x, y, axis_yaw, palm_x + Z_TOLERANCE)
        palm = np.unique(piece[np.abs(u) <= palm_y + Z_TOLERANCE])
        if palm.size:
            best = max(
                best, float(self.piece_top[palm].max()) + pose_z - (self.gripper.palm_bottom + self.gripper.pad_height / 2)
            )
        return best
