"""Adapting the planner to a user's assembly in minutes (``asmgrasp adapt --task TASK_DIR --trials N``).

Collection: ``N`` trials on the task's own part and fixture, each a random grasp of those GQN
expects to lift (Q_G at least the planner's ``min_quality``), corrected by GDN's prediction (with
``observe``: by the in-hand view of the held part, as ``plan --observe`` executes), then
inserted; a grasp that did not lift is no insertion example. Each example keeps IQN's inputs (the
masked patch and the vector with GDN's estimate and spread) and the task's labels (the lateral
error under each threshold and seated: :meth:`asmgrasp.tasks.assembly.AssemblyTask.labels`).

Training: the task's IQN starts from the shipped IQN of the part's family (every weight whose
shape fits; the last layer too when the family has as many thresholds), then Adam on the binary
cross-entropy, with a fifth of the examples held out; the epoch of least held-out loss is kept.
Written to ``TASK_DIR/adapted/`` (``model.safetensors``, ``config.json`` with the collection and
training record); ``plan --task``, ``evaluate --task`` and the service plan with it from then on.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.config import is_integer_in
from asmgrasp.errors import InputError


@dataclass(frozen=True)
class AdaptConfig:
    """An adaptation's settings (defaults: minutes on a laptop)."""

    trials: int = 300
    seed: int = 0
    epochs: int = 60
    lr: float = 1e-3
    batch: int = 64
    holdout: float = 0.2
    candidates: int = 200  # sampled per trial, of which one that GQN expects to lift is taken at random
    observe: bool = False  # each insertion corrected by the in-hand view (GDN's prediction where a view is refused)

    def __post_init__(self) -> None:
        for key, value, lo, hi in (
            ("trials", self.trials, 10, 100_000),
            ("epochs", self.epochs, 1, 10_000),
            ("batch", self.batch, 1, 4096),
            ("candidates", self.candidates, 1, 100_000),
        ):
            if not is_integer_in(value, lo, hi):
                raise InputError(f"--{key} must be an integer in [{lo}, {hi}], got {value!r}")
        if not is_integer_in(self.seed, 0):
            raise InputError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.observe, bool):
            raise InputError(f"--observe must be true or false, got {self.observe!r}")
        if not (0.0 < self.lr <= 1.0) or not (0.05 <= self.holdout <= 0.5):
            raise InputError(f"lr must be in (0, 1] and holdout in [0.05, 0.5], got {self.lr!r} and {self.holdout!r}")


@dataclass
class Examples:
    """IQN's inputs and labels of the collected insertions, and what each trial came to."""

    patches: list[Any]
    vectors: list[Any]
    labels: list[np.ndarray]
    seated: list[bool]
    lateral_mm: list[float]
    lifted: int = 0
    trials: int = 0
    views: dict[str, int] | None = None  # with the in-hand view: each verdict's count ("ok" or why refused)


def collect(task: Any, part: Any, planner: Any, cfg: AdaptConfig, progress: bool = True, first: int = 0) -> Examples:
    """Trials ``first`` .. ``first + cfg.trials`` (see the module docstring)."""
    import torch
    from tqdm import tqdm

    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.types import Displacement

    sim = InsertionSimulator(part, task=task)
    iqn_config = planner.models.iqn[part.family].config
    ex = Examples([], [], [], [], [])
    frame_local = np.asarray(part.insertion_frame.position)
    for t in tqdm(range(first, first + cfg.trials), unit="trial", disable=not progress, desc="adapt: insertions"):
        seed = int(np.random.SeedSequence([cfg.seed, 0xADA7, t]).generate_state(1, np.uint64)[0] >> np.uint64(1))
        pose, depth = sim.table_view(seed)
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0xCA4D]))
        grasps = planner.candidates(rng, cfg.candidates)
        q_g = planner.score(depth, pose, grasps, stages=1)["q_g"]
        likely = np.flatnonzero(q_g.numpy() >= planner.config.min_quality)
        pick = int(rng.choice(likely)) if len(likely) else int(torch.argmax(q_g))
        batch = planner.batch(depth, pose, [grasps[pick]])
        from asmgrasp.models.batch import gdn_displacement

        with torch.no_grad():
            gdn_grasp, gdn_world, logvar = gdn_displacement(planner.models.gdn, batch)
        predicted = Displacement.of_row(gdn_world[0])
        if cfg.observe:  # the insertion the planner's --observe makes: corrected by the view of the held part
            from asmgrasp.planner.observe import Observer, estimate_json

            observer = Observer(sim, part, predicted, seed)
            r = sim.insert(grasps[pick], observer, seed)
            said = estimate_json(observer.last)["view"]
            ex.views = ex.views or {}
            ex.views[said] = ex.views.get(said, 0) + 1
        else:
            r = sim.insert(grasps[pick], predicted, seed)
        ex.trials += 1
        if not r.lifted or not r.inserted:
            continue
        ex.lifted += 1
        centre = pose.apply(np.asarray(part.geometric_center))[:2]
        frame = pose.apply(frame_local)[:2]
        spread = logvar.double() if iqn_config.spread and logvar is not None else None
        ex.patches.append(batch.masked_patch(torch.from_numpy((frame - centre)[None])))
        ex.vectors.append(batch.vector(iqn_config, gdn_grasp.double(), spread))
        seated, lateral = bool(r.best), float(r.error or 0.0)
        ex.labels.append(task.labels(np.array([1 if seated else 0]), np.array([lateral]), np.array([seated]))[0])
        ex.seated.append(seated)
        ex.lateral_mm.append(lateral * 1e3)
    return ex


