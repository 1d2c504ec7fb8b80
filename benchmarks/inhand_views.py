"""Which in-hand view and registration recover the held part's pose best (issue 28): on novel parts'
lifted grasps (the cascade's choice), the error of the registered pose's geometric centre against
the simulator's truth, per camera (straight below the grasp point, or leaning 45 degrees across the
fingers or between them) and per registration (small_gicp's ICP or GICP, the default GICP with and
without its final refinement on the mesh), each started from GDN's prediction; beside it GDN's own
error. Prints RMSE, median and max (mm) and the share refused per
variant, one JSON line last.

    .venv/bin/python benchmarks/inhand_views.py [--parts 6 --seed 5]
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _variants() -> dict[str, tuple[Any, Any]]:
    from asmgrasp.planner.observe import ObserveConfig
    from asmgrasp.sim.inhand import InHandCamera

    return {
        "below_icp": (InHandCamera(tilt_deg=0.0), ObserveConfig(method="ICP")),
        "below_gicp": (InHandCamera(tilt_deg=0.0), ObserveConfig(method="GICP")),
        "tilt45_across_icp": (InHandCamera(azimuth_deg=90.0), ObserveConfig(method="ICP")),
        "tilt45_between_icp": (InHandCamera(), ObserveConfig(method="ICP")),
        "tilt45_between_gicp_unrefined": (InHandCamera(), ObserveConfig(method="GICP", refine_steps=0)),
        "tilt45_between_gicp": (InHandCamera(), ObserveConfig(method="GICP")),  # the defaults: refined on the mesh
    }


def _trial(family: str, index: int, seed: int, variants: dict[str, tuple[Any, Any]]) -> dict[str, float] | None:
    from asmgrasp import api
    from asmgrasp.planner.observe import prior_pose, register
    from asmgrasp.sim.inhand import render_in_hand
    from asmgrasp.sim.insert import InsertionSimulator

    part = api.generate_part(family, seed=seed, index=index)
    planned = api.plan(part, seed=index)
    sim = InsertionSimulator(part)
    g = sim.run(planned.plan.best.grasp, index)
    if not g.lifted:
        return None
    truth, c = sim.part_pose_now(), np.asarray(part.geometric_center)
    prior = prior_pose(part, g, None, planned.plan.estimate)
    out = {"gdn": float(np.linalg.norm(prior.apply(c) - truth.apply(c)) * 1e3)}
    for name, (camera, cfg) in variants.items():
        view = render_in_hand(sim, camera, np.random.default_rng([seed, index]))
        found = register(part, view, prior, cfg)
        out[name] = float("nan") if found.pose is None else float(np.linalg.norm(found.pose.apply(c) - truth.apply(c)) * 1e3)
    return out


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, parts=(6, "novel parts per family"), seed=5)
    args = ap.parse_args()
    variants = _variants()
    errors: dict[str, list[float]] = {"gdn": [], **{k: [] for k in variants}}
    for family in ("bracket", "gear", "shape"):
        for index in range(args.parts):
            r = _trial(family, index, args.seed, variants)
            for k, v in (r or {}).items():
                errors[k].append(v)
    summary = {}
    for k, v in errors.items():
        x = np.array(v)
        ok = x[~np.isnan(x)]
        summary[k] = {
            "n": len(x),
            "refused": round(float(np.isnan(x).mean()), 3) if len(x) else None,
            "rmse_mm": round(float(np.sqrt(np.mean(ok**2))), 3),
            "median_mm": round(float(np.median(ok)), 3),
            "max_mm": round(float(ok.max()), 3),
        }
        print(k, summary[k], flush=True)
    common.emit({"config": vars(args), "centre_error": summary})


if __name__ == "__main__":
    main()
