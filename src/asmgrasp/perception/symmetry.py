"""A part's rotational symmetry, found on its surface, and pose errors modulo it.

A gear with 12 teeth looks the same turned by 30 degrees, a plain cylinder turned by any angle: a
pose of it is only defined up to those turns, and a located pose is right when it equals the
truth under one of them. The symmetry is found by turning the surface's samples about its
principal axes (through its centroid) and measuring how far the turned points lie from the
surface: the turns that leave them on it (within ``tol``) are the part's.

Transforms are 4 x 4 in the mesh file's frame (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.perception.registration import SurfaceModel, rotation_of_vector

Array = NDArray[np.float64]
_ORDERS = tuple(range(64, 1, -1))  # the discrete orders tried about an axis, the largest first
_CONTINUOUS = (0.413, 1.137, 2.291)
#: A shape this close to its turned self (m) looks the same to a depth camera (a pixel at 0.5 m is 0.8 mm).
SEEN_M = 0.0005  # turns (rad) a continuous symmetry passes, no discrete order does


@dataclass(frozen=True, eq=False)
class Symmetry:
    """The turns that leave the part as it is: ``elements`` (4 x 4, the identity first) and, for a
    body of revolution, its ``axis`` (unit, mesh frame, through ``centre``)."""

    elements: tuple[Array, ...]
    centre: Array
    axis: Array | None = None  # continuous about this axis
    order: int = 1  # the discrete order about the main axis (1: none)
    flips: int = 0  # half turns about perpendicular axes
    near: tuple[Array, ...] = ()  # turns that almost keep the part (a feature or two tells them apart): a view may not
    principal: tuple[Array, ...] = ()  # the surface's principal axes (unit, mesh frame): where a near symmetry's axis lies

    @property
    def label(self) -> str:
        if self.axis is not None:
            return "revolution" + (" with a flip" if self.flips else "")
        if self.order == 1 and not self.flips:
            return "none"
        return f"{self.order}-fold" + (f" with {self.flips} flip(s)" if self.flips else "")

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.label,
            "order": "continuous" if self.axis is not None else self.order,
            "flips": self.flips,
            "axis": None if self.axis is None else [round(float(v), 6) for v in self.axis],
            "elements": len(self.elements),
            "near": len(self.near),
        }

    def free_directions(self, t: Array) -> list[Array]:
        """The rotation axes (``t``'s frame) no view can pin down: a body of revolution's axis."""
        return [] if self.axis is None else [t[:3, :3] @ self.axis]

    def error(self, estimate: Array, truth: Array) -> tuple[float, float]:
        """The pose error modulo the symmetry: the centroid's distance (m) and the rotation's angle
        (rad) of the nearest equivalent of ``estimate`` to ``truth`` (a body of revolution: the
        angle between its axes)."""
        moved = float(np.linalg.norm((estimate[:3, :3] - truth[:3, :3]) @ self.centre + estimate[:3, 3] - truth[:3, 3]))
        if self.axis is not None:  # each element's turn of the axis (a flip reverses it)
            b = truth[:3, :3] @ self.axis
            dots = [float((estimate[:3, :3] @ e[:3, :3] @ self.axis) @ b) for e in self.elements]
            if self.flips:
                dots += [-d for d in dots]
            return moved, min(math.acos(float(np.clip(d, -1.0, 1.0))) for d in dots)
        angle = min(_angle(estimate[:3, :3] @ s[:3, :3], truth[:3, :3]) for s in self.elements)
        return moved, angle

    def about(self, axis: Array) -> Symmetry:
        """The symmetry with a turn about ``axis`` (mesh frame, through ``centre``) left free as well:
        what a pose trusted up to that turn (:attr:`Located.free_turn`) is judged modulo (its
        axis and centre; reversed where the part has a flip)."""
        return Symmetry(self.elements, self.centre, axis / np.linalg.norm(axis), 0, self.flips, (), self.principal)

    def same_direction(self, a: Array, b: Array, radians: float = math.radians(2)) -> bool:
        """Whether a turn of the symmetry takes direction ``a`` (unit, mesh frame) to ``b``: two
        resting faces the part cannot be told apart on."""
        if self.axis is not None:
            ca, cb = float(a @ self.axis), float(b @ self.axis)
            return abs(ca - cb) < radians or (self.flips > 0 and abs(ca + cb) < radians)
        return any(float((e[:3, :3] @ a) @ b) > math.cos(radians) for e in self.elements)

    def equivalent(self, a: Array, b: Array, metres: float = 0.005, radians: float = math.radians(5)) -> bool:
        """Whether poses ``a`` and ``b`` put the part in the same place, up to its symmetry."""
        moved, angle = self.error(a, b)
        return moved < metres and angle < radians


def surface_moments(vertices: Array, faces: NDArray[np.int64]) -> tuple[Array, Array]:
    """A triangle mesh's surface centroid and the second moments of its surface about it (per
    unit area), exactly."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    centre = (area[:, None] * tri.mean(1)).sum(0) / total
    rel = tri - centre
    s = rel.sum(1)
    second = np.einsum("t,tki,tkj->ij", area, rel, rel) + np.einsum("t,ti,tj->ij", area, s, s)
    return centre, second / (12.0 * total)


def _angle(r1: Array, r2: Array) -> float:
    return math.acos(float(np.clip((np.trace(r1.T @ r2) - 1.0) / 2.0, -1.0, 1.0)))


def _turn(axis: Array, angle: float, centre: Array) -> Array:
    out = np.eye(4)
    out[:3, :3] = rotation_of_vector(axis * angle)
    out[:3, 3] = centre - out[:3, :3] @ centre
    return out


