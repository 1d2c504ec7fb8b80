"""Network inputs and targets from stored (or planned) trials: one implementation for training and
planning. Grasps are given as in the datasets: the part's pose, the grasp in the part frame
relative to its geometric centre, and the geometric centre in the world (the image centre)."""

from __future__ import annotations

import math
from typing import Any

import torch

from asmgrasp.models import patches
from asmgrasp.parts.registry import FAMILIES, context_families, context_slot
from asmgrasp.registry import LiveNames
from asmgrasp.tasks import NO_GO_RADIUS


class ContextOrder(LiveNames):
    """The families with a slot of their own in the networks' one-hot context, in slot order (a
    format of the trained weights: the shipped networks' bracket, gear, shape), from the family
    records at each use. ``index(family)`` is the slot a family's parts take: its own, or for a
    family that reads another's networks that family's (:func:`asmgrasp.parts.registry.context_slot`)."""

    def __init__(self) -> None:
        super().__init__(context_families)

    def index(self, value: Any, start: int = 0, stop: int | None = None) -> int:
        return context_slot(value)


#: The networks' one-hot context order (:class:`ContextOrder`).
CONTEXT_FAMILIES = ContextOrder()


def context_of_codes(codes: torch.Tensor) -> torch.Tensor:
    """(N,) datasets' family codes -> their families' context slots (the same numbers for the
    shipped families; a family that reads another's networks takes that family's slot)."""
    table = {f.code: context_slot(f.name) for f in FAMILIES.values()}
    lookup = torch.tensor([table.get(c, c) for c in range(max(table) + 1)], dtype=torch.long)
    return lookup[codes.long()]


