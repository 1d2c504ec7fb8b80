"""What locating a part works with: its settings (:class:`LocateConfig`), the answer
(:class:`Located`) and the mesh made ready once (:class:`MeshModel`: surface samples, stable
resting poses, symmetry).

Frames: the camera frame in OpenCV's axes; the mesh file's coordinates in metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.config import check_value
from asmgrasp.errors import InputError
from asmgrasp.perception.registration import FacingSurface, SurfaceModel, facing_surface, model_of
from asmgrasp.perception.symmetry import Symmetry, find_symmetry, surface_moments

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LocateConfig:
    """How a part is located and when its pose is trusted (m, rad, shares). A threshold given in
    metres is a floor: at the part's depth it grows with the depth noise measured on the table
    (sigma), by the factor beside it."""

    seed: int = 0  # RANSAC's draws
    plane_m: float = 0.004  # a point within this of the plane is the table's
    plane_draws: int = 300
    above_m: float = 0.0015  # an object stands this far above the table (at least 4 sigma of the smoothed heights)
    cluster_m: float = 0.006  # points closer than this are one object
    voxel_m: float = 0.0015  # the objects' points thinned to one per voxel to be cut into objects
    noise_floor: float = 0.0003  # m: the depth noise taken at least (the mesh's sampling, a pixel's rounding)
    fit_points: int = 1500  # at most this many of a site's points in the fit
    model_points: int = 4000
    check_points: int = 40000
    yaw_steps: int = 36  # hypotheses per stable face
    stable_faces: int = 12  # the most likely stable faces tried (faces equal under the part's symmetry once)
    stable_share: float = 0.002  # a face less likely than this is not tried
    refined: int = 5  # the best hypotheses refined
    max_sites: int = 60  # the places an object of the part's size may be tried at (each scored quickly)
    max_tried: int = 6  # ... of which at most this many are refined coarsely
    deep: int = 3  # ... and this many of those, scoring best, refined fully
    deep_margin: float = 0.3  # ... those after the first only where they scored within this of it
    good_fit: float = 0.9  # a fit scoring this (its points' share on the mesh less its free-space share) ends the search
    inlier_m: float = 0.002  # a measured point this near the mesh is explained (or 3 sigma)
    min_points: int = 100  # fewer part points: refused
    min_inliers: float = 0.8
    max_rmse: float = 0.0012  # the explained points' RMS (or 1.5 sigma)
    free_m: float = 0.004  # the camera saw this far behind the model's surface: a violation (or 4 sigma smoothed)
    max_free: float = 0.06  # share of the model's visible surface in violation
    max_outside: float = 0.1  # share of the model's visible surface outside the image
    max_hidden: float = 0.75  # share of the model's visible surface behind other objects
    max_continued: float = 0.3  # share of the pixels round the model's outline where the measured surface goes on
    max_spread: float = 0.002  # the fit's formal spread along its weakest direction, m
    close_score: float = 0.1  # fits scoring within this of the best are weighed by their misfit
    ambiguity: float = 6.5  # another pose explains the points less than this many standard deviations worse: ambiguous
    # (the points' errors go together over neighbouring pixels: a paired test over them is over-confident about twice)
    free_turns: bool = False  # trust a pose up to a turn the view leaves free (check.free_turn); off: measured on 270
    # scenes it halved the refusals (30% -> 16%) but trusted 2 more wrong (a gear on another gear, a 5.4 deg tilt)
    free_fit: float = 25.0  # a fit of all six degrees of freedom replaces the resting one when it lowers the cost this much
    global_registration: bool = True  # FPFH + RANSAC where the resting hypotheses do not fit
    global_below: float = 0.3  # ... where no resting fit scores this (its points' share on the mesh less its free-space share)
    time_budget_s: float = 5.0  # the global registration stops here

    def __post_init__(self) -> None:
        for name in ("plane_m", "above_m", "cluster_m", "voxel_m", "inlier_m", "free_m", "max_rmse", "max_spread"):
            check_value("LocateConfig", name, getattr(self, name), 1e-5, 0.1)
        check_value("LocateConfig", "noise_floor", self.noise_floor, 1e-6, 0.01)
        for name in ("min_inliers", "max_free", "max_outside", "max_hidden", "max_continued", "stable_share"):
            check_value("LocateConfig", name, getattr(self, name), 0.0, 1.0)
        check_value("LocateConfig", "free_fit", self.free_fit, 0.0, 1e6)
        check_value("LocateConfig", "ambiguity", self.ambiguity, 0.0, 1e6)


@dataclass(frozen=True)
class Located:
    """Where the part is (``pose``: 4 x 4, mesh file coordinates in metres to the camera frame;
    None when nothing fit at all), whether it is ``trusted`` (else ``reason`` says why not), and the
    check's numbers."""

    pose: Array | None
    trusted: bool
    reason: str
    points: int = 0  # the part's measured points the fit used
    inliers: float = math.nan  # their share within inlier_m of the mesh
    rmse: float = math.nan  # m
    free_space: float = math.nan  # share of the model's visible surface the camera saw behind
    spread: float = math.nan  # m: the fit's formal spread along its weakest direction
    runner_up: float = math.nan  # how much worse the best other pose explains the points (standard deviations; nan: none)
    continued: float = math.nan  # share of the pixels round the outline where the measured surface goes on
    hypothesis: str = ""  # "resting" or "global": where the chosen pose came from
    free_turn: Array | None = None  # unit, mesh frame: a turn about this axis through the part's centre the view does not
    # pin down (every pose fitting about as well is the chosen turned about it, the part's surface kept within its near
    # symmetries' 3%): the pose is trusted up to that turn (its axis and centre are); None: pinned down
    symmetry: Symmetry | None = None
    table: Array | None = None  # the table plane (n, d: n . p + d = 0, n to the camera)
    noise: float = math.nan  # the depth noise measured on the table at the part's depth, m (its thresholds grow with it)
    seconds: float = 0.0
    candidates: list[dict[str, Any]] = field(default_factory=list)  # each tried cluster: size and score

    def to_json(self) -> dict[str, Any]:
        def finite(x: float, scale: float = 1.0, digits: int = 4) -> float | None:
            return round(x * scale, digits) if math.isfinite(x) else None

        return {
            "pose": None if self.pose is None else [[float(v) for v in row] for row in self.pose],
            "frame": "camera (OpenCV: x right, y down, z forward); the mesh file's coordinates, m",
            "trusted": self.trusted,
            "reason": self.reason,
            "check": {
                "points": self.points,
                "inliers": finite(self.inliers),
                "rms_mm": finite(self.rmse, 1e3, 3),
                "free_space": finite(self.free_space),
                "spread_mm": finite(self.spread, 1e3, 3),
                "runner_up": finite(self.runner_up, 1.0, 2),
                "continued": finite(self.continued),
                "noise_mm": finite(self.noise, 1e3, 3),
            },
            "hypothesis": self.hypothesis,
            "free_turn": None
            if self.free_turn is None or self.pose is None
            else {
                "axis_mesh": [round(float(v), 6) for v in self.free_turn],
                "axis_camera": [round(float(v), 6) for v in self.pose[:3, :3] @ self.free_turn],
                "through": "the part's centre (symmetry.centre)",
            },
            "symmetry": None if self.symmetry is None else self.symmetry.to_json(),
            "table": None if self.table is None else [float(v) for v in self.table],
            "seconds": round(self.seconds, 3),
        }


