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
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from asmgrasp.pipeline.evaluate import evaluate
from benchmarks import common
from benchmarks.common import FAMILIES

SHARED = ("gqn_only", "full")  # planned variants whose numbers must equal the oracles' run


def _family(args: argparse.Namespace, family: str, oracles: dict[str, Any]) -> dict[str, Any]:
    cfg = common.eval_config(args, family, "floor_draws", "verify", "verify_draws", oracles=False)
    t0 = time.perf_counter()
    m = evaluate(cfg, args.models, Path(args.out) / family, args.workers)
    v = m["variants"]
    s: dict[str, Any] = {"seconds": round(time.perf_counter() - t0, 1), "n": v["full"]["n"], "measure": m["measure"]}
    metric = common.TASK_METRIC[family]
    s.update({name: common.variant_row(v[name], metric, "measure_mean", "rmse_mm", "floor_rmse_mm") for name in v})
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
    ap = common.parser(__doc__)
    seed = (1216, "the evaluation seed (default 1216: no choice was tuned on it)")
    common.add(ap, parts=10, trials=2, seed=seed, verify=4, verify_draws=4, floor_draws=4)
    ap.add_argument("--oracles-from", default="docs/results/honest_oracle.json", help="honest_oracle.py's summary")
    common.add(ap, models=None, families=",".join(FAMILIES), workers=0, out="runs/verified_eval")
    args = ap.parse_args()
    oracles: dict[str, Any] = {}
    source = Path(args.oracles_from)
    if source.is_file():
        run = json.loads(source.read_text())
        c = run["config"]
        if (c["parts"], c["trials"], c["seed"]) == (args.parts, args.trials, args.seed):
            oracles = run["families"]
    summary = {}
    for family in common.families(args):
        summary[family] = s = _family(args, family, oracles)
        print(
            f"{family}: verified {s['verified']['metric']} {s['verified']['metric_ci']}, full {s['full']['metric']}, "
            f"gqn_only {s['gqn_only']['metric']}, oracle_model {s.get('oracle_model', {}).get('metric')}  [{s['seconds']} s]",
            flush=True,
        )
    common.emit({"config": vars(args), "oracles_from": str(source) if oracles else None, "families": summary})


if __name__ == "__main__":
    main()
