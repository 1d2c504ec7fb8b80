"""How low the hand can go over the fixture before its fingers (or its palm) land on it
(:func:`finger_floor`): what a search takes as the bottom of its reach (issue 38).

Where the fingers cannot follow the part into its opening (a bracket in a walled jig: 20 mm pads
beside a 4 mm plate), the part goes in only as far as the fingers let it before they stand on the
fixture's top, a fraction of a millimetre here. A search that waits for a fall deeper than that
never ends, and going back to where it began it puts the part back on the wall's top. The robot
knows the fixture's model, its own fingers and where it commanded the hand: the fixture's top
under each of the gripper's boxes gives the height at which the first of them lands, and a search
whose hand comes down to it has found the opening.

Pure geometry on the fixture's pieces (their outlines and tops, the fixture frame at
the scene's ``fixture_origin`` in the world), the gripper's boxes as the scene
holds them, moved from the hand's true pose to the one the robot believes it commanded. A piece's
top is its highest point over its whole outline (a chamfer counts at its top), as the planner's
:mod:`asmgrasp.planner.reach` takes it. World z up, SI units.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Points sampled along and across each box's bottom face.
SAMPLES = (5, 3)
#: A search whose hand comes within this of where the fingers land on the fixture has found the
#: opening (m): the part is as deep as this hand can take it. Twice this above it, it does not
#: start (the believed height of the part in the hand, the view's, is good to about this).
FLOOR_TOLERANCE = 0.0002


def top_under(pieces: Any, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """The top of the highest of ``pieces`` (convex outlines and tops, fixture frame) over each of
    ``points`` (n, 2; fixture frame, m); -inf where none stands."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    top = np.full(len(points), -np.inf)
    for piece in pieces:
        hull = np.asarray(piece.polygon, dtype=np.float64)
        lo, hi = hull.min(axis=0), hull.max(axis=0)
        near = np.flatnonzero(np.all((points >= lo - 1e-9) & (points <= hi + 1e-9), axis=1))
        if not len(near):
            continue
        if (np.roll(hull[:, 0], -1) - hull[:, 0]) @ (np.roll(hull[:, 1], -1) + hull[:, 1]) > 0:
            hull = hull[::-1]  # clockwise: turned, so that inside is on the left of every edge
        p = points[near]
        inside = np.ones(len(near), dtype=bool)
        for a, b in zip(hull, np.roll(hull, -1, axis=0), strict=True):
            inside &= (b[0] - a[0]) * (p[:, 1] - a[1]) - (b[1] - a[1]) * (p[:, 0] - a[0]) >= -1e-9
        top[near[inside]] = np.maximum(top[near[inside]], float(piece.z1))
    return top


def finger_floor(scene: Any, believed: tuple[NDArray[np.float64], float] | None = None) -> float:
    """The hand's height (world z of its grasp point, m) at which the first of the gripper's boxes
    (pads, fingers, palm) lands on ``scene``'s fixture, the hand at its x, y and yaw now or, given,
    at ``believed`` (the grasp point's x, y and the yaw the robot commanded: the boxes' offsets from
    the hand are the fingers' as they are, their opening known to the robot). -inf without a fixture
    or where no box is over it."""
    fixture = scene.fixture
    if fixture is None:
        return -math.inf
    model, data, ids = scene.model, scene.data, scene.ids
    hand = scene.hand_pose()
    x, y, yaw = (hand[0], hand[1], hand[3]) if believed is None else (believed[0][0], believed[0][1], believed[1])
    c, s = math.cos(yaw - hand[3]), math.sin(yaw - hand[3])  # the boxes turned from the hand's true yaw to the believed one
    u = np.linspace(-1.0, 1.0, SAMPLES[0])
    v = np.linspace(-1.0, 1.0, SAMPLES[1])
    grid = np.stack(np.meshgrid(u, v, indexing="ij"), axis=-1).reshape(-1, 2)
    geoms = ids.gripper_geoms
    size, centre, rot = model.geom_size[geoms], data.geom_xpos[geoms], data.geom_xmat[geoms].reshape(-1, 3, 3)
    corners = (
        centre[:, None]
        + (grid[None, :, :1] * size[:, None, :1]) * rot[:, None, :, 0]
        + (grid[None, :, 1:] * size[:, None, 1:2]) * rot[:, None, :, 1]
    )  # (boxes, samples, 3)
    bottom = centre[:, 2] - np.einsum("bi,bi->b", np.abs(rot[:, 2]), size)  # each box's lowest point, world z
    rel = corners[..., :2] - hand[:2]  # from the hand's true grasp point
    world = np.array([x, y]) + np.stack([c * rel[..., 0] - s * rel[..., 1], s * rel[..., 0] + c * rel[..., 1]], axis=-1)
    origin = scene.fixture_origin
    top = top_under(fixture.pieces, world.reshape(-1, 2) - np.asarray(origin[:2])).reshape(len(geoms), -1).max(axis=1)
    return float(np.max(top + origin[2] + (float(hand[2]) - bottom)))
