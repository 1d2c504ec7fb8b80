"""Two sets of networks on the same evaluation, trial by trial: which to ship.

Reads two ``asmgrasp evaluate`` directories per family (``trials.jsonl`` of each, the same
``--parts``, ``--trials`` and ``--seed``, so trial (part, trial) is the same placement and draw in
both) and, per model variant, the lift rate and the task's measure of each, and the mean paired
difference of the measure (new - old, over the trials where both inserted; mm, lower is better for
every family) with its 95% bootstrap interval. Prints one JSON line last.

    .venv/bin/python benchmarks/paired_models.py --new runs/paper/eval --old runs/paper_vs_shipped

Two versions of the code on the same trials pair the same way (``--variants full,observed``).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

VARIANTS = ("gqn_only", "gqn_gdn", "confident", "full_qi", "full")


def compare(new: Path, old: Path, family: str, seed: int = 0, variants: tuple[str, ...] = VARIANTS) -> dict[str, Any]:
    from asmgrasp.pipeline.summary import bootstrap_ci

    a, b = common.read_rows(new / family / "trials.jsonl"), common.read_rows(old / family / "trials.jsonl")
    out: dict[str, Any] = {}
    for v in variants:
        keys = sorted(k for k in a if k[0] == v and k in b)
        if not keys:
            continue
        if any(a[k]["seed"] != b[k]["seed"] for k in keys):
            raise SystemExit(f"{family}: the two evaluations' trial seeds differ: not the same trials")
        both = [k for k in keys if a[k]["inserted"] and b[k]["inserted"]]
        d = np.array([a[k]["measure"] - b[k]["measure"] for k in both], float)
        d = d[np.isfinite(d)]
        out[v] = {
            "n": len(keys),
            "lift_new": float(np.mean([a[k]["lifted"] for k in keys])),
            "lift_old": float(np.mean([b[k]["lifted"] for k in keys])),
            "measure_new": float(np.mean([a[k]["measure"] for k in both])) if both else math.nan,
            "measure_old": float(np.mean([b[k]["measure"] for k in both])) if both else math.nan,
            "paired_n": len(d),
            "diff": float(d.mean()) if len(d) else math.nan,
            "diff_ci": list(bootstrap_ci(d, np.mean, 2000, seed)) if len(d) else [math.nan, math.nan],
        }
    return out


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--new", type=Path, required=True, help="the new networks' evaluation (FAMILY/trials.jsonl under it)")
    ap.add_argument("--old", type=Path, required=True, help="the shipped networks' evaluation of the same trials")
    ap.add_argument("--families", default="bracket,gear,shape")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="the variants to pair (observed too, with --observe on both)")
    ap.add_argument("--json-out", type=Path)
    args = ap.parse_args()
    variants = tuple(args.variants.split(","))
    report = {f: compare(args.new, args.old, f, variants=variants) for f in args.families.split(",")}
    for f, r in report.items():
        for v, x in r.items():
            print(
                f"{f:8s} {v:10s} measure {x['measure_new']:.3f} vs {x['measure_old']:.3f}: {x['diff']:+.3f} "
                f"[{x['diff_ci'][0]:+.3f}, {x['diff_ci'][1]:+.3f}] over {x['paired_n']}; "
                f"lift {x['lift_new']:.2f} vs {x['lift_old']:.2f}"
            )
    result = {"benchmark": "paired_models", "new": str(args.new), "old": str(args.old), "families": report}
    if args.json_out:
        args.json_out.write_text(json.dumps(result) + "\n")
    common.emit(result)


if __name__ == "__main__":
    main()
