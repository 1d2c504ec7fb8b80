"""The boundary mesh of prism unions: closed, oriented, exact volume, components; and its limits."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given
from hypothesis import strategies as st

from asmgrasp.errors import GeometryError
from asmgrasp.parts.boundary import TriMesh, union_mesh
from asmgrasp.parts.solid import Prism, center_of_mass


def box(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float) -> Prism:
    return Prism(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), z0, z1)


def _check(mesh: TriMesh, volume: float) -> trimesh.Trimesh:
    assert mesh.is_watertight()
    t = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    assert t.is_watertight and t.is_winding_consistent
    assert mesh.volume() == pytest.approx(volume, rel=1e-12)
    return t


def test_boxes_sharing_a_face_merge_into_one_body() -> None:
    pieces = [box(0, 0, 0.01, 0.01, 0, 0.01), box(0.01, 0, 0.02, 0.01, 0, 0.01)]
    mesh = union_mesh(pieces)
    _check(mesh, 2e-6)
    assert mesh.components() == 1
    assert len(mesh.vertices) == 12  # the shared face's corners are kept; no internal faces
    assert len(mesh.faces) == 20


def test_disjoint_boxes_are_separate_bodies() -> None:
    mesh = union_mesh([box(0, 0, 0.01, 0.01, 0, 0.01), box(0.03, 0, 0.04, 0.01, 0, 0.02)])
    _check(mesh, 3e-6)
    assert mesh.components() == 2


def test_wall_flush_with_plate_edge_has_no_t_junction() -> None:
    # a wall on part of a plate's edge, its outer face flush with the plate's side
    pieces = [box(0, 0, 0.05, 0.04, 0, 0.003), box(0.01, 0, 0.03, 0.004, 0.003, 0.03)]
    _check(union_mesh(pieces), 0.05 * 0.04 * 0.003 + 0.02 * 0.004 * 0.027)


@given(st.lists(st.tuples(st.integers(1, 8), st.integers(1, 8)), min_size=1, max_size=6))
def test_random_staircases_are_closed(steps: list[tuple[int, int]]) -> None:
    """Nested boxes growing narrower upwards, sharing one corner: a terraced solid."""
    pieces, z, volume = [], 0.0, 0.0
    w = 0.1
    for dw, dz in steps:
        w -= 0.01 * dw / 8
        pieces.append(box(0, 0, w, w, z, z + 0.001 * dz))
        volume += w * w * 0.001 * dz
        z += 0.001 * dz
    _check(union_mesh(pieces), volume)


def test_edge_contact_is_not_watertight() -> None:
    # two boxes touching along one vertical line only: not a 2-manifold
    mesh = union_mesh([box(0, 0, 0.01, 0.01, 0, 0.01), box(0.01, 0.01, 0.02, 0.02, 0, 0.01)])
    assert not mesh.is_watertight()


def test_overhang_is_refused() -> None:
    with pytest.raises(GeometryError, match="overhangs the slab below"):
        union_mesh([box(0, 0, 0.01, 0.01, 0, 0.01), box(0, 0, 0.02, 0.01, 0.01, 0.02)])
    with pytest.raises(GeometryError, match="no pieces"):
        union_mesh([])


def test_center_of_mass_and_prism_round_trip() -> None:
    pieces = [box(0, 0, 0.02, 0.01, 0, 0.01), box(0, 0, 0.01, 0.01, 0.01, 0.02)]
    np.testing.assert_allclose(center_of_mass(pieces), [(2 * 0.01 + 0.005) / 3, 0.005, (2 * 0.005 + 0.015) / 3])
    p = pieces[1]
    q = Prism.from_vertices(p.vertices())
    assert np.array_equal(q.polygon, p.polygon) and (q.z0, q.z1) == (p.z0, p.z1)
    with pytest.raises(GeometryError, match="even number"):
        Prism.from_vertices(np.zeros((5, 3)))


@given(st.integers(min_value=0, max_value=10_000))
def test_a_hull_has_the_volume_centroid_shadow_and_faces_of_its_points(seed: int) -> None:
    """Against trimesh's convex hull and shapely's: volume, centre of mass, the x-y shadow; every
    point satisfies every half-space, the corners lie on at least three faces."""
    import shapely

    from asmgrasp.parts.solid import Hull

    pts = np.random.default_rng(seed).normal(0.0, 0.01, (30, 3))
    hull = Hull(pts)
    ref = trimesh.convex.convex_hull(pts)
    assert hull.volume == pytest.approx(ref.volume, rel=1e-9)
    assert hull.centroid == pytest.approx(ref.center_mass, abs=1e-12)
    shadow = shapely.MultiPoint([tuple(p) for p in pts[:, :2]]).convex_hull
    assert shapely.Polygon(hull.polygon).symmetric_difference(shadow).area < 1e-15
    normals, offsets = hull.halfspaces()
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.all(pts @ normals.T <= offsets + 1e-12)
    on = np.abs(hull.points @ normals.T - offsets) < 1e-12
    assert np.all(on.sum(axis=1) >= 3)
    assert (hull.z0, hull.z1) == (pts[:, 2].min(), pts[:, 2].max())


def test_a_hull_stored_as_vertices_comes_back_a_hull_even_when_they_look_like_rings() -> None:
    """A box's corners in index order (bottom four, top four, same x-y) are not a prism's rings
    (the ring would be a bowtie): they come back as the hull, not a zero-volume prism."""
    from asmgrasp.parts.solid import Hull, piece_from_vertices

    corners = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1]], float)
    back = piece_from_vertices(Hull(corners).vertices())
    assert isinstance(back, Hull) and back.volume == pytest.approx(1.0)
    prism = box(0, 0, 1, 1, 0, 1)
    assert isinstance(piece_from_vertices(prism.vertices()), Prism)
    with pytest.raises(GeometryError, match="a hull piece must span a volume"):
        Hull(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float))  # flat
