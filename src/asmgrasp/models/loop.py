"""The epochs of one training run: each a pass over the training examples in the epoch's order, a
validation, the curriculum's and the learning rate's schedule, the best model kept and early
stopping; every epoch checkpointed (rank 0) and logged to TensorBoard. Under ``torchrun`` each
process takes its share of every batch list."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from asmgrasp.models import features
from asmgrasp.models.checkpoint import LoopState, save_checkpoint
from asmgrasp.models.config import TrainConfig
from asmgrasp.models.examples import Examples, predict
from asmgrasp.models.io import save_model
from asmgrasp.models.metrics import loss_of
from asmgrasp.models.nets import GraspNet


@dataclass(frozen=True)
class Loop:
    """What every epoch of one run shares (the parts that change are in :class:`LoopState`)."""

    net: GraspNet
    model: torch.nn.Module  # ``net``, or ``net`` in DistributedDataParallel
    opt: torch.optim.Optimizer
    cfg: TrainConfig
    dev: torch.device
    out: Path
    run: dict[str, Any]
    rank: int
    world: int
    last_stage: int  # the curriculum's final stage (0 without one)
    stage_budget: int  # epochs at most in a stage before the last


def run_epochs(
    loop: Loop, state: LoopState, train_ex: Examples, val_ex: Examples, progress: bool, interrupt_after: int | None
) -> None:
    """Epochs until ``cfg.epochs`` or early stopping, each checkpointed (rank 0) and logged to
    TensorBoard; ``interrupt_after``: a KeyboardInterrupt after that many, as a kill would."""
    from tqdm import tqdm

    writer = None
    if loop.rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(loop.out / "tb"))
    bar = tqdm(total=loop.cfg.epochs, initial=state.epoch, unit="epoch", disable=not progress or loop.rank != 0)
    while state.epoch < loop.cfg.epochs:
        epoch = state.epoch
        weights = _stage_weights(loop.net, loop.cfg, state.stage)
        train_loss = _train_epoch(loop, train_ex, epoch, weights)
        row = _validate(loop, val_ex, weights, epoch, state.stage, train_loss)
        at_last = _advance(loop, state, row)
        if loop.rank == 0:
            save_checkpoint(loop.net, loop.opt, loop.out, state)
            if writer is not None:
                for key, value in row.items():
                    if key != "epoch":
                        writer.add_scalar(key, value, epoch + 1)
        bar.update(1)
        bar.set_postfix(val_loss=f"{row['val_loss']:.4f}", stage=state.stage, refresh=False)
        if at_last and state.since_best >= loop.cfg.patience:
            break
        if interrupt_after is not None and state.epoch >= interrupt_after:
            bar.close()
            raise KeyboardInterrupt
    bar.close()
    if writer is not None:
        writer.close()


def _train_epoch(loop: Loop, ex: Examples, epoch: int, weights: torch.Tensor | None) -> float:
    """One pass over the training examples in the epoch's order (each reflected at random with
    ``cfg.symmetry``); returns the mean training loss per example."""
    cfg, n = loop.cfg, len(ex)
    loop.model.train()
    g = torch.Generator().manual_seed(cfg.seed * 1000 + epoch)
    order = torch.randperm(n, generator=g)
    total, count = 0.0, 0
    # every process takes its share of every batch: the same number of steps everywhere, and the
    # averaged gradients are those of the whole batch
    batches = [
        order[i : i + cfg.batch][loop.rank :: loop.world] for i in range(0, n, cfg.batch) if min(cfg.batch, n - i) >= loop.world
    ]
    for b in batches:
        p, v, t = ex.patch[b], ex.vector[b], ex.target[b]
        if cfg.symmetry:
            signs = torch.randint(0, 2, (2, len(b)), generator=g) * 2 - 1
            p, v, t = features.mirror(loop.net.config, p, v, t, signs[0], signs[1])
        p, v, t = p.to(loop.dev), v.to(loop.dev), t.to(loop.dev)
        loss = loss_of(loop.net, loop.model(p, v), t, None if weights is None else weights.to(loop.dev))
        loop.opt.zero_grad()
        loss.backward()
        loop.opt.step()
        total += float(loss.detach()) * len(b)
        count += len(b)
    return total / max(1, count)


def _validate(
    loop: Loop, ex: Examples, weights: torch.Tensor | None, epoch: int, stage: int, train_loss: float
) -> dict[str, Any]:
    """The epoch's row of the history: the losses, and the validation accuracy (IQN: the final
    threshold's, and its loss)."""
    net = loop.net
    net.cpu()
    val_out = predict(net, ex)
    val_loss = float(loss_of(net, val_out, ex.target, weights))
    row = {"epoch": epoch + 1, "stage": stage, "train_loss": train_loss, "val_loss": val_loss}
    if net.config.kind == "iqn":
        prob = torch.sigmoid(val_out[:, -1]).numpy()
        row["val_accuracy_final"] = float(((prob > 0.5) == (ex.target[:, -1].numpy() > 0.5)).mean())
        row["val_loss_final"] = float(loss_of(net, val_out, ex.target, _final_weights(net)))
    elif net.config.kind == "gqn":
        row["val_accuracy"] = float(((torch.sigmoid(val_out[:, 0]) > 0.5).float() == ex.target).float().mean())
    net.to(loop.dev)
    return row


