"""Networks for another gripper: in the Robotiq 2F-85's cell, the Franka Hand's networks against its own.

Both evaluations plan, verify and execute in ``--cell`` (default robotiq_2f85) on the same novel
parts, poses, candidates and draws (the same evaluation seed): one with the networks trained for
the Franka Hand (the shipped ones, ``--allow-other-gripper``: their patches span 100 mm, the
2F-85's opening is 85 mm), one with the networks of ``asmgrasp reproduce --cell robotiq_2f85``
(``--models``). Per family: gqn_only / full / verified of each, and each variant's Robotiq-networks
minus Franka-networks difference of the task measure, paired trial by trial over the trials where
both inserted (lower is better), with its 95% bootstrap interval. Prints a Markdown table and one
JSON line last.

    .venv/bin/python benchmarks/cell_networks.py --models runs/robotiq_small/models --parts 50 --trials 3
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

import numpy as np

from asmgrasp.pipeline.summary import bootstrap_ci
from benchmarks import common
from benchmarks.common import FAMILIES
from benchmarks.lean import evaluate_lean

VARIANTS = ("gqn_only", "full", "verified")


def _family(args: argparse.Namespace, family: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    runs = {"franka_networks": (None, True), "own_networks": (args.models, False)}
    for name, (models, other) in runs.items():
        cfg = common.eval_config(args, family, "verify", "verify_draws", oracles=False, cell=args.cell, allow_other_gripper=other)
        target = Path(args.out) / name / family
        m = evaluate_lean(cfg, models, target, args.workers)  # gqn_only, full, verified (benchmarks/lean.py)
        out[name] = {v: common.variant_row(m["variants"][v], common.TASK_METRIC[family], "n") for v in VARIANTS}
    franka = common.read_rows(Path(args.out) / "franka_networks" / family / "trials.jsonl")
    own = common.read_rows(Path(args.out) / "own_networks" / family / "trials.jsonl")
    out["own_minus_franka"] = {}
    for v in VARIANTS:
        d = [
            own[k]["measure"] - r["measure"]
            for k, r in franka.items()
            if k[0] == v and k in own and r["inserted"] and own[k]["inserted"]
        ]
        x = np.array(d, float)
        out["own_minus_franka"][v] = {
            "n": len(x),
            "mean": float(x.mean()) if len(x) else None,
            "ci": bootstrap_ci(x, np.mean, 1000, args.seed) if len(x) else None,
        }
    return out


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--models", required=True, help="the networks trained for --cell (a reproduction's models/)")
    common.add(ap, cell="robotiq_2f85", parts=50, trials=3, seed=(2424, "an evaluation seed of its own"))
    common.add(ap, verify=4, verify_draws=4, workers=0, out="runs/cell_networks")
    args = ap.parse_args()
    t0 = time.perf_counter()
    summary = {family: _family(args, family) for family in FAMILIES}
    lines = ["| family | variant | Franka networks | own networks | own - Franka (paired measure) |", "|---|---|---|---|---|"]
    for family, s in summary.items():
        for v in VARIANTS:
            a, b, p = s["franka_networks"][v], s["own_networks"][v], s["own_minus_franka"][v]
            pair = "-" if p["mean"] is None else f"{p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}] (n {p['n']})"
            lines.append(
                f"| {family} | {v} | {a['metric']:.2f} [{a['metric_ci'][0]:.2f}, {a['metric_ci'][1]:.2f}] | "
                f"{b['metric']:.2f} [{b['metric_ci'][0]:.2f}, {b['metric_ci'][1]:.2f}] | {pair} |"
            )
    print("\n".join(lines))
    common.emit({"cell": args.cell, "seconds": round(time.perf_counter() - t0), "summary": summary})


if __name__ == "__main__":
    main()
