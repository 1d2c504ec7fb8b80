"""What each step of ``asmgrasp reproduce`` costs per unit on this machine, and what each scale
would take: measured before sizing a paper-scale run (issue 26).

Runs every step of the pipeline once at a small size in a temporary directory, with ``--workers``
processes: grasp trials (``--grasp-parts`` parts per family x 35 trials), insertions corrected by
the shipped GDN (``--insert-parts`` per family x 10), one and three epochs of GQN, GDN and an
ordinal IQN per family on those (after a warm-up run; an epoch's cost: the difference), and the evaluation
(``--eval-trials`` trials of one novel part per family, every variant and the oracles). From the
wall times it gives each step's cost per unit (grasp trial, insertion, training example-epoch,
evaluation trial) and multiplies them out for every scale of
:data:`asmgrasp.pipeline.reproduce.SCALES` (the comparison IQNs, curriculum and direct, where a
scale trains them, counted as the ordinal one each; an epoch's validation charged to its training examples; every network
charged the slowest rate measured, since a small run's fixed costs blur an epoch's). Linear in the
units: the collections' fixed costs (process start, compiles) are charged to the small run, so the
projection errs long. Prints, last, one JSON line.

    .venv/bin/python benchmarks/stage_costs.py [--grasp-parts 20 --insert-parts 16 --eval-trials 2 --workers 2]
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def _timed(run: object) -> float:
    t0 = time.perf_counter()
    run()  # type: ignore[operator]
    return time.perf_counter() - t0


def main() -> None:
    from asmgrasp.cell import default_cell
    from asmgrasp.data.collect import collect
    from asmgrasp.data.spec import CollectSpec
    from asmgrasp.models.config import TrainConfig
    from asmgrasp.models.io import shipped_models_dir
    from asmgrasp.models.train import train
    from asmgrasp.pipeline.estimates import GdnEstimates
    from asmgrasp.pipeline.evaluate import EvalConfig, evaluate
    from asmgrasp.pipeline.reproduce import SCALES
    from asmgrasp.tasks import families

    FAMILIES = families()  # the families with a task

    ap = common.parser(__doc__)
    ap.add_argument("--grasp-parts", type=int, default=20)
    ap.add_argument("--insert-parts", type=int, default=16)
    ap.add_argument("--eval-trials", type=int, default=2)
    common.add(ap, workers=common.cores())
    args = ap.parse_args()
    cell, w = default_cell(), args.workers
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        split = (0.5, 0.25, 0.25)  # a validation part per family even in a small run
        gspec = CollectSpec("grasps", 0, 35, tuple((f, args.grasp_parts) for f in FAMILIES), split=split, cell=cell)
        gdn = str(shipped_models_dir() / "gdn")
        parts = tuple((f, args.insert_parts) for f in FAMILIES)
        ispec = CollectSpec("insertions", 0, 10, parts, estimate=gdn, split=split, cell=cell)
        s: dict[str, float] = {}
        s["grasps"] = _timed(lambda: collect(gspec, out / "g", w, progress=False, warn=lambda _m: None))
        s["insertions"] = _timed(lambda: collect(ispec, out / "i", w, progress=False, warn=lambda _m: None, model=GdnEstimates()))
        for epochs in (1, 1, 3):  # the first run warms up (discarded); an epoch's cost: 3 epochs less 1
            c = TrainConfig(epochs=epochs, seed=0)
            s[f"gqn_{epochs}"] = _timed(lambda c=c: train("gqn", out / "g", out / "gqn", config=c, progress=False))
            gqn = out / "gqn"
            s[f"gdn_{epochs}"] = _timed(lambda c=c, g=gqn: train("gdn", out / "g", out / "gdn", init=g, config=c, progress=False))
            s[f"iqn_{epochs}"] = sum(
                _timed(lambda f=f, c=c: train("iqn", out / "i", out / f"iqn_{f}", f, out / "gqn", c, progress=False))
                for f in FAMILIES
            )
            for name in ("gqn", "gdn", *(f"iqn_{f}" for f in FAMILIES)):
                shutil.rmtree(out / name)
        evals = [EvalConfig(f, 1, args.eval_trials, 0, 1000, 20) for f in FAMILIES]
        s["eval"] = sum(_timed(lambda c=c: evaluate(c, None, out / "e" / c.family, w, False)) for c in evals)
    n_grasps = 35 * args.grasp_parts * len(FAMILIES)
    n_inserts = 10 * args.insert_parts * len(FAMILIES)
    unit = {
        "grasp_trial_s": s["grasps"] / n_grasps,
        "insertion_s": s["insertions"] / n_inserts,
        "gqn_example_epoch_s": (s["gqn_3"] - s["gqn_1"]) / 2 / (0.5 * n_grasps),
        "gdn_example_epoch_s": (s["gdn_3"] - s["gdn_1"]) / 2 / (0.5 * n_grasps),
        "iqn_example_epoch_s": (s["iqn_3"] - s["iqn_1"]) / 2 / (0.5 * n_inserts),
        "eval_trial_s": s["eval"] / (args.eval_trials * len(FAMILIES)),
    }
    # at these sizes a run's fixed costs (validation, checkpoints, plots) blur an epoch's: the three
    # networks are one architecture, so every one is charged the slowest rate measured
    epoch_s = max(unit["gqn_example_epoch_s"], unit["gdn_example_epoch_s"], unit["iqn_example_epoch_s"])
    projected = {}
    for name, sc in SCALES.items():
        g, i = sc.parts * sc.trials * len(FAMILIES), sc.insertion_parts * sc.insertions * len(FAMILIES)
        iqns = 3 if sc.comparison_iqns else 1  # ordinal (and curriculum, direct)
        train_s = sc.epochs * sc.split[0] * epoch_s * (2 * g + iqns * i)  # GQN and GDN; the IQNs
        stages = {
            "collect_grasps_h": g * unit["grasp_trial_s"] / 3600,
            "train_gqn_gdn_iqn_h": train_s / 3600,
            "collect_insertions_h": i * unit["insertion_s"] / 3600,
            "evaluate_h": sc.eval_parts * sc.eval_trials * len(FAMILIES) * unit["eval_trial_s"] / 3600,
        }
        projected[name] = {**{k: round(v, 2) for k, v in stages.items()}, "total_h": round(sum(stages.values()), 2)}
        print(name, projected[name], flush=True)
    result = {
        "config": vars(args),
        "seconds": {k: round(v, 1) for k, v in s.items()},
        "unit": {k: float(f"{v:.4g}") for k, v in unit.items()},
        "projected": projected,
    }
    common.emit(result)


if __name__ == "__main__":
    main()
