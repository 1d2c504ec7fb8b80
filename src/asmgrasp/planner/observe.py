"""The in-hand estimate: the part's pose in the hand from the in-hand view, and the insertion's
correction from it (the variant ``observed``).

The known part mesh is registered to the view's points (small_gicp's GICP), started where GDN's
prediction puts the part (coarse, then fine correspondences), and the result is checked: enough of
the view's points must lie on the registered mesh (``min_inliers`` of them within ``inlier_m``,
at an RMS distance under ``max_rmse``), else the view is refused and the caller falls back to the
prediction. The registered pose gives the displacement the insertion corrects by: where the part's
centre is relative to the hand now, minus where it was (as the robot believed) at the grasp pose,
and the yaw likewise (:mod:`asmgrasp.sim.insert_motions`); a pose error before the grasp is
therefore corrected as well.

Frames: world (z up); a part pose maps part-frame points to the world; SI units.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from asmgrasp.parts.part import Part
from asmgrasp.perception.hand import HandFit, fit_hand, hidden_by, in_frustum
from asmgrasp.perception.registration import SurfaceModel, distances, gicp, model_of, pose_of, refine_on_mesh
from asmgrasp.perception.registration import spread as view_spread
from asmgrasp.sim.inhand import Boxes, InHandCamera, InHandView, camera_frame, presented, render_in_hand
from asmgrasp.sim.results import GraspResult
from asmgrasp.types import Displacement, Pose, wrap_angle


@dataclass(frozen=True)
class ObserveConfig:
    """The registration and its trust check (m)."""

    model_points: int = 6000  # sampled on the part's mesh, area-weighted, to register
    check_points: int = 60000  # ... to check (dense enough that a point on the mesh is within 0.2 mm of one)
    coarse_m: float = 0.012  # the first pass's correspondence distance (GDN's errors are mm to ~1 cm)
    fine_m: float = 0.002
    method: str = "GICP"  # small_gicp's registration: GICP, ICP (point to point) or PLANE_ICP (GICP is best: docs/inhand.md)
    start_m: float = 0.003  # the other starts: the prior moved this far along x and y ...
    start_rad: float = 0.05  # ... and turned this far either way
    min_points: int = 80  # fewer part points in the view: refused (an empty hand, a hidden part)
    inlier_m: float = 0.001
    min_inliers: float = 0.85
    max_rmse: float = 0.0007
    refine_steps: int = 15  # the final point-to-plane steps on the dense mesh (0: GICP's pose as it is)
    hand: bool = True  # read the part against the fingers seen in the view (perception.hand), not the commanded hand


@dataclass(frozen=True)
class InHandEstimate:
    """What the view said: the part's registered world pose (None when refused, with the reason),
    with the check's numbers."""

    pose: Pose | None
    points: int
    inliers: float  # share of the view's points within inlier_m of the registered mesh (nan: no registration ran)
    rmse: float  # their RMS distance, m
    reason: str  # "ok" or why the view was refused
    spread: float = math.nan  # how weakly the view pins the pose down, m (``perception.registration.spread``; nan: none ran)

    def to_json(self) -> dict[str, Any]:
        """The verdict (``view``: ``ok`` or why refused; ``trusted``) and the check's numbers (mm;
        None where no registration ran)."""

        def finite(x: float, scale: float = 1.0) -> float | None:
            return x * scale if math.isfinite(x) else None

        return {
            "view": self.reason,
            "trusted": self.pose is not None,
            "inliers": finite(self.inliers),
            "rms_mm": finite(self.rmse, 1e3),
            "spread_mm": finite(self.spread, 1e3),
        }


def estimate_json(seen: InHandEstimate | None) -> dict[str, Any]:
    """:meth:`InHandEstimate.to_json`, or what no view gives (``no view``: the estimate was never asked for)."""
    if seen is None:
        return {"view": "no view", "trusted": False, "inliers": None, "rms_mm": None, "spread_mm": None}
    return seen.to_json()


def prior_pose(part: Part, g: GraspResult, belief: Pose | None, estimate: Displacement) -> Pose:
    """Where the robot believes the part is now (the end of the hold), from where it believed the
    part lay (``belief``; default the true pose), the hand's motion and ``estimate``: the part's
    pose before the grasp, moved with the hand and by the estimate (world-aligned)."""
    reached, held = g.snapshots["reached"]["hand"], g.snapshots["held"]["hand"]
    return prior_at(part, belief or g.part_pose, reached, held, estimate)


