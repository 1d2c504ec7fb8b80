"""The verified variant against the cascade, GQN-only and the honest oracle, on novel parts of seed 1216.

Runs ``asmgrasp evaluate`` for every family with ``--verify K --verify-draws M --no-oracles
--floor-draws F`` on the trials of ``benchmarks/honest_oracle.py``'s run (same parts, seed and
trials, so the same poses, candidates and draws) and takes that run's oracles from its summary
(``--oracles-from``, default docs/results/honest_oracle.json: oracle_model over GQN's first 25
survivors x 4 draws, and the oracle that knows the draw); it checks that the planned variants it
shares with that run came out identical (the same trials), so the oracles belong to them. Writes
``--out``/<family>/ (metrics.json, report.md, figures) and prints one JSON line last.

    .venv/bin/python benchmarks/verified_eval.py --parts 100 --trials 3 --verify 4 --verify-draws 4
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

from asmgrasp.pipeline.evaluate import EvalConfig, evaluate

FAMILIES = ("bracket", "gear", "shape")
TASK = {"bracket": "error_mm_mean", "gear": "best_peg_mean", "shape": "best_slot_mean"}
SHARED = ("gqn_only", "full")  # planned variants whose numbers must equal the oracles' run


def _variant(v: dict[str, Any], metric: str) -> dict[str, Any]:
    return {
        "lift_rate": round(v["lift_rate"], 3),
        "metric": round(v[metric], 3),
        "metric_ci": [round(x, 3) for x in v[metric + "_ci"]],
        "measure_mean": round(v["measure_mean"], 3),
        "rmse_mm": round(v["rmse_mm"], 2),
        "floor_rmse_mm": round(v.get("floor_rmse_mm", math.nan), 2),
    }


def _family(args: argparse.Namespace, family: str, oracles: dict[str, Any]) -> dict[str, Any]:
    cfg = EvalConfig(
        family,
        args.parts,
        args.trials,
        args.seed,
        floor_draws=args.floor_draws,
        verify=args.verify,
        verify_draws=args.verify_draws,
        oracles=False,
    )
    t0 = time.perf_counter()
    m = evaluate(cfg, args.models, Path(args.out) / family, args.workers)
    v = m["variants"]
    s: dict[str, Any] = {"seconds": round(time.perf_counter() - t0, 1), "n": v["full"]["n"], "measure": m["measure"]}
    s.update({name: _variant(v[name], TASK[family]) for name in v})
    theirs = oracles.get(family)
    if theirs is not None:
        for name in SHARED:
            if s[name]["metric"] != theirs[name]["metric"] or s[name]["lift_rate"] != theirs[name]["lift_rate"]:
                raise SystemExit(
                    f"{family} {name} differs from the oracles' run: not the same trials ({s[name]} vs {theirs[name]})"
                )
        s["oracle_model"], s["oracle"] = theirs["oracle_model"], theirs["oracle"]
    base, model = s["gqn_only"]["measure_mean"], s.get("oracle_model", {}).get("measure_mean", math.nan)
    for name in ("full", "verified"):
        s[f"{name}_vs_gqn_only"] = round((s[name]["measure_mean"] - base) / base, 3)
        s[f"{name}_vs_oracle_model"] = round((s[name]["measure_mean"] - model) / model, 3)
    s["paired_vs_full"] = m["paired_vs_full"]
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", type=int, default=10, help="novel parts per family (default 10)")
    ap.add_argument("--trials", type=int, default=2, help="placements per part (default 2)")
    ap.add_argument("--seed", type=int, default=1216, help="the evaluation seed (default 1216: no choice was tuned on it)")
    ap.add_argument("--verify", type=int, default=4, help="K: the cascade's best grasps checked (default 4)")
    ap.add_argument("--verify-draws", type=int, default=4, help="M: draws per checked grasp (default 4)")
    ap.add_argument("--floor-draws", type=int, default=4, help="extra draws of each chosen grasp (default 4)")
    ap.add_argument("--oracles-from", default="docs/results/honest_oracle.json", help="honest_oracle.py's summary")
    ap.add_argument("--models", default=None, help="a models directory (default: the shipped models)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--out", default="runs/verified_eval")
    args = ap.parse_args()
    oracles: dict[str, Any] = {}
    source = Path(args.oracles_from)
    if source.is_file():
        run = json.loads(source.read_text())
        c = run["config"]
        if (c["parts"], c["trials"], c["seed"]) == (args.parts, args.trials, args.seed):
            oracles = run["families"]
    summary = {}
    for family in args.families.split(","):
        summary[family] = s = _family(args, family, oracles)
        print(
            f"{family}: verified {s['verified']['metric']} {s['verified']['metric_ci']}, full {s['full']['metric']}, "
            f"gqn_only {s['gqn_only']['metric']}, oracle_model {s.get('oracle_model', {}).get('metric')}  [{s['seconds']} s]",
            flush=True,
        )
    print(json.dumps({"config": vars(args), "oracles_from": str(source) if oracles else None, "families": summary}))


if __name__ == "__main__":
    main()
