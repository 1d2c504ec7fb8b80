"""Insertion-trial throughput per family, on one core, against the grasp trial as the baseline.

A fixed, seeded mix: for each family, ``--parts`` parts and ``--grasps`` random grasps each (the
paper's sampler); every grasp runs as an insertion trial with the true displacement as the estimate
(grasp, carry, insert; grasps that do not lift end after the grasp, as in data collection), then as
a plain grasp trial. Prints, last, one JSON line with ``insertion_trials_per_s_per_core`` (an object
keyed by family), ``lifted_insertion_trials_per_s_per_core`` (the lifted ones alone),
``cost_vs_grasp`` (an insertion trial's time over the same grasp trial's), ``attempts_per_lifted``
and ``insert_ms_per_attempt``: a gear trial of six pegs restores the state after the grasp for each
peg instead of repeating the grasp.
Run: ``.venv/bin/python benchmarks/insertion_throughput.py [--parts 3 --grasps 20]``.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sampling import sample_grasps
    from asmgrasp.sim.trial import GraspSimulator

    parser = common.parser(__doc__)
    common.add(parser, parts=(3, "parts per family"))
    parser.add_argument("--grasps", type=int, default=20, help="grasps per part")
    args = parser.parse_args()
    out: dict[str, dict[str, float]] = {
        k: {}
        for k in (
            "insertion_trials_per_s_per_core",
            "lifted_insertion_trials_per_s_per_core",
            "cost_vs_grasp",
            "attempts_per_lifted",
            "insert_ms_per_attempt",
            "lift_rate",
        )
    }
    for family in ("gear", "bracket", "shape"):
        t_ins = t_grasp = t_lifted = t_attempts = 0.0
        trials = lifted = attempts = 0
        for index in range(args.parts):
            part = generate_part(FAMILIES[family], 2024, index)  # not timed: stage 1's cost
            t0 = time.perf_counter()
            ins = InsertionSimulator(part)
            grasp_sim = GraspSimulator(part)
            t_ins += time.perf_counter() - t0  # compile, once per part (as in data collection)
            for k, g in enumerate(sample_grasps(part, args.grasps, np.random.default_rng([9, index]))):
                seed = 1000 * index + k
                t0 = time.perf_counter()
                r = ins.insert(g, "true", seed)
                dt = time.perf_counter() - t0
                t_ins += dt
                t0 = time.perf_counter()
                grasp_sim.run(g, seed)
                t_grasp += time.perf_counter() - t0
                trials += 1
                if r.inserted:
                    lifted += 1
                    t_lifted += dt
                    attempts += len(r.attempts)
                    t_attempts += r.timings["insert"]
        out["insertion_trials_per_s_per_core"][family] = round(trials / t_ins, 1)
        out["lifted_insertion_trials_per_s_per_core"][family] = round(lifted / t_lifted, 1) if lifted else 0.0
        out["cost_vs_grasp"][family] = round(t_ins / t_grasp, 2)
        out["attempts_per_lifted"][family] = round(attempts / lifted, 2) if lifted else 0.0
        out["insert_ms_per_attempt"][family] = round(1e3 * t_attempts / attempts, 2) if attempts else 0.0
        out["lift_rate"][family] = round(lifted / trials, 3)
        print(family, {k: v[family] for k, v in out.items()}, flush=True)
    common.emit({"trials_per_family": args.parts * args.grasps, **out})


if __name__ == "__main__":
    main()