def prior_at(part: Part, initial: Pose, reached: Any, held: Any, estimate: Displacement) -> Pose:
    """:func:`prior_pose` of the hand's poses given: the part believed at ``initial`` before the
    grasp, the hand (x, y, z of its grasp point and its yaw: world) at ``reached`` when the close
    began and at ``held`` at the end of the hold (where the view is taken)."""
    centre = np.asarray(part.geometric_center)
    centre_now = initial.apply(centre) - np.asarray(reached[:3]) + estimate.as_array()[:3] + np.asarray(held[:3])
    turn = Pose.planar(0.0, 0.0, float(held[3]) - float(reached[3]) + estimate.dtheta).rotation_matrix()
    rot = turn @ initial.rotation_matrix()
    return pose_of(rot, centre_now - rot @ centre)


def displacement_of(part: Part, g: GraspResult, belief: Pose | None, seen: Pose) -> Displacement:
    """The displacement that makes the robot's belief (:func:`prior_pose`) the ``seen`` pose: the
    inverse of :func:`prior_pose` in the centre and the yaw."""
    reached, held = g.snapshots["reached"]["hand"], g.snapshots["held"]["hand"]
    return displacement_at(part, belief or g.part_pose, reached, held, seen)


def displacement_at(part: Part, initial: Pose, reached: Any, held: Any, seen: Pose) -> Displacement:
    """:func:`displacement_of` of the hand's poses given (as :func:`prior_at`): the inverse of
    :func:`prior_at` in the centre and the yaw."""
    centre = np.asarray(part.geometric_center)
    d = seen.apply(centre) - np.asarray(held[:3]) - (initial.apply(centre) - np.asarray(reached[:3]))
    dtheta = wrap_angle(seen.yaw - initial.yaw - (float(held[3]) - float(reached[3])))
    return Displacement(float(d[0]), float(d[1]), float(d[2]), dtheta)


#: The parts whose sampled surfaces are kept (:func:`surface_model`): a part's trials, and the service's parts, reuse them.
_MODELS: OrderedDict[tuple[int, int, int], tuple[Part, SurfaceModel]] = OrderedDict()
_KEPT_MODELS = 8
_MODELS_LOCK = threading.Lock()


def surface_model(part: Part, cfg: ObserveConfig) -> SurfaceModel:
    """``part``'s :class:`SurfaceModel` (sampled once per part with fixed seeds, then kept)."""
    key = (id(part), cfg.model_points, cfg.check_points)
    with _MODELS_LOCK:  # the verification's threads register at once
        kept = _MODELS.get(key)
        if kept is not None and kept[0] is part:
            _MODELS.move_to_end(key)
            return kept[1]
    model = model_of(part.mesh.vertices, part.mesh.faces, cfg.model_points, cfg.check_points)
    with _MODELS_LOCK:
        _MODELS[key] = (part, model)
        while len(_MODELS) > _KEPT_MODELS:
            _MODELS.popitem(last=False)
    return model


#: The parts' axes of revolution about their own z (None: not round), by part (see :func:`nearest_turn`).
_ROUND: OrderedDict[int, tuple[Part, NDArray[np.float64] | None]] = OrderedDict()


def revolution_centre(part: Part, cfg: ObserveConfig) -> NDArray[np.float64] | None:
    """Where the axis of a part that is a body of revolution about its own vertical axis passes
    (part frame; :func:`asmgrasp.perception.symmetry.find_symmetry` to a depth camera's
    resolution), or None for a part that is not round (a view tells its yaw)."""
    from asmgrasp.perception.symmetry import find_symmetry, surface_moments

    with _MODELS_LOCK:
        kept = _ROUND.get(id(part))
        if kept is not None and kept[0] is part:
            return kept[1]
    vertices, faces = np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces)
    size = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    sym = find_symmetry(surface_model(part, cfg), size, moments=surface_moments(vertices, faces))
    centre = None if sym.axis is None or abs(float(sym.axis[2])) < 0.99 else np.asarray(sym.centre, dtype=np.float64)
    with _MODELS_LOCK:
        _ROUND[id(part)] = (part, centre)
        while len(_ROUND) > _KEPT_MODELS:
            _ROUND.popitem(last=False)
    return centre


