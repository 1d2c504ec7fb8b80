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

from asmgrasp.parts.part import Part
from asmgrasp.parts.render import draw_mesh, save_figure
from asmgrasp.parts.solid import TriMesh
from asmgrasp.sim import scene as sc
from asmgrasp.sim.trial import GraspResult


def _box_faces(centre: np.ndarray, half: np.ndarray, rot: np.ndarray) -> list[np.ndarray]:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    corners = centre + (signs * half) @ rot.T
    idx = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    return [corners[i] for i in idx]


def _gripper_boxes(hand: np.ndarray, fingers: tuple[float, float], pad_width: float) -> list[np.ndarray]:
    x, y, z, yaw = hand
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    origin = np.array([x, y, z])
    faces = []
    upper = sc.FINGER_LENGTH - sc.PAD_HEIGHT
    for sign, q in ((1.0, fingers[0]), (-1.0, fingers[1])):
        y = sign * (sc.FINGER_STROKE - q + sc.FINGER_THICKNESS / 2)
        faces += _box_faces(
            origin + rot @ np.array([0, y, 0]), np.array([pad_width / 2, sc.FINGER_THICKNESS / 2, sc.PAD_HEIGHT / 2]), rot
        )
        up = np.array([0, y + sign * sc.FINGER_RECESS, sc.PAD_HEIGHT / 2 + upper / 2])
        faces += _box_faces(origin + rot @ up, np.array([pad_width / 2, sc.FINGER_THICKNESS / 2, upper / 2]), rot)
    palm_z = sc.FINGER_LENGTH - sc.PAD_HEIGHT / 2 + sc.PALM_SIZE[2]
    faces += _box_faces(origin + rot @ np.array([0, 0, palm_z]), np.array(sc.PALM_SIZE), rot)
    return faces


def _draw_state(ax: Any, part: Part, snap: dict[str, Any], pad_width: float, title: str) -> None:
    draw_mesh(ax, TriMesh(snap["part"].apply(part.mesh.vertices), part.mesh.faces), (0.55, 0.65, 0.85))
    boxes = [f * 1e3 for f in _gripper_boxes(snap["hand"], snap["fingers"], pad_width)]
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
    part: Part, result: GraspResult, out: Path, pad_width: float = sc.PAD_WIDTH, pixel_size: float = 0.0025
) -> Path:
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
        c = mid + sign * axis * (sc.FINGER_STROKE + sc.FINGER_THICKNESS / 2) * 1e3
        pts = [
            c + da * axis * sc.FINGER_THICKNESS / 2 * 1e3 + db * across * pad_width / 2 * 1e3
            for da, db in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        ax.add_patch(PolygonPatch(np.array(pts), closed=True, fill=False, edgecolor="red", linewidth=1.5))
    ax.plot(*zip(mid - axis * 40, mid + axis * 40, strict=True), color="red", linewidth=0.8, linestyle="--")
    ax.set_title("depth image (part-centric) and grasp", fontsize=8)
    ax.set_xlabel("x (mm)", fontsize=7)
    ax.tick_params(labelsize=6)
    snaps = result.snapshots
    d = result.displacement.as_array()
    verdict = f"lifted={result.lifted}, valid={result.valid} ({result.reason})"
    for k, (key, title) in enumerate((("reached", "reached grasp pose"), ("closed", "fingers closed"), ("held", "end of hold"))):
        a3 = fig.add_subplot(1, 4, k + 2, projection="3d")
        if key in snaps:
            _draw_state(a3, part, snaps[key], pad_width, title)
        else:
            a3.set_title(f"{title}: not reached", fontsize=8)
    fig.suptitle(
        f"{part.name}, seed {result.seed}, noise '{result.noise_model}': {verdict}; displacement "
        f"{d[0] * 1e3:.1f}, {d[1] * 1e3:.1f}, {d[2] * 1e3:.1f} mm, {math.degrees(d[3]):.1f} deg; "
        f"tilt {math.degrees(result.tilt):.1f} deg",
        fontsize=9,
    )
    fig.tight_layout()
    return save_figure(fig, Path(out))
