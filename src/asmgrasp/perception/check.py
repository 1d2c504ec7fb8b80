"""The check on a located pose: the share of the part's measured points on the mesh and their RMS,
the share of the mesh's visible surface the camera saw behind (free-space violations), whether the
measured surface goes on past the mesh's outline (an object larger than the mesh), how well the
points pin the pose down, and whether another pose not equal under the part's symmetry fits about
as well. Every threshold given in metres is a floor that grows with the depth noise at the part.

Frames: the camera frame in OpenCV's axes; SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from asmgrasp.perception.model import LocateConfig, Located, MeshModel
from asmgrasp.perception.registration import along_rays, distances, linearised, point_costs
from asmgrasp.types import PinholeCamera

Array = NDArray[np.float64]


def visible_model(
    t: Array, camera: PinholeCamera, model: MeshModel, step: int = 2
) -> tuple[Array, NDArray[np.int64], NDArray[np.int64]]:
    """The mesh's dense points at ``t`` the camera sees (nearest along their pixel's ray, pixels
    pooled ``step`` x ``step``), with their pixel rows and columns."""
    pts = model.surface.dense @ t[:3, :3].T + t[:3, 3]
    front = (pts[:, 2] > 1e-3) & (((model.surface.dense_normals @ t[:3, :3].T) * pts).sum(1) < 0)
    pts = pts[front]
    uv = camera.project(pts)
    u, v = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    pts, u, v = pts[inside], u[inside], v[inside]
    cell = (v // step) * (camera.width // step + 1) + u // step
    nearest = np.full(int(cell.max()) + 1 if len(cell) else 1, np.inf)
    np.minimum.at(nearest, cell, pts[:, 2])
    seen = pts[:, 2] <= nearest[cell] + 0.0015
    return pts[seen], v[seen], u[seen]


@dataclass(frozen=True, eq=False)
class Seen:
    """What the free-space check compares the model with, at the pixels asked for (and kept for
    the next ask): the 30th percentile of the depths over ``side`` x ``side`` pixels round each (a
    hole counts as far; ``side`` 1: the nearest within a pixel either way), so that a noisy
    sensor's noise shrinks by about the side, a silhouette's pixel of rounding or a flying pixel
    is no violation, and an edge stays where it is (the nearer surface wins from 30% of the window on)."""

    depth: Array  # m, inf where no measurement
    side: int
    done: Array  # the values found so far (nan: not yet)

    def at(self, v: NDArray[np.int64], u: NDArray[np.int64]) -> Array:
        """The values at pixels (``v``, ``u``); inf where most of the window has no measurement."""
        rows, cols = self.depth.shape
        flat = v * cols + u
        todo = np.unique(flat[np.isnan(self.done.ravel()[flat])])
        if len(todo):
            side = max(self.side, 3)
            off = np.arange(side) - side // 2
            r = np.clip(todo[:, None, None] // cols + off[None, :, None], 0, rows - 1)
            c = np.clip(todo[:, None, None] % cols + off[None, None, :], 0, cols - 1)
            window = self.depth[r, c].reshape(len(todo), -1)
            k = 0 if self.side <= 1 else int(0.3 * (window.shape[1] - 1))
            self.done.ravel()[todo] = np.partition(window, k, axis=1)[:, k]
        return np.asarray(self.done.ravel()[flat])

    def nearest(self, v: NDArray[np.int64], u: NDArray[np.int64]) -> Array:
        """The nearest measurement within a pixel either way of each pixel (``v``, ``u``) (none: inf)."""
        rows, cols = self.depth.shape
        off = np.arange(-1, 2)
        r = np.clip(v[:, None, None] + off[None, :, None], 0, rows - 1)
        c = np.clip(u[:, None, None] + off[None, None, :], 0, cols - 1)
        return np.asarray(self.depth[r, c].reshape(len(v), -1).min(1))


def outside(t: Array, camera: PinholeCamera, model: MeshModel) -> float:
    """The share of the mesh's surface facing the camera at ``t`` that falls outside the image:
    a pose there is not seen, and no check can vouch for it."""
    pts = model.surface.points @ t[:3, :3].T + t[:3, 3]
    front = ((model.surface.normals @ t[:3, :3].T) * pts).sum(1) < 0
    pts = pts[front & (pts[:, 2] > 1e-3)]
    if len(pts) == 0:
        return 1.0
    uv = camera.project(pts)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] < camera.width - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < camera.height - 0.5)
    return float(1.0 - inside.mean())


def seen_depth(depth: Array, side: int = 1) -> Seen:
    """The :class:`Seen` of a depth image (m; 0: no measurement)."""
    d = np.where(depth > 0, depth, np.inf)
    return Seen(d, side, np.full(depth.shape, np.nan))


@dataclass(frozen=True, eq=False)
class View:
    """What the check sees of the scene: the depth image (m), ``seen`` (:func:`seen_depth`), the
    pixels of objects above the table, and the noise: ``noise`` (sigma at the part, m) and the
    smoothing's side (pixels)."""

    depth: Array
    seen: Seen
    objects: NDArray[np.bool_]
    camera: PinholeCamera
    noise: float
    side: int
    renders: dict[bytes, tuple[Array, NDArray[np.int64], NDArray[np.int64]]] = field(default_factory=dict)
    outlines: dict[tuple[bytes, int], tuple[NDArray[np.bool_], Array, tuple[int, int]]] = field(default_factory=dict)

    def visible(self, t: Array, model: MeshModel) -> tuple[Array, NDArray[np.int64], NDArray[np.int64]]:
        """:func:`visible_model` at ``t``, kept for the next few asks about the same pose."""
        key = t.tobytes()
        if key not in self.renders:
            if len(self.renders) >= 4:
                self.renders.pop(next(iter(self.renders)))
            self.renders[key] = visible_model(t, self.camera, model)
        return self.renders[key]

    def thresholds(self, cfg: LocateConfig) -> tuple[float, float, float]:
        """The inlier distance, the RMS allowed and the free-space depth at the part's noise (m)."""
        smoothed = 1.3 * self.noise / self.side
        return max(cfg.inlier_m, 3 * self.noise), max(cfg.max_rmse, 1.5 * self.noise), max(cfg.free_m, 4 * smoothed)


