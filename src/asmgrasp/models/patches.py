"""Grasp-centric patches (as in the paper and Dex-Net's GQ-CNN), batched with ``grid_sample``.

A patch is the depth image resampled on a square grid centred on the grasp, its x axis along the
grasp's closing axis, ``PATCH_PIXELS`` pixels over ``PATCH_SPAN`` metres (the 80 mm opening, both
8 mm fingers and a margin), with heights expressed relative to the grasp's height (so the fingers'
reach is the same number everywhere). Outside the image the table (height 0) is seen. The same
function serves training (one grasp per image) and planning (a thousand grasps on one image).

Frames: images are part-centric height maps, row 0 at +y, column 0 at -x (``asmgrasp.sim.depth``);
a grasp is given by its centre relative to the image centre (world x, y, m), its height (world z,
m) and the closing axis' yaw (world, rad).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

PATCH_PIXELS = 32
PATCH_SPAN = 0.1  # m: 3.125 mm per patch pixel


def sampling_grid(
    xy: torch.Tensor,
    yaw: torch.Tensor,
    image_pixels: int,
    pixel_size: float,
    pixels: int = PATCH_PIXELS,
    span: float = PATCH_SPAN,
) -> torch.Tensor:
    """The ``grid_sample`` grid (B, pixels, pixels, 2) of patches at ``xy`` (B, 2) with closing-axis
    yaw ``yaw`` (B,), in normalised image coordinates (align_corners=False)."""
    step = span / pixels
    coords = (torch.arange(pixels, dtype=xy.dtype, device=xy.device) - (pixels - 1) / 2) * step
    u = coords.view(1, 1, pixels)  # along the closing axis: patch columns
    v = -coords.view(1, pixels, 1)  # across it: patch rows, row 0 on the left of the axis (+v)
    c, s = torch.cos(yaw).view(-1, 1, 1), torch.sin(yaw).view(-1, 1, 1)
    half = image_pixels * pixel_size / 2
    # written in place into the grid (a thousand patches' grid is 8 MB): the same operations in the
    # same order as x / half and -y / half of x = x0 + u c - v s, y = y0 + u s + v c
    grid = torch.empty((len(xy), pixels, pixels, 2), dtype=xy.dtype, device=xy.device)
    gx, gy = grid[..., 0], grid[..., 1]
    torch.sub(xy[:, 0].view(-1, 1, 1) + u * c, v * s, out=gx)
    torch.add(xy[:, 1].view(-1, 1, 1) + u * s, v * c, out=gy)
    gx.div_(half)
    gy.neg_().div_(half)
    return grid


def extract(
    images: torch.Tensor,
    xy: torch.Tensor,
    z: torch.Tensor,
    yaw: torch.Tensor,
    pixel_size: float,
    index: torch.Tensor | None = None,
    masks: torch.Tensor | None = None,
    pixels: int = PATCH_PIXELS,
    span: float = PATCH_SPAN,
) -> torch.Tensor:
    """Patches (B, C, pixels, pixels): channel 0 the height relative to the grasp height ``z``; with
    ``masks`` (N, M, H, W), M more channels sampled alike. ``images`` (N, H, W); ``index`` (B,)
    picks each grasp's image (default: image b for grasp b; a single image serves every grasp)."""
    if images.ndim != 3:
        raise ValueError(f"images must be (N, H, W), got {tuple(images.shape)}")
    src = images.unsqueeze(1)
    if masks is not None:
        src = torch.cat([src, masks.to(images.dtype)], dim=1)
    grid = sampling_grid(xy.to(images.dtype), yaw.to(images.dtype), images.shape[-1], pixel_size, pixels, span)
    b = grid.shape[0]
    if src.shape[0] == 1 and b > 1:  # many grasps on one image (planning): one sampling pass
        out = F.grid_sample(
            src, grid.reshape(1, b * pixels, pixels, 2), mode="bilinear", padding_mode="zeros", align_corners=False
        )
        out = out.reshape(src.shape[1], b, pixels, pixels).transpose(0, 1)
    else:
        if index is not None:
            src = src[index]
        out = F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    heights = out[:, :1] - z.to(images.dtype).view(-1, 1, 1, 1)
    return heights if out.shape[1] == 1 else torch.cat([heights, out[:, 1:]], dim=1)


def to_grasp_frame(vectors: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """World-aligned (B, 3) vectors in the grasp frame (x along the closing axis, z up)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = vectors[:, 0], vectors[:, 1]
    return torch.stack([c * x + s * y, -s * x + c * y, vectors[:, 2]], dim=1)


def to_world(vectors: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Grasp-frame (B, 3) vectors in world-aligned axes (the inverse of :func:`to_grasp_frame`)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = vectors[:, 0], vectors[:, 1]
    return torch.stack([c * x - s * y, s * x + c * y, vectors[:, 2]], dim=1)


def wrap(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to (-pi, pi]."""
    return math.pi - torch.remainder(math.pi - angle, 2 * math.pi)
