"""Two decompositions of one CAD part, paired: the same grasps, trials and draws on each.

``--reference`` and ``--candidate`` are part files of the same mesh (``asmgrasp parts import``, on
two versions of the code or with two settings). The grasps are the paper's sampler's on the
reference part (seeded), in the part frame, so both parts get the same ones. Each grasp runs as the
insertion trial of its task (the grasp trial it begins with, then the insertion with the true
displacement) under the same seed on both parts, the two alternated grasp by grasp. Reports, last,
one JSON line: the pieces of each, the share of trials with the same lift result, the lift rates
and their paired difference, the in-hand displacement's difference where both lifted (median and
90th percentile, mm), the task's outcome (a gear's best peg, a shape's best slot, a bracket's error
in mm) on each and its paired difference with a 95% bootstrap interval, and each part's time per
trial.

    .venv/bin/python benchmarks/cad_pairs.py --reference OLD/gear.json --candidate NEW/gear.json [--grasps 60]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def _outcome(result: Any, family: str) -> float:
    """The task's outcome of one insertion trial: the best peg or slot (0: none), a bracket's error
    in mm (nan: not inserted)."""
    if family == "bracket":
        return 1e3 * float(result.error) if result.inserted else float("nan")
    return float(result.best or 0)


def main() -> None:
    from asmgrasp.parts.files import load_part
    from asmgrasp.pipeline.summary import bootstrap_ci
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sampling import sample_grasps

    ap = common.parser(__doc__)
    ap.add_argument("--reference", required=True, help="the reference decomposition's part file")
    ap.add_argument("--candidate", required=True, help="the candidate decomposition's part file (the same mesh)")
    ap.add_argument("--grasps", type=int, default=60, help="random grasps (the paper's sampler on the reference part)")
    common.add(ap, seed=7)
    args = ap.parse_args()
    parts = {"reference": load_part(args.reference), "candidate": load_part(args.candidate)}
    family = parts["reference"].family
    if parts["candidate"].family != family:
        raise SystemExit(f"the parts are of two families: {family} and {parts['candidate'].family}")
    sims = {k: InsertionSimulator(p) for k, p in parts.items()}
    grasps = sample_grasps(parts["reference"], args.grasps, np.random.default_rng([args.seed, 0xCA5]))
    rows: dict[str, list[Any]] = {k: [] for k in sims}
    seconds = dict.fromkeys(sims, 0.0)
    for n, g in enumerate(tqdm(grasps, desc="grasps", file=sys.stderr)):
        for k in list(sims) if n % 2 == 0 else list(reversed(sims)):
            t0 = time.perf_counter()
            rows[k].append(sims[k].insert(g, "true", args.seed * 1000 + n, "default"))
            seconds[k] += time.perf_counter() - t0
    ref, cand = rows["reference"], rows["candidate"]
    lifted = {k: np.array([r.lifted for r in v], dtype=float) for k, v in rows.items()}
    both = [i for i in range(len(grasps)) if ref[i].lifted and cand[i].lifted]
    apart = [1e3 * float(np.linalg.norm(ref[i].displacement.as_array()[:3] - cand[i].displacement.as_array()[:3])) for i in both]
    outcome = {k: np.array([_outcome(r, family) for r in v]) for k, v in rows.items()}
    paired = outcome["candidate"] - outcome["reference"]
    paired = paired[~np.isnan(paired)]
    out = {
        "config": vars(args),
        "family": family,
        "pieces": {k: len(p.pieces) for k, p in parts.items()},
        "same_lift": round(float(np.mean(lifted["reference"] == lifted["candidate"])), 3),
        "lift_rate": {k: round(float(v.mean()), 3) for k, v in lifted.items()},
        "lift_difference_ci": [round(x, 3) for x in bootstrap_ci(lifted["candidate"] - lifted["reference"])],
        "displacement_apart_mm": {
            "both_lifted": len(both),
            "median": round(float(np.median(apart)), 3) if apart else None,
            "p90": round(float(np.percentile(apart, 90)), 3) if apart else None,
        },
        "outcome": "error_mm" if family == "bracket" else "best",
        "outcome_mean": {k: round(float(np.nanmean(v)), 3) for k, v in outcome.items()},
        "outcome_difference": round(float(paired.mean()), 3) if len(paired) else None,
        "outcome_difference_ci": [round(x, 3) for x in bootstrap_ci(paired)] if len(paired) else None,
        "ms_per_trial": {k: round(1e3 * s / len(grasps), 1) for k, s in seconds.items()},
    }
    print(
        f"{family}: pieces {out['pieces']}; same lift {out['same_lift']}; {out['outcome']} {out['outcome_mean']}, "
        f"difference {out['outcome_difference']} {out['outcome_difference_ci']}"
    )
    common.emit(out)


if __name__ == "__main__":
    main()
