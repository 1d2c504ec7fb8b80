"""docs/assembly.md's six-assembly table from a ``task_closed_loop.py`` run, and the run paired
against another.

Reads ``--json`` (the run's ``--json-out``) and ``--rows`` (its ``--rows``: one sub-directory per
assembly with its ``trials.jsonl``) and prints the table's Markdown rows: per assembly and
variant the seated rate and the mean lateral error at first contact (mm), then *observed* minus
*random +true* paired with its 95% bootstrap interval. With ``--against ROWS`` (another run's rows
on the same trials: the same seed and trials), per assembly and variant the seated rate of each
and the paired difference (this run - that one), and the search's mean simulated time of each;
with ``--against-as NAME`` against that assembly's rows (a variant of tests.task_meshes against
its original). Prints one JSON line last.

    .venv/bin/python benchmarks/task_tables.py --json docs/results/task_closed_loop.json --rows runs/t38p/default-none \\
        --against runs/t38h/default-none
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

NAMES = {
    "peg_0.1": "peg, 0.1 mm fit (0.05)",
    "peg_0.5": "peg, 0.5 mm fit (0.25)",
    "dowel_pins": "plate over dowel pins (0.1)",
    "key_slot": "key into slot (0.2)",
    "ring_shaft": "ring onto shaft (0.1)",
    "bracket_jig": "bracket into jig (0.5)",
    "bracket_jig_lead_in": "bracket into jig with a 1 mm lead-in (0.5)",
}
COLUMNS = ("random", "random_gdn", "random_true", "full", "verified", "full_observed", "observed")
PAIRED = ("random_true", "full", "verified", "full_observed", "observed")


def _seated(rows: dict[tuple[Any, ...], dict[str, Any]], variant: str, keys: list[tuple[int, int]]) -> np.ndarray:
    return np.array([float(rows[(variant, *k)]["seated"]) for k in keys])


def _search_s(rows: dict[tuple[Any, ...], dict[str, Any]], variant: str, keys: list[tuple[int, int]]) -> np.ndarray:
    return np.array([float(rows[(variant, *k)].get("search_s") or 0.0) for k in keys])


def _ci(d: np.ndarray) -> list[float]:
    from asmgrasp.pipeline.summary import bootstrap_ci

    return [float(x) for x in bootstrap_ci(d)]


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--json", type=Path, required=True, help="the run's JSON line (task_closed_loop.py --json-out)")
    ap.add_argument("--rows", type=Path, required=True, help="the run's rows (task_closed_loop.py --rows)")
    ap.add_argument("--against", type=Path, help="another run's rows on the same trials, to pair with")
    ap.add_argument(
        "--against-as", help="pair each assembly with this assembly's rows in --against (a variant with its original)"
    )
    args = ap.parse_args()
    run = json.loads(args.json.read_text())["assemblies"]
    table, paired = {}, {}
    for name, label in NAMES.items():
        if name not in run:
            continue
        v = run[name]["variants"]
        rows = common.read_rows(args.rows / name / "trials.jsonl")
        keys = sorted({(k[1], k[2]) for k in rows})
        d = _seated(rows, "observed", keys) - _seated(rows, "random_true", keys)
        lo, hi = _ci(d)
        table[name] = {"observed_minus_random_true": float(d.mean()), "ci": [lo, hi]}
        cells = " | ".join(f"{v[c]['seated_rate']:.2f}, {v[c]['lateral_mm_mean']:.2f}" for c in COLUMNS)
        print(f"| {label} | {cells} | {d.mean():+.2f} [{lo:+.2f}, {hi:+.2f}] |")
        if args.against is not None:
            other = common.read_rows(args.against / (args.against_as or name) / "trials.jsonl")
            paired[name] = {}
            for c in PAIRED:
                x, y = _seated(other, c, keys), _seated(rows, c, keys)
                paired[name][c] = {"that": float(x.mean()), "this": float(y.mean()), "difference": float((y - x).mean())}
                paired[name][c]["ci"] = _ci(y - x)
                ts, tt = _search_s(other, c, keys), _search_s(rows, c, keys)  # the search's simulated time, s per trial
                paired[name][c]["search_s"] = {"that": float(ts.mean()), "this": float(tt.mean()), "ci": _ci(tt - ts)}
            print(
                name,
                "; ".join(
                    f"{c} {p['that']:.2f}->{p['this']:.2f} {p['difference']:+.2f} [{p['ci'][0]:+.2f}, {p['ci'][1]:+.2f}]"
                    f" (search {p['search_s']['that']:.2f}->{p['search_s']['this']:.2f} s)"
                    for c, p in paired[name].items()
                ),
            )
    common.emit({"benchmark": "task_tables", "json": str(args.json), "rows": str(args.rows), "table": table, "paired": paired})


if __name__ == "__main__":
    main()
