"""The three networks (paper section 3.4): one convolutional trunk class, three heads.

* GQN: Q_G = P(lift | grasp, observation): one logit.
* GDN: the displacement, predicted in the grasp frame (x along the closing axis) so that it is the
  same problem at every grasp angle: (dx, dy, dz) in cm and (sin, cos) of dtheta (no wrap-around
  to learn across); with ``uncertainty`` also a log-variance per component (Gaussian NLL).
* IQN: one logit per curriculum threshold of its family, Q_I,k = P(epsilon <= sigma_k | ...): the
  paper trains the last one (with or without the curriculum); trained on all at once (ordinal) the
  planner can choose its tolerance.

Inputs: a patch (C x 32 x 32; heights relative to the grasp, m, scaled by ``HEIGHT_SCALE``) and a
vector: GQN and GDN the (gx, gy, gz) from the grasp to the part's geometric centre in the grasp
frame; IQN that and GDN's displacement estimate in the grasp frame (7 numbers). The trunk has no
pooling: strided convolutions only (fast on a CPU).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from torch import nn

from asmgrasp.cell import Cell, default_cell
from asmgrasp.parts.registry import networks_family
from asmgrasp.tasks import families, task_for

HEIGHT_SCALE = 20.0  # patch heights in m times this (5 cm -> 1)
VECTOR_SCALE = 20.0  # vector inputs in m times this
DISPLACEMENT_SCALE = 100.0  # GDN's translation outputs are cm
CONTEXT_SIZE = 7  # features.part_context: the mass centre seen from the grasp (3), the part's size (1), the family (3)

#: IQN's thresholds per family with networks of its own (paper section 3.4): its default task's
#: (bracket error, m; best peg; best slot).
THRESHOLDS: dict[str, tuple[float, ...]] = {f: task_for(f).thresholds for f in families() if networks_family(f) == f}


@dataclass(frozen=True)
class NetConfig:
    kind: str  # gqn, gdn, iqn
    in_channels: int = 1
    vector: int = 3
    outputs: int = 1
    width: int = 32
    hidden: int = 128
    family: str | None = None
    uncertainty: bool = False
    thresholds: tuple[float, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)
    context: bool = False  # the vector also holds the whole part's context (features.part_context: 7 numbers)
    spread: bool = False  # IQN: the vector also holds GDN's predicted standard deviations (4 numbers)

    @classmethod
    def for_kind(
        cls, kind: str, family: str | None = None, uncertainty: bool = False, context: bool = False, spread: bool = False
    ) -> NetConfig:
        extra = CONTEXT_SIZE if context else 0
        if kind == "gqn":
            return cls("gqn", 1, 3 + extra, 1, context=context)
        if kind == "gdn":
            return cls("gdn", 1, 3 + extra, 9 if uncertainty else 5, uncertainty=uncertainty, context=context)
        if kind == "iqn":
            if family not in THRESHOLDS:
                raise ValueError(f"IQN needs a family, one of {', '.join(THRESHOLDS)}; got {family!r}")
            t = THRESHOLDS[family]
            size = 7 + (4 if spread else 0) + extra
            return cls("iqn", 3, size, len(t), family=family, thresholds=t, context=context, spread=spread)
        raise ValueError(f"unknown network {kind!r}; expected gqn, gdn or iqn")

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["thresholds"] = list(self.thresholds)
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> NetConfig:
        return cls(**{**data, "thresholds": tuple(data.get("thresholds", ()))})


class Trunk(nn.Module):
    """Strided convolutions, no pooling: 32x32 -> 16 -> 8 -> 4, then a linear layer to ``hidden``
    features (a full-resolution first layer cost 5x the time for the same depth)."""

    def __init__(self, in_channels: int, width: int = 32, hidden: int = 128) -> None:
        super().__init__()
        w = width
        self.conv = nn.Sequential(
            nn.Conv2d(in_channels, w // 2, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(w // 2, w, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(w, 2 * w, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(2 * w * 16, hidden), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x))


class GraspNet(nn.Module):
    """Trunk features and the vector input, then an MLP head."""

    def __init__(self, config: NetConfig, cell: Cell | None = None) -> None:
        super().__init__()
        self.config = config
        #: the cell the network was trained for (its gripper sets the patches' span); models saved
        #: before cells existed were trained for the default cell
        self.cell = cell or default_cell()
        #: a faster runner of the frozen network for inference (:func:`asmgrasp.models.runtime.compile_for_inference`)
        self.inference: Any = None
        self.trunk = Trunk(config.in_channels, config.width, config.hidden)
        self.head = nn.Sequential(
            nn.Linear(config.hidden + config.vector, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.outputs),
        )

    def forward(self, patch: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.trunk(patch * HEIGHT_SCALE), vector * VECTOR_SCALE], dim=1))

    def init_from(self, other: GraspNet) -> None:
        """Copy the convolution filters of ``other`` (GDN and IQN from a trained GQN: paper section
        3.4); a first layer with more input channels takes the filters on its first channel."""
        own = self.trunk.conv.state_dict()
        for name, value in other.trunk.conv.state_dict().items():
            mine = own[name]
            if mine.shape == value.shape:
                own[name] = value.clone()
            elif mine.ndim == 4 and mine.shape[0] == value.shape[0] and mine.shape[2:] == value.shape[2:]:
                mine[:, : value.shape[1]] = value
        self.trunk.conv.load_state_dict(own)


def gdn_outputs(raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """GDN's raw outputs -> (translation in the grasp frame, m; dtheta, rad; log-variances or None)."""
    t = raw[:, :3] / DISPLACEMENT_SCALE
    theta = torch.atan2(raw[:, 3], raw[:, 4])
    logvar = raw[:, 5:9] if raw.shape[1] >= 9 else None
    return t, theta, logvar
