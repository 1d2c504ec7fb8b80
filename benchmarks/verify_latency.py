"""The verification's latency beside the cascade's, and what halving its draws costs in outcome.

For ``--parts`` novel parts per family of seed 777 (each lying as trial i places it; the part's
simulators built beforehand, their compile not counted: a service keeps them per part), the full
cascade's plan, then its best K grasps checked under M draws each, three ways on the same plan:

* before: as before issue 26, every draw simulated one after another
  (``verified_plan(..., prune=False, workers=1)``);
* now: through the door every caller plans by (the variant ``verified`` of
  :class:`asmgrasp.planner.run.Planning`: draws ``--workers`` at a time on that many simulators in
  threads, a grasp dropped once it cannot win); it must choose as before;
* halving: the same door with ``verify_schedule="halving"`` (successive halving: one draw of every
  checked grasp, then the better half with twice the draws, until one is left): fewer insertions,
  a choice that may differ.

Each plan's total time (the cascade's and the check's) over the cascade plan's, per family: the
p50 ratio. Where halving chooses another grasp than now, both choices are executed in the trial's
own draw (which no verification sees), paired: the graded success (the fraction of the task's
thresholds met) of each, over every part (the same where the choice is the same). Prints, last,
one JSON line: per family the medians and largest times (ms), the ratios, the insertions
simulated, whether now chose as before, and halving's agreement and paired outcome.

    .venv/bin/python benchmarks/verify_latency.py [--parts 6] [--verify 4] [--verify-draws 4] [--workers 2]
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def main() -> None:
    import torch

    from asmgrasp.models.io import load_models
    from asmgrasp.pipeline.summary import bootstrap_ci
    from asmgrasp.planner.cascade import PlanConfig, Planner
    from asmgrasp.planner.run import Planning
    from asmgrasp.planner.spec import PlanOptions
    from asmgrasp.planner.verify import runners_up_for, verified_plan
    from asmgrasp.sim.insert import InsertionSimulator

    ap = common.parser(__doc__)
    common.add(
        ap,
        parts=(6, "novel parts per family (default 6)"),
        verify=(4, "K (default 4)"),
        verify_draws=(4, "M (default 4)"),
        workers=(common.cores(), "simulators in threads (default: the cores)"),
        families="bracket,gear,shape",
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    models = load_models()
    options = PlanOptions(verify=args.verify, verify_draws=args.verify_draws, verify_workers=args.workers)
    halving = replace(options, verify_schedule="halving")
    out: dict[str, dict[str, Any]] = {}
    for family in args.families.split(","):
        t: dict[str, list[float]] = {"cascade": [], "before": [], "now": [], "halving": []}
        simulated, halved, same, agree, paired = [], [], True, 0, []
        for i in range(args.parts):
            part = common.eval_part(family, 777, i)
            sim = InsertionSimulator(part)
            sim.replicas(args.workers)  # built beforehand, as the service keeps them
            planner = Planner(models, part, PlanConfig(runners_up=runners_up_for(args.verify)))
            seen = sim.table_view(i)
            run = Planning(planner, options, seed=i, seen=seen, simulator=sim)
            full = run.plan("full")
            # before: the full plan verified as before issue 26, every draw one after another. The door
            # has no such setting (pruning is the verification's own), so this reference arm times the
            # verification's stage itself: exempted by name in tests/test_benchmarks_layout.py.
            a = verified_plan(full, sim, i, args.verify, args.verify_draws, prune=False, workers=1)
            b = run.plan("verified")  # now: through the door, the same full plan's verification
            h = Planning(planner, halving, seed=i, seen=seen, simulator=sim).plan("verified")
            t["cascade"].append(full.timings_ms["total"])
            t["before"].append(full.timings_ms["total"] + a.timings_ms["verify"])
            t["now"].append(b.timings_ms["total"])
            t["halving"].append(h.timings_ms["total"])
            simulated.append(b.verification["simulated"] if b.verification else 0)
            halved.append(h.verification["simulated"] if h.verification else 0)
            same = same and a.best.index == b.best.index and a.estimate == b.estimate
            if h.best.index == b.best.index:
                agree += 1
                paired.append(0.0)
            else:  # both choices executed in the trial's own draw
                task = sim.task_def
                graded = [task.graded(sim.insert(p.best.grasp, p.estimate, i)) for p in (h, b)]
                paired.append(graded[0] - graded[1])
        p50 = {k: float(np.median(v)) for k, v in t.items()}
        out[family] = {
            **{f"{k}_median_ms": round(v, 1) for k, v in p50.items()},
            **{f"{k}_max_ms": round(max(t[k]), 1) for k in ("now", "halving")},
            "now_over_cascade": round(p50["now"] / p50["cascade"], 2),
            "halving_over_cascade": round(p50["halving"] / p50["cascade"], 2),
            "simulated_mean": round(float(np.mean(simulated)), 2),
            "halving_simulated_mean": round(float(np.mean(halved)), 2),
            "of": args.verify * args.verify_draws,
            "same_choice": same,
            "halving_same_choice": agree,
            "parts": args.parts,
            "halving_minus_now_graded": round(float(np.mean(paired)), 4),
            "halving_minus_now_graded_ci": [round(x, 4) for x in bootstrap_ci(np.asarray(paired))],
        }
        print(family, out[family], flush=True)
    common.emit({"config": vars(args), "families": out})


if __name__ == "__main__":
    main()
