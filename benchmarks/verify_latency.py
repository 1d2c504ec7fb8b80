"""The verification's latency: the time ``verified_plan`` takes to check the full cascade's best K
grasps under M draws each (K x M insertion trials), per family, on ``--parts`` novel parts of seed
777 (each lying as trial i places it), one thread, the part's simulator built beforehand (its
compile not counted). Prints, last, one JSON line: per family the median and the largest time (ms).

    .venv/bin/python benchmarks/verify_latency.py [--parts 6] [--verify 4] [--verify-draws 4]
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np


def main() -> None:
    import torch

    from asmgrasp.models.io import load_models
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.parts.registry import EVAL_SEED_BASE
    from asmgrasp.planner.cascade import PlanConfig, Planner
    from asmgrasp.planner.verify import runners_up_for, verified_plan
    from asmgrasp.sim.insert import InsertionSimulator

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", type=int, default=6, help="novel parts per family (default 6)")
    ap.add_argument("--verify", type=int, default=4, help="K (default 4)")
    ap.add_argument("--verify-draws", type=int, default=4, help="M (default 4)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    models = load_models()
    out: dict[str, dict[str, float]] = {}
    for family in ("bracket", "gear", "shape"):
        times = []
        for i in range(args.parts):
            part = generate_part(FAMILIES[family], EVAL_SEED_BASE + 777, i)
            sim = InsertionSimulator(part)
            pose, depth = sim.observe(i)
            planner = Planner(models, part, PlanConfig(runners_up=runners_up_for(args.verify)))
            plan = planner.plan(depth, pose, "full", np.random.default_rng(i))
            times.append(verified_plan(plan, sim, i, args.verify, args.verify_draws).timings_ms["verify"])
        out[family] = {"median_ms": round(float(np.median(times))), "max_ms": round(max(times))}
        print(family, out[family], flush=True)
    print(json.dumps({"config": vars(args), "families": out}))


if __name__ == "__main__":
    main()
