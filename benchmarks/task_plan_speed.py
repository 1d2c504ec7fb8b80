"""``plan --task --verify 4`` on every test assembly against a generated shape's verified plan, in
one run (issue 38: each within 2x).

The six test assemblies of ``tests/task_meshes.py`` are imported as the user would (``parts
import`` of the part, ``tasks import --frame auto``); ``--shapes`` novel shapes of the evaluation's
seed stream are written as part files. Then, ``--seeds`` rounds, each case in turn (alternated, so
that a slower minute of the machine falls on every case alike): ``asmgrasp plan --verify 4
--verify-workers 1 --json`` pinned to one core (``taskset -c 0``), its planner's own total
(``timings_ms.total``: the networks and the verification, not Python's start) kept. Reported per
case: the median total and verification (ms), the fixture's and the part's convex pieces, and the
ratio of the median total to the shapes' median. One JSON line last.

    .venv/bin/python benchmarks/task_plan_speed.py --seeds 3 --shapes 3
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*, tests.task_meshes

from benchmarks import common

#: The issue's bound: every test assembly's verified plan within this many times a shape's.
BOUND = 2.0


def timed_plan(args: list[str], seed: int) -> dict[str, float]:
    """One verified plan's timings (ms), on one core."""
    pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    cmd = [*pin, sys.executable, "-m", "asmgrasp", "plan", *args, "--verify", "4", "--verify-workers", "1"]
    out = subprocess.run([*cmd, "--seed", str(seed), "--json"], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)["timings_ms"]


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, seed=0)
    ap.add_argument("--seeds", type=int, default=3, help="rounds over every case (default 3)")
    ap.add_argument("--shapes", type=int, default=3, help="novel shapes planned beside the assemblies (default 3)")
    ap.add_argument("--only", nargs="*", help="assemblies to run (default all)")
    ap.add_argument("--json-out", help="also write the JSON line to this file")
    args = ap.parse_args()

    from tests.task_meshes import ASSEMBLIES

    from asmgrasp.cad.fixture import FixtureSettings, import_task, write_task
    from asmgrasp.cad.mesh import load_mesh_part
    from asmgrasp.parts.files import write_part

    cases: dict[str, list[str]] = {}
    pieces: dict[str, dict[str, int]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for k in range(args.shapes):
            part = common.eval_part("shape", args.seed, k)
            (work / "shapes").mkdir(exist_ok=True)
            write_part(part, work / "shapes")
            cases[f"shape_{k}"] = ["--part", str(work / "shapes" / f"{part.name}.json")]
            pieces[f"shape_{k}"] = {"part": len(part.pieces), "fixture": len(part_fixture(part).pieces)}
        for name, build in ASSEMBLIES.items():
            if args.only and name not in args.only:
                continue
            a = build(work)
            part, _ = load_mesh_part(a.part, a.family, units="mm", name=name.replace(".", "_"))
            task, spec, _ = import_task(a.fixture, part, FixtureSettings(units="mm", name=name.replace(".", "_")))
            write_task(task, spec, part, work / f"task_{name}")
            cases[name] = ["--task", str(work / f"task_{name}")]
            pieces[name] = {"part": len(part.pieces), "fixture": len(task.fixture(part).pieces)}
        times: dict[str, list[dict[str, float]]] = {name: [] for name in cases}
        for seed in range(args.seeds):
            for name, given in cases.items():
                times[name].append(timed_plan(given, seed))
                print(f"seed {seed} {name:12s} {times[name][-1]['total']:7.0f} ms", flush=True)
    shape_ms = float(np.median([t["total"] for name, ts in times.items() if name.startswith("shape_") for t in ts]))
    rows = {}
    for name, ts in times.items():
        total = float(np.median([t["total"] for t in ts]))
        rows[name] = {
            "total_ms": total,
            "verify_ms": float(np.median([t.get("verify", 0.0) for t in ts])),
            "over_shape": total / shape_ms,
            **{f"{k}_pieces": v for k, v in pieces[name].items()},
        }
    assemblies = {n: r for n, r in rows.items() if not n.startswith("shape_")}
    result = {
        "benchmark": "task_plan_speed",
        "seeds": args.seeds,
        "shape_ms": shape_ms,
        "cases": rows,
        "worst_over_shape": max(r["over_shape"] for r in assemblies.values()) if assemblies else None,
        "met": all(r["over_shape"] <= BOUND for r in assemblies.values()),
        "bound": BOUND,
    }
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(result, indent=1) + "\n")
    common.emit(result)


def part_fixture(part: object) -> object:
    """The fixture a generated part is inserted into (its family's task's)."""
    from asmgrasp.tasks import task_of

    return task_of(part).fixture(part)  # type: ignore[arg-type]


if __name__ == "__main__":
    main()
