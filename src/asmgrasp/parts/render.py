"""Pictures of parts and fixtures for a person to look at (matplotlib, no display needed)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a screen
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from asmgrasp.io import save_figure
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.fixtures import Fixture
from asmgrasp.parts.part import Part
from asmgrasp.types import Pose

_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
_COLORS = {"bracket": (0.55, 0.65, 0.85), "gear": (0.85, 0.7, 0.45), "shape": (0.6, 0.8, 0.6), "fixture": (0.6, 0.6, 0.6)}


def draw_mesh(ax: Axes3D, mesh: TriMesh, color: tuple[float, float, float]) -> None:
    tris = mesh.vertices[mesh.faces] * 1e3  # mm
    shade = 0.45 + 0.55 * np.clip(mesh.face_normals() @ _LIGHT, 0.0, 1.0)
    colors = np.clip(np.outer(shade, color), 0.0, 1.0)
    ax.add_collection3d(Poly3DCollection(tris, facecolors=colors, edgecolors=(0, 0, 0, 0.15), linewidths=0.2))


def _draw_frame(ax: Axes3D, pose: Pose, length: float) -> None:
    origin = np.asarray(pose.position) * 1e3
    rot = pose.rotation_matrix()
    for axis, color in zip(range(3), ("red", "green", "blue"), strict=True):
        tip = origin + rot[:, axis] * length * 1e3
        ax.plot(*zip(origin, tip, strict=True), color=color, linewidth=2.0, zorder=10)
    ax.scatter(*origin, color="black", s=12, zorder=11)


def _frame_axes(ax: Axes3D, lo: np.ndarray, hi: np.ndarray, elev: float, azim: float) -> None:
    """True-scale axes around the box [lo, hi] (m), drawn in mm."""
    pad = 0.04 * float((hi - lo).max())
    lo_mm, hi_mm = (lo - pad) * 1e3, (hi + pad) * 1e3
    ax.set_xlim(lo_mm[0], hi_mm[0])
    ax.set_ylim(lo_mm[1], hi_mm[1])
    ax.set_zlim(lo_mm[2], hi_mm[2])
    ax.set_box_aspect(tuple(hi_mm - lo_mm))
    ax.set_proj_type("ortho")
    ax.view_init(elev=elev, azim=azim)
    ax.tick_params(labelsize=5, pad=0)


def _draw_top(ax: Axes, mesh: TriMesh, frames: Sequence[Pose], axis_len: float) -> None:
    """Top view as a height map: upward faces coloured by height, frames as x (red) / y (green)."""
    from matplotlib.collections import PolyCollection

    up = mesh.face_normals()[:, 2] > 0.5
    tris = mesh.vertices[mesh.faces[up]] * 1e3
    heights = tris[:, :, 2].mean(axis=1)
    order = np.argsort(heights)
    coll = PolyCollection(list(tris[order, :, :2]), array=heights[order], cmap="viridis", edgecolors="face", linewidths=0.3)
    ax.add_collection(coll)
    ax.figure.colorbar(coll, ax=ax, shrink=0.7, pad=0.02).ax.tick_params(labelsize=5)
    for pose in frames:
        origin = np.asarray(pose.position[:2]) * 1e3
        rot = pose.rotation_matrix()
        for axis, color in ((0, "red"), (1, "green")):
            tip = origin + rot[:2, axis] * axis_len * 1e3
            ax.annotate(
                "",
                xy=(float(tip[0]), float(tip[1])),
                xytext=(float(origin[0]), float(origin[1])),
                arrowprops={"arrowstyle": "->", "color": color, "lw": 1.5},
            )
        ax.plot(*origin, "o", color="black", markersize=3)
    tips = [np.asarray(p.position[:2]) * 1e3 + p.rotation_matrix()[:2, a] * axis_len * 1e3 for p in frames for a in (0, 1)]
    pts = np.concatenate([mesh.vertices[:, :2] * 1e3, np.reshape(tips, (-1, 2))])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=5)


def _caption(part: Part) -> str:
    size = part.size * 1e3
    p = part.params
    if part.family == "bracket":
        extra = f"{p['style']}, {'convex' if p['convex'] else 'concave'}, {len(p['plate'])} v, {len(p['walls'])} walls"
    elif part.family == "gear":
        extra = f"{len(p['layers'])} layers, " + "/".join(str(layer["vertices"]) for layer in p["layers"]) + " v"
    else:
        extra = f"{len(p['cuboids'])} cuboids"
    return f"{part.name}: {extra}\n{size[0]:.0f}x{size[1]:.0f}x{size[2]:.0f} mm, {len(part.pieces)} pieces"


def contact_sheet(parts: Sequence[Part], out: Path, columns: int = 4) -> Path:
    """A grid with a top and an oblique view of each part; the insertion frame drawn as axes
    (x red, y green, z blue)."""
    rows = max(1, math.ceil(len(parts) / columns))
    fig = plt.figure(figsize=(columns * 4.6, rows * 2.4), dpi=110)
    for k, part in enumerate(parts):
        lo, hi = part.bbox
        color = _COLORS.get(part.family, _COLORS["fixture"])
        axis_len = 0.4 * float(max(part.size[:2].min(), 0.02))
        top = fig.add_subplot(rows, columns * 2, 2 * k + 1)
        _draw_top(top, part.mesh, [part.insertion_frame], axis_len)
        top.set_title(_caption(part), fontsize=6, loc="left")
        ax = fig.add_subplot(rows, columns * 2, 2 * k + 2, projection="3d")
        draw_mesh(ax, part.mesh, color)
        _draw_frame(ax, part.insertion_frame, axis_len)
        _frame_axes(ax, lo, hi, 28.0, -55.0)
    fig.suptitle("asmgrasp parts (mm; insertion frame: x red, y green, z blue)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out)


def fixtures_sheet(fixtures: Sequence[Fixture], out: Path) -> Path:
    """An oblique and a top view of each fixture with its target frames."""
    fig = plt.figure(figsize=(11.0, 3.6 * len(fixtures)), dpi=110)
    for k, fx in enumerate(fixtures):
        lo, hi = fx.mesh.vertices.min(axis=0), fx.mesh.vertices.max(axis=0)
        top = fig.add_subplot(len(fixtures), 2, 2 * k + 1)
        _draw_top(top, fx.mesh, [t.pose for t in fx.targets], 0.02)
        for t in fx.targets:
            label = t.name + (f" ({t.info['diameter'] * 1e3:g} mm)" if "diameter" in t.info else "")
            label += f" ({t.info['clearance'] * 1e3:g} mm)" if "clearance" in t.info else ""
            top.text(t.pose.position[0] * 1e3, t.pose.position[1] * 1e3 - 8, label, fontsize=5, ha="center", va="top")
        top.set_title(f"{fx.name} (top, height in mm)", fontsize=7, loc="left")
        ax = fig.add_subplot(len(fixtures), 2, 2 * k + 2, projection="3d")
        draw_mesh(ax, fx.mesh, _COLORS["fixture"])
        for target in fx.targets:
            _draw_frame(ax, target.pose, 0.02)
        _frame_axes(ax, lo, hi, 35.0, -60.0)
    fig.suptitle("asmgrasp fixtures (mm; target frames: x red, y green, z blue)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out)