def _advance(loop: Loop, state: LoopState, row: dict[str, Any]) -> bool:
    """Book the epoch's ``row`` into ``state``: the learning rate's decay, the curriculum's next stage
    when this one stops improving (or has had its budget), at the last stage the best model (rank 0
    keeps it in ``best``) and early stopping's count. Returns whether the epoch was at the last stage."""
    val_loss = row["val_loss"]
    state.history.append(row)
    state.epoch += 1
    if loop.cfg.lr_decay < 1.0 and state.stage >= loop.last_stage:
        row["lr"] = _decay_on_plateau(loop.opt, state, val_loss, loop.cfg)
    # the curriculum moves on when the current stage stops improving; early stopping on the last
    if val_loss < state.stage_best - 1e-4:
        state.stage_best, state.since_stage = val_loss, 0
    else:
        state.since_stage += 1
    at_last = state.stage >= loop.last_stage
    if at_last:
        if val_loss < state.best - 1e-4:
            state.best, state.since_best = val_loss, 0
            if loop.rank == 0:
                save_model(loop.net.cpu(), loop.out / "best", {"run": loop.run, "cell": loop.run["cell"]})
                loop.net.to(loop.dev)
        else:
            state.since_best += 1
    elif state.since_stage >= loop.cfg.stage_patience or state.in_stage + 1 >= loop.stage_budget:
        state.stage += 1
        state.stage_best, state.since_stage, state.in_stage = math.inf, 0, -1
    state.in_stage += 1
    return at_last


def _decay_on_plateau(opt: torch.optim.Optimizer, state: LoopState, val_loss: float, cfg: TrainConfig) -> float:
    """Multiply the learning rate by ``cfg.lr_decay`` after ``cfg.lr_patience`` epochs without a
    better validation loss (kept in the checkpointed ``state``); returns the rate now."""
    if val_loss < (math.inf if state.lr_best is None else state.lr_best) - 1e-4:
        state.lr_best, state.lr_since = val_loss, 0
    else:
        state.lr_since = (state.lr_since or 0) + 1
        if state.lr_since >= cfg.lr_patience:
            for group in opt.param_groups:
                group["lr"] *= cfg.lr_decay
            state.lr_since = 0
    return float(opt.param_groups[0]["lr"])


def _stage_weights(net: GraspNet, cfg: TrainConfig, stage: int) -> torch.Tensor | None:
    """IQN's loss weights over the thresholds at curriculum ``stage``: that threshold alone, all of
    them (``ordinal``) or the final one (``direct``); None for the other networks."""
    if net.config.kind != "iqn":
        return None
    if cfg.mode == "direct":
        return _final_weights(net)
    w = torch.zeros(net.config.outputs)
    if cfg.mode == "ordinal":
        w[:] = 1.0
    else:
        w[stage] = 1.0
    return w


def _final_weights(net: GraspNet) -> torch.Tensor | None:
    """IQN's loss weights on the final threshold alone (its validation loss there, whatever the
    mode); None for the other networks."""
    if net.config.kind != "iqn":
        return None
    w = torch.zeros(net.config.outputs)
    w[-1] = 1.0
    return w