def nearest_turn(part: Part, seen: Pose, prior: Pose, cfg: ObserveConfig) -> Pose:
    """``seen`` turned about a round part's own axis to the yaw ``prior`` says (the view cannot
    tell a body of revolution's turn about its axis, and the correction should not turn the wrist
    by what it cannot see); any other part's ``seen`` as it is."""
    centre = revolution_centre(part, cfg)
    if centre is None:
        return seen
    turn = wrap_angle(seen.yaw - prior.yaw)
    c, s = math.cos(-turn), math.sin(-turn)
    spin = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # about the part's z, through its axis
    rot = seen.rotation_matrix() @ spin
    shift = seen.apply(centre) - rot @ centre
    return pose_of(rot, shift)


class SeenPoints(Protocol):
    """What a registration needs of a view: the part's points (world, m; the gripper's taken out)
    and where the camera that measured them was (world, m). The simulated view
    (:class:`~asmgrasp.sim.inhand.InHandView`) and a real camera's (:class:`ViewPoints`) are both."""

    @property
    def points(self) -> NDArray[np.float64]: ...

    @property
    def camera(self) -> NDArray[np.float64]: ...


@dataclass(frozen=True, eq=False)
class ViewPoints:
    """A view's points and its camera's position (world, m): :class:`SeenPoints` of a real image."""

    points: NDArray[np.float64]
    camera: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Sight:
    """What the camera could have seen, for :func:`register`: its axes (columns: image x, image y,
    the optical axis; world, in the view's frame), the tangent of half its field of view, and the
    gripper's boxes that may stand in its way (None: none known)."""

    frame: NDArray[np.float64]
    half_tan: float
    fingers: Boxes | None = None


def register(
    part: Part, view: SeenPoints, prior: Pose, cfg: ObserveConfig, seed: int = 0, sight: Sight | None = None
) -> InHandEstimate:
    """Register ``part``'s mesh to ``view``'s points (the simulated in-hand view, or a real camera's
    :class:`ViewPoints`) from ``prior`` (a world pose) and check the result.

    The mesh's points registered are those the camera faces at the prior and, with ``sight``, could
    see: inside its field of view and not behind the fingers. A face the camera cannot see has no
    points in the view, and left in, GICP draws it onto the nearest seen ones (a 30 mm peg's end out
    of the image pulled onto its lowest seen points: 2-7 mm along its axis).
    GICP from the prior and the starts around it (:func:`_starts`); the best of them by a truncated
    distance to the mesh, then refined on the mesh itself (:func:`refine_on_mesh`: point to plane against
    the dense surface, truncated), then checked. ``seed`` is kept for callers; the part's surface is
    sampled once per part (:func:`surface_model`)."""
    n = len(view.points)
    if n < cfg.min_points:
        return InHandEstimate(None, n, math.nan, math.inf, f"{n} points of the part in view (at least {cfg.min_points})")
    model = surface_model(part, cfg)
    rot0 = prior.rotation_matrix()
    at_prior = prior.apply(model.points)
    facing = ((model.normals @ rot0.T) * (view.camera - at_prior)).sum(1) > 0
    if sight is not None:
        facing &= in_frustum(at_prior, view.camera, sight.frame, sight.half_tan)
        if sight.fingers is not None and len(sight.fingers):
            facing &= ~hidden_by(at_prior, view.camera, sight.fingers)
    source = model.points[facing] if facing.sum() >= cfg.min_points else model.points  # the side the camera sees
    best: tuple[float, NDArray[np.float64]] | None = None
    for start in _starts(prior, cfg):  # GICP slides on a flat face: several starts, the best fit kept
        transform = gicp(view.points, source, start, (cfg.coarse_m, cfg.fine_m), cfg.method)
        dist, _ = distances(model, view.points, transform)
        cost = float(np.mean(np.minimum(dist, cfg.inlier_m) ** 2))  # truncated: an outlier counts once
        if best is None or cost < best[0]:
            best = (cost, transform)
    assert best is not None
    transform = refine_on_mesh(model, view.points, best[1], cfg.refine_steps, cfg.inlier_m) if cfg.refine_steps else best[1]
    dist, _ = distances(model, view.points, transform)
    near = dist < cfg.inlier_m
    share = float(near.mean())
    rmse = float(np.sqrt(np.mean(dist[near] ** 2))) if near.any() else math.inf
    seen = pose_of(transform[:3, :3], transform[:3, 3])
    spread = view_spread(model, view.points, transform, cfg.inlier_m)
    if share < cfg.min_inliers or rmse > cfg.max_rmse:
        why = f"the registered mesh explains {share:.0%} of the view (RMS {rmse * 1e3:.2f} mm)"
        return InHandEstimate(None, n, share, rmse, why, spread)
    return InHandEstimate(seen, n, share, rmse, "ok", spread)


