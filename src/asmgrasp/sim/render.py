"""Pictures of a grasp trial: the depth image with the grasp drawn on it, and the part and gripper
when the hand reached the grasp pose, when the fingers closed, and at the end of the hold."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Polygon as PolygonPatch
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from asmgrasp.cell import Gripper, default_cell
from asmgrasp.io import save_figure
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.part import Part
from asmgrasp.parts.render import draw_mesh
from asmgrasp.sim.results import GraspResult
from asmgrasp.types import PIXEL_SIZE


def _box_faces(centre: np.ndarray, half: np.ndarray, rot: np.ndarray) -> list[np.ndarray]:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    corners = centre + (signs * half) @ rot.T
    idx = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    return [corners[i] for i in idx]


def _gripper_boxes(hand: np.ndarray, fingers: tuple[float, float], gripper: Gripper) -> list[np.ndarray]:
    """The faces of the gripper's boxes (pads, fingers, palm; m, world) with the hand at ``hand``
    and the finger joints at ``fingers`` (as the simulator builds them: :mod:`asmgrasp.sim.scene`)."""
    x, y, z, yaw = hand
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    origin = np.array([x, y, z])
    faces = []
    g = gripper
    upper = g.finger_length - g.pad_height
    for sign, q in ((1.0, fingers[0]), (-1.0, fingers[1])):
        y = sign * (g.stroke - q + g.finger_thickness / 2)
        faces += _box_faces(
            origin + rot @ np.array([0, y, 0]), np.array([g.pad_width / 2, g.finger_thickness / 2, g.pad_height / 2]), rot
        )
        up = np.array([0, y + sign * g.finger_recess, g.pad_height / 2 + upper / 2])
        faces += _box_faces(origin + rot @ up, np.array([g.pad_width / 2, g.finger_thickness / 2, upper / 2]), rot)
    palm_z = g.palm_bottom + g.palm_half_size[2]
    faces += _box_faces(origin + rot @ np.array([0, 0, palm_z]), np.array(g.palm_half_size), rot)
    return faces


def _draw_state(ax: Any, part: Part, snap: dict[str, Any], gripper: Gripper, title: str) -> None:
    draw_mesh(ax, TriMesh(snap["part"].apply(part.mesh.vertices), part.mesh.faces), (0.55, 0.65, 0.85))
    boxes = [f * 1e3 for f in _gripper_boxes(snap["hand"], snap["fingers"], gripper)]
    ax.add_collection3d(Poly3DCollection(boxes, facecolors=(0.3, 0.3, 0.3, 0.35), edgecolors=(0, 0, 0, 0.6), linewidths=0.4))
    centre = np.array([snap["hand"][0], snap["hand"][1], 0.06]) * 1e3
    half = 90.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(0, 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_proj_type("ortho")
    ax.view_init(elev=22, azim=-60)
    ax.tick_params(labelsize=5, pad=0)
    ax.set_title(title, fontsize=8)


def trial_picture(
    part: Part, result: GraspResult, out: Path, gripper: Gripper | None = None, pixel_size: float = PIXEL_SIZE
) -> Path:
    """A grasp trial: the depth image with the open fingers' footprints, then the part and
    ``gripper`` (the trial's cell's; default: the default cell's) at the grasp pose, closed and held."""
    g = gripper or default_cell().gripper
    fig = plt.figure(figsize=(14, 3.8), dpi=110)
    ax = fig.add_subplot(1, 4, 1)
    n = result.depth.shape[0]
    half = n * pixel_size / 2 * 1e3
    centre = result.part_pose.apply(np.asarray(part.geometric_center))[:2]
    im = ax.imshow(result.depth * 1e3, cmap="viridis", extent=(-half, half, -half, half), origin="upper")
    fig.colorbar(im, ax=ax, shrink=0.8, label="height (mm)")
    gx, gy, _, yaw = result.grasp_world
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    across = np.array([-axis[1], axis[0]])
    mid = (np.array([gx, gy]) - centre) * 1e3
    for sign in (1.0, -1.0):  # the open fingers' footprints
        c = mid + sign * axis * (g.stroke + g.finger_thickness / 2) * 1e3
        pts = [
            c + da * axis * g.finger_thickness / 2 * 1e3 + db * across * g.pad_width / 2 * 1e3
            for da, db in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        ax.add_patch(PolygonPatch(np.array(pts), closed=True, fill=False, edgecolor="red", linewidth=1.5))
    reach = g.stroke * 1e3
    ax.plot(*zip(mid - axis * reach, mid + axis * reach, strict=True), color="red", linewidth=0.8, linestyle="--")
    ax.set_title(f"depth image (part-centric) and grasp ({g.name})", fontsize=8)
    ax.set_xlabel("x (mm)", fontsize=7)
    ax.tick_params(labelsize=6)
    snaps = result.snapshots
    verdict = f"lifted={result.lifted}, valid={result.valid} ({result.reason})"
    for k, (key, title) in enumerate((("reached", "reached grasp pose"), ("closed", "fingers closed"), ("held", "end of hold"))):
        a3 = fig.add_subplot(1, 4, k + 2, projection="3d")
        if key in snaps:
            _draw_state(a3, part, snaps[key], g, title)
        else:
            a3.set_title(f"{title}: not reached", fontsize=8)
    fig.suptitle(
        f"{part.name}, seed {result.seed}, noise '{result.noise_model}': {verdict}; displacement "
        f"{result.displacement.text()}; "
        f"tilt {math.degrees(result.tilt):.1f} deg",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, Path(out))


def _mask_panel(ax: Any, mask: np.ndarray, half: float, title: str, colour: str) -> None:
    ax.imshow(mask, cmap=matplotlib.colors.ListedColormap(["#f4f4f4", colour]), extent=(-half, half, -half, half), vmin=0, vmax=1)
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=6)


def insertion_picture(
    part: Part,
    result: Any,
    fixture: Any,
    out: Path,
    origin: Any,
    gripper: Gripper | None = None,
    pixel_size: float = PIXEL_SIZE,
) -> Path:
    """An insertion trial: the depth image with its contact and no-go masks, then the part and
    ``gripper`` (default: the default cell's) over the fixture (its frame at ``origin``, world: the
    simulator's ``scene.fixture_origin``) when placed, at the end of the insertion, and after release."""
    from asmgrasp.sim.insert import insertion_masks

    g = gripper or default_cell().gripper
    grasp: GraspResult = result.grasp
    fig = plt.figure(figsize=(12, 7.6), dpi=110)
    n = grasp.depth.shape[0]
    half = n * pixel_size / 2 * 1e3
    ax = fig.add_subplot(2, 3, 1)
    im = ax.imshow(grasp.depth * 1e3, cmap="viridis", extent=(-half, half, -half, half))
    fig.colorbar(im, ax=ax, shrink=0.8, label="height (mm)")
    centre = grasp.part_pose.apply(np.asarray(part.geometric_center))[:2]
    gx, gy, _, yaw = grasp.grasp_world
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    mid = (np.array([gx, gy]) - centre) * 1e3
    reach = g.stroke * 1e3
    ax.plot(*zip(mid - axis * reach, mid + axis * reach, strict=True), color="red", linewidth=1.2)
    frame = (grasp.part_pose.apply(np.asarray(part.insertion_frame.position))[:2] - centre) * 1e3
    ax.plot(frame[0], frame[1], marker="x", color="white", markersize=8)
    ax.set_title("depth image, grasp (red), insertion frame (x)", fontsize=8)
    ax.tick_params(labelsize=6)
    contact, nogo = insertion_masks(part, grasp, pixel_size)
    _mask_panel(fig.add_subplot(2, 3, 2), contact, half, "contact mask (>= 2 cm from the insertion frame)", "#2c7fb8")
    _mask_panel(fig.add_subplot(2, 3, 3), nogo, half, "no-go mask (< 2 cm)", "#d7301f")
    fixture_mesh = TriMesh(fixture.mesh.vertices + np.asarray(origin), fixture.mesh.faces)
    snaps = result.snapshots
    for k, (key, title) in enumerate(
        (("placed", "placed over the fixture"), ("inserted", "end of the insertion"), ("released", "after release"))
    ):
        a3 = fig.add_subplot(2, 3, 4 + k, projection="3d")
        snap = snaps.get(key) or (snaps.get("inserted") if key == "released" else None)
        if snap is None:
            a3.set_title(f"{title}: not reached", fontsize=8)
            continue
        draw_mesh(a3, fixture_mesh, (0.45, 0.6, 0.45))
        _draw_state(a3, part, snap, g, title if key in snaps else f"{title} (held: no release)")
        c = np.array([snap["hand"][0], snap["hand"][1]]) * 1e3
        a3.set_xlim(c[0] - 70, c[0] + 70)
        a3.set_ylim(c[1] - 70, c[1] + 70)
        a3.set_zlim(0, 140)
    outcome = result.outcome
    fig.suptitle(
        f"{part.name}, seed {grasp.seed}: lifted={result.lifted}; displacement {result.displacement.text()}; "
        f"estimate {result.estimate_source}; {outcome} ({result.reason})",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, Path(out))


def plan_picture(
    part: Part, depth: np.ndarray, pose: Any, plan: Any, out: Path, gripper: Gripper | None = None, pixel_size: float = PIXEL_SIZE
) -> Path:
    """The chosen grasp (red) and the runners-up (orange) on the depth image, beside the masks;
    each line spans ``gripper``'s opening (default: the default cell's)."""
    from asmgrasp.tasks import masks

    reach = (gripper or default_cell().gripper).stroke * 1e3

    n = depth.shape[0]
    half = n * pixel_size / 2 * 1e3
    centre = pose.apply(np.asarray(part.geometric_center))
    frame = pose.apply(np.asarray(part.insertion_frame.position))[:2] - centre[:2]
    contact, nogo = masks(depth, frame, pixel_size)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), dpi=110)
    im = axes[0].imshow(depth * 1e3, cmap="viridis", extent=(-half, half, -half, half))
    fig.colorbar(im, ax=axes[0], shrink=0.8, label="height (mm)")
    overlay = np.zeros((*depth.shape, 4))
    overlay[contact] = (0.17, 0.5, 0.72, 0.8)
    overlay[nogo] = (0.84, 0.19, 0.12, 0.8)
    axes[1].imshow(overlay, extent=(-half, half, -half, half))
    rot = pose.rotation_matrix()
    yaw0 = math.atan2(rot[1, 0], rot[0, 0])
    for ax in axes:
        for k, s in enumerate((plan.best, *plan.runners_up)):
            g = s.grasp
            offset = rot @ np.array([g.gx, g.gy, g.gz])
            mid = offset[:2] * 1e3
            yaw = yaw0 + g.gtheta
            axis = np.array([math.cos(yaw), math.sin(yaw)])
            colour, width = ("red", 2.0) if k == 0 else ("orange", 1.0)
            ax.plot(*zip(mid - axis * reach, mid + axis * reach, strict=True), color=colour, linewidth=width)
        mark = "white" if ax is axes[0] else "black"
        ax.plot(frame[0] * 1e3, frame[1] * 1e3, marker="x", color=mark, markersize=8)
        heading = yaw0 + part.insertion_frame.yaw  # the frame's x axis, 10 mm long
        ax.annotate(
            "",
            xy=(frame[0] * 1e3 + 10 * math.cos(heading), frame[1] * 1e3 + 10 * math.sin(heading)),
            xytext=(frame[0] * 1e3, frame[1] * 1e3),
            arrowprops={"arrowstyle": "->", "color": mark, "linewidth": 1.2},
        )
        ax.set_xlabel("x (mm)", fontsize=7)
        ax.tick_params(labelsize=6)
    axes[0].set_title("depth image: the plan (red) and the runners-up (orange)", fontsize=8)
    axes[1].set_title("contact (blue) and no-go (red) masks; insertion frame (x, its x axis)", fontsize=8)
    q_i = "-" if plan.best.insertion is None else f"{plan.best.insertion:.2f}"
    fig.suptitle(
        f"{part.name}: {plan.variant}; Q_G {plan.best.quality:.2f}, Q_I {q_i}; predicted displacement {plan.estimate.text()}",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, Path(out))