def rotations(quaternions: torch.Tensor) -> torch.Tensor:
    """(N, 4) unit quaternions (w, x, y, z) -> (N, 3, 3) rotation matrices."""
    w, x, y, z = quaternions.unbind(-1)
    return torch.stack(
        [
            torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def geometry(part_pose: torch.Tensor, grasp: torch.Tensor, centre: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per grasp: ``xy`` its centre relative to the image centre (m), ``z`` its height (world, m),
    ``yaw`` the closing axis' yaw (world, rad), ``to_centre`` the vector from the grasp to the part's
    geometric centre in the grasp frame (m)."""
    rot = rotations(part_pose[:, 3:7])
    offset = torch.einsum("nij,nj->ni", rot, grasp[:, :3])
    part_yaw = torch.atan2(rot[:, 1, 0], rot[:, 0, 0])
    yaw = patches.wrap(part_yaw + grasp[:, 3])
    return {
        "xy": offset[:, :2],
        "z": centre[:, 2] + offset[:, 2],
        "yaw": yaw,
        "to_centre": patches.to_grasp_frame(-offset, yaw),
    }


def mask_images(depth: torch.Tensor, frame_xy: torch.Tensor, pixel_size: float, radius: float = NO_GO_RADIUS) -> torch.Tensor:
    """(N, 2, H, W) float contact and no-go masks (``asmgrasp.tasks.masks``, batched)."""
    n = depth.shape[-1]
    coords = (torch.arange(n, dtype=depth.dtype, device=depth.device) - (n - 1) / 2) * pixel_size
    xs = coords.view(1, 1, n)
    ys = -coords.view(1, n, 1)
    seen = depth > 1e-4
    near = torch.hypot(xs - frame_xy[:, 0].view(-1, 1, 1), ys - frame_xy[:, 1].view(-1, 1, 1)) < radius
    return torch.stack([seen & ~near, seen & near], dim=1).to(depth.dtype)


def part_context(depth: torch.Tensor, geo: dict[str, torch.Tensor], pixel_size: float, family: torch.Tensor) -> torch.Tensor:
    """(N, 7) what the 100 mm patch does not show: where the whole part's mass is (the
    height-weighted centroid of the top-down image, the centre of volume of a part without
    overhangs) seen from each grasp in the grasp frame (m), the part's size (the cube root of its
    volume, m), and the family one-hot (scaled so that it weighs like 5 cm). ``depth``: (1 or N, H, W)
    height images (m), the image centre at the part's geometric centre; ``geo``: :func:`geometry`'s
    answer; ``family``: (N,) codes in :data:`CONTEXT_FAMILIES` order."""
    h = depth.double().clamp(min=0.0)
    n = h.shape[-1]
    coords = (torch.arange(n, dtype=h.dtype, device=h.device) - (n - 1) / 2) * pixel_size
    xs, ys = coords.view(1, 1, n), -coords.view(1, n, 1)  # row 0 at +y, as the image
    mass = h.sum((1, 2)).clamp(min=1e-12)
    centroid = torch.stack([(h * xs).sum((1, 2)) / mass, (h * ys).sum((1, 2)) / mass, (h * h / 2).sum((1, 2)) / mass], 1)
    size = (mass * pixel_size**2).pow(1.0 / 3.0)[:, None]
    count = len(geo["yaw"])
    centroid, size = centroid.expand(count, 3), size.expand(count, 1)
    rel = centroid - torch.cat([geo["xy"].double(), geo["z"].double()[:, None]], 1)
    onehot = torch.nn.functional.one_hot(family.long(), len(CONTEXT_FAMILIES)).double() * 0.05
    return torch.cat([patches.to_grasp_frame(rel, geo["yaw"].double()), size, onehot], 1)


def net_vector(
    config: Any,
    to_centre: torch.Tensor,
    context: torch.Tensor | None = None,
    estimate_grasp_frame: torch.Tensor | None = None,
    logvar: torch.Tensor | None = None,
) -> torch.Tensor:
    """The vector input of a network with ``config`` (a :class:`~asmgrasp.models.nets.NetConfig`):
    the one place that decides what a network reads. GQN, GDN: ``to_centre`` (3), then the part's
    context when the network reads it; IQN: :func:`iqn_vector` (7, or 11 with GDN's spread), then the
    context. Raises ValueError for an input the network needs and was not given."""
    if config.kind == "iqn":
        if estimate_grasp_frame is None:
            raise ValueError("an IQN needs GDN's displacement estimate")
        if config.spread and logvar is None:
            raise ValueError("this IQN reads GDN's predicted spread, and the GDN predicts none")
        parts = [iqn_vector(to_centre, estimate_grasp_frame, logvar if config.spread else None)]
    else:
        parts = [to_centre]
    if config.context:
        if context is None:
            raise ValueError(f"this {config.kind.upper()} reads the part's context")
        parts.append(context)
    out = torch.cat([p.double() for p in parts], 1)
    if out.shape[1] != config.vector:
        raise ValueError(f"{config.kind.upper()} expects a vector of {config.vector}, built {out.shape[1]}")
    return out.float()


def symmetry_indices(config: Any) -> tuple[list[int], list[int], list[int]]:
    """Where a network's vector holds grasp-frame x components, y components and angles (for
    :func:`mirror`)."""
    xs, ys, angles = [0], [1], []
    at = 3
    if config.kind == "iqn":
        xs, ys, angles = [0, 3], [1, 4], [6]
        at = 11 if config.spread else 7
    if config.context:
        xs, ys = [*xs, at], [*ys, at + 1]
    return xs, ys, angles


def mirror(
    config: Any, patch: torch.Tensor, vector: torch.Tensor, target: torch.Tensor, sx: torch.Tensor, sy: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The exact symmetries of a parallel-jaw grasp as free examples: per example, ``sx``, ``sy``
    (B,) in {1, -1} reflect the grasp frame's x (along the closing axis) and y. Both: the grasp at
    theta + pi, the same grasp; one: the mirrored part under the mirrored grasp, whose outcome is
    the mirror image. Patch columns run along x and rows along y (:func:`patches.sampling_grid`, a
    grid symmetric about the grasp), so a reflection is a flip; grasp-frame vectors change sign
    along the reflected axis, angles (dtheta) with an odd number of reflections. GDN's targets
    reflect alike; GQN's and IQN's labels do not change."""
    patch = torch.where((sx < 0).view(-1, 1, 1, 1), patch.flip(3), patch)
    patch = torch.where((sy < 0).view(-1, 1, 1, 1), patch.flip(2), patch)
    xs, ys, angles = symmetry_indices(config)
    scale = torch.ones_like(vector)
    scale[:, xs] = sx.view(-1, 1).to(vector.dtype)
    scale[:, ys] = sy.view(-1, 1).to(vector.dtype)
    if angles:
        scale[:, angles] = (sx * sy).view(-1, 1).to(vector.dtype)
    vector = vector * scale
    if config.kind == "gdn":
        t = torch.stack([sx, sy, torch.ones_like(sx), sx * sy], 1).to(target.dtype)
        target = target * t
    return patch, vector, target


def displacement_in_grasp_frame(displacement: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(N, 4) world-aligned displacements -> grasp frame (dtheta is the same in both)."""
    return torch.cat([patches.to_grasp_frame(displacement[:, :3], yaw), displacement[:, 3:4]], dim=1)


def displacement_in_world(in_grasp: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    return torch.cat([patches.to_world(in_grasp[:, :3], yaw), in_grasp[:, 3:4]], dim=1)


def iqn_vector(to_centre: torch.Tensor, estimate_grasp_frame: torch.Tensor, logvar: torch.Tensor | None = None) -> torch.Tensor:
    """IQN's vector: (gx, gy, gz) to the centre and the displacement estimate (grasp frame; dtheta
    scaled so that a radian weighs like 5 cm): the paper's 7 numbers; with GDN's log-variances
    (``logvar``: (N, 4), as :func:`asmgrasp.models.nets.gdn_outputs` gives them) 4 more, the
    predicted standard deviations (x, y, z in m; the angle's scaled like dtheta): 11 numbers."""
    parts = [to_centre, estimate_grasp_frame[:, :3], estimate_grasp_frame[:, 3:4] * 0.05]
    if logvar is not None:
        std = predicted_std(logvar)
        parts += [std[:, :3], std[:, 3:4] * 0.05]
    return torch.cat(parts, dim=1)


def predicted_std(logvar: torch.Tensor) -> torch.Tensor:
    """GDN's log-variances (cm^2 for x, y, z; the (sin, cos) pair's for the angle) -> (N, 4) standard
    deviations: x, y, z in m and dtheta in rad (the pair's spread is the angle's, for small angles)."""
    clamped = logvar.clamp(-8, 8)
    std = torch.exp(0.5 * clamped)
    return torch.cat([std[:, :3] / 100.0, std[:, 3:4]], dim=1)


__all__ = [
    "displacement_in_grasp_frame",
    "displacement_in_world",
    "geometry",
    "iqn_vector",
    "mask_images",
    "math",
    "mirror",
    "net_vector",
    "part_context",
    "predicted_std",
]