def _starts(prior: Pose, cfg: ObserveConfig) -> list[NDArray[np.float64]]:
    """The registration's starts (4 x 4 world transforms): the prior, the prior moved by
    ``start_m`` along world x and y, and turned by ``start_rad`` either way about the world z
    axis through the part frame's origin."""
    out = []
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = prior.rotation_matrix(), np.asarray(prior.position)
    moves = [(0.0, 0.0, 0.0)]
    moves += [(sx * cfg.start_m, sy * cfg.start_m, 0.0) for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1))]
    moves += [(0.0, 0.0, sign * cfg.start_rad) for sign in (1, -1)]
    for dx, dy, dyaw in moves:
        t = base.copy()
        t[:3, :3] = Pose.planar(0.0, 0.0, dyaw).rotation_matrix() @ t[:3, :3]
        t[:3, 3] = t[:3, 3] + np.array([dx, dy, 0.0])
        out.append(t)
    return out


def against_hand(view: InHandView) -> HandFit:
    """Where the fingers in ``view`` say the hand is relative to the camera (:func:`fit_hand` on the
    gripper's boxes): the shift that moves the view's points off the view pose's placement error.
    A view without its fingers' points (none in view, or a view made without them) gives no fit."""
    if view.finger_points is None or view.boxes is None:
        return HandFit(np.zeros(3), 0, 0, math.nan)
    return fit_hand(view.finger_points, view.boxes)


@dataclass
class Observer:
    """The estimate an insertion asks for after the lift (``InsertionSimulator.insert``'s estimate
    function): the in-hand view of the part held in ``sim``, registered from where ``fallback`` (the
    plan's prediction) puts it; ``fallback`` itself when the view is refused. ``belief``: where the
    robot believed the part lay before the grasp (default: the truth). ``camera``: the in-hand
    camera (default: the cell's, ``sim.cell.inhand``). Keeps the last estimate and what the view
    and the registration took (s, this machine's CPU)."""

    sim: Any
    part: Part
    fallback: Displacement
    seed: int
    belief: Pose | None = None
    camera: InHandCamera | None = None
    config: ObserveConfig = field(default_factory=ObserveConfig)
    last: InHandEstimate | None = None
    view: InHandView | None = None  # the last view (its depth image: the picture)
    hand: HandFit | None = None  # the last view's fingers registered (None: not asked, or not lifted)
    seconds: float = 0.0

    @property
    def in_use(self) -> InHandCamera:
        """The camera the view is taken with: ``camera``, or the cell's, as it is presented the
        part (:func:`asmgrasp.sim.inhand.presented`: a small part nearer)."""
        return presented(self.camera or self.sim.cell.inhand, self.part)

    def __call__(self, g: GraspResult) -> Displacement:
        if not g.valid or not g.lifted:  # nothing in the hand to look at: no view, the prediction kept
            self.last, self.view, self.hand = InHandEstimate(None, 0, math.nan, math.inf, "not lifted"), None, None
            self.seconds = 0.0
            return self.fallback
        t0 = time.perf_counter()
        view = self.view = render_in_hand(self.sim, self.in_use, np.random.default_rng([self.seed, 0x1A4D]))
        prior = prior_pose(self.part, g, self.belief, self.fallback)
        self.hand = against_hand(view) if self.config.hand else None
        seen_points = view if self.hand is None else ViewPoints(view.points + self.hand.shift, view.camera + self.hand.shift)
        camera = self.in_use
        sight = Sight(camera_frame(camera, float(view.hand[3])), math.tan(math.radians(camera.fov_deg) / 2), view.boxes)
        self.last = register(self.part, seen_points, prior, self.config, self.seed, sight)
        self.seconds = time.perf_counter() - t0
        if self.last.pose is None:
            return self.fallback
        seen = nearest_turn(self.part, self.last.pose, prior, self.config)
        self.last = replace(self.last, pose=seen)
        return displacement_of(self.part, g, self.belief, seen)
