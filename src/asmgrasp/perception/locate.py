"""A known CAD part located in one depth image: its 6D pose in the camera frame.

The method (chosen by measurement: benchmarks/locate.py, docs/perception.md):

1. **The table plane**: RANSAC over the image's points, refined by least squares on its inliers;
   its normal points to the camera, and the depth noise measured on it (sigma(z) = s z^2) sets
   every threshold after it.
2. **The objects**: the pixels whose height above the plane, averaged over a window that grows
   with the noise, stands clear of it (inside the region of interest or the mask when one is
   given), cut into objects by distance; the **sites** a part may be at: each object of the
   part's size, two pieces that together are, and windows of the part's size over a larger object
   (the part touching another, or partly hidden by one) (:mod:`asmgrasp.perception.points`).
3. **Hypotheses**: a part on a table rests on one of its stable faces (the convex hull's, weighted
   by how likely a drop ends on it), so each stable pose at every yaw step, centred on the site
   and shifted about it, is a hypothesis, scored in one batch by the truncated distance of the
   site's points to the mesh (looked up in its distance field); where none fits (a part leaning
   on another, no table in view), a global registration (FPFH features and RANSAC,
   :mod:`asmgrasp.perception.features`) adds its own.
4. **Refinement** of the best few: iteratively reweighted Gauss-Newton of the measured points to
   the mesh's surface facing the camera, each residual scaled by the depth noise along its ray,
   under a Cauchy loss (:func:`asmgrasp.perception.registration.robust_fit`), coarse then fine; a
   resting hypothesis keeps its face on the table (only its turn about the table's normal and its
   shift across it are fitted), and all six degrees of freedom replace that only where they lower
   the cost by ``free_fit`` (a part that does not rest).
5. **The check** (:mod:`asmgrasp.perception.check`): the share of the part's points on the mesh
   and their RMS, free-space violations, the measured surface going on past the mesh's outline,
   how well the points pin the pose down, and whether another pose, not equal to it under the
   part's symmetry, explains the view as well. A refusal says which failed.

Frames: the camera frame in OpenCV's axes (x right, y down, z forward); the pose maps the mesh
file's own coordinates (scaled to metres) to it. SI units.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import InputError
from asmgrasp.perception.check import View, check, costs, free_turn, part_points, runner_up, score, seen_depth
from asmgrasp.perception.model import LocateConfig, Located, MeshModel, mesh_model
from asmgrasp.perception.points import Objects, object_points, sites_of, smoothing, table_plane
from asmgrasp.perception.registration import along_rays, point_costs, robust_fit, rotation_of_vector
from asmgrasp.perception.resting import field_cost, resting_hypotheses, resting_poses, site_cost, yaw_scan
from asmgrasp.types import PinholeCamera

__all__ = ["LocateConfig", "Located", "MeshModel", "locate", "mesh_model"]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Site:
    """A place the part may be at: its points (camera frame), their depth noise and pixels."""

    points: Array
    sigma: Array
    pixels: NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Fit:
    """A refined hypothesis: its pose, where it came from, its score and robust cost, the table's
    normal where it rests, and its site."""

    pose: Array
    origin: str
    score: float
    cost: float
    axis: Array | None
    site: Site


def locate(
    depth: NDArray[Any],
    camera: PinholeCamera,
    mesh: Any,
    region: NDArray[np.bool_] | None = None,
    cfg: LocateConfig | None = None,
    model: MeshModel | None = None,
) -> Located:
    """The pose of ``mesh`` (a trimesh in its own coordinates, m, or its :class:`MeshModel`) in
    ``depth`` (height x width, m; 0 or NaN: no measurement) seen by ``camera``. ``region``: the
    pixels the part may be in (a detector's box or a mask); None: anywhere above the table."""
    t0 = time.perf_counter()
    cfg = cfg or LocateConfig()
    d = np.asarray(depth, dtype=np.float64)
    if d.shape != (camera.height, camera.width):
        raise InputError(f"the depth image is {d.shape[1]} x {d.shape[0]} pixels, the camera's {camera.width} x {camera.height}")
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
    model = model if model is not None else mesh_model(mesh, cfg)
    rng = np.random.default_rng(np.random.SeedSequence([0x10CA7E, cfg.seed]))
    pts, _ = camera.points(d)
    plane = table_plane(pts, cfg, rng)
    if plane is None and region is None:
        why = "no table plane in view and no region of interest or mask: the part cannot be told from the scene"
        return Located(None, False, why, seconds=time.perf_counter() - t0)
    objects = object_points(d, camera, plane, region, cfg, model.size)
    places, whole = sites_of(objects, cfg, model.size)
    sites = [_site(objects, s, cfg, rng) for s in places]
    table = None if plane is None else plane[:4]
    if not sites:
        why = f"no object above the table{' in the region' if region is not None else ''} of the part's size"
        return Located(None, False, why, table=table, seconds=time.perf_counter() - t0)
    noise = float(np.median(np.concatenate([s.sigma for s in sites])))
    side = smoothing(noise)
    mask = np.zeros(d.shape, dtype=bool)
    mask.ravel()[objects.pixels] = True
    view = View(d, seen_depth(d, side), mask, camera, noise, side)
    fits = _resting_fits(sites, whole, view, model, plane, cfg) if plane is not None else []
    if cfg.global_registration and not any(f.score > cfg.global_below for f in fits):
        fits += _global_fits(sites[:2], view, model, cfg, rng, t0)
    if not fits:
        return Located(None, False, "no pose hypothesis fits (no table to rest on, no features to match)", table=table)
    fits.sort(key=lambda f: -f.score)
    fits[0] = _freed(fits[0], model, cfg, camera.fx)
    found = _verdict(fits, view, model, cfg, None if plane is None else plane[:3])
    tried = [{"points": len(f.site.points), "hypothesis": f.origin, "score": round(f.score, 4)} for f in fits[:8]]
    return replace(found, table=table, candidates=tried, noise=noise, seconds=time.perf_counter() - t0)


def _site(objects: Objects, index: NDArray[np.int64], cfg: LocateConfig, rng: np.random.Generator) -> Site:
    if len(index) > cfg.fit_points:
        index = np.sort(rng.choice(index, cfg.fit_points, replace=False))
    return Site(objects.points[index], objects.sigma[index], objects.pixels[index])


def _verdict(fits: list[Fit], view: View, model: MeshModel, cfg: LocateConfig, normal: Array | None) -> Located:
    """The check on the fit that explains the part's points best: of the fits scoring within
    ``close_score`` of the best score, the one of least :func:`asmgrasp.perception.check.misfit` on
    the part's points at the best's pose (its site's inside the model's outline, occluders left
    out), against its rivals: the other fits and the chosen one turned where else it could be on
    the table (``normal``: its normal; :func:`_turns`), those not equal to it under the part's
    symmetry; a rival that explains the points better takes its place. Where every rival fitting
    about as well is the chosen turned by a near symmetry of the part about one axis
    (:func:`asmgrasp.perception.check.free_turn`), the pose is judged up to that turn."""
    best = fits[0]
    own = part_points(view, best.site.points, best.site.pixels, best.pose, model)
    points, sigma = best.site.points[own], best.site.sigma[own]
    if len(points) < 6:
        return check(points, view, best.pose, model, cfg, best.origin, axis=best.axis)
    weighed = [(costs(points, sigma, view, f.pose, model, cfg), f) for f in fits[:8]]
    close = [(c, f) for c, f in weighed if f.score >= best.score - cfg.close_score]
    mine, chosen = min(close, key=lambda cf: float(cf[0][0].sum()) + cf[0][1])
    site = Site(points, sigma, best.site.pixels[own])
    polished = _polish(chosen, site, view, model, normal)
    if polished is not chosen:
        weighed.append((costs(points, sigma, view, polished.pose, model, cfg), polished))
        if float(weighed[-1][0][0].sum()) + weighed[-1][0][1] < float(mine[0].sum()) + mine[1]:
            mine, chosen = weighed[-1]
    weighed += [(costs(points, sigma, view, f.pose, model, cfg), f) for f in _turns(chosen, site, view, model, normal)]
    rivals = [
        (runner_up(mine, c, sigmas=cfg.ambiguity), c, f) for c, f in weighed if not model.symmetry.equivalent(chosen.pose, f.pose)
    ]
    better = min(rivals, key=lambda r: r[0], default=None)
    if better is not None and better[0] < 0:  # a turn explains the part better: it is the answer, the chosen its rival
        mine, chosen = better[1], better[2]
        rivals = [
            (runner_up(mine, c, sigmas=cfg.ambiguity), c, f)
            for c, f in weighed
            if not model.symmetry.equivalent(chosen.pose, f.pose)
        ]
    ambiguous = [f.pose for z, _, f in rivals if z < cfg.ambiguity]
    free = free_turn(chosen.pose, ambiguous, model) if cfg.free_turns else None
    if free is not None:  # the view leaves a turn about the part's near-round axis free: trusted up to it
        rivals = [r for r in rivals if r[0] >= cfg.ambiguity]
    runner = min((r[0] for r in rivals), default=math.nan)
    return check(points, view, chosen.pose, model, cfg, chosen.origin, runner, chosen.axis, free)


def _polish(fit: Fit, site: Site, view: View, model: MeshModel, normal: Array | None) -> Fit:
    """The fit turned about the table's normal through the part's centre by whole degrees within
    20 either way (scored in one batch on the mesh's distance field), the best turn refined
    finely: a gear's teeth a few degrees off a tooth found; the fit itself where no turn is better."""
    axis = fit.axis if fit.axis is not None else normal
    if axis is None:
        return fit
    centre = fit.pose[:3, :3] @ model.symmetry.centre + fit.pose[:3, 3]
    turns = np.tile(np.eye(4), (41, 1, 1))
    for k, degrees in enumerate(range(-20, 21)):
        turn = rotation_of_vector(axis * math.radians(degrees))
        turns[k, :3, :3], turns[k, :3, 3] = turn @ fit.pose[:3, :3], turn @ (fit.pose[:3, 3] - centre) + centre
    cut = max(0.002, 3 * float(np.median(site.sigma)))
    best = int(np.argmin(field_cost(site.points[:: max(1, len(site.points) // 300)], turns, model, cut)))
    if best == 20:
        return fit
    pose, cost = fine(site, turns[best], model, fit.axis, view.camera.fx)
    return Fit(pose, fit.origin, fit.score, cost, fit.axis, site)


def _turns(fit: Fit, site: Site, view: View, model: MeshModel, normal: Array | None) -> list[Fit]:
    """The fit turned to where else the part could be: on the table where the yaw scan finds it,
    and by the part's near symmetries (a gear lying tilted turns about its own axis), each refined
    on the part's points (coarsely, then four fine steps on 400 of them; the table's normal fixed where the fit
    rests): the rivals that tell whether the view pins the part down. ``normal``: the table's (the
    yaw scan's axis for a fit that does not rest on it)."""
    starts = [fit.pose @ turn for turn in model.symmetry.near]
    axis = fit.axis if fit.axis is not None else normal
    if axis is not None:
        starts += yaw_scan(site.points, site.sigma, fit.pose, model, axis, keep=3)
    squash, reach = along_rays(site.points, site.sigma, view.camera.fx)
    few = slice(None, None, max(1, len(site.points) // 400))
    out = []
    for start in starts:
        pose = coarse(site, start, model, fit.axis)[0]
        fitted = robust_fit(
            model.facing(),
            model.symmetry.centre,
            site.points[few],
            site.sigma[few],
            pose,
            fit.axis,
            squash=squash,
            reach=reach,
            steps=4,
        )
        out.append(Fit(fitted.transform, fit.origin, fit.score, fitted.cost, fit.axis, site))
    return out


def _resting_fits(sites: list[Site], whole: int, view: View, model: MeshModel, plane: Array, cfg: LocateConfig) -> list[Fit]:
    """The part resting on the table, searched in two rounds. First, each of ``max_tried`` sites
    (the first ``whole``, objects of the part's size, then the windows it fits best by the quick
    cost): its two best hypotheses refined coarsely, the cheaper scored against the view. Then the
    ``deep`` sites that scored best (within ``deep_margin`` of the best): their other hypotheses and
    the yaw scan's turns of the best refined coarsely (a gear's teeth, a near symmetry: the rivals
    the check weighs), the two of least misfit (:func:`_misfit`) (one on the second site)
    finely on the points that are the part's there (pulled out of where the camera saw through the
    model); stopping at a fit that scores ``good_fit``."""
    axis = plane[:3]
    resting = resting_poses(model, plane, np.concatenate([s.points for s in sites]).mean(0), cfg)
    quick = [site_cost(s.points, s.sigma, resting, model, cfg) for s in sites]
    ranked = np.argsort([float(q.min()) if len(q) else math.inf for q in quick[whole:]]) + whole
    first = []
    for k in [*range(whole), *ranked][: cfg.max_tried]:
        site = sites[int(k)]
        hyps = resting_hypotheses(site.points, site.sigma, resting, model, cfg, quick[int(k)])
        if hyps:
            rough = sorted((coarse(site, h, model, axis, 150) for _, h in hyps[:2]), key=lambda pc: pc[1])
            first.append((_score(site, view, rough[0][0], model, cfg), site, hyps))
    first.sort(key=lambda f: -f[0])
    out: list[Fit] = []
    for rank, (quality, site, hyps) in enumerate(first[: cfg.deep]):
        if rank and quality < first[0][0] - cfg.deep_margin:
            break
        rough = sorted((coarse(site, h, model, axis) for _, h in hyps), key=lambda pc: pc[1])
        turned = yaw_scan(site.points, site.sigma, rough[0][0], model, axis, keep=2)  # a gear's teeth, a near symmetry
        rough += [coarse(site, t, model, axis) for t in turned]
        weighed = sorted(rough, key=lambda pc: _misfit(site, pc[0], model, view.camera.fx))
        for start, _ in weighed[: 2 if rank == 0 else 1]:
            own = _own(site, view, start, model, cfg)
            pose, cost = fine(own, start, model, axis, view.camera.fx, _puller(own, view, model, cfg))
            out.append(Fit(pose, "resting", _score(site, view, pose, model, cfg), cost, axis, own))
        if max(f.score for f in out) > cfg.good_fit:
            break
    return out


def _misfit(site: Site, pose: Array, model: MeshModel, fx: float) -> float:
    """A quick misfit of a pose to 400 of the site's points (their robust costs, no free space)."""
    few = slice(None, None, max(1, len(site.points) // 400))
    _, reach = along_rays(site.points, site.sigma, fx)
    return float(point_costs(model.facing(), model.symmetry.centre, site.points[few], site.sigma[few], pose, reach).sum())


def _own(site: Site, view: View, pose: Array, model: MeshModel, cfg: LocateConfig) -> Site:
    """The site's points that may be the part's near ``pose`` (inside its outline grown by a tenth
    of the part's size, so that a pose still that far off sees the points that pull it back; no
    occluder), or all of them where too few are."""
    margin = max(2, round(0.1 * model.size * view.camera.fx / max(float(pose[2, 3]), 0.05)))
    own = part_points(view, site.points, site.pixels, pose, model, margin)
    if own.sum() < cfg.min_points:
        return site
    return Site(site.points[own], site.sigma[own], site.pixels[own])


def _score(site: Site, view: View, pose: Array, model: MeshModel, cfg: LocateConfig) -> float:
    """How well the pose explains the view (:func:`asmgrasp.perception.check.score`: the share of
    the part's points on the mesh less the share of its visible surface seen through and of its
    outline the measured surface goes on past), scaled down where it has few points."""
    own = part_points(view, site.points, site.pixels, pose, model)
    if own.sum() < cfg.min_points / 2:
        return -1.0
    return score(site.points[own], view, pose, model, cfg) * min(1.0, float(own.sum()) / cfg.min_points)


def _global_fits(
    sites: list[Site], view: View, model: MeshModel, cfg: LocateConfig, rng: np.random.Generator, t0: float
) -> list[Fit]:
    """The global registration's hypotheses of the likeliest sites, refined in all six degrees of freedom."""
    from asmgrasp.perception.features import global_hypotheses

    out: list[Fit] = []
    for site in sites:
        if time.perf_counter() - t0 > cfg.time_budget_s:
            break
        for start in global_hypotheses(site.points, model.surface, cfg, rng, features=model.features(cfg)):
            pose, cost = fine(site, coarse(site, start, model, None)[0], model, None, view.camera.fx)
            out.append(Fit(pose, "global", _score(site, view, pose, model, cfg), cost, None, site))
    return out


def _freed(fit: Fit, model: MeshModel, cfg: LocateConfig, fx: float) -> Fit:
    """A resting fit with all six degrees of freedom, where they lower the robust cost by more
    than ``free_fit`` and by half (the part leans, or lies off its stable face: the resting pose
    cannot explain the view); else as it was."""
    if fit.axis is None:
        return fit
    pose, cost = fine(fit.site, fit.pose, model, None, fx)
    if fit.cost - cost > cfg.free_fit and cost < 0.5 * fit.cost:
        return replace(fit, pose=pose, cost=cost, axis=None, origin=fit.origin + ", freed")
    return fit


def _puller(site: Site, view: View, model: MeshModel, cfg: LocateConfig) -> Any:
    """The pull of a fit (:func:`asmgrasp.perception.registration.robust_fit`): at a pose, the
    model's surface samples facing the camera behind which it measured a surface the free-space
    depth or more farther away (the model would hide what was seen), each to the nearest of the
    site's points, of a spread of one and a half pixels."""
    from scipy.spatial import cKDTree

    tree = cKDTree(site.points)
    gap = view.thresholds(cfg)[2]
    spread = 1.5 * float(np.median(site.points[:, 2])) / view.camera.fx
    few = slice(None, None, max(1, len(model.surface.points) // 600))
    samples, normals = model.surface.points[few], model.surface.normals[few]

    def pull(t: Array) -> tuple[Array, Array, Array]:
        q = samples @ t[:3, :3].T + t[:3, 3]
        q = q[((normals @ t[:3, :3].T) * q).sum(1) < 0]
        uv = np.round(view.camera.project(q)).astype(np.int64)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < view.camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < view.camera.height)
        q, uv = q[inside], uv[inside]
        through = view.seen.at(uv[:, 1], uv[:, 0]) > q[:, 2] + gap
        q = q[through & np.isfinite(view.seen.at(uv[:, 1], uv[:, 0]))]
        _, near = tree.query(q)
        return q, site.points[near] - q, np.full(len(q), spread)

    return pull


def coarse(site: Site, start: Array, model: MeshModel, axis: Array | None, count: int = 300) -> tuple[Array, float]:
    """``start`` refined coarsely on ``count`` of the site's points (the noise taken at least 3 mm, a
    15 mm reach: :func:`asmgrasp.perception.registration.robust_fit`); ``axis``: the table's normal,
    the part resting on it. The pose and its robust cost."""
    few = slice(None, None, max(1, len(site.points) // count))
    loose = np.maximum(site.sigma[few], 0.003)
    out = robust_fit(
        model.facing(),
        model.symmetry.centre,
        site.points[few],
        loose,
        start,
        axis,
        squash=0.0,
        reach=0.015,
        steps=10,
        grid=model.distances().sample,
    )
    return out.transform, out.cost


def fine(
    site: Site, start: Array, model: MeshModel, axis: Array | None, fx: float, pull: Any = None, steps: int = 10
) -> tuple[Array, float]:
    """``start`` refined at the noise measured, the nearest surface point looked for along the rays
    where the noise is larger than a pixel (``fx``: the camera's focal length, pixels), on 400 of
    the site's points for up to ``steps`` steps, then four on all of them; ``pull``:
    :func:`_puller`'s. The pose and its robust cost on all the points."""
    squash, reach = along_rays(site.points, site.sigma, fx)
    facing, centre = model.facing(), model.symmetry.centre
    few = slice(None, None, max(1, len(site.points) // 400))
    pose = robust_fit(
        facing, centre, site.points[few], site.sigma[few], start, axis, squash=squash, reach=reach, steps=steps, pull=pull
    ).transform
    out = robust_fit(facing, centre, site.points, site.sigma, pose, axis, squash=squash, reach=reach, steps=4, pull=pull)
    return out.transform, out.cost
