"""What the page (``static/``) shows beside a plan: the scene of its 3D view, the depth picture the
CLI's ``plan --out`` draws, a simulated insertion of a grasp, and generated parts' meshes.

Frames and units: metres and radians. The scene is in the world frame: z up, the table top at
z = 0, the part lying at the plan's ``pose``. Matrices are 4 x 4, row-major, flattened (16 numbers).

The ghost (where the part sits in the hand after the lift, as the GDN predicts): a displacement is
the change of the part's geometric centre relative to the hand from reaching the grasp pose to the
end of the lift, in world-aligned axes, and dtheta its turn about the vertical (``asmgrasp.types``,
``asmgrasp.sim.trial``); the hand rises by the trial's lift height (``SimConfig.lift_height``)
without turning. So the centre goes from c0 to c0 + (dx, dy, dz) + (0, 0, lift) and the part turns
by dtheta about the vertical through it: ghost = T(c0 + d + lift) Rz(dtheta) T(-c0) x on-table pose.

Fingers are drawn closed on the part: each pad's inner face at the farthest point of the part's
footprint within the pads' sweep (the pad's width across the closing axis, pieces reaching into the
pad's height, within the stroke), where the symmetric fingers stop at the first contact; meeting
no part, the pads close at the grasp point.
"""

from __future__ import annotations

import base64
import math
import time
from typing import Any

import numpy as np

from asmgrasp.cell import Cell, Gripper, default_cell
from asmgrasp.parts.part import Part
from asmgrasp.types import Displacement, Grasp, Pose, turn_z, wrap_angle


