"""Network inputs and targets from stored (or planned) trials: one implementation for training and
planning. Grasps are given as in the datasets: the part's pose, the grasp in the part frame
relative to its geometric centre, and the geometric centre in the world (the image centre)."""

from __future__ import annotations

import math

import torch

from asmgrasp.models import patches
from asmgrasp.sim.insert import NO_GO_RADIUS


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
    """(N, 2, H, W) float contact and no-go masks (``asmgrasp.sim.insert.masks``, batched)."""
    n = depth.shape[-1]
    coords = (torch.arange(n, dtype=depth.dtype, device=depth.device) - (n - 1) / 2) * pixel_size
    xs = coords.view(1, 1, n)
    ys = -coords.view(1, n, 1)
    seen = depth > 1e-4
    near = torch.hypot(xs - frame_xy[:, 0].view(-1, 1, 1), ys - frame_xy[:, 1].view(-1, 1, 1)) < radius
    return torch.stack([seen & ~near, seen & near], dim=1).to(depth.dtype)


def displacement_in_grasp_frame(displacement: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """(N, 4) world-aligned displacements -> grasp frame (dtheta is the same in both)."""
    return torch.cat([patches.to_grasp_frame(displacement[:, :3], yaw), displacement[:, 3:4]], dim=1)


def displacement_in_world(in_grasp: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    return torch.cat([patches.to_world(in_grasp[:, :3], yaw), in_grasp[:, 3:4]], dim=1)


def iqn_vector(to_centre: torch.Tensor, estimate_grasp_frame: torch.Tensor) -> torch.Tensor:
    """IQN's 7-vector: (gx, gy, gz) to the centre and the displacement estimate (grasp frame; dtheta
    scaled so that a radian weighs like 5 cm)."""
    return torch.cat([to_centre, estimate_grasp_frame[:, :3], estimate_grasp_frame[:, 3:4] * 0.05], dim=1)


__all__ = ["displacement_in_grasp_frame", "displacement_in_world", "geometry", "iqn_vector", "mask_images", "math"]
