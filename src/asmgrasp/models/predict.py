"""Running trained networks on trials: GDN's displacement estimate for an insertion."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import torch

from asmgrasp.models import features
from asmgrasp.models.batch import GraspBatch, gdn_displacement
from asmgrasp.models.io import load_model
from asmgrasp.models.nets import GraspNet
from asmgrasp.parts.part import Part
from asmgrasp.sim.results import GraspResult
from asmgrasp.types import Displacement, Grasp, wrap_angle


def model_digest(path: Path | str) -> str:
    """SHA-256 of a model's weights and config (what a dataset records of the model it used)."""
    h = hashlib.sha256()
    for name in ("config.json", "model.safetensors"):
        h.update((Path(path) / name).read_bytes())
    return h.hexdigest()


@torch.no_grad()
def gdn_estimate(net: GraspNet, part: Part, result: GraspResult, grasp: Grasp) -> Displacement:
    """GDN's estimate of a grasp's displacement from what a robot knows before the insertion: the
    depth image taken before the grasp, the part's pose in it and the grasp it commanded."""
    if net.config.kind != "gdn":
        raise ValueError(f"expected a GDN, got {net.config.kind}")
    pose = result.part_pose
    centre = pose.apply(np.asarray(part.geometric_center))
    batch = GraspBatch.build(
        torch.from_numpy(result.depth[None].astype(np.float32)),
        torch.from_numpy(np.array([[*pose.position, *pose.quaternion]], dtype=np.float64)),
        torch.from_numpy(grasp.as_array()[None].astype(np.float64)),
        torch.from_numpy(np.asarray(centre, dtype=np.float64)[None]),
        torch.tensor([features.CONTEXT_FAMILIES.index(part.family)]),
        span=net.cell.gripper.patch_span,
    )
    world = gdn_displacement(net, batch)[1][0]
    return Displacement(float(world[0]), float(world[1]), float(world[2]), wrap_angle(float(world[3])))


def load_gdn(path: Path | str) -> GraspNet:
    """A GDN's model directory, checked (:func:`asmgrasp.models.io.load_model`): InputError,
    naming the file, for a damaged one or another network."""
    return load_model(path, kind="gdn")
