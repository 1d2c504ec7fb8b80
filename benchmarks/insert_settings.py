"""Paired check of cheaper insertion settings against the settings they replace, on novel parts.

For ``--parts`` novel parts per family (seed EVAL_SEED_BASE + 555, never trained on) and
``--trials`` trials each, the shipped cascade plans the trial's grasp (through
:func:`asmgrasp.planner.run.plan`) and the part is inserted with its true displacement as the
estimate (the insertion's own physics, not GDN's error), under the default noise, once with the
reference settings (by default ``InsertConfig(until_still=False, retreat_speed=0.1)``: the fingers
open for 0.15 s, the hand rises 3 cm at 0.1 m/s, the part settles for 0.2 s; ``--reference ''``:
the defaults) and once with the candidate (the defaults: the opening ends once the fingers let go,
the hand rises at 0.3 m/s, the settling ends once the part is still; ``--candidate`` changes more).
The same trial seed gives both the same draw.
Per family it prints the share of trials with the same outcome (the task's best threshold met),
the mean paired difference of the graded success and of the task's measure with 95% bootstrap
intervals, and the simulation steps and time per insertion of each. Prints one JSON line last.

    .venv/bin/python benchmarks/insert_settings.py [--parts 10 --trials 10] [--reference '' --candidate clearance=0.0015]
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def _paired_ci(diff: np.ndarray) -> list[float]:
    from asmgrasp.pipeline.summary import bootstrap_ci

    return [round(x, 4) for x in bootstrap_ci(diff, count=2000)] if len(diff) else [math.nan, math.nan]


def _settings(text: str) -> dict[str, Any]:
    """InsertConfig fields from ``KEY=VALUE,...`` (each value of its field's type)."""
    from dataclasses import fields

    from asmgrasp.sim.insert_config import InsertConfig

    kinds = {f.name: f.type for f in fields(InsertConfig)}
    out: dict[str, Any] = {}
    for key, value in (kv.split("=") for kv in text.split(",") if kv):
        kind = kinds[key]
        out[key] = bool(float(value)) if kind in ("bool", bool) else int(value) if kind in ("int", int) else float(value)
    return out


def _family(
    family: str, parts: int, trials: int, models: Any, candidate: dict[str, Any], reference: dict[str, Any]
) -> dict[str, object]:
    from asmgrasp.planner.run import plan
    from asmgrasp.planner.spec import PlanOptions
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.insert_config import InsertConfig
    from asmgrasp.tasks import task_for

    task = task_for(family)
    rows = []
    for p in range(parts):
        part = common.eval_part(family, 555, p)
        sims = {
            "reference": InsertionSimulator(part, insert_config=InsertConfig(**reference)),
            "candidate": InsertionSimulator(part, insert_config=InsertConfig(**candidate)),
        }
        for t in range(trials):
            seed = 1000 * p + t
            seen = sims["reference"].table_view(seed)
            grasp = plan(part, PlanOptions(), models=models, cell=models.cell, seed=seed, seen=seen).plan.best.grasp
            row: dict[str, object] = {}
            for name, sim in sims.items():
                t0 = time.perf_counter()
                r = sim.insert(grasp, "true", seed)
                row[name] = (r, time.perf_counter() - t0)
            rows.append(row)
    out: dict[str, object] = {"insertions": len(rows)}
    ref = [row["reference"][0] for row in rows]  # type: ignore[index]
    cand = [row["candidate"][0] for row in rows]  # type: ignore[index]
    inserted = [i for i, r in enumerate(ref) if r.lifted]
    out["lifted"] = len(inserted)
    out["same_outcome"] = round(float(np.mean([ref[i].best == cand[i].best for i in inserted])), 4) if inserted else None
    graded = np.array([task.graded(cand[i]) - task.graded(ref[i]) for i in inserted])
    out["graded_diff"] = round(float(graded.mean()), 4) if len(graded) else None
    out["graded_diff_ci"] = _paired_ci(graded)
    out["graded_reference"] = round(float(np.mean([task.graded(ref[i]) for i in inserted])), 4) if inserted else None
    both = [i for i in inserted if ref[i].inserted and cand[i].inserted]
    measure = np.array([task.measure(cand[i]) - task.measure(ref[i]) for i in both])
    out["measure_diff"] = round(float(measure.mean()), 4) if len(measure) else None
    out["measure_diff_ci"] = _paired_ci(measure)
    for name, results in (("reference", ref), ("candidate", cand)):
        out[f"steps_{name}"] = round(float(np.mean([r.steps for r in results])), 1)
        out[f"ms_{name}"] = round(1e3 * float(np.mean([row[name][1] for row in rows])), 2)  # type: ignore[index]
    return out


def main() -> None:
    import torch

    from asmgrasp.models.io import load_models

    ap = common.parser(__doc__)
    common.add(
        ap,
        parts=(10, "novel parts per family (default 10)"),
        trials=(10, "trials per part (default 10)"),
        families="bracket,gear,shape",
    )
    ap.add_argument("--candidate", default="", help="InsertConfig fields of the candidate beyond the defaults: KEY=VALUE,...")
    ap.add_argument(
        "--reference",
        default="until_still=0,retreat_speed=0.1",
        help="InsertConfig fields of the reference beyond the defaults (default: the settings before issue 26; '' the defaults)",
    )
    args = ap.parse_args()
    candidate, reference = _settings(args.candidate), _settings(args.reference)
    torch.set_num_threads(1)
    models = load_models()
    report = {}
    for family in args.families.split(","):
        report[family] = _family(family, args.parts, args.trials, models, candidate, reference)
        print(family, report[family], flush=True)
    common.emit({"config": vars(args), "families": report})


if __name__ == "__main__":
    main()
