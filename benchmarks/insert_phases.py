"""Where an insertion trial's time goes, phase by phase, per family (issue 40): the grasp trial it
begins with, then each attempt's carry, lowering, pushing (a bracket into its corner) and release.

For ``--parts`` novel parts per family (``EVAL_SEED_BASE + --seed``, never trained on) and
``--trials`` trials each, the shipped cascade plans the trial's grasp through the door
(:func:`asmgrasp.planner.run.plan`, not timed) and the part is inserted with its true displacement as
the estimate (the insertion's own physics), under the default noise. The insertion's grasp trial
(``run``) and its motions (``carry``, ``lower``, ``push``, ``release``: the public motions the tasks
call, wrapped on the simulator; a motion called inside another counts as the outer one's) are timed
as they run: for each, its steps per insertion, MuJoCo's own time per step (its profiler's
``mjTIMER_STEP``: the step without Python) and the rest per insertion (Python, NumPy, the checks,
and the free way's replayed chunks, :mod:`asmgrasp.sim.free_path`, which take no step).

Prints, last, one JSON line: per family ``insertions``, ``attempts`` (per insertion), ``ms``,
``steps`` and ``phases`` (per phase ``steps``, ``us_per_step_mujoco``, ``other_ms``, ``ms``, each per
insertion).

    taskset -c 1 .venv/bin/python benchmarks/insert_phases.py [--parts 6 --trials 6 --seed 556]
"""

from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import mujoco
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")

PHASES = ("run", "carry", "lower", "push", "release")
_STEP = mujoco.mjtTimer.mjTIMER_STEP


class _Phases:
    """An insertion simulator's grasp trial and motions wrapped: each outermost call's steps, wall
    time and MuJoCo step time added to ``sums`` (phase -> [steps, s, MuJoCo s])."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim
        self.sums: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
        self.depth = 0
        sim.run = self._wrap("run", sim.run)
        for name in PHASES[1:]:
            setattr(sim.motions, name, self._wrap(name, getattr(sim.motions, name)))

    def _wrap(self, name: str, fn: Any) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            scene = self.sim.scene
            self.depth += 1
            s0, t0, m0 = scene.steps, time.perf_counter(), scene.data.timer[_STEP].duration
            try:
                return fn(*args, **kwargs)
            finally:
                self.depth -= 1
                if self.depth == 0:  # the outermost call: a motion inside another is the outer one's
                    acc = self.sums[name]
                    acc[0] += scene.steps - s0
                    acc[1] += time.perf_counter() - t0
                    acc[2] += scene.data.timer[_STEP].duration - m0

        return call


def _family(family: str, parts: int, trials: int, seed: int, models: Any) -> dict[str, Any]:
    from asmgrasp.planner.run import plan
    from asmgrasp.planner.spec import PlanOptions
    from asmgrasp.sim.insert import InsertionSimulator

    sums: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
    count = attempts = 0
    wall = steps = 0.0
    bar = tqdm(total=parts * trials, desc=family, unit="insertion", file=sys.stderr)
    for p in range(parts):
        part = common.eval_part(family, seed, p)
        sim = InsertionSimulator(part)
        phases = _Phases(sim)
        for t in range(trials):
            trial = 1000 * p + t
            seen = sim.table_view(trial)
            grasp = plan(part, PlanOptions(), models=models, cell=models.cell, seed=trial, seen=seen).plan.best.grasp
            t0 = time.perf_counter()
            r = sim.insert(grasp, "true", trial)
            wall += time.perf_counter() - t0
            steps += r.steps
            attempts += len(r.attempts)
            count += 1
            bar.update()
        for name, acc in phases.sums.items():
            sums[name] = [a + b for a, b in zip(sums[name], acc, strict=True)]
    bar.close()
    rows = {}
    for name in PHASES:
        n_steps, seconds, mj = sums[name]
        rows[name] = {
            "steps": round(n_steps / count, 1),
            "us_per_step_mujoco": round(1e6 * mj / n_steps, 2) if n_steps else None,
            "other_ms": round(1e3 * (seconds - mj) / count, 3),
            "ms": round(1e3 * seconds / count, 3),
        }
    return {
        "insertions": count,
        "attempts": round(attempts / count, 2),
        "ms": round(1e3 * wall / count, 3),
        "steps": round(steps / count, 1),
        "phases": rows,
    }


def main() -> None:
    import torch

    from asmgrasp.models.io import load_models

    ap = common.parser(__doc__)
    common.add(
        ap,
        parts=(6, "novel parts per family (default 6)"),
        trials=(6, "trials per part (default 6)"),
        seed=(556, "the novel parts' seed offset (default 556)"),
        families="bracket,gear,shape",
    )
    args = ap.parse_args()
    torch.set_num_threads(1)
    models = load_models()
    report = {}
    for family in args.families.split(","):
        report[family] = _family(family, args.parts, args.trials, args.seed, models)
        print(family, report[family], flush=True)
    common.emit({"config": vars(args), "families": report})


if __name__ == "__main__":
    main()
