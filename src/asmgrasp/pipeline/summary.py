"""The evaluation's statistics: per variant its lift rate, displacement errors and the task's
measure with 95% percentile-bootstrap intervals, the paired differences against ``full``, and the
relative improvements and gaps to the oracles (the ``metrics.json`` of ``asmgrasp evaluate``)."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from asmgrasp.pipeline.config import EvalConfig, eval_cells
from asmgrasp.planner.spec import SPECS
from asmgrasp.tasks import task_for


def _bootstrap(values: np.ndarray, stat: Any, rng: np.random.Generator, count: int) -> list[float]:
    if not len(values):
        return [math.nan, math.nan]
    idx = rng.integers(0, len(values), (count, len(values)))
    stats = np.array([stat(values[i]) for i in idx])
    return [float(np.nanpercentile(stats, 2.5)), float(np.nanpercentile(stats, 97.5))]


def bootstrap_ci(values: np.ndarray, stat: Any = np.mean, count: int = 1000, seed: int = 0) -> list[float]:
    """The 95% percentile-bootstrap interval of ``stat`` over ``values``."""
    return _bootstrap(np.asarray(values, dtype=float), stat, np.random.default_rng(seed), count)


def summarise(cfg: EvalConfig, rows: list[dict[str, Any]]) -> dict[str, Any]:
    rng_seed = cfg.seed
    cell, world = eval_cells(cfg)
    out: dict[str, Any] = {
        "family": cfg.family,
        "config": asdict(cfg),
        "cell": {"assumed": cell.summary(), "world": world.summary()},
        "variants": {},
    }
    metric = task_for(cfg.family).metric
    task = metric.key
    for v in SPECS:
        sel = [r for r in rows if r["variant"] == v]
        if not sel:
            continue
        lifted = np.array([r["lifted"] for r in sel], float)
        err_mm = np.array([r["err_mm"] for r in sel if r["err_mm"] is not None], float)
        err_deg = np.array([r["err_deg"] for r in sel if r["err_deg"] is not None], float)
        ins = [r for r in sel if r["inserted"]]

        def rms(x: np.ndarray) -> float:
            return float(np.sqrt(np.mean(x**2))) if len(x) else math.nan

        res: dict[str, Any] = {
            "n": len(sel),
            "n_inserted": len(ins),
            "lift_rate": float(lifted.mean()) if len(sel) else math.nan,
            "lift_rate_ci": bootstrap_ci(lifted, np.mean, cfg.bootstrap, rng_seed),
            "rmse_mm": rms(err_mm),
            "rmse_mm_ci": bootstrap_ci(err_mm, rms, cfg.bootstrap, rng_seed),
            "rmse_deg": rms(err_deg),
            "rmse_deg_ci": bootstrap_ci(err_deg, rms, cfg.bootstrap, rng_seed),
        }
        floor = np.array([r["floor_var_mm2"] for r in sel if r.get("floor_var_mm2") is not None], float)
        if len(floor):
            res["floor_rmse_mm"] = float(np.sqrt(floor.mean()))  # no model of these grasps could do better
            res["floor_n"] = len(floor)
        b = np.array([r[metric.field] for r in ins], float)
        res.update(
            {
                task: float(b.mean()) if len(b) else math.nan,
                task.replace("mean", "std"): float(b.std()) if len(b) else math.nan,
            }
        )
        res[f"{task}_ci"] = bootstrap_ci(b, np.mean, cfg.bootstrap, rng_seed)
        res.update(task_for(cfg.family).summary_extra(b))
        m = np.array([r["measure"] for r in ins], float)
        res["measure_mean"] = float(m.mean()) if len(m) else math.nan
        out["variants"][v] = res
    full, base, oracle, model = (
        out["variants"].get(k, {}).get("measure_mean", math.nan) for k in ("full", "gqn_only", "oracle", "oracle_model")
    )
    out["measure"] = metric.measure
    out["relative_improvement_full_vs_gqn_only"] = (full - base) / base if base and not math.isnan(base) else math.nan
    out["paper_relative_improvement"] = task_for(cfg.family).paper_improvement
    out["paired_vs_full"] = _paired(cfg, rows)
    out["gap_to_oracle"] = full - oracle
    out["gap_to_oracle_model"] = full - model
    out["relative_gap_to_oracle_model"] = (full - model) / model if model and not math.isnan(model) else math.nan
    out["relative_improvement"] = {
        v: (out["variants"][v]["measure_mean"] - base) / base if base and not math.isnan(base) else math.nan
        for v in out["variants"]
    }
    return out


def _paired(cfg: EvalConfig, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per variant, the mean paired difference of the measure against ``full`` (variant - full, over
    the trials where both inserted) with its 95% bootstrap interval."""
    by = {(r["variant"], r["part"], r["trial"]): r for r in rows}
    out = {}
    for v in SPECS:
        if v == "full" or not any(r["variant"] == v for r in rows):
            continue
        d = [
            by[(v, p, t)]["measure"] - r["measure"]
            for (w, p, t), r in by.items()
            if w == "full" and (v, p, t) in by and r["inserted"] and by[(v, p, t)]["inserted"]
        ]
        x = np.array(d, float)
        out[v] = {
            "n": len(x),
            "mean": float(x.mean()) if len(x) else math.nan,
            "ci": bootstrap_ci(x, np.mean, cfg.bootstrap, cfg.seed),
        }
    return out
