"""Which ranking of GQN's survivors chooses grasps that insert? Paired, on novel parts of a dev seed.

Every trial: the part's pose, image and 1,000 candidates as ``evaluate`` draws them; GQN, GDN (its
estimate and predicted spread) and IQN score the candidates once; each ranking rule picks one of
GQN's survivors (the cascade's pool), and the pick is inserted on the trial's own draw, corrected by
GDN's estimate (rules that pick the same grasp share the simulation). Rules:

* ``full``: the cascade, Q_G x mean Q_I (the expected fraction of the task's thresholds met);
* ``pen<k>``: ``full`` x exp(-s / k mm), s = |GDN's predicted std of x, y, z| (a soft preference
  for grasps whose displacement GDN says it can tell);
* ``sure<p>``: ``full`` among the p% of survivors with the lowest s;
* ``confident``: the lowest s.

Reported per rule: the task's metric over inserted trials (the evaluation's), the insertion rate,
the mean graded success (fraction of thresholds met, 0 when not inserted) and the paired
difference of graded success to ``full`` with a 95% bootstrap interval.

    .venv/bin/python benchmarks/ranking.py --parts 50 --trials 2 --seed 4242
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

RULES = ("full", "pen1", "pen2", "pen4", "pen8", "sure10", "sure25", "sure50", "confident")


def picks(q_g: np.ndarray, grade: np.ndarray, s_mm: np.ndarray) -> dict[str, int]:
    """Each rule's pick (an index into the survivors, which are in Q_G order)."""
    full = q_g * grade
    out = {"full": int(np.argmax(full)), "confident": int(np.argmin(s_mm))}
    for k in (1, 2, 4, 8):
        out[f"pen{k}"] = int(np.argmax(full * np.exp(-s_mm / k)))
    for p in (10, 25, 50):
        cut = np.percentile(s_mm, p)
        masked = np.where(s_mm <= cut, full, -1.0)
        out[f"sure{p}"] = int(np.argmax(masked))
    return out


def run_part(args: tuple[str, int, int, int, str | None]) -> list[dict[str, Any]]:
    import torch

    from asmgrasp.models.io import load_models
    from asmgrasp.parts import FAMILIES as PART_FAMILIES
    from asmgrasp.parts import generate_part
    from asmgrasp.parts.registry import EVAL_SEED_BASE
    from asmgrasp.pipeline.config import EvalConfig
    from asmgrasp.pipeline.evaluate import trial_seed
    from asmgrasp.planner.cascade import PlanConfig, Planner
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.tasks import task_for
    from asmgrasp.types import Displacement, wrap_angle

    family, seed, index, trials, models_dir = args
    torch.set_num_threads(1)
    cfg = EvalConfig(family, 1, trials, seed)
    task = task_for(family)
    part = generate_part(PART_FAMILIES[family], EVAL_SEED_BASE + seed, index)
    planner = Planner(load_models(models_dir), part, PlanConfig())
    sim = InsertionSimulator(part)
    rows = []
    for t in range(trials):
        ts = trial_seed(cfg, index, t)
        pose, depth = sim.observe(ts)
        grasps = planner.candidates(np.random.default_rng(np.random.SeedSequence([ts, 0xCA4D])))
        out = planner.score(depth, pose, grasps, stages=3)
        keep = planner.survivors(out["q_g"]).numpy()
        q_g = out["q_g"].numpy()[keep]
        grade = out["q_i_mean"].numpy()[keep]
        s_mm = out["gdn_std"].numpy()[keep, :3].astype(float)
        s_mm = np.linalg.norm(s_mm, axis=1) * 1e3
        world = out["gdn_world"].numpy()[keep]
        chosen = picks(q_g, grade, s_mm)
        done: dict[int, dict[str, Any]] = {}
        for rule, j in chosen.items():
            if j not in done:
                d = world[j]
                est = Displacement(float(d[0]), float(d[1]), float(d[2]), wrap_angle(float(d[3])))
                r = sim.insert(grasps[int(keep[j])], est, ts)
                done[j] = {
                    "inserted": bool(r.inserted),
                    "lifted": bool(r.lifted),
                    "value": None if not r.inserted else float(r.best if task.metric.field == "best" else r.error * 1e3),
                    "graded": task.graded(r),
                    "s_mm": float(s_mm[j]),
                    "err_mm": float(np.linalg.norm(np.asarray(est.as_array()[:3]) - r.displacement.as_array()[:3]) * 1e3)
                    if r.lifted
                    else None,
                }
            rows.append({"rule": rule, "part": index, "trial": t, **done[j]})
    return rows


def ci(x: np.ndarray, seed: int = 0, n: int = 2000) -> list[float]:
    if not len(x):
        return [float("nan")] * 2
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), (n, len(x)))].mean(1)
    return [round(float(np.percentile(means, 2.5)), 4), round(float(np.percentile(means, 97.5)), 4)]


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    by = {(r["rule"], r["part"], r["trial"]): r for r in rows}
    keys = sorted({(r["part"], r["trial"]) for r in rows})
    out = {}
    for rule in RULES:
        sel = [by[(rule, *k)] for k in keys]
        vals = np.array([r["value"] for r in sel if r["inserted"]], float)
        g = np.array([r["graded"] for r in sel], float)
        g_full = np.array([by[("full", *k)]["graded"] for k in keys], float)
        both = [(by[(rule, *k)]["value"], by[("full", *k)]["value"]) for k in keys]
        diff = np.array([a - b for a, b in both if a is not None and b is not None], float)
        errs = np.array([r["err_mm"] for r in sel if r["err_mm"] is not None], float)
        out[rule] = {
            "metric": round(float(vals.mean()), 3) if len(vals) else None,
            "metric_ci": ci(vals),
            "inserted": round(float(np.mean([r["inserted"] for r in sel])), 3),
            "lifted": round(float(np.mean([r["lifted"] for r in sel])), 3),
            "graded": round(float(g.mean()), 4),
            "graded_vs_full": round(float((g - g_full).mean()), 4),
            "graded_vs_full_ci": ci(g - g_full),
            "metric_vs_full": round(float(diff.mean()), 3) if len(diff) else None,
            "metric_vs_full_ci": ci(diff),
            "gdn_rmse_mm": round(float(np.sqrt(np.mean(errs**2))), 2) if len(errs) else None,
            "predicted_std_mm": round(float(np.mean([r["s_mm"] for r in sel])), 2),
        }
    return out


def main() -> None:
    from asmgrasp.pool import init_worker, pool_context

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", type=int, default=6)
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--seed", type=int, default=4242, help="dev seed (default 4242; the README's evaluation uses others)")
    ap.add_argument("--families", default="bracket,gear,shape")
    ap.add_argument("--models", default=None)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    summary: dict[str, Any] = {"config": vars(args)}
    for family in args.families.split(","):
        t0 = time.perf_counter()
        jobs = [(family, args.seed, i, args.trials, args.models) for i in range(args.parts)]
        rows: list[dict[str, Any]] = []
        with pool_context().Pool(args.workers, initializer=init_worker) as pool:
            for i, part_rows in enumerate(pool.imap_unordered(run_part, jobs)):
                rows.extend(part_rows)
                print(f"\r{family}: {i + 1}/{len(jobs)} parts", end="", flush=True)
        print()
        summary[family] = {"seconds": round(time.perf_counter() - t0, 1), "trials": len(rows) // len(RULES), **summarise(rows)}
        for rule in RULES:
            print(family, rule, summary[family][rule])
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
