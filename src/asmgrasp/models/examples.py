"""Training examples: the patches, input vectors and targets of GQN, GDN or IQN, extracted once from
one split of a collected dataset (in blocks of parts), and a network run over them in batches."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from asmgrasp.cell import Cell
from asmgrasp.data import schema
from asmgrasp.data.store import Dataset
from asmgrasp.errors import InputError
from asmgrasp.models import features
from asmgrasp.models.batch import GraspBatch
from asmgrasp.models.io import load_model
from asmgrasp.models.nets import GraspNet, NetConfig, gdn_outputs
from asmgrasp.parts.registry import get_family


@dataclass
class Examples:
    patch: torch.Tensor  # (N, C, 32, 32)
    vector: torch.Tensor  # (N, 3 or 7)
    target: torch.Tensor  # GQN (N,) 0/1; GDN (N, 4) grasp frame; IQN (N, K) 0/1
    yaw: torch.Tensor  # (N,) closing-axis yaw (world)
    family: torch.Tensor  # (N,)

    def __len__(self) -> int:
        return len(self.patch)


def iqn_labels(family: str, best: np.ndarray, error: np.ndarray, seated: np.ndarray | None = None) -> np.ndarray:
    """(N, K) labels epsilon <= sigma_k of the family's task (:meth:`asmgrasp.tasks.Task.labels`):
    brackets error < sigma (m) and seated flat at the corner (``seated``; not resting on a wall);
    gears and shapes best >= k."""
    from asmgrasp.tasks import task_for

    return task_for(family).labels(best, error, seated)


def example_rows(ds: Dataset, kind: str, split: str, family: str | None = None, parts_below: int | None = None) -> np.ndarray:
    """The record indices of :func:`load_examples`'s examples, in their order."""
    return np.nonzero(_keep(ds, kind, split, family, parts_below))[0]


def _keep(ds: Dataset, kind: str, split: str, family: str | None, parts_below: int | None) -> np.ndarray:
    code = schema.SPLIT_CODES[split]
    if kind == "iqn" and ds.kind != "insertions":
        raise InputError(f"IQN trains on an insertion dataset; {str(ds.path)!r} is a {ds.kind} dataset")
    if kind in ("gqn", "gdn") and ds.kind != "grasps" and ds.kind != "insertions":
        raise InputError(f"unknown dataset kind {ds.kind!r}")
    keep = (ds.field("split") == code) & (ds.field("used") == 1) & (ds.field("valid") == 1)
    if kind == "gdn":
        keep &= ds.field("lifted") == 1
    if family is not None:
        keep &= ds.field("family") == get_family(family).code
    if parts_below is not None:
        keep &= ds.field("part_index") < parts_below
    return keep


def load_examples(
    ds: Dataset, kind: str, split: str, family: str | None = None, context: bool = False, parts_below: int | None = None
) -> Examples:
    """The examples of ``kind`` (gqn, gdn, iqn) in ``split`` of ``ds``; ``context``: the vectors hold
    the part's context (:func:`asmgrasp.models.features.part_context`); ``parts_below``: only parts
    whose index (in their family) is below it (a learning curve's smaller datasets)."""
    keep = _keep(ds, kind, split, family, parts_below)
    parts: list[Examples] = []
    for lo, depth, _, _ in ds.blocks():
        rows = np.nonzero(keep[lo : lo + len(depth)])[0]
        if not len(rows):
            continue
        idx = lo + rows
        parts.append(_examples(ds, kind, family, torch.from_numpy(depth[rows]), idx, context))
    if not parts:
        return Examples(
            torch.zeros(0, 3 if kind == "iqn" else 1, 32, 32),
            torch.zeros(0, NetConfig.for_kind(kind, family, context=context, spread=_estimate_gdn(ds) is not None).vector),
            torch.zeros(0),
            torch.zeros(0),
            torch.zeros(0),
        )
    return Examples(*(torch.cat([getattr(p, f) for p in parts]) for f in ("patch", "vector", "target", "yaw", "family")))


def _examples(
    ds: Dataset, kind: str, family: str | None, depth: torch.Tensor, idx: np.ndarray, context: bool = False
) -> Examples:
    def get(name: str) -> torch.Tensor:
        return torch.from_numpy(np.asarray(ds.field(name, idx), dtype=np.float64))

    fam = get("family").long()
    frame_xy = get("frame_xy") if kind == "iqn" else None
    span = dataset_cell(ds).gripper.patch_span  # the patches span the dataset's gripper's opening
    slots = features.context_of_codes(fam)  # the one-hot's slots (the shipped families': their codes)
    batch = GraspBatch.build(depth, get("part_pose"), get("grasp"), get("centre"), slots, frame_xy, span)
    patch, yaw = batch.patch, batch.geo["yaw"]
    if kind in ("gqn", "gdn"):
        vector = batch.vector(NetConfig.for_kind(kind, context=context))
        if kind == "gqn":
            return Examples(patch, vector, get("lifted").float(), yaw.float(), fam)
        target = features.displacement_in_grasp_frame(get("displacement"), yaw)
        return Examples(patch, vector, target.float(), yaw.float(), fam)
    assert family is not None
    estimate = features.displacement_in_grasp_frame(get("estimate"), yaw)
    seated = np.asarray(ds.field("attempt_success", idx))[:, 0] == 1
    labels = iqn_labels(family, ds.field("best", idx), ds.field("error", idx), seated)
    gdn = _estimate_gdn(ds)
    logvar = None
    if gdn is not None:  # the GDN that corrected these insertions: its predicted spread is an input
        _, _, logvar = gdn_outputs(predict(gdn, Examples(patch[:, :1], batch.vector(gdn.config), fam, fam, fam)))
    config = NetConfig.for_kind("iqn", family, context=context, spread=logvar is not None)
    vector = batch.vector(config, estimate, None if logvar is None else logvar.double())
    return Examples(patch, vector, torch.from_numpy(labels), yaw.float(), fam)


def dataset_cell(ds: Dataset) -> Cell:
    """The cell a dataset was collected in (its spec's record; before cells existed, the default)."""
    from asmgrasp.models.io import recorded_cell

    return recorded_cell(ds.spec.get("cell"), ds.path / "spec")


def _estimate_gdn(ds: Dataset) -> GraspNet | None:
    """The GDN an insertion dataset was corrected by, if it predicts its uncertainty (else None)."""
    path = ds.spec.get("estimate")
    if path in (None, "zero", "true"):
        return None
    from asmgrasp.models.predict import model_digest

    if not (Path(path) / "model.safetensors").is_file() or model_digest(path) != ds.spec.get("estimate_model_digest"):
        raise InputError(f"the GDN {path!r} that corrected the insertions of {str(ds.path)!r} is missing or has changed")
    net = _cached_model(str(path))
    return net if net.config.uncertainty else None


_MODELS: dict[str, GraspNet] = {}


def _cached_model(path: str) -> GraspNet:
    if path not in _MODELS:
        _MODELS[path] = load_model(path)
    return _MODELS[path]


@torch.no_grad()
def predict(net: GraspNet, ex: Examples, batch: int = 1024) -> torch.Tensor:
    net.eval()
    outs = [net(ex.patch[i : i + batch], ex.vector[i : i + batch]) for i in range(0, len(ex), batch)]
    return torch.cat(outs) if outs else torch.zeros(0, net.config.outputs)