@dataclass(frozen=True, eq=False)
class DistanceField:
    """The distance (m) from each cell of a grid around a mesh to its surface (its frame), and the
    dense surface sample nearest each cell: a pose hypothesis scored, or a coarse fit's points
    matched, by looking their cells up, not by searching a tree."""

    origin: Array  # the first cell's centre
    step: float
    values: NDArray[np.float32]
    nearest: NDArray[np.int32]  # the index of a dense sample in the nearest occupied cell

    def _cells(self, local: Array) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        cell = np.rint((local - self.origin) / self.step).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < np.asarray(self.values.shape)), axis=-1)
        return np.where(inside[..., None], cell, 0), inside

    def __call__(self, local: Array, cap: float) -> Array:
        """The distance of each point (..., 3, mesh frame) to the surface, at most ``cap`` (off the grid: ``cap``)."""
        cell, inside = self._cells(local)
        out = self.values[cell[..., 0], cell[..., 1], cell[..., 2]].astype(np.float64)
        return np.where(inside, np.minimum(out, cap), cap)

    def sample(self, local: Array) -> NDArray[np.int64]:
        """The dense sample near each point (n x 3, mesh frame): the one kept for its nearest
        occupied cell (within a cell of the nearest sample); -1 off the grid."""
        cell, inside = self._cells(local)
        return np.where(inside, self.nearest[cell[:, 0], cell[:, 1], cell[:, 2]], -1).astype(np.int64)


