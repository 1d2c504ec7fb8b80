"""The variant ``observed`` (issue 28) against the cascade and GQN-only, paired, on novel parts.

Runs ``asmgrasp evaluate --observe --no-oracles`` for every family (``--verify K`` also checks the
cascade's best K in simulation, and ``observed`` then takes the verified grasp) and prints, per
family, each variant's lift rate and task measure with their 95% intervals, the displacement
estimate's RMSE (GDN's on ``full``, the view's on ``observed``, over the lifted trials), the share
of views refused (the insertion then keeps GDN's prediction), the paired difference of the measure
``observed - full`` (and with ``--verify-robust`` ``observed_robust - observed``: ``--verify-robust
observed`` chooses the grasps for the view) and the in-hand view's cost (ray casting and registration, s per insertion, on
this machine; the robot's extra motion is the camera's ``view_s``), and of the view's estimate its
median error, how many trusted views were more than 2 mm off and the errors of the predictions
that refused views fell back to. One JSON line last.

    .venv/bin/python benchmarks/inhand_eval.py --parts 100 --trials 3 --seed 2812 [--pose-error]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common
from benchmarks.common import FAMILIES


def _family(family: str, args: argparse.Namespace) -> dict[str, Any]:
    from asmgrasp.pipeline.evaluate import evaluate
    from asmgrasp.sim.inhand import InHandCamera
    from asmgrasp.tasks import task_for

    out = Path(args.out) / family
    names = ("candidates", "verify", "verify_draws", "verify_robust", "pose_error")
    cfg = common.eval_config(args, family, *names, oracles=False, observe=True)
    t0 = time.perf_counter()
    m = evaluate(cfg, None, out, args.workers, progress=False)
    rows = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    key = task_for(family).metric.key
    variants = {
        v: {
            "n": r["n"],
            "lift_rate": round(r["lift_rate"], 3),
            key: round(r[key], 3),
            "ci": [round(x, 3) for x in r[f"{key}_ci"]],
            "rmse_mm": round(r["rmse_mm"], 2),
        }
        for v, r in m["variants"].items()
    }
    seen = [r for r in rows if r["variant"] == "observed" and r["lifted"]]
    refused = [r for r in seen if r["observed"] != "ok"]
    trusted = [r["err_mm"] for r in seen if r["observed"] == "ok"]
    estimate = {  # the view's estimate against the true displacement (lifted trials; no pose error)
        "median_mm": round(float(np.median(trusted)), 3) if trusted else None,
        "trusted_over_2mm": sum(e > 2.0 for e in trusted),
        "refused_fallback_err_mm": sorted(round(r["err_mm"], 1) for r in refused),
        "spread": _spread_vs_error([r for r in seen if r["observed"] == "ok"]),
    }
    paired = m["paired_vs_full"].get("observed", {})
    return {
        "variants": variants,
        "views_refused": round(len(refused) / max(len(seen), 1), 3),
        "observed_estimate": estimate,
        "observed_minus_full_measure": {
            "mean": round(paired.get("mean", math.nan), 3),
            "ci": [round(x, 3) for x in paired.get("ci", [])],
        },
        **_robust(rows, args.seed),
        "view_s_mean": round(sum(r["view_s"] for r in seen) / max(len(seen), 1), 3),
        "robot_view_s": InHandCamera().view_s,
        "minutes": round((time.perf_counter() - t0) / 60, 1),
    }


def _robust(rows: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    """With ``--verify-robust``: ``observed_robust`` (verified_robust's grasp, corrected by the view;
    with ``observed``: the grasps chosen for the view) against ``observed``, paired: the measure's
    mean difference over the trials where both inserted, its 95% bootstrap interval, and the share
    of its views refused."""
    from asmgrasp.pipeline.summary import bootstrap_ci

    by = {(r["variant"], r["part"], r["trial"]): r for r in rows}
    pairs = [
        (by[("observed_robust", p, t)]["measure"], r["measure"])
        for (v, p, t), r in by.items()
        if v == "observed" and ("observed_robust", p, t) in by and r["inserted"] and by[("observed_robust", p, t)]["inserted"]
    ]
    if not pairs:
        return {}
    d = np.array([a - b for a, b in pairs], float)
    seen = [r for r in rows if r["variant"] == "observed_robust" and r["lifted"]]
    return {
        "observed_robust_minus_observed_measure": {
            "n": len(d),
            "mean": round(float(d.mean()), 3),
            "ci": [round(x, 3) for x in bootstrap_ci(d, np.mean, 1000, seed)],
        },
        "observed_robust_views_refused": round(sum(r["observed"] != "ok" for r in seen) / max(len(seen), 1), 3),
    }


def _spread_vs_error(trusted: list[dict[str, Any]]) -> dict[str, Any]:
    """Whether the view's spread (how weakly it pins the pose down, known without the truth)
    flags its errors: the rank correlation of spread and error over the trusted views, and the
    error's median and the share over 1 mm among the tenth of views with the widest spread
    against the rest."""
    from scipy.stats import spearmanr

    pairs = [(r["view_spread_mm"], r["err_mm"]) for r in trusted if r.get("view_spread_mm") is not None]
    if len(pairs) < 10:
        return {}
    spread, err = np.array(pairs).T
    wide = spread >= np.quantile(spread, 0.9)
    return {
        "spearman": round(float(spearmanr(spread, err).statistic), 3),
        "widest_tenth_spread_mm": round(float(np.quantile(spread, 0.9)), 3),
        "widest_tenth_median_err_mm": round(float(np.median(err[wide])), 3),
        "rest_median_err_mm": round(float(np.median(err[~wide])), 3),
        "widest_tenth_over_1mm": round(float((err[wide] > 1.0).mean()), 3),
        "rest_over_1mm": round(float((err[~wide] > 1.0).mean()), 3),
    }


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, parts=10, trials=3, seed=2812, candidates=1000, verify=0, verify_draws=4, verify_robust="mean")
    ap.add_argument("--pose-error", action="store_true", help="the paper's real-robot pose estimate (5 mm / 5 deg)")
    common.add(ap, families=",".join(FAMILIES), workers=common.cores(), out="runs/inhand_eval")
    args = ap.parse_args()
    result = {"config": vars(args)}
    for family in common.families(args):
        result[family] = _family(family, args)
        print(family, json.dumps(result[family]), flush=True)
    common.emit(result)


if __name__ == "__main__":
    main()
