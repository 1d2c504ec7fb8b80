"""A surface that crosses itself, found from its cross-sections: the solid they enclose against
the volume the surface bounds (volumes in m^3)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

from asmgrasp.errors import InputError
from asmgrasp.parts.sections import section

#: A surface is refused as crossing itself when the solid its cross-sections enclose differs from
#: the volume it bounds (its signed volume) by more than this (a fraction): overlapping bodies count
#: their overlap twice (two boxes half overlapping: 37.5%), a surface turned inside out where it
#: crosses counts a part negative; a fine export's slivers that cross by float rounding change
#: nothing. (MeshFix's exact triangle test took a minute on a ring of 200 sections: not used.)
MAX_CROSSING_VOLUME = 0.01


def enclosed_volume(mesh: Any, boundaries: list[float], middles: list[Any]) -> float:
    """The volume (m^3) the mesh's cross-sections enclose (their union, layer by layer): Simpson's
    rule over each layer (exact where a section's area is quadratic in height: prisms, cones,
    spheres), its ends taken a hair inside the layer."""
    total = 0.0
    for (a, b), mid in zip(itertools.pairwise(boundaries), middles, strict=True):
        eps = 1e-4 * (b - a)
        ends = float(section(mesh, a + eps).area) + float(section(mesh, b - eps).area)
        total += (b - a) * (ends + 4.0 * float(mid.area)) / 6.0
    return total


def check_crossing(p: Path, mesh: Any, enclosed: float) -> None:
    """Refuse a surface that crosses itself: what its cross-sections enclose (``enclosed``, m^3)
    differs from the volume it bounds by more than :data:`MAX_CROSSING_VOLUME`."""
    differs = abs(enclosed - float(mesh.volume)) / max(float(mesh.volume), 1e-12)
    if differs > MAX_CROSSING_VOLUME:
        raise InputError(
            f"{str(p)!r} intersects itself: the solid its cross-sections enclose ({1e9 * enclosed:.5g} mm^3) differs from "
            f"the volume its surface bounds ({1e9 * float(mesh.volume):.5g} mm^3) by {100 * differs:.1f}%; expected one "
            "closed solid whose surface does not cross itself: union the overlapping bodies in the CAD tool"
        )