def initial_net(task: Any, shipped: Any) -> Any:
    """The task's IQN: the shipped family IQN's architecture with the task's thresholds, its weights where their shapes fit."""
    from asmgrasp.models.nets import GraspNet

    config = replace(shipped.config, outputs=len(task.thresholds), thresholds=tuple(task.thresholds))
    net = GraspNet(config, shipped.cell)
    own = net.state_dict()
    for name, value in shipped.state_dict().items():
        if name in own and own[name].shape == value.shape:
            own[name] = value.clone()
    net.load_state_dict(own)
    return net


def train(net: Any, ex: Examples, cfg: AdaptConfig, count: int | None = None) -> dict[str, Any]:
    """Train ``net`` on the first ``count`` examples (all by default); the record of the epochs."""
    import torch

    n = len(ex.labels) if count is None else min(count, len(ex.labels))
    if n < 5:
        raise InputError(f"adapt collected {n} insertion(s) of lifted grasps; at least 5 are needed: give more --trials")
    patch = torch.cat(ex.patches[:n]).float()
    vector = torch.cat(ex.vectors[:n]).float()
    labels = torch.from_numpy(np.stack(ex.labels[:n])).float()
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x7EA1]))
    order = rng.permutation(n)
    held = max(1, round(cfg.holdout * n))
    val, fit = order[:held], order[held:]
    torch.manual_seed(cfg.seed)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    loss_fn = torch.nn.BCEWithLogitsLoss()

    def held_loss() -> float:
        net.eval()
        with torch.no_grad():
            return float(loss_fn(net(patch[val], vector[val]), labels[val]))

    best = (held_loss(), 0, {k: v.clone() for k, v in net.state_dict().items()})
    initial = best[0]
    for epoch in range(1, cfg.epochs + 1):
        net.train()
        for k in range(0, len(fit), cfg.batch):
            idx = fit[rng.permutation(len(fit))][: cfg.batch] if k == 0 else fit[k : k + cfg.batch]
            opt.zero_grad()
            loss = loss_fn(net(patch[idx], vector[idx]), labels[idx])
            loss.backward()
            opt.step()
        value = held_loss()
        if value < best[0]:
            best = (value, epoch, {k2: v.clone() for k2, v in net.state_dict().items()})
    net.load_state_dict(best[2])
    net.eval()
    return {"examples": n, "held_out": held, "held_loss_initial": initial, "held_loss": best[0], "best_epoch": best[1]}


def adapt(task_dir: str | Path, cfg: AdaptConfig, models_dir: str | None = None, progress: bool = True) -> dict[str, Any]:
    """Collect, train, write ``TASK_DIR/adapted/`` (see the module docstring); the record."""
    from asmgrasp.models.io import load_models, save_model
    from asmgrasp.planner.cascade import Planner
    from asmgrasp.planner.config import PlanConfig
    from asmgrasp.tasks.assembly import load_task, task_part

    task = load_task(task_dir)
    part = task_part(task_dir)
    models = load_models(models_dir)
    if part.family not in models.iqn:
        raise InputError(f"the models at {models.source!r} have no IQN for {part.family}s to adapt from")
    planner = Planner(models, part, PlanConfig(candidates=cfg.candidates))
    ex = collect(task, part, planner, cfg, progress)
    net = initial_net(task, models.iqn[part.family])
    record = train(net, ex, cfg)
    record.update(
        {
            "trials": ex.trials,
            "insertions": ex.lifted,
            "seated_rate": float(np.mean(ex.seated)) if ex.seated else math.nan,
            "lateral_mm_mean": float(np.mean(ex.lateral_mm)) if ex.lateral_mm else math.nan,
            "config": asdict(cfg),
            "views": ex.views,
            "from": f"{models.source}/iqn_{part.family}",
            "task": task.name,
        }
    )
    save_model(net, Path(task_dir) / "adapted", {"adapted": record})
    return record


def adapted_models(models: Any, task: Any) -> Any:
    """``models`` with the task's adapted IQN in place of its family's."""
    from dataclasses import replace as replaced

    from asmgrasp.models.io import load_model

    net = load_model(task.directory / "adapted", "iqn", task.family)
    return replaced(models, iqn={**models.iqn, task.family: net})
