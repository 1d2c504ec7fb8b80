"""A mesh registered to measured points: the surface samples it registers and checks with, the
distance of points to it, GICP from a start, the refinement on the mesh itself and how well the
points pin the pose down. The in-hand view (:mod:`asmgrasp.planner.observe`) and the part located
in a camera's image (:mod:`asmgrasp.perception.locate`) share it.

A transform is a 4 x 4 homogeneous matrix mapping the mesh's frame to the points' frame; SI units.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.types import Pose

Array = NDArray[np.float64]


def surface_points(vertices: Array, faces: NDArray[np.int64], count: int, rng: np.random.Generator) -> tuple[Array, Array]:
    """``count`` points on a triangle mesh (its frame), area-weighted, with their faces' normals
    (outward where the mesh's winding is)."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    face = rng.choice(len(area), size=count, p=area / area.sum())
    a, b = rng.random((2, count))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[face]
    pts = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return pts, cross[face] / np.maximum(area[face, None], 1e-30)


@dataclass(frozen=True, eq=False)
class SurfaceModel:
    """A mesh's surface as the registration uses it (the mesh's frame, m): the points it registers
    (``points``, ``normals``) and the dense points it checks against (``dense``, ``dense_normals``,
    their k-d tree)."""

    points: Array
    normals: Array
    dense: Array
    dense_normals: Array
    tree: Any


def model_of(vertices: Array, faces: NDArray[np.int64], points: int, dense: int) -> SurfaceModel:
    """The :class:`SurfaceModel` of a mesh, sampled with fixed seeds (0 and 1): the same mesh gives
    the same model."""
    from scipy.spatial import cKDTree

    pts, normals = surface_points(vertices, faces, points, np.random.default_rng(0))
    dense_pts, dense_normals = surface_points(vertices, faces, dense, np.random.default_rng(1))
    return SurfaceModel(pts, normals, dense_pts, dense_normals, cKDTree(dense_pts))


def distances(model: SurfaceModel, points: Array, transform: Array, upper: float = math.inf) -> tuple[Array, Any]:
    """Each point's distance to the model at ``transform`` (mesh to the points' frame) and its
    nearest dense point's index: the points taken into the mesh frame, against its one k-d tree.
    ``upper``: farther points are not searched (their distance inf, their index the tree's size)."""
    local = (points - transform[:3, 3]) @ transform[:3, :3]
    dist, index = model.tree.query(local, distance_upper_bound=upper)
    return np.asarray(dist), index


def linearised(model: SurfaceModel, points: Array, t: Array, inlier_m: float) -> tuple[Array, Array, Array] | None:
    """The point-to-plane residuals of ``points`` against their nearest dense mesh points at ``t``
    (the mesh's own normals; the points farther than ``inlier_m`` left out), their Jacobian in
    (rotation about the centre, translation) (negated) and that centre (m); None with fewer than 6
    points."""
    dist, index = distances(model, points, t, inlier_m)
    near = dist < inlier_m
    if near.sum() < 6:
        return None
    rot = t[:3, :3]
    p = model.dense[index[near]] @ rot.T + t[:3, 3]  # the matched mesh points
    m = model.dense_normals[index[near]] @ rot.T
    r = ((points[near] - p) * m).sum(1)
    centre = p.mean(0)
    return np.hstack([np.cross(p - centre, m), m]), r, centre


def refine_on_mesh(model: SurfaceModel, points: Array, transform: Array, steps: int, inlier_m: float) -> Array:
    """``transform`` refined on the mesh: up to ``steps`` Gauss-Newton steps of the truncated
    point-to-plane distance (:func:`linearised`)."""
    t = transform.copy()
    for _ in range(steps):
        lin = linearised(model, points, t, inlier_m)
        if lin is None:
            break
        jac, r, centre = lin
        xi = np.asarray(np.linalg.solve(jac.T @ jac + 1e-12 * np.eye(6), jac.T @ r), dtype=np.float64)
        turn = rotation_of_vector(xi[:3])
        t[:3, :3] = turn @ t[:3, :3]
        t[:3, 3] = turn @ (t[:3, 3] - centre) + centre + xi[3:]
        if np.linalg.norm(xi[:3]) < 1e-6 and np.linalg.norm(xi[3:]) < 1e-7:
            break
    return t


def covariance(model: SurfaceModel, points: Array, t: Array, inlier_m: float) -> Array | None:
    """The point-to-plane fit's formal covariance at ``t`` (6 x 6: rotation about the matched
    points' centre, rad, then translation, m): the residuals' spread over the information of the
    points, their errors taken as independent (an underestimate: a number to compare fits by, not
    an error bar); None where fewer than 6 points match or the information is singular."""
    lin = linearised(model, points, t, inlier_m)
    if lin is None:
        return None
    jac, r, _ = lin
    try:
        return np.asarray(float(np.mean(r**2)) * np.linalg.inv(jac.T @ jac), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None


def spread(model: SurfaceModel, points: Array, t: Array, inlier_m: float) -> float:
    """How weakly the points pin the pose down: the formal standard deviation (m) of the matched
    points' centre along its least constrained direction (:func:`covariance`); inf when unpinned."""
    cov = covariance(model, points, t, inlier_m)
    if cov is None:
        return math.inf
    return float(np.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]).max(), 0.0)))


