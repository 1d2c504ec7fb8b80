"""Evaluate the planner on your own parts: every variant, paired, on the part files in a directory.

    python examples/evaluate_my_parts.py --parts-dir my_parts --family bracket --trials 3

Without a directory it writes two generated brackets there first (part files as
``asmgrasp parts generate`` or ``asmgrasp parts import`` writes them). Prints, per variant, the
lift rate and the task's measure with their 95% intervals; the full report (``report.md``,
``metrics.json``, ``trials.jsonl``, figures) is written to ``--out``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from asmgrasp import api
from asmgrasp.parts import family_names_text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts-dir", help="part files (*.json) of --family (default: two generated ones)")
    ap.add_argument("--family", default="bracket", help=family_names_text())
    ap.add_argument("--trials", type=int, default=1, help="placements per part")
    ap.add_argument("--candidates", type=int, default=200, help="grasp candidates per trial")
    ap.add_argument("--out", default=None, help="where the report goes (default: a temporary directory)")
    args = ap.parse_args()

    parts_dir = args.parts_dir
    if parts_dir is None:
        from asmgrasp.parts.files import write_part

        parts_dir = tempfile.mkdtemp()
        for index in range(2):
            write_part(api.generate_part(args.family, seed=0, index=index), Path(parts_dir))
    out = args.out or tempfile.mkdtemp()
    metrics = api.evaluate(
        args.family, out, parts_dir=parts_dir, trials=args.trials, candidates=args.candidates, oracle_candidates=10
    )
    from asmgrasp.tasks import task_for

    key = task_for(args.family).metric.key  # the task's measure in each variant's metrics
    print(f"{metrics['variants']['full']['n']} paired trials per variant; {metrics['measure']} (report: {out}/report.md)")
    for variant, m in metrics["variants"].items():
        lo, hi = m["lift_rate_ci"]
        print(f"{variant:>13}: lifted {m['lift_rate']:.2f} [{lo:.2f}, {hi:.2f}], {key} {m[key]:.3f}")


if __name__ == "__main__":
    main()
