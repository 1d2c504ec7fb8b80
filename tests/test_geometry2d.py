"""Exact convex decomposition, checked by invariants on random polygons with and without holes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given
from hypothesis import strategies as st

from asmgrasp.parts import geometry2d as g2


@st.composite
def star_polygons(draw: st.DrawFn) -> tuple[np.ndarray, list[np.ndarray]]:
    """Random star-shaped polygons around the origin, optionally with a central regular hole."""
    n = draw(st.integers(3, 40))
    gaps = np.array(draw(st.lists(st.floats(0.2, 1.0), min_size=n, max_size=n)))
    angles = np.cumsum(gaps) / gaps.sum() * 2 * math.pi
    radii = np.array(draw(st.lists(st.floats(0.012, 0.05), min_size=n, max_size=n)))
    outer = g2.quantize(np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1))
    holes = []
    if draw(st.booleans()):
        hole = g2.quantize(g2.regular_polygon(draw(st.integers(4, 24)), 0.005, phase=draw(st.floats(0, 1))))
        holes.append(hole)
    poly = shapely.Polygon(outer, [h[::-1] for h in holes])
    assume(poly.is_valid and all(shapely.Polygon(outer).contains(shapely.Polygon(h).buffer(1e-4)) for h in holes))
    return outer, holes


@given(star_polygons())
def test_decomposition_is_an_exact_convex_partition(poly: tuple[np.ndarray, list[np.ndarray]]) -> None:
    outer, holes = poly
    target = shapely.Polygon(outer, [h[::-1] for h in holes])
    pieces = g2.convex_decomposition(outer, holes)
    shapes = [shapely.Polygon(p) for p in pieces]
    for p in pieces:
        assert g2.is_convex(p)
    total = sum(s.area for s in shapes)
    assert total == pytest.approx(target.area, rel=1e-9)
    union = shapely.unary_union(shapes)
    assert union.symmetric_difference(target).area < 1e-9 * target.area
    # disjoint: union area equals the sum of areas
    assert union.area == pytest.approx(total, rel=1e-9)
    # uses only the polygon's own vertices: nothing approximated
    own = {tuple(v) for v in np.concatenate([outer, *holes])}
    assert all(tuple(v) in own for p in pieces for v in p)


@given(star_polygons())
def test_decomposition_beats_triangulation(poly: tuple[np.ndarray, list[np.ndarray]]) -> None:
    outer, holes = poly
    _, tri = g2.triangulate(outer, holes)
    pieces = g2.convex_decomposition(outer, holes)
    assert len(pieces) <= len(tri)
    if g2.is_convex(g2.ccw(outer)) and not holes:
        assert len(pieces) == 1


def test_convex_square_is_one_piece_and_l_needs_two() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert len(g2.convex_decomposition(square)) == 1
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    assert len(g2.convex_decomposition(ell)) == 2


def test_polygon_helpers() -> None:
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    assert g2.signed_area(square) == 4.0 and g2.signed_area(square[::-1]) == -4.0
    np.testing.assert_allclose(g2.centroid(square), [1, 1])
    np.testing.assert_allclose(np.degrees(g2.interior_angles(square)), 90.0)
    assert g2.is_convex(square) and not g2.is_convex(square[::-1])
    bowtie = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)
    assert not g2.is_convex(bowtie)
    with_mid = np.array([[0, 0], [1, 0], [2, 0], [2, 2], [0, 2]], float)
    assert len(g2.drop_collinear(with_mid)) == 4
    assert g2.distance_to_convex([3.0, 1.0], square) == pytest.approx(1.0)
    assert g2.distance_to_convex([1.0, 1.0], square) == 0.0


@given(st.integers(3, 60))
def test_interior_angles_sum(n: int) -> None:
    poly = g2.regular_polygon(n, 0.03, phase=0.3)
    assert g2.interior_angles(poly).sum() == pytest.approx((n - 2) * math.pi)
