"""One inference path: a batch of grasps with every input the networks read, built once, and the
networks' forward passes on it.

Paper section 3.2: each network sees a 32 x 32 patch of the part-centric depth image centred on
the grasp and turned into its frame (IQN: with the contact and no-go masks as two more channels)
and a vector (the grasp seen from the part's centre; here also the part's context, and for IQN
GDN's estimate and spread). Training metrics, the datasets' estimates (:mod:`asmgrasp.models.predict`),
the planner, ONNX and the service all build their inputs here, so a network sees the same numbers
wherever it runs.

Frames and units: poses and grasps as in :mod:`asmgrasp.types` (world, metres, radians); the
displacements a GDN predicts come out in the grasp frame (its training target) and in world-aligned
axes (what an insertion corrects by).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from asmgrasp.models import features, patches
from asmgrasp.models.nets import GraspNet, NetConfig, gdn_outputs
from asmgrasp.models.runtime import forward
from asmgrasp.types import PIXEL_SIZE


@dataclass(frozen=True)
class GraspBatch:
    """N grasps and their inputs.

    Attributes:
        image: (1 or N, H, W) float32 part-centric depth images (m above the table); one image
            serves every grasp of a plan.
        geo: :func:`asmgrasp.models.features.geometry` of the grasps (xy, z, yaw in the image,
            ``to_centre``: the grasp seen from the part's centre), float64.
        context: (N, CONTEXT_SIZE) the part's context (:func:`asmgrasp.models.features.part_context`).
        patch: (N, 1, 32, 32) heights relative to each grasp; (N, 3, 32, 32) with the contact and
            no-go masks when built with the insertion frame (IQN's examples).
        index: (N,) the image of each grasp, or None when there is one per grasp.
        span: the patches' side, m (the gripper's :attr:`asmgrasp.cell.Gripper.patch_span`: its
            opening, both fingers and a margin; the networks read patches of the span they were
            trained on).
    """

    image: torch.Tensor
    geo: dict[str, torch.Tensor]
    context: torch.Tensor
    patch: torch.Tensor
    index: torch.Tensor | None = None
    span: float = patches.PATCH_SPAN

    @classmethod
    def build(
        cls,
        image: torch.Tensor,
        part_pose: torch.Tensor,
        grasps: torch.Tensor,
        centre: torch.Tensor,
        family: torch.Tensor,
        frame_xy: torch.Tensor | None = None,
        span: float = patches.PATCH_SPAN,
    ) -> GraspBatch:
        """``image`` (1 or N, H, W) float32; ``part_pose`` (N, 7) position and quaternion (w, x, y,
        z); ``grasps`` (N, 4) part frame; ``centre`` (N, 3) the part's geometric centre in the
        world; ``family`` (N,) codes of :data:`asmgrasp.models.features.CONTEXT_FAMILIES`;
        ``frame_xy`` (N, 2): the insertion frame from each image's centre, for patches with masks;
        ``span``: the patches' side (m)."""
        geo = features.geometry(part_pose, grasps, centre)
        masks = None if frame_xy is None else features.mask_images(image, frame_xy.float(), PIXEL_SIZE)
        patch = patches.extract(
            image, geo["xy"].float(), geo["z"].float(), geo["yaw"].float(), PIXEL_SIZE, masks=masks, span=span
        )
        return cls(image, geo, features.part_context(image, geo, PIXEL_SIZE, family), patch, span=span)

    def __len__(self) -> int:
        return int(self.patch.shape[0])

    def select(self, rows: torch.Tensor) -> GraspBatch:
        """The grasps ``rows`` (a survivor set) with their inputs; the images are shared."""
        index = None
        if self.image.shape[0] > 1:  # one image per grasp: keep track of each grasp's
            index = (self.index if self.index is not None else torch.arange(len(self)))[rows]
        return GraspBatch(
            self.image, {k: v[rows] for k, v in self.geo.items()}, self.context[rows], self.patch[rows], index, self.span
        )

    def vector(self, config: NetConfig, estimate: torch.Tensor | None = None, logvar: torch.Tensor | None = None) -> torch.Tensor:
        """The vector input of a network of ``config`` (IQN: with GDN's estimate, grasp frame, and spread)."""
        return features.net_vector(config, self.geo["to_centre"], self.context, estimate, logvar)

    def masked_patch(self, frame_xy: torch.Tensor) -> torch.Tensor:
        """IQN's patch (N, 3, 32, 32): the heights and the contact and no-go masks of the insertion
        frame at ``frame_xy`` ((1 or N, 2) world x, y from the image centre, m)."""
        masks = features.mask_images(self.image, frame_xy.float(), PIXEL_SIZE)
        geo = self.geo
        return patches.extract(
            self.image,
            geo["xy"].float(),
            geo["z"].float(),
            geo["yaw"].float(),
            PIXEL_SIZE,
            index=self.index,
            masks=masks,
            span=self.span,
        )


def gqn_quality(net: GraspNet, batch: GraspBatch) -> torch.Tensor:
    """Q_G (N,): the probability that each grasp lifts the part."""
    return torch.sigmoid(forward(net, batch.patch[:, :1], batch.vector(net.config))[:, 0])


def gdn_displacement(net: GraspNet, batch: GraspBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """GDN's displacement (N, 4) in the grasp frame, the same in world-aligned axes (float64), and
    its log-variances (N, 4) where the GDN predicts its spread (else None)."""
    t, theta, logvar = gdn_outputs(forward(net, batch.patch[:, :1], batch.vector(net.config)))
    grasp_frame = torch.cat([t, theta[:, None]], 1)
    return grasp_frame, features.displacement_in_world(grasp_frame.double(), batch.geo["yaw"]), logvar


def iqn_quality(
    net: GraspNet, batch: GraspBatch, frame_xy: torch.Tensor, estimate: torch.Tensor, logvar: torch.Tensor | None = None
) -> torch.Tensor:
    """Q_I (N, K): the probability that each grasp, corrected by GDN's ``estimate`` (grasp frame),
    meets each of the task's K thresholds."""
    spread = logvar.double() if net.config.spread and logvar is not None else None
    return torch.sigmoid(forward(net, batch.masked_patch(frame_xy), batch.vector(net.config, estimate.double(), spread)))
