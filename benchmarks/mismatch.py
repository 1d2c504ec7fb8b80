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
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from asmgrasp.cell import Cell, get_cell
from asmgrasp.pipeline.evaluate import EvalConfig

FAMILIES = ("bracket", "gear", "shape")
TASK = {"bracket": "error_mm_mean", "gear": "best_peg_mean", "shape": "best_slot_mean"}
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


def _variant(v: dict[str, Any], metric: str) -> dict[str, Any]:
    return {
        "lift_rate": round(v["lift_rate"], 3),
        "metric": round(v[metric], 3),
        "metric_ci": [round(x, 3) for x in v[metric + "_ci"]],
        "n": v["n"],
    }


#: The variants the benchmark plans (the evaluation's others are not needed here and cost an insertion each).
LEAN = ["gqn_only", "full"]


def _lean_oracle(cfg: Any, planner: Any, sim: Any, index: int, t: int, seed: int, seen: Any, grasps: list[Any]) -> list[Any]:
    """oracle_model's row alone (the evaluation's ``_oracle_rows`` without the oracle that knows the draw)."""
    import asmgrasp.pipeline.evaluate as ev

    pool = ev._oracle_pool(cfg, planner, seen[1], seen[0], grasps)
    g, estimate = ev._oracle_model_pick(cfg, sim, pool, seed)
    return [ev._row(cfg.family, "oracle_model", index, t, seed, g, estimate, sim.insert(g, estimate, seed, cfg.noise))]


def _lean_part(job: tuple[Any, str | None, int]) -> list[dict[str, Any]]:
    """One part's trials as ``asmgrasp evaluate`` runs them (the same seeds, poses, candidates, draws
    and code), with only the variants of :data:`LEAN`, verified and oracle_model."""
    import asmgrasp.pipeline.evaluate as ev

    ev.available_variants = lambda models: list(LEAN)  # type: ignore[assignment]
    ev._oracle_rows = _lean_oracle  # type: ignore[assignment]
    cfg, models, index = job
    return ev.evaluate_part((cfg, models, index, None))


def evaluate_lean(cfg: EvalConfig, models: str | None, out: Path, workers: int) -> dict[str, Any]:
    """The paired evaluation of ``cfg`` over its parts in ``workers`` processes, lean (see
    :func:`_lean_part`); writes ``out``/metrics.json and trials.jsonl (resumable: done when they are
    there with this config)."""
    from asmgrasp.pipeline.summary import summarise
    from asmgrasp.pool import pool_context

    done = out / "metrics.json"
    if done.is_file() and json.loads(done.read_text())["config"] == json.loads(json.dumps(asdict(cfg), default=str)):
        return dict(json.loads(done.read_text()))
    jobs = [(cfg, models, i) for i in range(cfg.parts)]
    rows: list[dict[str, Any]] = []
    with pool_context().Pool(max(1, min(workers or os.cpu_count() or 1, len(jobs)))) as pool:
        for part_rows in pool.imap(_lean_part, jobs):
            rows += part_rows
    m = summarise(cfg, rows)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "trials.jsonl", "w") as fh:
        fh.writelines(json.dumps(r, default=str) + "\n" for r in rows)
    done.write_text(json.dumps(m, indent=1, default=str))
    return m


def _one(args: argparse.Namespace, world_file: Path, family: str, out: Path) -> dict[str, Any]:
    cfg = EvalConfig(
        family,
        args.parts,
        args.trials,
        args.seed,
        oracle_candidates=args.oracle_candidates,
        oracle_pool=args.oracle_pool,
        verify=args.verify,
        verify_draws=args.verify_draws,
        verify_robust=args.verify_robust,
        cell=args.cell,
        world=str(world_file),
    )
    m = evaluate_lean(cfg, args.models, out, args.workers)
    v = m["variants"]
    paired = m["paired_vs_full"]
    return {
        "measure": m["measure"],
        **{name: _variant(v[name], TASK[family]) for name in (*VARIANTS, "verified_robust") if name in v},
        **{
            f"{name}_minus_full": {"n": paired[name]["n"], "mean": paired[name]["mean"], "ci": paired[name]["ci"]}
            for name in ("verified", "verified_robust")
            if name in paired
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cell", default="franka_hand", help="the cell the planner assumes")
    ap.add_argument("--models", help="models directory (default: the shipped ones)")
    ap.add_argument("--parts", type=int, default=15)
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2323, help="an evaluation seed of its own (not the README's)")
    ap.add_argument("--oracle-candidates", type=int, default=8)
    ap.add_argument("--oracle-pool", default="survivors", help="the oracles' K: GQN's first K survivors (default) or candidates")
    ap.add_argument("--verify", type=int, default=4)
    ap.add_argument("--verify-draws", type=int, default=4)
    ap.add_argument("--verify-robust", default="mean", help="also the variant verified_robust scored so (quantile, widened)")
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--only", help="comma-separated world names (default: all)")
    ap.add_argument("--out", default="runs/mismatch")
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
    print(json.dumps({"worlds": len(summary), "seconds": round(time.perf_counter() - t0), "summary": summary}))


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
