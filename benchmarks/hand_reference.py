"""The in-hand view read against the fingers it sees, or against the commanded hand (issue 38): on
novel parts' lifted grasps (the cascade's choice), the error of the registered pose's geometric
centre and yaw against the simulator's truth (relative to the hand), in the default cell and in a
world ten times sloppier in placement (docs/results/cells/franka_hand_sloppy.toml), per variant:
``commanded`` (ObserveConfig(hand=False): the part read against where the hand was commanded) and
``fingers`` (the default: the fingers in the same view registered first, perception.hand). Paired:
the same grasp, the same view, the same noise. Prints median / p90 / max (mm, deg) per cell and
variant, one JSON line last. ``--sensor``: the in-hand camera's sensor model in both cells (its
noise, holes, flying pixels and calibration error, docs/inhand.md) in place of the ideal one.

    .venv/bin/python benchmarks/hand_reference.py [--parts 6 --seed 11 --sensor realsense_d405]
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")

FAMILIES = ("bracket", "gear", "shape")
SLOPPY = Path(__file__).resolve().parents[1] / "docs" / "results" / "cells" / "franka_hand_sloppy.toml"


def _trial(family: str, index: int, seed: int, cell: Any) -> dict[str, tuple[float, float, int]] | None:
    from asmgrasp import api
    from asmgrasp.planner.observe import ObserveConfig, Observer
    from asmgrasp.sim.insert import InsertionSimulator

    part = common.eval_part(family, seed, index)
    planned = api.plan(part, seed=index)
    sim = InsertionSimulator(part, cell=cell)
    g = sim.run(planned.plan.best.grasp, index)
    if not g.lifted:
        return None
    truth, c = sim.part_pose_now(), np.asarray(part.geometric_center)
    out = {}
    for name, cfg in (("commanded", ObserveConfig(hand=False)), ("fingers", ObserveConfig())):
        obs = Observer(sim, part, planned.plan.estimate, seed=seed * 1000 + 100 * FAMILIES.index(family) + index, config=cfg)
        obs(g)
        seen = obs.last.pose if obs.last is not None else None
        pinned = obs.hand.pinned if obs.hand is not None else 0
        if seen is None:
            out[name] = (math.nan, math.nan, pinned)
            continue
        err = float(np.linalg.norm(seen.apply(c) - truth.apply(c)) * 1e3)
        yaw = abs(math.degrees(math.remainder(seen.yaw - truth.yaw, 2 * math.pi)))
        out[name] = (err, yaw, pinned)
    return out


def _summary(rows: list[tuple[float, float, int]]) -> dict[str, Any]:
    x = np.array([r[0] for r in rows])
    y = np.array([r[1] for r in rows])
    ok = ~np.isnan(x)
    return {
        "n": len(x),
        "refused": round(float((~ok).mean()), 3) if len(x) else None,
        "median_mm": round(float(np.median(x[ok])), 3),
        "p90_mm": round(float(np.percentile(x[ok], 90)), 3),
        "max_mm": round(float(x[ok].max()), 3),
        "median_yaw_deg": round(float(np.median(y[ok])), 3),
        "pinned_3": round(float(np.mean([r[2] == 3 for r in rows])), 3),
    }


def main() -> None:
    from asmgrasp.cell.presets import get_cell, load_cell_file

    ap = common.parser(__doc__)
    common.add(ap, parts=(6, "novel parts per family"), seed=11)
    ap.add_argument("--sensor", default="ideal", help="the in-hand camera's sensor model (ideal, realsense_d405, phoxi_m)")
    args = ap.parse_args()
    cells = {"franka_hand": get_cell("franka_hand"), "sloppy": load_cell_file(SLOPPY)}
    cells = {k: replace(c, inhand=replace(c.inhand, sensor=args.sensor)) for k, c in cells.items()}
    result: dict[str, Any] = {}
    for cname, cell in cells.items():
        rows: dict[str, list[tuple[float, float, int]]] = {"commanded": [], "fingers": []}
        for family in FAMILIES:
            for index in range(args.parts):
                r = _trial(family, index, args.seed, cell)
                for k, v in (r or {}).items():
                    rows[k].append(v)
        result[cname] = {k: _summary(v) for k, v in rows.items()}
        print(cname, result[cname], flush=True)
    common.emit({"config": vars(args), "centre_error": result})


if __name__ == "__main__":
    main()
