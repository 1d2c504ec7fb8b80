"""The simplified cross-section's coves (issue 40): a cove that Douglas-Peucker leaves as three or
more reflex corners in a row (a root fillet deeper than the tolerance) is drawn with one corner
fewer where that stays within the tolerance of the mesh's outline both ways, and left as it is
where it would not."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
import shapely.affinity

from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.sections import simplify_region, straighten_coves
from asmgrasp.parts.sleeves import sleeves, with_sleeve

TOLERANCE = 5e-5  # m: the import's default (asmgrasp.cad.settings.SECTION_TOLERANCE)


def _filleted_l(radius_mm: float) -> shapely.Polygon:
    """An L of 10 mm legs 4 mm wide (m) with its inner corner rounded to ``radius_mm``, finely
    tessellated, as a CAD export draws it."""
    l_shape = shapely.Polygon([(0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10)])
    return shapely.affinity.scale(l_shape.buffer(radius_mm, 32).buffer(-radius_mm, 32), 1e-3, 1e-3, origin=(0, 0))


def _reflex(polygon: shapely.Polygon) -> int:
    ring = g2.ccw(np.asarray(polygon.exterior.coords)[:-1])
    return int((g2.turn_cross(ring) < 0).sum())


@pytest.mark.parametrize("radius_mm", [0.5, 0.6, 0.8])
def test_a_cove_deeper_than_the_tolerance_loses_a_reflex_corner_and_stays_within_it(radius_mm: float) -> None:
    raw = _filleted_l(radius_mm)
    plain = shapely.Polygon(raw.exterior).simplify(TOLERANCE)
    straight = simplify_region(raw, TOLERANCE)
    assert _reflex(plain) >= 3 and _reflex(straight) == _reflex(plain) - 1
    ring = g2.ccw(np.asarray(straight.exterior.coords)[:-1])
    plain_ring = g2.ccw(np.asarray(plain.exterior.coords)[:-1])
    assert len(g2.convex_decomposition(ring)) < len(g2.convex_decomposition(plain_ring))
    assert straight.is_valid
    assert shapely.hausdorff_distance(straight.exterior, raw.exterior, densify=0.01) <= TOLERANCE * (1 + 1e-6)
    assert abs(straight.area - raw.area) < TOLERANCE * raw.length


def test_a_cove_whose_chord_would_stray_beyond_the_tolerance_is_left_as_it_was() -> None:
    """A 0.4 mm fillet turning 90 degrees: Douglas-Peucker's three reflex corners; one chord, moved
    half its depth, would stray about 0.06 mm: kept."""
    raw = _filleted_l(0.4)
    plain = shapely.Polygon(raw.exterior).simplify(TOLERANCE)
    assert _reflex(plain) == 3
    assert straighten_coves(plain, raw.exterior, TOLERANCE).equals_exact(plain, 0.0)


def test_an_outline_without_coves_is_unchanged() -> None:
    square = shapely.Polygon([(0, 0), (0.01, 0), (0.01, 0.01), (0, 0.01)]).buffer(0.001, 16)
    plain = square.simplify(TOLERANCE)
    assert straighten_coves(plain, square.exterior, TOLERANCE).equals_exact(plain, 0.0)


def _bored(outline: shapely.Polygon, sides: int = 20, radius: float = 0.004) -> shapely.Polygon:
    angles = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    return shapely.Polygon(outline.exterior, [radius * np.column_stack([np.cos(angles), np.sin(angles)])])


def test_a_bore_through_two_stacks_gets_a_sleeve_of_the_fewest_sides_that_fits() -> None:
    """A rim and a hub (two stacks: their shadows differ) with the same bore: one sleeve through both,
    a triangle where the hub holds one, each stack's hole the sleeve's; none for a hub too narrow
    for a hexagon, or where the bores differ."""
    rim, hub = shapely.Point(0, 0).buffer(0.02, 64), shapely.Point(0, 0).buffer(0.01, 64)
    shadows = [_bored(rim), _bored(hub)]
    (sleeve,) = sleeves(shadows, TOLERANCE)
    assert sleeve.stacks == (0, 1) and len(sleeve.outline) == 3
    outline = shapely.Polygon(sleeve.outline)
    assert all(shapely.Polygon(disc.exterior).buffer(-TOLERANCE).contains(outline) for disc in (rim, hub))
    assert outline.contains(shapely.Polygon(sleeve.hole))
    for shadow in shadows:
        (hole,) = with_sleeve(shadow, sleeve).interiors
        assert shapely.Polygon(hole).equals(outline)
    narrow = shapely.Point(0, 0).buffer(0.0045, 64)  # a hexagon about the bore reaches 4.68 mm
    assert sleeves([_bored(rim), _bored(narrow)], TOLERANCE) == []
    assert sleeves([_bored(rim), _bored(hub, radius=0.0035)], TOLERANCE) == []


def test_two_bores_side_by_side_never_get_overlapping_sleeves() -> None:
    """Two 8 mm bores through a plate and a boss above it, 8.4 to 20 mm apart: each gets a sleeve
    or keeps its rings of pieces, and no two sleeves overlap (nor hold the other's bore)."""
    plate, boss = shapely.box(-0.03, -0.02, 0.03, 0.02), shapely.box(-0.025, -0.014, 0.025, 0.014)
    angles = 2 * np.pi * (np.arange(20) + 0.5) / 20
    ring = 0.004 * np.column_stack([np.cos(angles), np.sin(angles)])
    for apart in np.linspace(0.0084, 0.02, 30):
        bores = [ring + np.array([-apart / 2, 0.0]), ring + np.array([apart / 2, 0.0])]
        found = sleeves([shapely.Polygon(outline.exterior, bores) for outline in (plate, boss)], TOLERANCE)
        outlines = [shapely.Polygon(s.outline) for s in found]
        assert all(not a.intersects(b) for i, a in enumerate(outlines) for b in outlines[i + 1 :]), apart
        for outline, sleeve in zip(outlines, found, strict=True):
            others = [b for b in bores if not np.allclose(b, sleeve.hole)]
            assert not any(outline.intersects(shapely.Polygon(b)) for b in others), apart
    assert len(found) == 2  # 20 mm apart: a sleeve each
