"""How many of the cascade's best grasps to check in simulation, under how many draws? Paired, dev seed.

Every trial (the pose, image and candidates ``evaluate`` draws): the cascade ranks GQN's survivors by
expected success; its best 16 are each simulated under 4 independent draws of the unknowns (density,
friction, execution error; never the trial's own draw); for every K in {2, 4, 8, 16} and M in
{1, 2, 4} the verification (:func:`asmgrasp.planner.verify.verify`'s rule on the first K grasps and
the first M draws) picks a grasp, corrected by the mean displacement of its lifted draws, and the
pick is inserted on the trial's own draw. ``k8m4_gdn`` is K = 8, M = 4's pick corrected by GDN's
estimate instead. Reported per rule: the task's metric over inserted trials, the insertion and lift
rates, the mean graded success and its paired difference to ``full`` (95% bootstrap interval), the
estimate's RMSE, and the simulations per trial.

    .venv/bin/python benchmarks/verified.py --parts 75 --trials 2 --seed 4242
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

KS = (2, 4, 8, 16)
MS = (1, 2, 4)
RULES = ("full", *(f"k{k}m{m}" for k in KS for m in MS), "k8m4_gdn")


def run_part(args: tuple[str, int, int, int, str | None]) -> list[dict[str, Any]]:
    import torch

    from asmgrasp.models.io import load_models
    from asmgrasp.parts import FAMILIES as PART_FAMILIES
    from asmgrasp.parts import generate_part
    from asmgrasp.parts.registry import EVAL_SEED_BASE
    from asmgrasp.pipeline.config import EvalConfig
    from asmgrasp.pipeline.evaluate import trial_seed
    from asmgrasp.planner.cascade import PlanConfig, Planner
    from asmgrasp.planner.verify import VERIFY_REDRAW, ExpectedOutcome, mean_displacement
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.tasks import task_for

    family, seed, index, trials, models_dir = args
    torch.set_num_threads(1)
    cfg = EvalConfig(family, 1, trials, seed)
    task = task_for(family)
    part = generate_part(PART_FAMILIES[family], EVAL_SEED_BASE + seed, index)
    planner = Planner(load_models(models_dir), part, PlanConfig(runners_up=max(KS) - 1))
    sim = InsertionSimulator(part)
    rows = []
    for t in range(trials):
        ts = trial_seed(cfg, index, t)
        pose, depth = sim.observe(ts)
        grasps = planner.candidates(np.random.default_rng(np.random.SeedSequence([ts, 0xCA4D])))
        plan = planner.plan(depth, pose, "full", grasps=grasps)
        ranked = [plan.best, *plan.runners_up]
        sims = [[sim.insert(s.grasp, "true", ts, redraw=VERIFY_REDRAW + j) for j in range(max(MS))] for s in ranked]
        chosen: dict[str, tuple[int, Any]] = {"full": (0, plan.estimate)}
        for k in KS:
            for m in MS:
                outs = []
                for i in range(min(k, len(ranked))):
                    o = sims[i][:m]
                    lifted = [x.displacement for x in o if x.lifted]
                    ms = [task.measure(x) for x in o if x.inserted]
                    outs.append(
                        ExpectedOutcome(
                            float(np.mean([task.graded(x) for x in o])),
                            len(lifted) / m,
                            float(np.mean(ms)) if ms else float("inf"),
                            mean_displacement(lifted) if lifted else o[0].displacement,
                            m,
                        )
                    )
                best = min(range(len(outs)), key=lambda i: outs[i].key(i))
                chosen[f"k{k}m{m}"] = (best, outs[best].displacement)
        j8 = chosen["k8m4"][0]
        chosen["k8m4_gdn"] = (j8, ranked[j8].displacement)
        done: dict[tuple[Any, ...], dict[str, Any]] = {}
        for rule, (j, est) in chosen.items():
            key = (j, *est.as_array().round(9).tolist())
            if key not in done:
                r = sim.insert(ranked[j].grasp, est, ts)
                done[key] = {
                    "inserted": bool(r.inserted),
                    "lifted": bool(r.lifted),
                    "value": None if not r.inserted else float(r.best if task.metric.field == "best" else r.error * 1e3),
                    "graded": task.graded(r),
                    "err_mm": float(np.linalg.norm(est.as_array()[:3] - r.displacement.as_array()[:3]) * 1e3)
                    if r.lifted
                    else None,
                }
            rows.append({"rule": rule, "part": index, "trial": t, "rank": j, **done[key]})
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
        errs = np.array([r["err_mm"] for r in sel if r["err_mm"] is not None], float)
        k, m = (8, 4) if rule == "k8m4_gdn" else (0, 0)
        if rule.startswith("k") and rule != "k8m4_gdn":
            k, m = (int(x) for x in rule[1:].split("m"))
        out[rule] = {
            "metric": round(float(vals.mean()), 3) if len(vals) else None,
            "metric_ci": ci(vals),
            "inserted": round(float(np.mean([r["inserted"] for r in sel])), 3),
            "lifted": round(float(np.mean([r["lifted"] for r in sel])), 3),
            "graded": round(float(g.mean()), 4),
            "graded_vs_full": round(float((g - g_full).mean()), 4),
            "graded_vs_full_ci": ci(g - g_full),
            "rmse_mm": round(float(np.sqrt(np.mean(errs**2))), 2) if len(errs) else None,
            "mean_rank": round(float(np.mean([r["rank"] for r in sel])), 2),
            "simulations": k * m,
        }
    return out


def main() -> None:
    from asmgrasp.pool import init_worker, pool_context

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", type=int, default=4)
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
            print(family, rule, summary[family][rule], flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