def _b64(array: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def _matrix(rot: np.ndarray, pos: np.ndarray) -> list[float]:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, pos
    return [float(v) for v in m.ravel()]


def _turned(d: Displacement, angle: float) -> Displacement:
    """``d`` with its translation turned by ``angle`` about the vertical (the same displacement of a
    part lying turned by ``angle``)."""
    x, y, z = turn_z(angle) @ np.array([d.dx, d.dy, d.dz])
    return Displacement(float(x), float(y), float(z), d.dtheta)


class Footprints:
    """A part's pieces' polygons stacked (part frame, m), for :func:`closed_half_opening` to clip
    all pieces at once: every vertex, the next vertex of its polygon, its piece, and each piece's
    z range (m)."""

    def __init__(self, part: Part) -> None:
        polygons = [np.asarray(p.polygon, dtype=float) for p in part.pieces]
        counts = np.array([len(q) for q in polygons], dtype=np.intp)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
        self.a = np.concatenate(polygons) if polygons else np.zeros((0, 2))
        following = np.arange(len(self.a)) + 1
        following[starts + counts - 1] = starts  # each polygon closes on its first vertex
        self.b = self.a[following]
        self.piece = np.repeat(np.arange(len(polygons)), counts)
        self.z = np.array([(p.z0, p.z1) for p in part.pieces], dtype=float).reshape(-1, 2)


def closed_half_opening(
    part: Part, pose: Pose, where: np.ndarray, axis_yaw: float, gripper: Gripper, footprints: Footprints | None = None
) -> float:
    """Half the opening (m) at which the pads of a grasp at ``where`` (world grasp point) with its
    closing axis at ``axis_yaw`` first touch the part lying at ``pose``: the farthest point along
    the closing axis of the pieces' footprints clipped to the pads' sweep (a clipped convex
    polygon's vertices are its vertices inside the band and its edges' crossings of the band's
    sides), among the pieces reaching into the pads' height, within ``gripper``'s stroke; 0 when none.
    ``footprints``: the part's :class:`Footprints` (made here if not given), all pieces clipped at once."""
    fp = footprints or Footprints(part)
    rot = pose.rotation_matrix()[:2, :2]
    u_dir = np.array([math.cos(axis_yaw), math.sin(axis_yaw)])
    v_dir = np.array([-u_dir[1], u_dir[0]])
    half, lo_z, hi_z = gripper.pad_width / 2, where[2] - gripper.pad_height / 2, where[2] + gripper.pad_height / 2
    lifted = fp.z + pose.position[2]
    on = ((lifted[:, 1] > lo_z) & (lifted[:, 0] < hi_z))[fp.piece]  # pieces reaching into the pads' height
    shift = np.asarray(pose.position[:2]) - where[:2]
    a, b, piece = fp.a[on] @ rot.T + shift, fp.b[on] @ rot.T + shift, fp.piece[on]
    ua, va, ub, vb = a @ u_dir, a @ v_dir, b @ u_dir, b @ v_dir
    inside = np.abs(va) <= half
    us, ids = [ua[inside]], [piece[inside]]
    for line in (half, -half):
        cross = (va - line) * (vb - line) < 0
        us.append(ua[cross] + (line - va[cross]) / (vb[cross] - va[cross]) * (ub[cross] - ua[cross]))
        ids.append(piece[cross])
    u, which = np.concatenate(us), np.concatenate(ids)
    lo, hi = np.full(len(fp.z), np.inf), np.full(len(fp.z), -np.inf)
    np.minimum.at(lo, which, u)
    np.maximum.at(hi, which, u)
    lo, hi = np.maximum(lo, -gripper.stroke), np.minimum(hi, gripper.stroke)
    met = lo <= hi  # a piece with no point in the band: inf > -inf
    return float(np.maximum(np.abs(lo[met]), np.abs(hi[met])).max()) if met.any() else 0.0


def _grasp_marker(part: Part, pose: Pose, scored: Any, chosen: bool, gripper: Gripper, fp: Footprints) -> dict[str, Any]:
    """One grasp in the world: its grasp point (as the trial places it: the pads' centres at least
    the table clearance above the table), closing-axis yaw and the pads' half opening."""
    from asmgrasp.sim.config import SimConfig

    g = scored.grasp
    where = pose.apply(np.asarray(part.geometric_center) + np.array([g.gx, g.gy, g.gz]))
    where[2] = max(float(where[2]), gripper.pad_height / 2 + SimConfig().table_clearance)
    axis_yaw = wrap_angle(pose.yaw + g.gtheta)
    return {
        "position": where.tolist(),
        "yaw": axis_yaw,
        "half_opening": closed_half_opening(part, pose, where, axis_yaw, gripper, fp),
        "chosen": chosen,
        "q_g": scored.quality,
        "expected_success": scored.expected_success,
    }


def gripper_dimensions(gripper: Gripper) -> dict[str, Any]:
    """What the 3D view draws of a gripper (m; ``stroke`` bounds each finger's travel): the scene's
    ``gripper`` and ``GET /cells``' ``dimensions``, one dict so that the two agree."""
    g = gripper
    return {
        "name": g.name,
        "stroke": g.stroke,
        "finger_thickness": g.finger_thickness,
        "pad_width": g.pad_width,
        "pad_height": g.pad_height,
        "finger_length": g.finger_length,
        "finger_recess": g.finger_recess,
        "palm_half_size": list(g.palm_half_size),
        "frame": "hand: origin at the grasp point (between the pads' centres), the pads on the closing axis, z up",
    }


def scene(part: Part, pose: Pose, plan: Any, cell: Cell | None = None) -> dict[str, Any]:
    """The 3D view's scene of ``plan`` on ``part`` lying at ``pose`` with ``cell``'s gripper
    (default: the default cell's; see the module docstring)."""
    from asmgrasp.sim.config import SimConfig

    gripper = (cell or default_cell()).gripper
    lift = SimConfig().lift_height
    rot = pose.rotation_matrix()
    centre = pose.apply(np.asarray(part.geometric_center))
    d = plan.estimate
    turn = turn_z(d.dtheta)
    ghost_rot = turn @ rot
    ghost_centre = centre + np.array([d.dx, d.dy, d.dz + lift])
    ghost_pos = ghost_centre + turn @ (np.asarray(pose.position) - centre)
    frame = part.insertion_frame
    mesh = part.mesh
    fp = Footprints(part)
    return {
        "mesh": {
            "vertices": _b64(mesh.vertices, "<f4"),
            "faces": _b64(mesh.faces, "<u4"),
            "counts": [len(mesh.vertices), len(mesh.faces)],
            "encoding": "base64 little-endian: vertices float32 x, y, z (part frame, m); faces uint32 triples",
        },
        "part": _matrix(rot, np.asarray(pose.position)),
        "ghost": _matrix(ghost_rot, ghost_pos),
        "lift": lift,
        "centre": centre.tolist(),
        "grasps": [_grasp_marker(part, pose, s, k == 0, gripper, fp) for k, s in enumerate((plan.best, *plan.runners_up))],
        "gripper": gripper_dimensions(gripper),
        "insertion_frame": {"position": pose.apply(np.asarray(frame.position)).tolist(), "yaw": pose.yaw + frame.yaw},
        "ghost_insertion_frame": {
            "position": (ghost_rot @ np.asarray(frame.position) + ghost_pos).tolist(),
            "yaw": pose.yaw + frame.yaw + d.dtheta,
        },
        "frame": "world (m, rad): z up, the table top at z = 0; matrices 4 x 4 row-major, part frame to world",
    }


def picture(part: Part, depth: np.ndarray, pose: Pose, plan: Any, cell: Cell | None = None) -> tuple[str, dict[str, Any]]:
    """What ``asmgrasp plan --out`` draws (the depth image with the plan and the runners-up, beside
    the contact and no-go masks) as a PNG ``data:`` URL, drawn in pixels (:mod:`asmgrasp.service.picture`:
    milliseconds, where the figure took most of a second), and its legend."""
    from asmgrasp.service.picture import picture as drawn
    from asmgrasp.sim.depth import DepthConfig

    return drawn(part, depth, pose, plan, (cell or default_cell()).gripper.stroke, DepthConfig().pixel_size)


def searched(task: Any, part: Part, search: str | None) -> Any:
    """``task`` (None: the part's family's) with a request's ``search`` (a copy that makes it), or as it is."""
    if search is None:
        return task
    from asmgrasp.tasks import task_of, with_search

    return with_search(task if task is not None else task_of(part), search)


def simulate(
    part: Part,
    grasp: Grasp,
    estimate: Displacement,
    planned: tuple[float, float, float],
    seed: int,
    cell: Cell | None = None,
    task: Any = None,
    sims: tuple[Any, Any] | None = None,
    observe: bool = False,
) -> dict[str, Any]:
    """The insertion trial ``seed`` of ``grasp`` (``asmgrasp sim insert``'s), corrected by ``estimate``
    (with ``observe``, by the in-hand view: :func:`_observed`).

    The part is dropped where the plan has it (``planned``: x, y, yaw) and settles; the seed draws
    the rest (its density and friction, the execution and placement errors). The grasp is in the
    part's frame, and the estimate (world-aligned for the part at the planned yaw) is turned with
    the part by the little it turned while settling. The answer: the trial's JSON (``sim insert
    --json``), its outcome in words, and the measured displacement turned back to the plan's axes,
    beside the estimate, so that the two compare; and the cell (``cell``, default the default cell) it ran in.
    ``task``: a user's assembly to insert into (default: the family's fixture). ``sims``: the
    service's kept simulators (:class:`asmgrasp.service.sims.Simulators`) and this part's key."""
    from contextlib import nullcontext

    from asmgrasp.sim.insert import InsertionSimulator

    planned_yaw = planned[2]
    t0 = time.perf_counter()
    cell = cell or default_cell()

    def build() -> Any:
        return InsertionSimulator(part, cell=cell, task=task)

    observer: list[Any] = []

    def corrected(g: Any) -> Displacement:  # the estimate for the part as the trial placed it
        turned = _turned(estimate, g.part_pose.yaw - planned_yaw)
        if not observe:
            return turned
        from asmgrasp.planner.observe import Observer

        observer.append(Observer(sim, part, turned, seed))
        return observer[0](g)

    with sims[0].borrow(sims[1], build) if sims is not None else nullcontext(build()) as sim:
        built = time.perf_counter()
        result = sim.insert(grasp, corrected, seed, at=Pose.planar(*planned))
    done = time.perf_counter()
    turn = result.grasp.part_pose.yaw - planned_yaw
    seen = _observed(observer[0], result, turn) if observer else {}
    return {
        **result.to_json(),
        **seen,
        "outcome": result.outcome,
        "measured_displacement": _turned(result.displacement, -turn).as_array().tolist(),
        "estimate_in_plan_axes": estimate.as_array().tolist(),
        "trial_part_yaw": result.grasp.part_pose.yaw,
        "cell": cell.summary(),
        "timings_ms": {"build": (built - t0) * 1e3, "trial": (done - built) * 1e3, "total": (done - t0) * 1e3},
    }


def _observed(observer: Any, result: Any, turn: float) -> dict[str, Any]:
    """What the in-hand view gave a simulated insertion: the check's verdict (``view``: ``ok`` or why
    it was refused; ``trusted``), the displacement the insertion corrected by (in the plan's axes,
    beside ``estimate_in_plan_axes``: the view's where trusted, the prediction kept where refused)
    and the view's depth image as a PNG with its legend (the plan picture's colours, near to far;
    nothing seen in its background). A grasp that did not lift gets no view (``not lifted``)."""
    from asmgrasp.planner.observe import estimate_json
    from asmgrasp.service.picture import depth_pixels, png

    said = estimate_json(observer.last)
    answer: dict[str, Any] = {
        "observed": {
            **{k: said[k] for k in ("view", "trusted", "inliers", "rms_mm")},
            "displacement_in_plan_axes": _turned(result.estimate, -turn).as_array().tolist(),
            "view_ms": observer.seconds * 1e3,
        }
    }
    if observer.view is not None:
        depth = np.asarray(observer.view.depth, dtype=float)
        rgb = depth_pixels(depth)
        answer["observed"]["picture"] = "data:image/png;base64," + base64.b64encode(png(rgb)).decode("ascii")
        seen_depth = depth[np.isfinite(depth)]
        camera = observer.in_use
        answer["observed"]["picture_legend"] = {
            "colour": "depth along each ray, viridis from the nearest (dark) to the farthest (yellow); white: nothing seen",
            "near_mm": float(seen_depth.min()) * 1e3 if seen_depth.size else None,
            "far_mm": float(seen_depth.max()) * 1e3 if seen_depth.size else None,
            "pixels": camera.pixels,
            "fov_deg": camera.fov_deg,
            "distance_mm": camera.distance * 1e3,  # the camera looks up at the grasp point from here ...
            "tilt_deg": camera.tilt_deg,  # ... leaning this far from the vertical
            "fingers_masked": True,
        }
    return answer


def generated_mesh(family: str, index: int, seed: int) -> tuple[bytes, str, list[float]]:
    """Generated part ``index`` of ``family`` under ``seed`` as an STL upload (metres): its bytes,
    its name and its insertion frame (x, y, z, yaw: what ``auto`` finds on its mesh)."""
    from asmgrasp.parts import generate_part, get_family
    from asmgrasp.parts.part import stl_bytes

    part = generate_part(get_family(family), seed, index)
    frame = part.insertion_frame
    return stl_bytes(part.mesh, part.name), part.name, [*frame.position, frame.yaw]
