"""Grasp-trial throughput on a fixed, seeded mix of parts and grasps of all three families.

Runs the mix in one process, then split over two processes, and prints, last, one JSON line with
``trials_per_s_per_core`` (one process), ``ms_per_trial`` (compile, settle, render, grasp; compile
is amortised over the part's trials), ``us_per_step``, ``steps_per_trial``, ``lift_rate``,
``invalid_rate``, ``trials_per_s_2proc``, ``scaling`` (2-process over 1-process throughput) and
``step_share``: the share of MuJoCo's step time in the constraint solver, collision and integration.
The issue's target is 150 trials/s/core; the prototype recorded in docs/notes.md reached about 100.
Run: ``.venv/bin/python benchmarks/sim_throughput.py [--parts 4 --grasps 25]``.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")


_TIMERS = ("STEP", "CONSTRAINT", "POS_COLLISION", "ADVANCE")


def _work(job: tuple[str, int, int]) -> dict[str, float]:
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.sim.trial import GraspSimulator
    from asmgrasp.types import Grasp

    family, index, grasps = job
    part = generate_part(FAMILIES[family], 1234, index)  # not timed: stage 1's cost
    t0 = time.perf_counter()
    sim = GraspSimulator(part)
    rng = np.random.default_rng([7, index, len(family)])
    lo, hi = part.bbox
    totals = {"compile": sim.compile_s, "settle": 0.0, "render": 0.0, "grasp": 0.0, "steps": 0.0, "lifted": 0.0, "invalid": 0.0}
    totals.update({f"timer_{k}": 0.0 for k in _TIMERS})
    for k in range(grasps):
        g = rng.uniform(lo, hi) - part.geometric_center
        r = sim.run(Grasp(*g, float(rng.uniform(-math.pi / 2, math.pi / 2))), 1000 * index + k)
        for key in ("settle", "render", "grasp"):
            totals[key] += r.timings[key]
        totals["steps"] += r.steps
        totals["lifted"] += r.lifted
        totals["invalid"] += not r.valid
        for k in _TIMERS:  # MuJoCo's own profiler, summed over the trial's steps
            totals[f"timer_{k}"] += sim.data.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{k}")].duration
    totals["busy"] = time.perf_counter() - t0
    return totals


def _run(jobs: list[tuple[str, int, int]], processes: int) -> tuple[float, dict[str, float]]:
    t0 = time.perf_counter()
    if processes == 1:
        results = [_work(j) for j in jobs]
    else:
        with mp.get_context("fork").Pool(processes) as pool:
            results = pool.map(_work, jobs, chunksize=1)
    wall = time.perf_counter() - t0
    merged = {k: sum(r[k] for r in results) for k in results[0]}
    return wall, merged


def main() -> None:
    parser = common.parser(__doc__)
    common.add(parser, parts=(4, "parts per family"))
    parser.add_argument("--grasps", type=int, default=25, help="grasps per part")
    args = parser.parse_args()
    jobs = [(f, i, args.grasps) for f in ("bracket", "gear", "shape") for i in range(args.parts)]
    n = len(jobs) * args.grasps
    _, m = _run(jobs, 1)
    wall1 = m["busy"]  # simulation only (parts are generated outside the timer)
    wall2, _ = _run(jobs, 2)  # wall clock, pool start included
    physics = m["settle"] + m["grasp"]
    result = {
        "trials": n,
        "trials_per_s_per_core": round(n / wall1, 1),
        "ms_per_trial": {k: round(1e3 * m[k] / n, 3) for k in ("compile", "settle", "render", "grasp")},
        "us_per_step": round(1e6 * physics / m["steps"], 2),
        "steps_per_trial": round(m["steps"] / n, 1),
        "lift_rate": round(m["lifted"] / n, 3),
        "invalid_rate": round(m["invalid"] / n, 4),
        "trials_per_s_2proc": round(n / wall2, 1),
        "scaling": round(wall1 / wall2, 3),
        "step_share": {k.lower(): round(m[f"timer_{k}"] / m["timer_STEP"], 3) for k in _TIMERS[1:]},
    }
    common.emit(result)


if __name__ == "__main__":
    main()
