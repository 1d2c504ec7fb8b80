"""How far the cascade is from what any model of the expected outcome could reach, on its own pool.

Runs ``asmgrasp evaluate`` for every family on novel parts of a fresh seed with the stronger honest
oracle: ``oracle_model`` takes the first ``--k`` of GQN's survivors (the pool the cascade ranks),
simulates each under ``--draws`` independent draws of the unknowns (density, friction, execution
error), picks the best mean graded success (the fraction of the family's IQN thresholds met) and
corrects by the mean displacement of those draws; ``oracle`` knows the executed draw. Every chosen
grasp is re-run under ``--floor-draws`` more draws, so each variant's GDN RMSE stands beside the
floor of the grasps it chose (what no predictor of those grasps can beat).

Writes ``--out``/<family>/ (metrics.json, report.md, figures) and prints one JSON line last.

    .venv/bin/python benchmarks/honest_oracle.py --parts 100 --trials 3 --seed 1216 --out runs/honest_oracle
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from asmgrasp.pipeline.evaluate import EvalConfig, evaluate

FAMILIES = ("bracket", "gear", "shape")
TASK = {"bracket": "error_mm_mean", "gear": "best_peg_mean", "shape": "best_slot_mean"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", type=int, default=10, help="novel parts per family (default 10)")
    ap.add_argument("--trials", type=int, default=2, help="placements per part (default 2)")
    ap.add_argument("--seed", type=int, default=1216, help="the evaluation seed (default 1216: no model was tuned on it)")
    ap.add_argument("--k", type=int, default=25, help="GQN survivors the oracles simulate (default 25)")
    ap.add_argument("--draws", type=int, default=4, help="independent draws per candidate for oracle_model (default 4)")
    ap.add_argument("--floor-draws", type=int, default=4, help="extra draws of each chosen grasp (default 4)")
    ap.add_argument("--models", default=None, help="a models directory (default: the shipped models)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--out", default="runs/honest_oracle")
    args = ap.parse_args()
    summary = {}
    for family in args.families.split(","):
        cfg = EvalConfig(
            family,
            args.parts,
            args.trials,
            args.seed,
            oracle_candidates=args.k,
            oracle_draws=args.draws,
            oracle_pool="survivors",
            floor_draws=args.floor_draws,
        )
        t0 = time.perf_counter()
        m = evaluate(cfg, args.models, Path(args.out) / family, args.workers)
        v = m["variants"]
        summary[family] = {
            "seconds": round(time.perf_counter() - t0, 1),
            "n": v["full"]["n"],
            "measure": m["measure"],
            "task_metric": TASK[family],
            **{
                name: {
                    "lift_rate": round(v[name]["lift_rate"], 3),
                    "metric": round(v[name][TASK[family]], 3),
                    "metric_ci": [round(x, 3) for x in v[name][TASK[family] + "_ci"]],
                    "measure_mean": round(v[name]["measure_mean"], 3),
                    "rmse_mm": round(v[name]["rmse_mm"], 2),
                    "floor_rmse_mm": round(v[name].get("floor_rmse_mm", float("nan")), 2),
                }
                for name in v
            },
            "full_vs_gqn_only": round(m["relative_improvement_full_vs_gqn_only"], 3),
            "full_vs_oracle_model": round(m["relative_gap_to_oracle_model"], 3),
            "paired_vs_full": m["paired_vs_full"],
        }
        s = summary[family]
        print(
            f"{family}: full {s['full']['metric']} (GDN RMSE {s['full']['rmse_mm']} mm, floor {s['full']['floor_rmse_mm']}), "
            f"oracle_model {s['oracle_model']['metric']}, oracle {s['oracle']['metric']}, gqn_only {s['gqn_only']['metric']}"
            f"  [{s['seconds']} s]",
            flush=True,
        )
    print(json.dumps({"config": vars(args), "families": summary}))


if __name__ == "__main__":
    main()
