"""The compliant search (issue 38), paired: the same trials with and without ``--search spiral``.

Two ways in:

* ``--family F [--world CELL] --parts N --trials T --seed S``: runs ``asmgrasp evaluate --observe
  --no-oracles`` twice into ``--out``/none and ``--out``/spiral (``--search none`` and ``spiral``;
  resumable: an arm whose ``trials.jsonl`` exists is not run again), then pairs them;
* ``--rows A B``: pairs two directories of ``evaluate --task`` rows (``benchmarks/task_closed_loop.py
  --rows``: one sub-directory per assembly, each with its ``trials.jsonl``), A without the search, B
  with it.

Per variant (and assembly): the measure without and with the search (the family's: best peg, best
slot, or the bracket's error; a task's: seated), the paired difference with its 95% bootstrap
interval, and the search's mean simulated time where the rows record it. The same trial is the same
part, pose, candidates and draws in both arms (every draw is the trial seed's), so the pairs differ
by the search alone. One JSON line last.

    .venv/bin/python benchmarks/search_pairs.py --family gear --world docs/results/cells/franka_hand_sloppy.toml \\
        --parts 40 --trials 2 --seed 3802 --out runs/search_gears
    .venv/bin/python benchmarks/search_pairs.py --rows runs/t38/default-none runs/t38/default-spiral
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def interval(d: np.ndarray, seed: int = 0) -> list[float]:
    """The 95% bootstrap interval of the mean of ``d``."""
    rng = np.random.default_rng(seed)
    means = [float(rng.choice(d, len(d)).mean()) for _ in range(2000)]
    return [float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))]


def pair(a: dict[tuple[Any, ...], dict[str, Any]], b: dict[tuple[Any, ...], dict[str, Any]], value: Any) -> dict[str, Any]:
    """Per variant: ``value(row)`` without (``a``) and with (``b``) the search, paired."""
    out = {}
    for v in sorted({k[0] for k in a} & {k[0] for k in b}):
        keys = sorted(k for k in a if k[0] == v and k in b)
        x = np.array([value(a[k]) for k in keys], float)
        y = np.array([value(b[k]) for k in keys], float)
        d = y - x
        searched = [b[k].get("search_s") for k in keys if b[k].get("search_s") is not None]
        out[v] = {
            "n": len(keys),
            "without": float(x.mean()),
            "with": float(y.mean()),
            "difference": float(d.mean()),
            "difference_ci": interval(d),
            "search_s_mean": float(np.mean(searched)) if searched else None,
        }
    return out


def family_arms(args: Any) -> dict[str, Any]:
    """Both arms of ``evaluate --family`` run (or found) under ``--out`` and paired."""
    out = Path(args.out)
    for arm in ("none", "spiral"):
        if (out / arm / "trials.jsonl").exists():
            continue
        cmd = [sys.executable, "-m", "asmgrasp", "evaluate", "--family", args.family, "--parts", str(args.parts)]
        cmd += ["--trials", str(args.trials), "--seed", str(args.seed), "--observe", "--no-oracles", "--search", arm]
        cmd += ["--out", str(out / arm), "--workers", str(args.workers), "--no-progress"]
        if args.world:
            cmd += ["--world", args.world]
        subprocess.run(cmd, check=True)
    from asmgrasp.tasks import task_for

    field = task_for(args.family).metric.field
    lower_is_better = field == "error_mm"

    def value(r: dict[str, Any]) -> float:
        got = r.get(field)
        if got is None:  # not inserted: no peg, no slot; a bracket's error not measured
            return float("nan") if lower_is_better else 0.0
        return float(got)

    a, b = common.read_rows(out / "none" / "trials.jsonl"), common.read_rows(out / "spiral" / "trials.jsonl")
    metrics = {arm: json.loads((out / arm / "metrics.json").read_text())["variants"] for arm in ("none", "spiral")}
    key = task_for(args.family).metric.key
    reported = {v: {arm: metrics[arm][v].get(key) for arm in metrics} for v in metrics["none"] if v in metrics["spiral"]}
    return {"family": args.family, "world": args.world, "measure": field, "paired": pair(a, b, value), key: reported}


def task_arms(a_dir: Path, b_dir: Path) -> dict[str, Any]:
    """The assemblies' seated rates paired, each assembly's rows in its own sub-directory."""
    out = {}
    for sub in sorted(p for p in a_dir.iterdir() if (p / "trials.jsonl").exists()):
        if (b_dir / sub.name / "trials.jsonl").exists():
            a, b = common.read_rows(sub / "trials.jsonl"), common.read_rows(b_dir / sub.name / "trials.jsonl")
            out[sub.name] = pair(a, b, lambda r: float(bool(r["seated"])))
    return {"measure": "seated", "assemblies": out}


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, parts=40, trials=2, seed=3802, workers=1)
    ap.add_argument("--family", help="a family to evaluate with and without the search")
    ap.add_argument("--world", help="the cell the trials execute in (a preset or TOML file)")
    ap.add_argument("--out", default="runs/search_pairs", help="where the two evaluations go (resumable)")
    ap.add_argument("--rows", nargs=2, metavar=("WITHOUT", "WITH"), help="two directories of evaluate --task rows to pair")
    ap.add_argument("--json-out", help="also write the JSON line to this file")
    args = ap.parse_args()
    if bool(args.family) == bool(args.rows):
        ap.error("give --family (run both arms) or --rows WITHOUT WITH (pair two runs)")
    result = {"benchmark": "search_pairs", **(family_arms(args) if args.family else task_arms(*map(Path, args.rows)))}
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(result, indent=1) + "\n")
    common.emit(result)


if __name__ == "__main__":
    main()
