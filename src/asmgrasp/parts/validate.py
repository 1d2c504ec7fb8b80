"""Checks every part passes before it is written (and that tests run on loaded parts).

General checks, for any family:

* every piece is a convex prism of positive volume;
* per horizontal slab, the pieces do not overlap (the area of their union equals the sum of their
  areas) and their union is exactly the designed cross-section (symmetric difference ~ 0);
* the mesh is watertight, outward-oriented, one connected body, and its volume equals the pieces'
  within :data:`VOLUME_TOL`.

Family checks (corner angle, hole clearance, ...) live with each family's generator.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from asmgrasp.errors import ValidationError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.solid import Prism

#: Relative tolerance of mesh volume against the pieces' volume (the issue's 0.1%).
VOLUME_TOL = 1e-3
#: Pieces must be convex to within the 10 nm coordinate grid (relative cross-product tolerance).
CONVEX_TOL = 1e-5
#: Relative area tolerance of the exact 2D partition checks (float round-off only).
AREA_TOL = 1e-7


@dataclass(frozen=True, eq=False)
class Slab:
    """A designed cross-section ``region`` (shapely polygon(s), m) occupied over [z0, z1]."""

    region: BaseGeometry
    z0: float
    z1: float


def check_pieces(pieces: Sequence[Prism]) -> None:
    if not pieces:
        raise ValidationError("part has no pieces")
    for k, p in enumerate(pieces):
        if not g2.is_convex(p.polygon, CONVEX_TOL):
            raise ValidationError(f"piece {k} is not a convex counter-clockwise polygon")
        if not p.z1 > p.z0 or p.volume <= 0.0:
            raise ValidationError(f"piece {k} has non-positive volume {p.volume:.3g} m^3")


def check_partition(pieces: Sequence[Prism], design: Sequence[Slab]) -> None:
    """Pieces are disjoint and their union equals the design, slab by slab."""
    levels = sorted({p.z0 for p in pieces} | {p.z1 for p in pieces} | {s.z0 for s in design} | {s.z1 for s in design})
    for za, zb in itertools.pairwise(levels):
        zm = 0.5 * (za + zb)
        polys = [shapely.Polygon(p.polygon) for p in pieces if p.z0 < zm < p.z1]
        wanted = [s.region for s in design if s.z0 < zm < s.z1]
        target = shapely.unary_union(wanted) if wanted else shapely.Polygon()
        got = shapely.unary_union(polys) if polys else shapely.Polygon()
        scale = max(target.area, got.area, 1e-12)
        summed = float(sum(p.area for p in polys))
        if summed - got.area > AREA_TOL * scale:
            raise ValidationError(
                f"pieces overlap between z = {za:.4f} and {zb:.4f} m: {summed - got.area:.3g} m^2 counted twice"
            )
        diff = got.symmetric_difference(target).area
        if diff > AREA_TOL * scale:
            raise ValidationError(
                f"pieces differ from the designed cross-section between z = {za:.4f} and {zb:.4f} m by {diff:.3g} m^2"
            )


def check_mesh(mesh: TriMesh, pieces_volume: float, components: int = 1) -> None:
    if not mesh.is_watertight():
        raise ValidationError("mesh is not watertight (an edge is not shared by exactly two faces)")
    volume = mesh.volume()
    if volume <= 0.0:
        raise ValidationError(f"mesh volume {volume:.3g} m^3 is not positive (inward-facing mesh?)")
    if abs(volume - pieces_volume) > VOLUME_TOL * pieces_volume:
        raise ValidationError(f"mesh volume {volume:.6g} m^3 differs from the pieces' {pieces_volume:.6g} m^3 by more than 0.1%")
    found = mesh.components()
    if found != components:
        raise ValidationError(f"expected {components} solid body(ies), the mesh has {found} components")


def check_solid(pieces: Sequence[Prism], mesh: TriMesh, design: Sequence[Slab], components: int = 1) -> None:
    """All general checks; a part is one body (``components`` = 1)."""
    check_pieces(pieces)
    check_partition(pieces, design)
    check_mesh(mesh, float(np.sum([p.volume for p in pieces])), components)
