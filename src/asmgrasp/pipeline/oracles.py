"""The evaluation's two oracles, registered as specs (``needs = "truth"``: they simulate the
trial's own unknowns, so no planner can be one): what is reachable at all, and what a perfect
model of the expected outcome reaches (see :mod:`asmgrasp.pipeline.evaluate`).

Both choose among the same pool of the trial's candidates (:func:`oracle_pool`: the first
``oracle_candidates`` sampled, or GQN's first survivors), computed once per trial.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from asmgrasp.pipeline.config import EvalConfig
from asmgrasp.pipeline.trials import Trial, floor_variance, outcome, trial_row
from asmgrasp.planner.spec import PlanSpec, register_spec
from asmgrasp.planner.verify import verify

if TYPE_CHECKING:
    from asmgrasp.planner.run import Planning

#: The redraw index of the independent draw ``oracle_model`` simulates (any fixed number); with
#: ``oracle_draws`` M it takes M consecutive indices from here.
ORACLE_MODEL_REDRAW = 1


def oracle_pool(cfg: EvalConfig, planner: Any, depth: np.ndarray, pose: Any, grasps: list[Any]) -> list[tuple[int, Any]]:
    """oracle_model's and oracle's K candidates with their indices: the first K sampled, or GQN's
    first K survivors (:meth:`Planner.survivors`: the pool the cascade ranks, best Q_G first)."""
    if cfg.oracle_pool == "candidates":
        return list(enumerate(grasps[: cfg.oracle_candidates]))
    keep = planner.survivors(planner.score(depth, pose, grasps, stages=1)["q_g"])
    return [(int(i), grasps[int(i)]) for i in keep[: cfg.oracle_candidates]]


def oracle_model_pick(cfg: EvalConfig, sim: Any, pool: list[tuple[int, Any]], seed: int) -> tuple[Any, Any]:
    """oracle_model's grasp and estimate: the pool's best by its outcome under independent draws."""
    if cfg.oracle_draws > 1:  # a perfect model of the expected outcome (the verification's choice)
        v = verify(sim, [g for _, g in pool], seed, cfg.noise, cfg.oracle_draws, ORACLE_MODEL_REDRAW, [k for k, _ in pool])
        return v.grasp, v.estimate
    best: tuple[Any, Any, Any] | None = None
    for k, g in pool:  # the oracle: one draw, lifted first, then the measure
        m = sim.insert(g, "true", seed, cfg.noise, redraw=ORACLE_MODEL_REDRAW)
        key = (0 if m.lifted else 1, outcome(cfg.family, m), k)
        if best is None or key < best[0]:
            best = (key, g, m.displacement)
    assert best is not None
    return best[1], best[2]


@dataclass(frozen=True)
class OracleModel(PlanSpec):
    """``oracle_model``: the pool's best under independent draws, executed on the trial's own draw
    corrected by the simulated displacement."""

    def row(self, trial: Trial, run: Planning) -> dict[str, Any]:
        cfg, sim, seed = trial.cfg, trial.sim, trial.seed
        g, estimate = oracle_model_pick(cfg, sim, _pool(trial, run), seed)
        row = trial_row(cfg.family, self.name, trial.index, trial.t, seed, g, estimate, sim.insert(g, estimate, seed, cfg.noise))
        if cfg.floor_draws:
            row["floor_var_mm2"] = floor_variance(sim, row, seed, cfg)
        return row


@dataclass(frozen=True)
class Oracle(PlanSpec):
    """``oracle``: each of the pool simulated on the trial's own draw with the true displacement,
    the truly best kept (lifted first, then the task's measure)."""

    def row(self, trial: Trial, run: Planning) -> dict[str, Any]:
        cfg, sim, seed = trial.cfg, trial.sim, trial.seed
        best = None
        for k, g in _pool(trial, run):
            r = sim.insert(g, "true", seed, cfg.noise)
            key = (0 if r.lifted else 1, outcome(cfg.family, r), k)
            if best is None or key < best[0]:
                best = (key, g, r)
        assert best is not None
        _, g, r = best
        return trial_row(cfg.family, self.name, trial.index, trial.t, seed, g, r.displacement, r)


def _pool(trial: Trial, run: Planning) -> list[tuple[int, Any]]:
    """The trial's oracle pool, computed once for both oracles."""
    if trial.oracle_pool is None:
        trial.oracle_pool = oracle_pool(trial.cfg, run.planner, run.depth, run.pose, run.grasps)
    return trial.oracle_pool


ORACLE_MODEL = register_spec(
    OracleModel(
        "oracle_model",
        "the pool's best under independent draws of the unknowns (a perfect model of the outcome)",
        needs="truth",
        colour="#a6d96a",
    )
)
ORACLE = register_spec(
    Oracle("oracle", "the pool's truly best on the trial's own draw (an upper bound)", needs="truth", colour="#1a9641")
)