def find_symmetry(
    surface: SurfaceModel, size: float, tol: float | None = None, moments: tuple[Array, Array] | None = None
) -> Symmetry:
    """The part's symmetry from its surface samples: turns about its principal axes that leave all
    but 1% of 2,000 dense samples within ``tol`` of the surface (default: 0.5% of the part's size,
    at least :data:`SEEN_M`: what a depth camera can tell apart, so that a many-sided polygon counts
    as round and a gear's teeth do not), the distance taken to the tangent planes of the three nearest other samples
    (so the samples' spacing does not count), so that a gear's teeth or a polygon's flats break the
    turns they break; the ``near`` turns keep the samples within 3% of the part's size on average.
    ``moments``: the surface's centroid and second moments about it, exact (:func:`surface_moments`;
    None: the samples'): a turn about an axis a tenth of a millimetre off moves the far side by more
    than the tolerance."""
    pts = surface.dense[: min(len(surface.dense), 2000)]
    tol = tol if tol is not None else max(0.005 * size, SEEN_M)
    centre, second = (
        moments if moments is not None else (surface.dense.mean(0), np.cov((surface.dense - surface.dense.mean(0)).T))
    )
    _, vecs = np.linalg.eigh(second)
    axes = [vecs[:, k] for k in range(3)]

    def keeps(t: Array) -> bool:
        """Whether turn ``t`` leaves all but 1% of the samples within ``tol`` of the surface: a
        tooth or a hole that moves shows in the tail, not in the mean."""
        for few in (pts[:100], pts[:400], pts):  # most turns fail on a few points
            moved = few @ t[:3, :3].T + t[:3, 3]
            _, near = surface.tree.query(moved, k=3)
            off = np.abs(((moved[:, None, :] - surface.dense[near]) * surface.dense_normals[near]).sum(2)).min(1)
            if np.mean(off > tol) > 0.01:
                return False
        return True

    best: tuple[int, Array | None, int] = (1, None, 0)  # order, axis, which
    for k, axis in enumerate(axes):
        if all(keeps(_turn(axis, a, centre)) for a in _CONTINUOUS):
            perpendicular = [axes[j] for j in range(3) if j != k]
            flips = int(any(keeps(_turn(p, math.pi, centre)) for p in perpendicular))
            elements = [np.eye(4)] + ([_turn(perpendicular[0], math.pi, centre)] if flips else [])
            return Symmetry(tuple(elements), centre, axis / np.linalg.norm(axis), 0, flips, (), tuple(axes))  # no near turns
        for n in _ORDERS:
            if n <= best[0]:
                break
            if all(keeps(_turn(axis, 2 * math.pi * j / n, centre)) for j in range(1, min(n // 2, 3) + 1)):
                best = (n, axis, k)
                break
    near = tuple(
        t
        for axis in axes
        for angle in (math.pi / 2, math.pi, 1.5 * math.pi, 2 * math.pi / 3, 4 * math.pi / 3)
        if _loosely(surface, surface.points, t := _turn(axis, angle, centre), 0.03 * size)
    )
    order, main, which = best
    elements = [np.eye(4)]
    if main is not None:
        elements = [_turn(main, 2 * math.pi * i / order, centre) for i in range(order)]
    flips = 0
    others = [axes[j] for j in range(3) if j != which] if main is not None else axes
    if main is not None and order >= 3:  # the moments are round about the main axis: its perpendicular axes are any two
        others = [_mirror_axis(surface, pts, main, others[0], order, centre)]
    for p in others:
        flip = _turn(p, math.pi, centre)
        if keeps(flip) and not any(_angle(flip[:3, :3], e[:3, :3]) < 1e-3 for e in elements):
            elements = elements + [flip @ e for e in elements]
            flips += 1
            if main is not None:
                break  # a cyclic group with one flip is dihedral: the rest follow
    near = tuple(t for t in near if not any(_angle(t[:3, :3], e[:3, :3]) < 0.05 for e in elements))
    return Symmetry(tuple(elements[:256]), centre, None, order, flips, near, tuple(axes))


def _mirror_axis(surface: SurfaceModel, pts: Array, main: Array, first: Array, order: int, centre: Array) -> Array:
    """The axis square to ``main`` whose half turn best keeps the surface: of an order-``order``
    part, the second moments are the same about every axis square to ``main``, so the principal
    axes there say nothing; a half turn about the axis at angle a, composed with the part's turns,
    covers every axis a + k pi / order, so the angles in [0, pi / order) are scanned (64 of them,
    by the samples' mean distance to the surface's tangent planes), the best refined by a golden-section search."""
    second = np.cross(main, first)
    few = pts[:200]

    def axis_at(angle: float) -> Array:
        return math.cos(angle) * first + math.sin(angle) * second

    def off(angle: float) -> float:
        t = _turn(axis_at(angle), math.pi, centre)
        moved = few @ t[:3, :3].T + t[:3, 3]
        _, near = surface.tree.query(moved, k=3)  # to the tangent planes, as :func:`find_symmetry` measures
        return float(np.abs(((moved[:, None, :] - surface.dense[near]) * surface.dense_normals[near]).sum(2)).min(1).mean())

    step = math.pi / order / 64
    angles = step * np.arange(64)
    best = float(angles[int(np.argmin([off(float(a)) for a in angles]))])
    lo, hi = best - step, best + step
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(16):
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        if off(a) < off(b):
            hi = b
        else:
            lo = a
    return axis_at((lo + hi) / 2)


def _loosely(surface: SurfaceModel, pts: Array, t: Array, tol: float) -> bool:
    d, _ = surface.tree.query(pts[:300] @ t[:3, :3].T + t[:3, 3], distance_upper_bound=4 * tol)
    return bool(np.mean(np.minimum(d, 4 * tol)) < tol)
