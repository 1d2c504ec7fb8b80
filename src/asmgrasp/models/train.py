"""Training GQN, GDN and IQN on the collected datasets (paper section 3.4).

Examples come from one split of a dataset (training: ``train``, validation every epoch: ``val``,
final metrics: ``test``, or ``val`` when the test split is empty); patches are extracted once, in
blocks of parts, and kept. Every random draw (initial weights, batch order) follows from the seed
and the epoch, so a run resumed from its checkpoint continues exactly. Checkpoints and models are
safetensors beside JSON; nothing is unpickled. Under ``torchrun`` (WORLD_SIZE > 1) the model is
wrapped in DistributedDataParallel and each process takes its share of every batch list; only rank
0 writes. Here: a run's setup and its results; the examples, the epochs, the checkpoints, the
metrics and the plots have modules of their own beside it.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from asmgrasp.cell import cell_from_record
from asmgrasp.data.store import Dataset
from asmgrasp.errors import InputError
from asmgrasp.models.checkpoint import LoopState, start_or_resume
from asmgrasp.models.config import TrainConfig
from asmgrasp.models.examples import Examples, dataset_cell, load_examples
from asmgrasp.models.files import json_default
from asmgrasp.models.io import load_model, save_model
from asmgrasp.models.loop import Loop, run_epochs
from asmgrasp.models.metrics import metrics_of
from asmgrasp.models.nets import GraspNet, NetConfig
from asmgrasp.models.plots import training_plots
from asmgrasp.parts.registry import get_family


def train(
    kind: str,
    data: Path | str,
    out: Path | str,
    family: str | None = None,
    init: Path | str | None = None,
    config: TrainConfig | None = None,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """Train one network; returns the metrics written to ``out/metrics.json``."""
    cfg = config or TrainConfig()
    out = Path(out)
    dev = _device(device)
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    if kind == "iqn" and family is None:
        raise InputError("train iqn needs --family (one IQN per family)")
    if family is not None:
        get_family(family)  # a registered family, or an InputError naming them
    ds = Dataset(data)
    cell = dataset_cell(ds)
    if init is not None:  # a damaged --init, or one for another gripper, fails before the examples are extracted
        start = load_model(init)
        if start.cell.gripper.digest() != cell.gripper.digest():
            raise InputError(
                f"--init {str(init)!r} was trained for the {start.cell.gripper.name} (gripper {start.cell.gripper.digest()}), "
                f"the data {str(ds.path)!r} is the {cell.gripper.name}'s (gripper {cell.gripper.digest()})"
            )
    train_ex = load_examples(ds, kind, "train", family, cfg.context)
    val_ex = load_examples(ds, kind, "val", family, cfg.context)
    test_ex = load_examples(ds, kind, "test", family, cfg.context)
    if len(train_ex) == 0 or len(val_ex) == 0:
        raise InputError(
            f"{str(ds.path)!r} has {len(train_ex)} training and {len(val_ex)} validation examples for {kind}; need both"
        )
    run = {
        "kind": kind,
        "family": family,
        "data": str(ds.path),
        "records": len(ds),
        "train": asdict(cfg),
        "init": str(init) if init else None,
        "cell": cell.record(),
    }
    return fit(kind, family, train_ex, val_ex, test_ex, out, cfg, init, dev, progress, run)


def fit(
    kind: str,
    family: str | None,
    train_ex: Examples,
    val_ex: Examples,
    test_ex: Examples,
    out: Path,
    cfg: TrainConfig,
    init: Path | str | None = None,
    dev: torch.device | None = None,
    progress: bool = False,
    run: dict[str, Any] | None = None,
    interrupt_after: int | None = None,
) -> dict[str, Any]:
    """The training loop on given examples (``train`` reads them from a dataset). ``interrupt_after``
    stops the run after that many epochs as a kill would (for tests of resuming)."""
    dev = dev or torch.device("cpu")
    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    run = run or {"kind": kind, "family": family, "train": asdict(cfg), "examples": len(train_ex)}
    torch.manual_seed(cfg.seed)  # the initial weights
    cell = cell_from_record(run.get("cell"))
    run.setdefault("cell", cell.record())
    net = GraspNet(_config_for(kind, family, cfg, int(train_ex.vector.shape[1])), cell)
    if init is not None:
        net.init_from(load_model(init))
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state = start_or_resume(net, opt, out, run)
    model: torch.nn.Module = net.to(dev)
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(net)
    last_stage = net.config.outputs - 1 if kind == "iqn" and cfg.mode == "curriculum" else 0
    # no stage may take more than its share, so that the final threshold always gets trained
    stage_budget = max(1, cfg.epochs // (last_stage + 2))
    loop = Loop(net, model, opt, cfg, dev, out, run, rank, world, last_stage, stage_budget)
    run_epochs(loop, state, train_ex, val_ex, progress, interrupt_after)
    if rank != 0:
        return {}
    return _finish(loop, state, test_ex, val_ex)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available here; use --device cpu or auto")
    if name not in ("cpu", "cuda"):
        raise InputError(f"--device must be cpu, cuda or auto, got {name!r}")
    return torch.device(name)


def _config_for(kind: str, family: str | None, cfg: TrainConfig, width: int) -> NetConfig:
    """The network for examples whose vectors have ``width`` numbers: with or without the part's
    context, and (IQN) with or without GDN's spread, as the examples were built."""
    for context in (cfg.context, not cfg.context):
        for spread in (True, False) if kind == "iqn" else (False,):
            config = NetConfig.for_kind(kind, family, cfg.uncertainty, context, spread)
            if config.vector == width:
                return config
    raise InputError(f"examples with vectors of {width} numbers fit no {kind.upper()} input layout")


def _finish(loop: Loop, state: LoopState, test_ex: Examples, val_ex: Examples) -> dict[str, Any]:
    """Rank 0 after the last epoch: the best model's held-out metrics (test, or val when the test
    split is empty), written beside it with the history (JSON, CSV) and the plots."""
    out = loop.out
    best = load_model(out / "best") if (out / "best" / "model.safetensors").is_file() else loop.net.cpu()
    held = test_ex if len(test_ex) else val_ex
    metrics = metrics_of(best, held, loop.cfg.mode)
    metrics.update(
        {
            "held_out": "test" if len(test_ex) else "val",
            "epochs": state.epoch,
            "curve": [row.get("val_accuracy_final", row.get("val_accuracy", math.nan)) for row in state.history],
            "history": state.history,
        }
    )
    save_model(best, out, {"run": loop.run, "cell": loop.run["cell"], "metrics": metrics})
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=json_default))
    with open(out / "metrics.csv", "w", newline="") as fh:
        keys = sorted({k for row in state.history for k in row})
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(state.history)
    training_plots(best, held, state.history, metrics, out)
    return metrics
