"""Grasp-trial throughput on a fixed, seeded mix of parts and grasps of all three families, and
the same parts and grasps in two reference trials beside it (issue 40).

Runs the mix in one process, alternated with the references (``benchmarks/reference_trial.py``:
PyBullet 3.2.7 at 480 Hz, the paper's engine and rate, and plain MuJoCo) part by part: project,
references, then references, project, and so on, over ``--rounds`` rounds (a day's load drifts
within a run: alternating by parts lets it fall on all three alike); then the mix split over two
processes. Prints, last, one JSON line with ``trials_per_s_per_core`` (one process; the rounds'
median), ``ms_per_trial`` (compile, settle, render, grasp; compile is amortised over the part's
trials), ``us_per_step``, ``steps_per_trial``, ``lift_rate``, ``invalid_rate``,
``trials_per_s_2proc``, ``scaling`` (2-process over 1-process throughput), ``step_share`` (the share
of MuJoCo's step time in the constraint solver, collision and integration), ``steps_only_ms_per_trial`` (MuJoCo's own
time in ``mj_step`` per trial, its profiler's), ``ceiling_vs_pybullet`` and ``ceiling_vs_mujoco``
(the ratios the project's trial would reach if it cost only those steps: no Python, no rendering,
no model building; a floor of the trial's time for its steps and settings), ``reference`` (for
``pybullet_480hz`` and ``mujoco_plain``: their
``trials_per_s``, ``lift_rate``, ``ms_per_trial``, ``build_ms_per_trial``, ``steps_per_trial`` and
``us_per_step``, the trials' time over their steps; the rounds' medians), and ``ratio_vs_pybullet`` and ``ratio_vs_mujoco``: the
project's trials/s over each reference's (null for PyBullet when it is not installed: then one line
on stderr says so).

What is timed, on both sides, is building each part's model (the project's: its simulator, compile,
camera and footprint) and every trial of it, each trial's reset and settle included (every trial
drops and settles its part). The project's trial also renders its depth image (``render``); the
references render none. Generating the parts, drawing the grasps and connecting to PyBullet are not
timed. The issue's targets: 150 trials/s/core (the prototype in docs/notes.md reached about 100);
since issue 40, 7x PyBullet at 480 Hz and 3x plain MuJoCo, measured in one run.
Run: ``taskset -c 1 .venv/bin/python benchmarks/sim_throughput.py [--parts 4 --grasps 25 --rounds 2]``.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common, reference_trial

os.environ.setdefault("OMP_NUM_THREADS", "1")


_TIMERS = ("STEP", "CONSTRAINT", "POS_COLLISION", "ADVANCE")


def part_and_grasps(family: str, index: int, grasps: int) -> tuple[Any, list[Any]]:
    """Part ``index`` of ``family`` and its seeded random grasps (not timed: stage 1's cost)."""
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.types import Grasp

    part = generate_part(FAMILIES[family], 1234, index)
    rng = np.random.default_rng([7, index, len(family)])
    lo, hi = part.bbox
    out = []
    for _ in range(grasps):
        g = rng.uniform(lo, hi) - part.geometric_center
        out.append(Grasp(*g, float(rng.uniform(-math.pi / 2, math.pi / 2))))
    return part, out


def _work(job: tuple[str, int, int]) -> dict[str, float]:
    from asmgrasp.sim.trial import GraspSimulator

    family, index, grasps = job
    part, chosen = part_and_grasps(family, index, grasps)
    t0 = time.perf_counter()
    sim = GraspSimulator(part)
    totals = {"compile": sim.compile_s, "settle": 0.0, "render": 0.0, "grasp": 0.0, "steps": 0.0, "lifted": 0.0, "invalid": 0.0}
    totals.update({f"timer_{k}": 0.0 for k in _TIMERS})
    for k, grasp in enumerate(chosen):
        r = sim.run(grasp, 1000 * index + k)
        for key in ("settle", "render", "grasp"):
            totals[key] += r.timings[key]
        totals["steps"] += r.steps
        totals["lifted"] += r.lifted
        totals["invalid"] += not r.valid
        for t in _TIMERS:  # MuJoCo's own profiler, summed over the trial's steps
            totals[f"timer_{t}"] += sim.data.timer[getattr(mujoco.mjtTimer, f"mjTIMER_{t}")].duration
    totals["busy"] = time.perf_counter() - t0
    return totals


def _reference_part(engine: str, part: Any, grasps: list[Any], seed: int) -> dict[str, float]:
    """Build ``engine``'s reference model of ``part`` and run a trial of each grasp (placements drawn
    from ``seed``): ``busy`` (build and trials, s), ``build`` (s), ``lifted`` and ``steps``."""
    from asmgrasp.cell import default_cell
    from asmgrasp.sim.config import SimConfig

    cell, rng = default_cell(), np.random.default_rng([0x40, seed])
    push = (cell.robot.push_xy, cell.robot.push_z)
    pb = reference_trial.pb
    client = pb.connect(pb.DIRECT) if engine == "pybullet_480hz" else -1  # not timed
    try:
        with tempfile.TemporaryDirectory(prefix="asmgrasp_reference_") as folder:
            t0 = time.perf_counter()
            if client >= 0:
                sim: Any = reference_trial.PyBullet480(part, cell.gripper, *push, client, folder)
            else:
                sim = reference_trial.MujocoPlain(part, cell.gripper, *push)
            build = time.perf_counter() - t0
            results = [reference_trial.trial(sim, part, g, rng, cell.gripper, SimConfig()) for g in grasps]
            busy = time.perf_counter() - t0
    finally:
        if client >= 0:
            pb.disconnect(physicsClientId=client)
    return {"busy": busy, "build": build, "lifted": sum(r[0] for r in results), "steps": sum(r[1] for r in results)}


def _round(jobs: list[tuple[str, int, int]], engines: list[str], flip: bool) -> dict[str, dict[str, float]]:
    """One round: part by part, the project's trials and each reference's, in turn (the order reversed
    every other part, and every other round with ``flip``), so that the machine's drift falls on all
    of them alike; each one's totals over the parts."""
    runs: dict[str, list[dict[str, float]]] = {e: [] for e in ["project", *engines]}
    for k, job in enumerate(jobs):
        order = ["project", *engines]
        if (k + flip) % 2:
            order.reverse()
        for name in order:
            if name == "project":
                runs[name].append(_work(job))
            else:
                part, chosen = part_and_grasps(*job)
                runs[name].append(_reference_part(name, part, chosen, 1000 * job[1] + len(job[0])))
    return {name: {key: sum(r[key] for r in rs) for key in rs[0]} for name, rs in runs.items()}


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
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the project's trials and the references', alternated")
    args = parser.parse_args()
    jobs = [(f, i, args.grasps) for f in ("bracket", "gear", "shape") for i in range(args.parts)]
    n = len(jobs) * args.grasps
    engines, missing = reference_trial.engines()
    if missing:
        print(missing, file=sys.stderr)
    # one process: part by part, project, references, then references, project, ...; the rounds' medians
    rounds = [_round(jobs, engines, flip=r % 2 == 1) for r in range(args.rounds)]
    project = [r["project"] for r in rounds]
    references = {e: [r[e] for r in rounds] for e in engines}
    m = {k: statistics.median(r[k] for r in project) for k in project[0]}
    wall1 = m["busy"]  # simulation only (parts are generated outside the timer)
    wall2, _ = _run(jobs, 2)  # wall clock, pool start included
    physics = m["settle"] + m["grasp"]
    result: dict[str, Any] = {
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
    result["reference"] = {e: _reference_row(runs, n) for e, runs in references.items()}
    for key, engine in (("ratio_vs_pybullet", "pybullet_480hz"), ("ratio_vs_mujoco", "mujoco_plain")):
        runs = references.get(engine)  # the same trials: the ratio of the times is that of the trials/s
        result[key] = round(statistics.median(r["busy"] for r in runs) / wall1, 2) if runs else None
    # the ceiling: the project's trials costing only MuJoCo's own step time (the rounds' median)
    steps_only = statistics.median(r["timer_STEP"] for r in project)
    result["steps_only_ms_per_trial"] = round(1e3 * steps_only / n, 3)
    for key, engine in (("ceiling_vs_pybullet", "pybullet_480hz"), ("ceiling_vs_mujoco", "mujoco_plain")):
        runs = references.get(engine)
        result[key] = round(statistics.median(r["busy"] for r in runs) / steps_only, 2) if runs else None
    common.emit(result)


def _reference_row(runs: list[dict[str, float]], n: int) -> dict[str, float]:
    """A reference's medians over the rounds: trials/s (build and trials timed), lift rate, steps."""
    busy = statistics.median(r["busy"] for r in runs)
    return {
        "trials_per_s": round(n / busy, 1),
        "lift_rate": round(runs[0]["lifted"] / n, 3),
        "ms_per_trial": round(1e3 * busy / n, 3),
        "build_ms_per_trial": round(1e3 * statistics.median(r["build"] for r in runs) / n, 3),
        "steps_per_trial": round(runs[0]["steps"] / n, 1),
        "us_per_step": round(1e6 * (busy - statistics.median(r["build"] for r in runs)) / runs[0]["steps"], 2),
    }


if __name__ == "__main__":
    main()
