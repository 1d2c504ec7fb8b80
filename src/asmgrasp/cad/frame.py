"""The automatic insertion frame: where a part's task wants it, found on the placed, repaired mesh
(a gear's bore axis, a bracket's 90 degree corner, a shape's centre of mass; part frame, m)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import InputError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.sections import polygons

#: The angle (rad) within which a bracket's corner counts as 90 degrees for ``auto``.
CORNER_TOLERANCE = math.radians(2.0)


def auto_frame(mesh: Any, rule: str, shadow: Any) -> tuple[np.ndarray, float, str]:
    """The insertion frame (part frame, m; yaw, rad) a task uses (``rule``: its
    :attr:`~asmgrasp.tasks.PartNeeds.frame`), found on the placed, repaired mesh, and how:
    "bore", a gear's bore axis (the centre of the largest circle inside the through-hole, a hole of
    its top-down ``shadow``, nearest the part's centre) on its bottom face; "corner", a bracket's
    90 degree corner of its shadow's outline (of those within :data:`CORNER_TOLERANCE`, the one
    whose two sides are longest) on its bottom face, x along the corner's bisector into the part;
    "mass", a shape's centre of mass (uniform density)."""
    if rule == "mass":
        com = np.asarray(mesh.center_mass, dtype=np.float64)
        return com, 0.0, "auto: the centre of mass"
    if rule == "bore":
        found = []
        for poly in polygons(shadow):
            for ring in poly.interiors:
                circle = shapely.maximum_inscribed_circle(shapely.Polygon(ring), 1e-7)
                centre = np.asarray(circle.coords[0])
                found.append((float(np.linalg.norm(centre)), -circle.length, centre))
        if not found:
            raise InputError(
                "found no through-hole for the gear's bore (its top-down outline has no hole); give --insertion-frame X,Y,Z"
            )
        _, radius, centre = min(found, key=lambda f: (round(f[0], 6), f[1]))
        return (
            np.array([centre[0], centre[1], 0.0]),
            0.0,
            f"auto: the axis of the through-hole nearest the centre, {-2e3 * radius:.2f} mm wide",
        )
    outline = max(polygons(shadow), key=lambda g: g.area)
    ring = g2.ccw(np.asarray(shapely.Polygon(outline.exterior).simplify(1e-5).exterior.coords)[:-1])
    angles = g2.interior_angles(ring)
    sides = np.linalg.norm(np.roll(ring, -1, axis=0) - ring, axis=1)  # side k runs from vertex k to k + 1
    corners = np.flatnonzero(np.abs(angles - math.pi / 2) <= CORNER_TOLERANCE)
    if not len(corners):
        raise InputError("found no 90 degree corner on the bracket's outline (seen from above); give --insertion-frame X,Y,Z,YAW")
    k = int(max(corners, key=lambda c: (round(min(sides[c], sides[c - 1]), 6), sides[c] + sides[c - 1])))
    into = (ring[(k + 1) % len(ring)] - ring[k]) / sides[k]
    back = (ring[k - 1] - ring[k]) / sides[k - 1]
    bisector = into + back
    yaw = math.atan2(bisector[1], bisector[0])
    shorter = 1e3 * min(sides[k], sides[k - 1])
    return (
        np.array([ring[k][0], ring[k][1], 0.0]),
        yaw,
        f"auto: the 90 degree corner with the longest sides ({shorter:.1f} mm and longer; {len(corners)} such corners)",
    )
