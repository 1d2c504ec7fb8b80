"""World against assumption: the planner assumes one cell, the trials execute in another.

The planner and its verification assume ``--cell`` (default: franka_hand); every world below
departs from it in one respect, and ``asmgrasp evaluate --cell CELL --world WORLD`` runs the
paired evaluation there (the same novel parts, poses, candidates and draws for every variant;
``oracle_model`` simulates in the *world*, so it is what a verification that knew the world would
reach). The worlds are written as TOML cell files into ``--out`` (each a copy of the assumed cell
with the one change), so every row can be rerun by hand with ``asmgrasp evaluate --world FILE``.

Lean: only gqn_only, full, verified (and verified_robust with ``--verify-robust``) and oracle_model
are run, through the evaluation's own code (``evaluate_part``) with its other variants and the
oracle that knows the draw left out: a bracket's insertion costs ~0.2 s here, and those are 14 of
an evaluation's 40 insertions per trial.

Per world and family: the task metric of gqn_only / full / verified / oracle_model with its 95%
bootstrap interval, and verified - full paired over the trials where both inserted (the measure:
mm for brackets, lower is better; peg and slot numbers turned so that lower is better too) with
its interval. Prints a Markdown table and one JSON line last; writes ``--out``/summary.json.

    .venv/bin/python benchmarks/mismatch.py --parts 15 --trials 3 --out runs/mismatch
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

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from asmgrasp.cell import Cell, get_cell
from benchmarks import common
from benchmarks.common import FAMILIES
from benchmarks.lean import evaluate_lean

VARIANTS = ("gqn_only", "full", "verified", "oracle_model")


def worlds(cell: Cell) -> dict[str, tuple[str, Cell]]:
    """The worlds: name -> (what departs from the assumed ``cell``, the world's cell)."""
    g = cell.gripper
    deg = math.radians
    return {
        "as_assumed": ("the world is the assumed cell", cell),
        "weak_grip": (
            f"grip force {g.grip_force / 2:g} N per pad, half the assumed",
            cell.with_values(gripper={"grip_force": g.grip_force / 2}),
        ),
        "slippery_pads": (
            "pad friction 0.3-0.5, below the assumed range",
            cell.with_values(gripper={"pad_friction": [0.3, 0.5]}),
        ),
        "heavy_material": (
            "density 9,000-11,500 kg/m^3 (bronze to lead), above the range",
            cell.with_values(material={"density": [9000.0, 11500.0]}),
        ),
        "sloppy_robot": (
            "execution error 2 mm / 2 deg, placement 0.2 mm / 0.2 deg",
            cell.with_values(
                robot={
                    "grasp_xy_std": 0.002,
                    "grasp_z_std": 0.002,
                    "grasp_yaw_std": deg(2.0),
                    "place_xy_std": 0.0002,
                    "place_z_std": 0.0002,
                    "place_yaw_std": deg(0.2),
                }
            ),
        ),
        "precise_robot": (
            "execution error 0.2 mm / 0.2 deg, placement 0.01 mm",
            cell.with_values(
                robot={
                    "grasp_xy_std": 0.0002,
                    "grasp_z_std": 0.0002,
                    "grasp_yaw_std": deg(0.2),
                    "place_xy_std": 0.00001,
                    "place_z_std": 0.00001,
                    "place_yaw_std": deg(0.01),
                }
            ),
        ),
        "unexpected_pose_error": (
            "a Gaussian pose estimate (1.5 mm, 1.5 deg) where the planner assumes an exact one",
            cell.with_values(perception={"pose_error": "gaussian", "pose_xy": 0.0015, "pose_yaw": deg(1.5)}),
        ),
        "soft_contacts": (
            "contact time constant 10 ms (softer) instead of 4 ms",
            cell.with_values(material={"contact_solref": 0.01}),
        ),
    }


def _one(args: argparse.Namespace, world_file: Path, family: str, out: Path) -> dict[str, Any]:
    names = ("oracle_candidates", "oracle_pool", "verify", "verify_draws", "verify_robust", "cell")
    cfg = common.eval_config(args, family, *names, world=str(world_file))
    m = evaluate_lean(cfg, args.models, out, args.workers)
    v = m["variants"]
    paired = m["paired_vs_full"]
    metric = common.TASK_METRIC[family]
    return {
        "measure": m["measure"],
        **{name: common.variant_row(v[name], metric, "n") for name in (*VARIANTS, "verified_robust") if name in v},
        **{
            f"{name}_minus_full": {"n": paired[name]["n"], "mean": paired[name]["mean"], "ci": paired[name]["ci"]}
            for name in ("verified", "verified_robust")
            if name in paired
        },
    }


def main() -> None:
    ap = common.parser(__doc__)
    common.add(
        ap,
        cell=("franka_hand", "the cell the planner assumes"),
        models=None,
        parts=15,
        trials=3,
        seed=(2323, "an evaluation seed of its own (not the README's)"),
        oracle_candidates=8,
        oracle_pool=("survivors", "the oracles' K: GQN's first K survivors (default) or candidates"),
        verify=4,
        verify_draws=4,
        verify_robust=("mean", "also the variant verified_robust scored so (quantile, widened)"),
        workers=0,
    )
    ap.add_argument("--only", help="comma-separated world names (default: all)")
    common.add(ap, out="runs/mismatch")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = worlds(get_cell(args.cell))
    names = args.only.split(",") if args.only else [*list(table)[1:], "as_assumed"]  # the departing worlds first
    summary: dict[str, Any] = {}
    t0 = time.perf_counter()
    for name in names:
        what, world = table[name]
        world_file = out / f"{name}.toml"
        world_file.write_text(f"# {what}\n" + world.to_toml())
        summary[name] = {"departure": what, "world_digest": world.digest()}
        for family in FAMILIES:
            summary[name][family] = _one(args, world_file, family, out / name / family)
            print(name, family, json.dumps(summary[name][family]), flush=True)
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(_markdown(summary))
    common.emit({"worlds": len(summary), "seconds": round(time.perf_counter() - t0), "summary": summary})


def _markdown(summary: dict[str, Any]) -> str:
    head = "| world | family | gqn_only | full | verified | oracle_model | verified - full (paired) |"
    lines = [head, "|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        for family in FAMILIES:
            f = s[family]
            cells = [
                f"{f[v]['metric']:.2f} [{f[v]['metric_ci'][0]:.2f}, {f[v]['metric_ci'][1]:.2f}]" if v in f else "-"
                for v in VARIANTS
            ]
            p = f.get("verified_minus_full", {"mean": None})
            pair = "-" if p["mean"] is None else f"{p['mean']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}] (n {p['n']})"
            lines.append(f"| {name} | {family} | " + " | ".join(cells) + f" | {pair} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
