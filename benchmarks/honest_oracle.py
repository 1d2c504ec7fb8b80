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

import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from asmgrasp.pipeline.evaluate import evaluate
from benchmarks import common
from benchmarks.common import FAMILIES, TASK_METRIC


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, parts=10, trials=2, seed=(1216, "the evaluation seed (default 1216: no model was tuned on it)"))
    ap.add_argument("--k", type=int, default=25, help="GQN survivors the oracles simulate (default 25)")
    ap.add_argument("--draws", type=int, default=4, help="independent draws per candidate for oracle_model (default 4)")
    common.add(ap, floor_draws=4, models=None, families=",".join(FAMILIES), workers=0, out="runs/honest_oracle")
    args = ap.parse_args()
    summary = {}
    for family in common.families(args):
        cfg = common.eval_config(
            args, family, "floor_draws", oracle_candidates=args.k, oracle_draws=args.draws, oracle_pool="survivors"
        )
        t0 = time.perf_counter()
        m = evaluate(cfg, args.models, Path(args.out) / family, args.workers)
        v = m["variants"]
        summary[family] = {
            "seconds": round(time.perf_counter() - t0, 1),
            "n": v["full"]["n"],
            "measure": m["measure"],
            "task_metric": TASK_METRIC[family],
            **{name: common.variant_row(v[name], TASK_METRIC[family], "measure_mean", "rmse_mm", "floor_rmse_mm") for name in v},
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
    common.emit({"config": vars(args), "families": summary})


if __name__ == "__main__":
    main()
