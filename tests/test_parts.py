"""Every family, over many seeds: the constraints of issue 2, checked independently of the
generator's own validation (trimesh for the mesh, shapely and ray tests for the pieces)."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from asmgrasp.errors import GeometryError, ValidationError
from asmgrasp.parts import FAMILIES, Part, generate_part
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.bracket import BracketConfig
from asmgrasp.parts.family import Draft, part_rng
from asmgrasp.parts.gear import HOLE_CLEAR_DIAMETER, HOLE_DIAMETER, GearConfig
from asmgrasp.parts.shape import ShapeConfig
from asmgrasp.parts.solid import Prism
from asmgrasp.parts.validate import Slab, check_partition
from conftest import examples

GRID = g2.QUANTUM
seeds = st.integers(0, 2**31 - 1)
indices = st.integers(0, 99_999)


def _trimesh(part: Part) -> trimesh.Trimesh:
    return trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=True)


def _assert_general(part: Part) -> None:
    mesh = _trimesh(part)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume
    assert mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 1, "part must be one solid"
    pieces_volume = sum(p.volume for p in part.pieces)
    assert abs(mesh.volume - pieces_volume) <= 1e-3 * pieces_volume
    assert part.volume == pytest.approx(pieces_volume)
    for p in part.pieces:  # convex (to the 10 nm grid): the hull of its vertices has its volume
        hull = trimesh.convex.convex_hull(p.vertices())
        assert hull.volume == pytest.approx(p.volume, rel=1e-5)
    # non-overlapping: pairwise, any two pieces sharing a height range share no area
    for a, b in itertools.combinations(part.pieces, 2):
        if min(a.z1, b.z1) - max(a.z0, b.z0) > 1e-12:
            pa, pb = shapely.Polygon(a.polygon), shapely.Polygon(b.polygon)
            # coordinates snap to the 10 nm grid: two pieces may overlap by a sliver a grid step wide
            assert pa.intersection(pb).area <= g2.QUANTUM * min(pa.length, pb.length)
    # frames: bounding-box centre on the z axis, bottom at z = 0, centre of mass from the mesh
    lo, hi = mesh.bounds
    np.testing.assert_allclose((lo + hi)[:2] / 2, 0.0, atol=2e-8)
    assert abs(lo[2]) < 1e-12
    np.testing.assert_allclose(part.center_of_mass, mesh.center_mass, atol=1e-6)
    np.testing.assert_allclose(part.geometric_center, (lo + hi) / 2, atol=1e-8)


@given(seeds, indices)
@settings(max_examples=examples(60))
def test_bracket_constraints(seed: int, index: int) -> None:
    part = generate_part(FAMILIES["bracket"], seed, index)
    _assert_general(part)
    cfg = BracketConfig()
    base = [p for p in part.pieces if p.z0 == 0.0]
    walls = [p for p in part.pieces if p.z0 > 0.0]
    plate = shapely.unary_union([shapely.Polygon(p.polygon) for p in base])
    ring = g2.drop_collinear(g2.ccw(np.asarray(plate.exterior.coords)[:-1]))
    assert 4 <= len(ring) <= 8 and len(plate.interiors) == 0
    # a 90 degree corner (within 0.1 degree) at the insertion frame, x along its bisector
    origin = np.asarray(part.insertion_frame.position)
    assert origin[2] == 0.0
    k = int(np.argmin(np.linalg.norm(ring - origin[:2], axis=1)))
    assert np.linalg.norm(ring[k] - origin[:2]) < 1e-8
    assert abs(math.degrees(g2.interior_angles(ring)[k]) - 90.0) <= 0.1
    x_axis = part.insertion_frame.rotation_matrix()[:2, 0]
    assert plate.contains(shapely.Point(origin[:2] + 0.002 * x_axis))  # bisector points into the plate
    to_next, to_prev = ring[(k + 1) % len(ring)] - ring[k], ring[k - 1] - ring[k]
    bisector = to_next / np.linalg.norm(to_next) + to_prev / np.linalg.norm(to_prev)
    off = math.degrees(math.acos(np.clip(np.dot(bisector / np.linalg.norm(bisector), x_axis), -1, 1)))
    assert off <= 0.1, f"insertion x axis {off:.3f} deg off the bisector"
    np.testing.assert_allclose(part.insertion_frame.rotation_matrix()[:, 2], [0, 0, 1], atol=1e-9)
    # 1-5 walls, heights 10-50 mm above the plate, on the plate
    thickness = base[0].z1
    assert all(p.z1 == thickness for p in base)
    assert 1 <= len(walls) <= 5
    for w in walls:
        assert w.z0 == thickness
        assert cfg.wall_height[0] - 1e-9 <= w.height <= cfg.wall_height[1] + 1e-9
        footprint = shapely.Polygon(w.polygon)
        assert footprint.difference(plate).area < footprint.length * GRID  # inside, to the grid
        # a wall stands on an edge of the plate: one of its sides lies on the plate's boundary
        on_edge = footprint.boundary.intersection(plate.boundary.buffer(2 * GRID)).length
        assert on_edge >= cfg.min_wall_length - 1e-7
    assert cfg.plate_thickness[0] - 1e-9 <= thickness <= cfg.plate_thickness[1] + 1e-9
    size = part.size
    assert cfg.plate_size[0] - 1e-7 <= size[0] <= cfg.plate_size[1] + 1e-7
    assert cfg.plate_size[0] - 1e-7 <= size[1] <= cfg.plate_size[1] + 1e-7


def test_brackets_are_often_convex_and_often_concave() -> None:
    convex = [generate_part(FAMILIES["bracket"], 7, i).params["convex"] for i in range(150)]
    share = sum(convex) / len(convex)
    assert 0.25 <= share <= 0.75, f"convex share {share:.2f}"
    styles = {generate_part(FAMILIES["bracket"], 7, i).params["style"] for i in range(60)}
    assert styles == {"rectilinear", "convex", "concave"}


@given(seeds, indices)
@settings(max_examples=examples(40))
def test_gear_constraints(seed: int, index: int) -> None:
    part = generate_part(FAMILIES["gear"], seed, index)
    _assert_general(part)
    cfg = GearConfig()
    axis = np.asarray(part.insertion_frame.position)
    assert axis[2] == 0.0 and part.insertion_frame.quaternion == (1.0, 0.0, 0.0, 0.0)
    # the hole is clear for a 6.2 mm cylinder along the whole length: no point of that cylinder is
    # inside any piece, at every piece's height
    r = HOLE_CLEAR_DIAMETER / 2
    circle = axis[:2] + r * np.stack([np.cos(np.linspace(0, 2 * np.pi, 181)), np.sin(np.linspace(0, 2 * np.pi, 181))], 1)
    for p in part.pieces:
        assert not any(g2.point_in_convex(c, p.polygon) for c in circle)
        assert g2.distance_to_convex(axis[:2], p.polygon) >= r
    # the bore is the nominal 6.3 mm: every face edge of the bore stays outside that circle
    edges = part.mesh.vertices[part.mesh.faces][:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2, 3)[:, :, :2]
    ab = edges[:, 1] - edges[:, 0]
    t = np.clip(((axis[:2] - edges[:, 0]) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-300), 0, 1)
    closest = np.linalg.norm(edges[:, 0] + t[:, None] * ab - axis[:2], axis=1).min()
    assert closest >= HOLE_DIAMETER / 2, f"bore only {2 * closest * 1e3:.4f} mm across"
    assert closest <= HOLE_DIAMETER / 2 / math.cos(math.pi / cfg.hole_sides) + 1e-6  # and not oversized
    # 1-5 stacked layers, each strictly narrower than the one under it, 4-50 vertices each
    levels = sorted({p.z0 for p in part.pieces})
    assert 1 <= len(levels) <= 5
    radii = []
    for z0 in levels:
        layer = [p for p in part.pieces if p.z0 == z0]
        outline = shapely.unary_union([shapely.Polygon(p.polygon) for p in layer])
        assert len(outline.interiors) == 1  # the shaft hole
        ring = g2.drop_collinear(g2.ccw(np.asarray(outline.exterior.coords)[:-1]), rel_tol=1e-6)
        assert cfg.vertices[0] <= len(ring) <= cfg.vertices[1]
        radii.append(float(np.linalg.norm(ring - axis[:2], axis=1).max()))
    assert all(a > b for a, b in itertools.pairwise(radii))


@given(seeds, indices)
@settings(max_examples=examples(60))
def test_shape_constraints(seed: int, index: int) -> None:
    part = generate_part(FAMILIES["shape"], seed, index)
    _assert_general(part)
    cfg = ShapeConfig()
    assert 1 <= len(part.pieces) <= 5
    for p in part.pieces:  # axis-aligned boxes on the table, in the paper's size ranges
        assert p.z0 == 0.0 and cfg.height[0] - 1e-9 <= p.height <= cfg.height[1] + 1e-9
        lo, hi = p.polygon.min(0), p.polygon.max(0)
        assert shapely.box(*lo, *hi).symmetric_difference(shapely.Polygon(p.polygon)).area < 1e-12
    dims = [(c["length"], c["width"]) for c in part.params["cuboids"]]
    for length, width in dims:
        assert cfg.length[0] - 1e-8 <= length <= cfg.length[1] + 1e-8
        assert cfg.width[0] - 1e-8 <= width <= cfg.width[1] + 1e-8
    # the insertion frame is at the centre of mass, from the mesh
    np.testing.assert_allclose(part.insertion_frame.position, _trimesh(part).center_mass, atol=1e-6)


@pytest.mark.parametrize("rejected", [0, 1, 4])
def test_rejected_drafts_are_resampled_and_counted(rejected: int) -> None:
    """A family whose check rejects the first k drafts yields draft k, with resamples = k."""
    seen: list[int] = []

    def picky(part: Part, cfg: object) -> None:
        seen.append(1)
        if len(seen) <= rejected:
            raise ValidationError("rejected on purpose")

    shape = FAMILIES["shape"]
    fam = dataclasses.replace(shape, check=picky)
    part = generate_part(fam, 3, 7)
    assert part.resamples == rejected and part.to_json()["resamples"] == rejected
    direct = shape.draft(part_rng(shape, 3, 7, rejected), ShapeConfig())
    assert part.params == direct.params


def test_generator_gives_up_with_a_clear_error() -> None:
    def never(part: Part, cfg: object) -> None:
        raise ValidationError("never good")

    shape = FAMILIES["shape"]
    with pytest.raises(GeometryError, match=r"shape 2 \(seed 1\): no valid draft in 200 attempts; last: never good"):
        generate_part(dataclasses.replace(shape, check=never), 1, 2)


def test_shapes_with_min_gap_zero_still_join_cuboids() -> None:
    cfg = ShapeConfig(min_gap=0.0, cuboids=(3, 3))
    assert all(len(generate_part(FAMILIES["shape"], 0, i, cfg).pieces) == 3 for i in range(20))


def test_partition_check_catches_overlap_and_gaps() -> None:
    sq = np.array([[0, 0], [0.01, 0], [0.01, 0.01], [0, 0.01]], float)
    design = [Slab(shapely.Polygon(sq), 0.0, 0.01)]
    check_partition([Prism(sq, 0.0, 0.01)], design)
    half = np.array([[0, 0], [0.006, 0], [0.006, 0.01], [0, 0.01]], float)
    with pytest.raises(ValidationError, match="pieces overlap"):
        check_partition([Prism(sq, 0.0, 0.01), Prism(half, 0.0, 0.01)], design)
    with pytest.raises(ValidationError, match="differ from the designed cross-section"):
        check_partition([Prism(half, 0.0, 0.01)], design)


def test_invalid_solids_are_never_returned() -> None:
    """Drafts whose pieces overlap, or whose mesh cannot close, are resampled by generate_part."""
    shape = FAMILIES["shape"]
    calls: list[int] = []

    def faulty(rng: np.random.Generator, cfg: ShapeConfig) -> Draft:
        draft = shape.draft(rng, cfg)
        calls.append(1)
        if len(calls) == 1:  # overlapping pieces: the first piece twice
            return Draft(draft.params, [*draft.pieces, draft.pieces[0]], draft.design, draft.insertion_frame)
        if len(calls) == 2:  # a piece the design does not have
            extra = draft.pieces[0].translated(0.5, 0.0)
            return Draft(draft.params, [*draft.pieces, extra], draft.design, draft.insertion_frame)
        return draft

    def no_family_check(part: Part, cfg: object) -> None:  # only the general checks may catch these
        return None

    part = generate_part(dataclasses.replace(shape, draft=faulty, check=no_family_check), 0, 0)
    assert part.resamples == 2 and len(calls) == 3
