"""Checkpoints of a training run: where the run stands after its last finished epoch
(:class:`LoopState`), saved with the network's and the optimiser's tensors as safetensors beside
JSON after every epoch, and resumed exactly from there. Nothing is unpickled."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from asmgrasp.errors import InputError
from asmgrasp.models.files import json_default, one_line, read_json_object
from asmgrasp.models.nets import GraspNet
from asmgrasp.models.tensors import read_safetensors


@dataclass
class LoopState:
    """Where a run stands after its last finished epoch: what the checkpoint keeps, so that a resumed
    run continues exactly. On disk it is the JSON object of :meth:`to_dict` (the checkpoint's format
    predates the class: its keys are unchanged, and ``lr_best``/``lr_since`` appear only once set)."""

    run: dict[str, Any]  # the run's description; a checkpoint resumes only the same run
    epoch: int = 0  # epochs finished
    stage: int = 0  # IQN curriculum: the threshold being trained (0 without a curriculum)
    best: float = math.inf  # best validation loss at the last stage (the kept ``best`` model's)
    since_best: int = 0  # epochs at the last stage without a better one (early stopping)
    since_stage: int = 0  # epochs of this stage without a better stage_best
    stage_best: float = math.inf  # best validation loss of this stage
    history: list[dict[str, Any]] = field(default_factory=list)  # one row per epoch
    lr_best: float | None = None  # plateau decay: best validation loss (None until one improves on inf)
    lr_since: int | None = None  # plateau decay: epochs without a better one (None before its first epoch)
    in_stage: int = 0  # epochs finished in this stage

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "epoch": self.epoch,
            "stage": self.stage,
            "best": self.best,
            "since_best": self.since_best,
            "since_stage": self.since_stage,
            "stage_best": self.stage_best,
            "history": self.history,
            "run": self.run,
        }
        if self.lr_best is not None:
            out["lr_best"] = self.lr_best
        if self.lr_since is not None:
            out["lr_since"] = self.lr_since
        out["in_stage"] = self.in_stage
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LoopState:
        return cls(
            run=d["run"],
            epoch=d["epoch"],
            stage=d["stage"],
            best=d["best"],
            since_best=d["since_best"],
            since_stage=d["since_stage"],
            stage_best=d["stage_best"],
            history=d["history"],
            lr_best=d.get("lr_best"),
            lr_since=d.get("lr_since"),
            in_stage=d.get("in_stage", 0),
        )


def save_checkpoint(net: GraspNet, opt: torch.optim.Optimizer, out: Path, state: LoopState) -> None:
    tensors = {f"model.{k}": v.detach().contiguous().clone() for k, v in net.state_dict().items()}
    opt_state = opt.state_dict()
    for idx, entry in opt_state["state"].items():
        for key, value in entry.items():
            tensors[f"opt.{idx}.{key}"] = torch.as_tensor(value).detach().contiguous().clone()
    tmp = out / "checkpoint.safetensors.tmp"
    save_file(tensors, str(tmp))
    os.replace(tmp, out / "checkpoint.safetensors")
    meta = {**state.to_dict(), "param_groups": opt_state["param_groups"]}
    tmpj = out / "checkpoint.json.tmp"
    tmpj.write_text(json.dumps(meta, default=json_default))
    os.replace(tmpj, out / "checkpoint.json")


def load_checkpoint(net: GraspNet, opt: torch.optim.Optimizer, out: Path) -> dict[str, Any] | None:
    if not (out / "checkpoint.json").is_file() or not (out / "checkpoint.safetensors").is_file():
        return None
    meta = read_json_object(out / "checkpoint.json")
    tensors = read_safetensors(out / "checkpoint.safetensors", floats=False)
    try:
        net.load_state_dict({k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")})
        state: dict[int, dict[str, torch.Tensor]] = {}
        for k, v in tensors.items():
            if k.startswith("opt."):
                _, idx, key = k.split(".", 2)
                state.setdefault(int(idx), {})[key] = v
        opt.load_state_dict({"state": state, "param_groups": meta.pop("param_groups")})
    except (RuntimeError, ValueError, KeyError, TypeError) as exc:
        raise InputError(
            f"{str(out / 'checkpoint.safetensors')!r} is not a checkpoint of this network: {one_line(exc)}"
        ) from None
    return dict(meta)


def start_or_resume(net: GraspNet, opt: torch.optim.Optimizer, out: Path, run: dict[str, Any]) -> LoopState:
    """A fresh state, or the checkpoint's in ``out`` (loading ``net`` and ``opt`` too) if it is one of
    this ``run``."""
    resumed = load_checkpoint(net, opt, out)
    if resumed is None:
        held = [n for n in ("model.safetensors", "config.json") if (out / n).is_file()]
        if held:  # a trained model (a shipped one, a copy) without the checkpoint that would make this its run
            raise InputError(
                f"{str(out)!r} holds a trained model ({', '.join(held)}) that is not this training run's checkpoint; "
                "training would overwrite it: use a new --out"
            )
        return LoopState(run)
    if resumed.get("run") != run:
        raise InputError(f"{str(out)!r} holds a checkpoint of another training run; use a new --out or the same command")
    return LoopState.from_dict(resumed)