def coverage(view: View, t: Array, model: MeshModel, cfg: LocateConfig) -> tuple[float, float]:
    """Of the model's visible surface at ``t`` where the camera measured something: the share
    behind which it measured a surface the free-space depth or more farther away (free-space
    violations: where the model would hide what was seen) and the share in front of which it did
    (occluded: another object nearer). Within half the smoothing's window of the model's outline
    the nearest raw measurement a pixel either way is what counts (a window there straddles the
    edge, and a pixel of the sensor's lateral noise or a flying pixel is no violation). Pixels
    with no measurement (holes) say nothing; no visible surface: all violated."""
    from scipy.ndimage import binary_erosion

    pts, v, u = view.visible(t, model)
    if len(pts) == 0:
        return 1.0, 0.0
    measured = view.seen.at(v, u)
    if view.side > 1:
        cover, _, (r0, c0) = _outline(t, view, model)
        inner = binary_erosion(cover, iterations=view.side // 2 + 1)[v - r0, u - c0]
        measured = np.where(inner, measured, view.seen.nearest(v, u))
    known = np.isfinite(measured)
    if not known.any():
        return 0.0, 0.0
    gap = view.thresholds(cfg)[2]
    depth, seen = pts[known, 2], measured[known]
    return float(np.mean(seen > depth + gap)), float(np.mean(seen < depth - gap))


def free_space(view: View, t: Array, model: MeshModel, cfg: LocateConfig) -> float:
    """The share of the model's visible surface at ``t`` the camera saw behind (:func:`coverage`)."""
    return coverage(view, t, model, cfg)[0]


def _outline(t: Array, view: View, model: MeshModel, pad: int = 8) -> tuple[NDArray[np.bool_], Array, tuple[int, int]]:
    """The pixels the model covers at ``t`` (a hole of its point splat filled) and its depth there
    (inf off it), in a crop of the image ``pad`` pixels round it, and the crop's first row and
    column; kept for the next few asks about the same pose."""
    key = (t.tobytes(), pad)
    if key not in view.outlines:
        if len(view.outlines) >= 4:
            view.outlines.pop(next(iter(view.outlines)))
        view.outlines[key] = _drawn(t, view, model, pad)
    return view.outlines[key]


def _drawn(t: Array, view: View, model: MeshModel, pad: int) -> tuple[NDArray[np.bool_], Array, tuple[int, int]]:
    from scipy.ndimage import binary_closing

    pts, v, u = view.visible(t, model)
    if len(pts) == 0:
        return np.zeros((1, 1), dtype=bool), np.full((1, 1), np.inf), (0, 0)
    r0, c0 = max(int(v.min()) - pad, 0), max(int(u.min()) - pad, 0)
    r1, c1 = min(int(v.max()) + pad + 1, view.depth.shape[0]), min(int(u.max()) + pad + 1, view.depth.shape[1])
    depth = np.full((r1 - r0, c1 - c0), np.inf)
    np.minimum.at(depth, (v - r0, u - c0), pts[:, 2])
    cover = binary_closing(np.isfinite(depth), iterations=1)
    return cover, depth, (r0, c0)


def continued(view: View, t: Array, model: MeshModel, cfg: LocateConfig) -> float:
    """The share of the pixels just outside the model's outline (2 to 5 pixels out) where an
    object's surface goes on at the depth of the model's nearest edge: the measured object is
    larger than the mesh (a wrong mesh fitted into a larger part)."""
    from scipy.ndimage import binary_dilation, distance_transform_edt

    cover, depth, (r0, c0) = _outline(t, view, model)
    if not cover.any():
        return 0.0
    inner = binary_dilation(cover, iterations=2)
    ring = binary_dilation(inner, iterations=3) & ~inner
    _, (r, c) = distance_transform_edt(~np.isfinite(depth), return_indices=True)
    edge = depth[r, c]
    crop = (slice(r0, r0 + depth.shape[0]), slice(c0, c0 + depth.shape[1]))
    measured = np.where(view.depth[crop] > 0, view.depth[crop], np.nan)
    near = np.abs(measured - edge) < max(3 * view.noise, 0.003)
    known = ring & np.isfinite(measured)
    if known.sum() == 0:
        return 0.0
    return float(np.sum(known & view.objects[crop] & near) / known.sum())


def part_points(
    view: View, points: Array, pixels: NDArray[np.int64], t: Array, model: MeshModel, margin: int = 2
) -> NDArray[np.bool_]:
    """Which of a site's ``points`` (their ``pixels``, row-major) are the part's at ``t``: inside the
    model's outline (``margin`` pixels out) and not in front of it (an occluder, 3 sigma nearer)."""
    from scipy.ndimage import binary_dilation, minimum_filter

    cover, depth, (r0, c0) = _outline(t, view, model, pad=margin + 8)
    rows, cols = pixels // view.depth.shape[1] - r0, pixels % view.depth.shape[1] - c0
    inside = (rows >= 0) & (rows < cover.shape[0]) & (cols >= 0) & (cols < cover.shape[1])
    rows, cols = np.where(inside, rows, 0), np.where(inside, cols, 0)
    near = minimum_filter(depth, size=5)[rows, cols]
    covered = binary_dilation(cover, iterations=margin)[rows, cols] & inside
    front = points[:, 2] < near - max(3 * view.noise, 0.002)
    return np.asarray(covered & ~front)


def costs(points: Array, sigma: Array, view: View, t: Array, model: MeshModel, cfg: LocateConfig) -> tuple[Array, float]:
    """A pose's misfit to the part's ``points`` (of depth noise ``sigma``), point by point: each
    one's robust cost as the refinement counts it
    (:func:`asmgrasp.perception.registration.point_costs`, about chi-squared over 6.25 where it
    fits; all the dense surface, so that no choice of view direction tips the scales between two
    poses); and the free-space violations of the model's visible surface, each counted as a share
    of the points 3 sigmas off."""
    _, reach = along_rays(points, sigma, view.camera.fx)
    each = point_costs(model.facing(), model.symmetry.centre, points, sigma, t, reach)
    return each, free_space(view, t, model, cfg) * len(points) * math.log1p((3 / 2.5) ** 2)


def misfit(points: Array, sigma: Array, view: View, t: Array, model: MeshModel, cfg: LocateConfig) -> float:
    """A pose's misfit to the part's ``points``: the sum of its :func:`costs`."""
    each, free = costs(points, sigma, view, t, model, cfg)
    return float(each.sum()) + free


def runner_up(own: tuple[Array, float], rival: tuple[Array, float], least: float = 10.0, sigmas: float = 3.0) -> float:
    """How much worse a rival pose explains the points than the chosen one, in standard deviations
    of the difference (a paired test over the points, their :func:`costs` differences; the
    free-space terms added, with the variance of a count), but scaled down where the difference is less than ``least`` (ten
    points at 2.5 sigmas: a difference the mesh's own sampling makes is no evidence however
    consistent) so that it falls under ``sigmas`` there: under ``sigmas``, the view does not tell
    the two apart."""
    d = rival[0] - own[0]
    total = float(d.sum()) + rival[1] - own[1]
    counted = (rival[1] + own[1]) * math.log1p((3 / 2.5) ** 2)  # the violations counted as points: as many again their variance
    z = total / (float(np.sqrt(np.sum((d - d.mean()) ** 2) + counted)) + 1.0)
    return min(z, sigmas * total / least)


def near_turn(a: Array, b: Array, model: MeshModel, share: float = 0.03) -> Array | None:
    """The axis (unit, mesh frame) of the turn that takes pose ``a`` to pose ``b``, where that turn is
    one of the part's near symmetries: the surface at ``b`` lies on average within ``share`` of the
    part's size of the surface at ``a`` (their ADD-S; :attr:`Symmetry.near`'s measure) and the part's
    centre moved less than that (the axis runs through it); the turn taken modulo the part's
    symmetry (its smallest equivalent) and its axis the principal axis of the surface within 10
    degrees of it (a near symmetry's axis is one; a fitted rival's tilt is noise). None where it is
    not (or the turn is under 5 degrees: no axis to speak of)."""
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    bound = share * model.size
    rel = np.linalg.inv(a) @ b
    centre = model.symmetry.centre
    if np.linalg.norm(rel[:3, :3] @ centre + rel[:3, 3] - centre) > bound:
        return None
    turns = [Rotation.from_matrix(rel[:3, :3] @ e[:3, :3]).as_rotvec() for e in model.symmetry.elements]
    turn = min(turns, key=lambda w: float(np.linalg.norm(w)))  # the turn itself, not its composition with a symmetry
    if np.linalg.norm(turn) < math.radians(5):
        return None
    axis = turn / np.linalg.norm(turn)
    if model.symmetry.principal:  # a near symmetry turns about a principal axis: the one within 10 degrees, else none
        nearest = max(model.symmetry.principal, key=lambda p: abs(float(p @ axis)))
        if abs(float(nearest @ axis)) < math.cos(math.radians(10)):
            return None
        axis = nearest
    pts = model.surface.points[::4]
    gap, _ = cKDTree(pts @ b[:3, :3].T + b[:3, 3]).query(pts @ a[:3, :3].T + a[:3, 3])
    return axis if float(np.mean(gap)) < bound else None


def free_turn(chosen: Array, rivals: list[Array], model: MeshModel) -> Array | None:
    """The axis (unit, mesh frame) about which every one of ``rivals`` (the poses fitting the view
    about as well as ``chosen``) is ``chosen`` turned by a near symmetry of the part
    (:func:`near_turn`; their axes within 10 degrees): the view pins the pose down but for that
    turn. None where there are no rivals or one is not such a turn (a flip onto another face, a
    shift): then the view is ambiguous."""
    axes = [near_turn(chosen, r, model) for r in rivals]
    if not axes or any(x is None for x in axes):
        return None
    first = axes[0]
    assert first is not None
    if any(abs(float(x @ first)) < math.cos(math.radians(10)) for x in axes if x is not None):
        return None
    return first


def score(points: Array, view: View, t: Array, model: MeshModel, cfg: LocateConfig) -> float:
    """How well the pose explains the view: the share of the points on the mesh less the share of
    the model's visible surface the camera saw behind, half the share it saw something in front of
    (a pose under another object explains nothing) and the share of its outline the measured
    surface goes on past (:func:`continued`)."""
    cut = view.thresholds(cfg)[0]
    dist, _ = distances(model.surface, points, t, cut)
    free, hidden = coverage(view, t, model, cfg)
    return float(np.mean(dist < cut)) - free - 0.5 * hidden - continued(view, t, model, cfg)


def check(
    points: Array,
    view: View,
    t: Array,
    model: MeshModel,
    cfg: LocateConfig,
    source: str,
    runner_up: float = math.nan,
    axis: Array | None = None,
    free: Array | None = None,
) -> Located:
    """The verdict on pose ``t`` of the part's ``points``: trusted, or refused with the first reason
    that holds. ``runner_up``: how much worse the best other pose tried, not equal to ``t`` under
    the part's symmetry, explains them (:func:`runner_up`, standard deviations; nan: none); under
    ``ambiguity`` the view is ambiguous. ``axis``: the table's normal where the part rests on it
    (its tilt and height are the table's, not the view's; the spread may then be ten times
    ``max_spread``, as the part's outline, which the spread does not count, pins it across the
    table too). ``free``: the axis of a turn the view does not pin down (:func:`free_turn`),
    reported with the answer."""
    cut, most_rms, _ = view.thresholds(cfg)
    dist, _ = distances(model.surface, points, t, cut) if len(points) else (np.zeros(0), None)
    near = dist < cut
    share = float(near.mean()) if len(points) else 0.0
    rmse = float(np.sqrt(np.mean(dist[near] ** 2))) if near.any() else math.inf
    seen_through, hidden = coverage(view, t, model, cfg)
    beyond = continued(view, t, model, cfg)
    spread = _spread(points, t, model, cut, axis) if len(points) >= 6 else math.inf
    reason = "ok"
    out = outside(t, view.camera, model)
    if out > cfg.max_outside:
        reason = f"{out:.0%} of the located mesh's visible surface lies outside the image (at most {cfg.max_outside:.0%})"
    elif len(points) < cfg.min_points:
        reason = f"{len(points)} points of the part in view (at least {cfg.min_points})"
    elif share < cfg.min_inliers or rmse > most_rms:
        reason = (
            f"the located mesh explains {share:.0%} of the part's points "
            f"(RMS {rmse * 1e3:.2f} mm; at least {cfg.min_inliers:.0%} within {cut * 1e3:.1f} mm)"
        )
    elif hidden > cfg.max_hidden:
        reason = f"{hidden:.0%} of the located mesh's visible surface is behind other objects (at most {cfg.max_hidden:.0%})"
    elif seen_through > cfg.max_free:
        reason = f"the camera saw through {seen_through:.0%} of the located mesh's visible surface (at most {cfg.max_free:.0%})"
    elif beyond > cfg.max_continued:
        reason = (
            f"the measured surface goes on past {beyond:.0%} of the located mesh's outline "
            f"(at most {cfg.max_continued:.0%}): a larger object"
        )
    elif spread > cfg.max_spread * (1 if axis is None else 10):
        reason = f"the view pins the pose down only to {spread * 1e3:.1f} mm (at most {cfg.max_spread * 1e3:.1f} mm)"
    elif math.isfinite(runner_up) and runner_up < cfg.ambiguity:
        reason = (
            f"another pose fits the view about as well ({runner_up:.1f} standard deviations worse; at least {cfg.ambiguity:g}): "
            "ambiguous"
        )
    return Located(
        t, reason == "ok", reason, len(points), share, rmse, seen_through, spread, runner_up, beyond, source, free, model.symmetry
    )


def _spread(points: Array, t: Array, model: MeshModel, cut: float, axis: Array | None) -> float:
    """The fit's formal spread along its weakest translation (m): over the degrees of freedom the
    fit had (resting on the table, ``axis`` its normal: the turn about it and the shift across it),
    the turn the part's continuous symmetry leaves free taken out."""
    lin = linearised(model.surface, points, t, cut)
    if lin is None:
        return math.inf
    jac, r, centre = lin
    basis = np.eye(6)
    if axis is not None:
        e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        basis = np.zeros((6, 3))
        basis[:3, 0], basis[3:, 1], basis[3:, 2] = axis, e1, np.cross(axis, e1)
    middle = t[:3, :3] @ model.symmetry.centre + t[:3, 3]
    for free in model.symmetry.free_directions(t):  # a turn about the symmetry's axis no view pins down: out of the fit
        turn = basis.T @ np.concatenate([free, np.cross(free, centre - middle)])
        if np.linalg.norm(turn) > 0.9:
            basis = basis @ np.linalg.svd(turn[None])[2][1:].T  # the fit's directions without that turn
    info = basis.T @ jac.T @ jac @ basis
    try:
        cov = basis @ (float(np.mean(r**2)) * np.linalg.inv(info)) @ basis.T
    except np.linalg.LinAlgError:
        return math.inf
    return float(np.sqrt(max(np.linalg.eigvalsh(cov[3:, 3:]).max(), 0.0)))