def distance_field(dense: Array, size: float) -> DistanceField:
    """The :class:`DistanceField` of surface samples ``dense`` (m), cells of a 60th of the part's
    size (at least 1 mm), reaching 2 cm (or a third of the part) beyond it."""
    from scipy.ndimage import distance_transform_edt

    step = max(size / 60.0, 0.001)
    margin = min(0.02, size / 3) + step
    origin = dense.min(0) - margin
    shape = tuple(int(v) for v in np.ceil((dense.max(0) + margin - origin) / step).astype(np.int64) + 1)
    kept = np.full(shape, -1, dtype=np.int32)
    cell = np.rint((dense - origin) / step).astype(np.int64)
    kept[cell[:, 0], cell[:, 1], cell[:, 2]] = np.arange(len(dense), dtype=np.int32)
    distance, (i, j, k) = distance_transform_edt(kept < 0, return_indices=True)
    return DistanceField(origin, step, (distance * step).astype(np.float32), kept[i, j, k])


@dataclass(frozen=True, eq=False)
class MeshModel:
    """A mesh ready to be located: its surface samples, stable resting poses and symmetry (mesh
    file frame, m). Made once per mesh (:func:`mesh_model`)."""

    surface: SurfaceModel
    stable: list[Array]  # 4 x 4: mesh to a frame with z up, resting at z = 0, the hull's footprint centred
    stable_share: list[float]
    symmetry: Symmetry
    size: float  # the bounding box's diagonal, m
    field: DistanceField | None = None
    seen_from: FacingSurface | None = None
    feats: Any = None

    def distances(self) -> DistanceField:
        """The surface's :class:`DistanceField` (made once)."""
        if self.field is None:
            object.__setattr__(self, "field", distance_field(self.surface.dense, self.size))
        assert self.field is not None
        return self.field

    def facing(self) -> FacingSurface:
        """The surface as seen from each direction (:class:`FacingSurface`, made once)."""
        if self.seen_from is None:
            object.__setattr__(self, "seen_from", facing_surface(self.surface))
        assert self.seen_from is not None
        return self.seen_from

    def features(self, cfg: LocateConfig) -> Any:
        """The surface's FPFH features for the global registration (made once)."""
        if self.feats is None:
            from asmgrasp.perception.features import model_features

            object.__setattr__(self, "feats", model_features(self.surface, cfg))
        return self.feats


def mesh_model(mesh: Any, cfg: LocateConfig | None = None) -> MeshModel:
    """The :class:`MeshModel` of a trimesh (its own coordinates, m): its surface, symmetry, stable
    resting poses (the hull's, the likeliest first; faces equal under the symmetry once, their
    shares added) and distance field."""
    import trimesh

    cfg = cfg or LocateConfig()
    vertices, faces = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
    if len(faces) == 0:
        raise InputError("the mesh has no triangles to locate")
    surface = model_of(vertices, faces, cfg.model_points, cfg.check_points)
    size = float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    symmetry = find_symmetry(surface, size, moments=surface_moments(vertices, faces))
    solid = trimesh.Trimesh(vertices, faces, process=False)
    hull = solid.convex_hull
    centre = solid.center_mass if solid.is_watertight and solid.volume > 0 else hull.center_mass
    poses, share = trimesh.poses.compute_stable_poses(hull, center_mass=centre)
    stable: list[Array] = []
    shares: list[float] = []
    for t, p in sorted(zip(poses, share, strict=True), key=lambda tp: -float(tp[1])):
        down = t[2, :3]  # the mesh's direction that points up when resting (the table's normal in its frame)
        same = [k for k, s in enumerate(stable) if symmetry.same_direction(s[2, :3], down)]
        if same:
            shares[same[0]] += float(p)
            continue
        placed = (t[:3, :3] @ vertices.T).T + t[:3, 3]
        lo, hi = placed.min(0), placed.max(0)
        t = t.copy()
        t[:3, 3] += [-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]]
        stable.append(np.asarray(t, dtype=np.float64))
        shares.append(float(p))
    likely = [k for k in np.argsort(-np.asarray(shares)) if shares[k] >= cfg.stable_share]
    order = likely[: cfg.stable_faces]
    model = MeshModel(surface, [stable[k] for k in order], [shares[k] for k in order], symmetry, size)
    model.distances()
    return model