def gicp(
    target: Array, source: Array, start: Array, reaches: tuple[float, ...], method: str = "GICP", iterations: int = 40
) -> Array:
    """small_gicp's registration of ``source`` (mesh frame) to ``target`` (the points' frame) from
    ``start``, one pass per correspondence distance in ``reaches`` (coarse to fine)."""
    import small_gicp

    transform = start
    for reach in reaches:
        result = small_gicp.align(
            target,
            source,
            init_T_target_source=transform,
            registration_type=method,
            downsampling_resolution=0.0005,
            max_correspondence_distance=reach,
            max_iterations=iterations,
        )
        transform = np.asarray(result.T_target_source)
    return transform


def rotation_of_vector(w: Array) -> Array:
    """The rotation matrix of the rotation vector ``w`` (Rodrigues)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def pose_of(rot: Array, pos: Array) -> Pose:
    """The :class:`Pose` of a rotation matrix and a position."""
    from scipy.spatial.transform import Rotation

    w_last = Rotation.from_matrix(rot).as_quat()  # x, y, z, w
    return Pose(tuple(float(v) for v in pos), (float(w_last[3]), *(float(v) for v in w_last[:3])))  # type: ignore[arg-type]


def sphere_directions(count: int) -> Array:
    """``count`` unit vectors spread evenly over the sphere (a Fibonacci lattice)."""
    k = np.arange(count) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / count)
    turn = math.pi * (1.0 + math.sqrt(5.0)) * k
    return np.stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar), np.cos(polar)], axis=1)


@dataclass(frozen=True, eq=False)
class FacingSurface:
    """A mesh's dense surface as a camera sees it from each of ``directions`` (unit, mesh frame,
    from the part to the camera): the dense points whose normals face that way (within about 107
    degrees, so that a wall seen at a grazing angle stays; the back of a thin plate does not), in a
    k-d tree whose coordinates along the direction are shrunk by a ``squash`` factor, made when
    first asked for. A depth camera's noise lies along its rays: in the shrunk coordinates the
    nearest surface point of a noisy measurement is the one on its ray, not the one its noise
    pushed it towards (the back of a plate, the far side of an edge)."""

    surface: SurfaceModel
    directions: Array
    trees: dict[tuple[int, float], tuple[NDArray[np.int64], Any, Array]]

    def facing(self, direction: Array, squash: float) -> tuple[NDArray[np.int64], Any, Array]:
        """The dense points facing ``direction`` (their indices), their shrunk k-d tree and the
        shrinking matrix (3 x 3: mesh frame to the tree's coordinates); ``squash`` 0: all the dense
        points, in their own tree."""
        from scipy.spatial import cKDTree

        if squash == 0:
            return np.arange(len(self.surface.dense)), self.surface.tree, np.eye(3)
        k = int(np.argmax(self.directions @ direction))
        key = (k, float(squash))
        if key not in self.trees:
            d = self.directions[k]
            every = np.arange(0, len(self.surface.dense), 2)  # half the dense points: about 0.5 mm apart on a hand-sized part
            index = every[self.surface.dense_normals[every] @ d > -0.3]
            shrink = np.eye(3) + (squash - 1.0) * np.outer(d, d)
            self.trees[key] = (index, cKDTree(self.surface.dense[index] @ shrink), shrink)
        return self.trees[key]


def along_rays(points: Array, sigma: Array, fx: float) -> tuple[float, float]:
    """How a fit of ``points`` (camera frame) of depth noise ``sigma`` (m) seen at focal length
    ``fx`` (pixels) looks for their surface points (:class:`FacingSurface`): the squash (the
    lateral spread of a pixel over the depth noise, in powers of two from a quarter to 1) and the
    reach (six sigmas, 4 to 15 mm); a squash of 1 is given as 0: all the dense points in one tree,
    nothing to shrink."""
    pixel = float(np.median(points[:, 2])) / fx
    noise = float(np.median(sigma))
    squash = float(np.clip(2.0 ** round(math.log2(max(0.7 * pixel / noise, 1e-6))), 0.25, 1.0))
    return (0.0 if squash >= 1.0 else squash), min(0.015, max(0.004, 6 * noise))


def facing_surface(surface: SurfaceModel, count: int = 64) -> FacingSurface:
    """The :class:`FacingSurface` of ``surface`` over ``count`` view directions."""
    return FacingSurface(surface, sphere_directions(count), {})


@dataclass(frozen=True)
class RobustFit:
    """A fit's pose (mesh to camera), its robust cost (the Cauchy loss of the points' depth-scaled
    point-to-plane residuals, an unmatched point at the loss of ``reach``) and the points matched."""

    transform: Array
    cost: float
    matched: int


def _matches(
    facing: FacingSurface,
    centre: Array,
    points: Array,
    rays: Array,
    t: Array,
    squash: float,
    reach: float,
    grid: Callable[[Array], NDArray[np.int64]] | None = None,
) -> tuple[NDArray[np.bool_], Array, Array]:
    """Each point's surface point facing the camera (the first of its four nearest in the shrunk
    tree whose normal faces its ray): which points matched, the matches and their normals (camera frame)."""
    rot, shift = t[:3, :3], t[:3, 3]
    middle = rot @ centre + shift
    index, tree, shrink = facing.facing(rot.T @ (-middle) / max(float(np.linalg.norm(middle)), 1e-9), squash)
    local = ((points - shift) @ rot) @ shrink
    if grid is not None and squash == 0:  # a grid's sample, no search: a coarse fit's
        chosen = grid(local)
        ok = chosen >= 0
        chosen = np.maximum(chosen, 0)
        ok &= ((facing.surface.dense_normals[chosen] @ rot.T) * rays).sum(1) < -0.02
        ok &= np.linalg.norm(local - facing.surface.dense[chosen], axis=1) < reach
        chosen = chosen[ok]
        return ok, facing.surface.dense[chosen] @ rot.T + shift, facing.surface.dense_normals[chosen] @ rot.T
    dist, near = tree.query(local, distance_upper_bound=reach)
    ok = np.isfinite(dist)
    chosen = index[np.minimum(near, len(index) - 1)]
    ok &= ((facing.surface.dense_normals[chosen] @ rot.T) * rays).sum(1) < -0.02
    again = np.flatnonzero(np.isfinite(dist) & ~ok)  # the nearest faces away: the next three nearest asked
    if len(again):
        d3, n3 = tree.query(local[again], k=4, distance_upper_bound=reach)
        n3 = np.minimum(n3, len(index) - 1)
        faces = (((facing.surface.dense_normals[index[n3]] @ rot.T) * rays[again, None, :]).sum(2) < -0.02) & np.isfinite(d3)
        first = np.argmax(faces, axis=1)
        rows = np.arange(len(again))
        ok[again] = faces[rows, first]
        chosen[again] = index[n3[rows, first]]
    chosen = chosen[ok]
    return ok, facing.surface.dense[chosen] @ rot.T + shift, facing.surface.dense_normals[chosen] @ rot.T


def robust_fit(
    facing: FacingSurface,
    centre: Array,
    points: Array,
    sigma: Array,
    start: Array,
    axis: Array | None = None,
    squash: float = 1.0,
    reach: float = 0.01,
    steps: int = 20,
    loss: float = 2.5,
    grid: Callable[[Array], NDArray[np.int64]] | None = None,
    pull: Callable[[Array], tuple[Array, Array, Array]] | None = None,
) -> RobustFit:
    """``start`` (mesh to camera) refined on ``points`` (camera frame, the camera at the origin) by
    iteratively reweighted Gauss-Newton: each point's residual to the tangent plane of its facing
    surface point (:class:`FacingSurface`), scaled by its depth noise ``sigma`` (m) as seen along
    the plane's normal, under a Cauchy loss of scale ``loss`` sigmas. ``axis`` (a unit vector,
    camera frame: the table's normal): only the turn about it and the shift across it are free (a
    part sliding and turning on the table). ``centre``: the mesh's centre (its frame), where the
    view direction is taken; ``squash`` 0: all the surface looked in at once (quicker where the
    pose changes much; the back of a thin plate may then catch a noisy point), and with a ``grid``
    (a point's dense sample by its cell, no search) quicker still. ``pull``: at a pose, model points
    (camera frame) to be moved across their rays by the vectors given, each of the spread given
    (the model's surface where the camera saw through it, pulled to the measured part). The
    lowest-cost pose met is the answer."""
    t = start.copy()
    rays = points / points[:, 2:3]
    basis = None
    if axis is not None:
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        basis = np.zeros((6, 3))
        basis[:3, 0], basis[3:, 1], basis[3:, 2] = axis, e1, np.cross(axis, e1)
    cap = float(np.log1p((reach / (float(np.median(sigma)) * loss)) ** 2))
    best = RobustFit(t.copy(), math.inf, 0)
    done = False
    for _ in range(steps + 1):
        ok, q, n = _matches(facing, centre, points, rays, t, squash, reach, grid)
        if ok.sum() < 6:
            break
        scale = sigma[ok] * np.maximum(np.abs((n * rays[ok]).sum(1)), 0.25)
        blocks = [(q, n, ((points[ok] - q) * n).sum(1), scale)]
        if pull is not None:
            blocks += _pulled(*pull(t))
        cost = sum(float(np.log1p((r / (sc * loss)) ** 2).sum()) for _, _, r, sc in blocks) + cap * float(len(points) - ok.sum())
        if cost < best.cost:
            best = RobustFit(t.copy(), cost, int(ok.sum()))
        if done or cost > best.cost * 1.5:
            break
        middle = q.mean(0)
        xi = _step(blocks, middle, basis, loss)
        turn = rotation_of_vector(xi[:3])
        t[:3, :3] = turn @ t[:3, :3]
        t[:3, 3] = turn @ (t[:3, 3] - middle) + middle + xi[3:]
        done = bool(np.linalg.norm(xi[:3]) < 1e-5 and np.linalg.norm(xi[3:]) < 1e-6)
    return best


def point_costs(
    facing: FacingSurface,
    centre: Array,
    points: Array,
    sigma: Array,
    t: Array,
    reach: float,
    squash: float = 0.0,
    loss: float = 2.5,
) -> Array:
    """Each point's robust cost at pose ``t`` as :func:`robust_fit` counts it (its Cauchy loss; an
    unmatched point's at ``reach``): what two poses are compared by, point by point."""
    rays = points / points[:, 2:3]
    ok, q, n = _matches(facing, centre, points, rays, t, squash, reach)
    out = np.full(len(points), float(np.log1p((reach / (float(np.median(sigma)) * loss)) ** 2)))
    scale = sigma[ok] * np.maximum(np.abs((n * rays[ok]).sum(1)), 0.25)
    out[ok] = np.log1p((((points[ok] - q) * n).sum(1) / (scale * loss)) ** 2)
    return out


def _pulled(q: Array, d: Array, scale: Array) -> list[tuple[Array, Array, Array, Array]]:
    """The residuals of model points ``q`` (camera frame) to be moved by ``d`` across their rays
    (two axes square to each ray), each of spread ``scale`` (m)."""
    if len(q) == 0:
        return []
    ray = q / np.linalg.norm(q, axis=1, keepdims=True)
    side = np.cross(ray, [0.0, 1.0, 0.0])
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    up = np.cross(ray, side)
    return [(q, a, (d * a).sum(1), scale) for a in (side, up)]


def _step(blocks: list[tuple[Array, Array, Array, Array]], middle: Array, basis: Array | None, loss: float) -> Array:
    """One Gauss-Newton step (rotation about ``middle``, then translation) of residuals ``r`` =
    ``a . (target - q)`` over all ``blocks`` (q, a, r, scale), Cauchy-weighted, in ``basis``'s
    directions; at most 6 degrees and 5 mm."""
    dim = 6 if basis is None else basis.shape[1]
    h, g = np.zeros((dim, dim)), np.zeros(dim)
    for q, a, r, scale in blocks:
        w = 1.0 / (1.0 + (r / (scale * loss)) ** 2) / scale**2
        jac = np.hstack([np.cross(q - middle, a), a])
        if basis is not None:
            jac = jac @ basis
        h += jac.T @ (w[:, None] * jac)
        g += jac.T @ (w * r)
    x = np.linalg.solve(h + 1e-3 * np.diag(np.diag(h)) + 1e-12 * np.eye(dim), g)
    xi = basis @ x if basis is not None else x
    xi[:3] *= min(1.0, 0.1 / max(float(np.linalg.norm(xi[:3])), 1e-12))
    xi[3:] *= min(1.0, 0.005 / max(float(np.linalg.norm(xi[3:])), 1e-12))
    return np.asarray(xi)


def voxel_down(points: Array, voxel: float) -> Array:
    """One point per ``voxel``-sized cube (their mean)."""
    key = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    out = np.zeros((len(counts), 3))
    np.add.at(out, inverse.ravel(), points)
    return out / counts[:, None]
