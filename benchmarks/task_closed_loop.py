"""The closed loop on users' own assemblies: six test assemblies imported from their meshes.

Each assembly of ``tests/task_meshes.py`` (a round peg into a hole of 0.1 and of 0.5 mm diametral
clearance, a plate over two dowel pins, a key into its slot, a ring onto a shaft, a bracket into a
three-wall jig) is imported as the user would (``parts import`` of the part, ``tasks import`` of the
fixture with ``--frame auto``), then:

* the automatic mating frame against the construction's truth (mm, degrees; a round fit's yaw is free);
* a verified plan (``--verify 4``) timed on one core (the planner's own total);
* ``evaluate --task``'s paired closed loop, ``--trials`` per assembly: random, random corrected by GDN,
  by the true displacement, the cascade's plan and the verified plan, and (unless ``--no-observe``)
  full's and verified's grasps corrected by the in-hand view (``full_observed``, ``observed``).

Run: ``python benchmarks/task_closed_loop.py --trials 40 --workers 2`` (about 15 minutes on 2 cores).
Prints a table, writes ``docs/results/task_closed_loop.json`` with ``--write``, and one JSON line last.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*, tests.task_meshes

from benchmarks import common

ROOT = common.ROOT


def frame_error(a: object, part: object, seat: dict) -> tuple[float, float]:
    """The automatic mating frame's distance (mm) and yaw (deg) from the truth."""
    x, y, z, yaw = a.seated  # type: ignore[attr-defined]
    p = np.asarray(part.insertion_frame.position) * 1e3  # type: ignore[attr-defined]
    c, s = math.cos(yaw), math.sin(yaw)
    truth = np.array([x + c * p[0] - s * p[1], y + s * p[0] + c * p[1], z + p[2]])
    got = np.asarray(seat["frame_in_file"][:3])
    period = math.pi if a.name in ("dowel_pins", "key_slot") else 2 * math.pi  # type: ignore[attr-defined]
    dyaw = abs(math.degrees(math.remainder(seat["frame_in_file"][3] - yaw - part.insertion_frame.yaw, period)))  # type: ignore[attr-defined]
    return float(np.linalg.norm(got - truth)), (math.nan if a.symmetric else dyaw)  # type: ignore[attr-defined]


def plan_time(task_dir: Path) -> float:
    """The planner's total (ms) of a verified plan (K = 4) on one core, the median of three seeds."""
    times = []
    for seed in range(3):
        out = subprocess.run(
            ["taskset", "-c", "0", sys.executable, "-m", "asmgrasp", "plan", "--task", str(task_dir), "--verify", "4",
             "--seed", str(seed), "--json"],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        times.append(json.loads(out.stdout)["timings_ms"]["total"])
    return float(np.median(times))


def targets(results: dict) -> dict:
    """The issue's targets per assembly: ``observed`` (verified + the view) within 10 points of
    random grasps corrected by the true displacement, at least 90% where that reference is at least
    90%, the dowel pins at least 80%."""
    out = {}
    for name, r in results.items():
        v = r["variants"]
        if "observed" not in v:
            continue
        got, ref = v["observed"]["seated_rate"], v["random_true"]["seated_rate"]
        ok = got >= ref - 0.10 and (ref < 0.9 or got >= 0.9) and (name != "dowel_pins" or got >= 0.8)
        out[name] = {"observed": got, "random_true": ref, "met": bool(ok)}
    return out


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, trials=40, workers=2, seed=2525)
    ap.add_argument(
        "--only", nargs="*", help="assemblies to run (default the six; also a variant of tests.task_meshes.VARIANT_ASSEMBLIES)"
    )
    ap.add_argument("--write", action="store_true", help="write docs/results/task_closed_loop.json")
    ap.add_argument("--no-observe", action="store_true", help="leave out the in-hand view's variants")
    ap.add_argument("--no-timing", action="store_true", help="leave out the verified plan's timing")
    ap.add_argument(
        "--search", help="the search where the part stops above its seat (none, spiral[:...]; default the task's own)"
    )
    ap.add_argument("--world", help="the cell the trials execute in (a preset or TOML file; default the default cell)")
    ap.add_argument("--rows", help="keep each assembly's metrics.json and trials.jsonl under this directory (for pairing)")
    ap.add_argument("--json-out", help="write the JSON line to this file too")
    args = ap.parse_args()

    from tests.task_meshes import ASSEMBLIES, VARIANT_ASSEMBLIES

    from asmgrasp.cad.fixture import FixtureSettings, import_task, write_task
    from asmgrasp.cad.mesh import load_mesh_part
    from asmgrasp.parts.files import write_part
    from asmgrasp.pipeline.task_eval import TaskEvalConfig, evaluate_task

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        known = {**ASSEMBLIES, **VARIANT_ASSEMBLIES}
        unknown = sorted(set(args.only or ()) - set(known))
        if unknown:
            raise SystemExit(f"--only: no assembly {', '.join(unknown)}; expected some of {', '.join(known)}")
        for name, build in known.items():
            if (args.only and name not in args.only) or (not args.only and name in VARIANT_ASSEMBLIES):
                continue
            a = build(work)
            part, _ = load_mesh_part(a.part, a.family, units="mm", name=name.replace(".", "_"))
            write_part(part, work)
            t0 = time.perf_counter()
            task, spec, _ = import_task(a.fixture, part, FixtureSettings(units="mm", name=name.replace(".", "_")))
            import_s = time.perf_counter() - t0
            task_dir = work / f"task_{name}"
            write_task(task, spec, part, task_dir)
            dist, dyaw = frame_error(a, part, spec["seat"])
            ms = math.nan if args.no_timing else plan_time(task_dir)
            cfg = TaskEvalConfig(
                trials=args.trials, seed=args.seed, verify=4, verify_draws=4, observe=not args.no_observe, search=args.search,
                world=args.world,
            )  # fmt: skip
            rows_dir = Path(args.rows) / name if args.rows else None
            m = evaluate_task(task_dir, None, None, cfg, rows_dir, args.workers, progress=False)
            results[name] = {
                "family": a.family,
                "frame_error_mm": dist,
                "frame_error_deg": dyaw,
                "clearance_mm": spec["seat"]["clearance"] * 1e3,
                "capture_mm": spec["seat"]["capture"] * 1e3,
                "import_s": import_s,
                "verified_plan_ms_one_core": ms,
                "fixture_pieces": len(task.fixture(part).pieces),
                "variants": m["variants"],
                "observed_views": m["observed_views"],
            }
            v = m["variants"]
            print(
                f"{name:12s} frame {dist:.4f} mm {dyaw:.3f} deg; plan {ms:.0f} ms; seated "
                + "  ".join(f"{k} {v[k]['seated_rate']:.2f}" for k in v)
                + f"; full-random {v['full']['seated_minus_random']:+.2f} {v['full']['seated_minus_random_ci']}",
                flush=True,
            )
    summary = {
        "benchmark": "task_closed_loop",
        "trials": args.trials,
        "seed": args.seed,
        "search": args.search,
        "world": args.world,
        "assemblies": results,
    }
    summary["targets"] = targets(results)
    if args.write:
        out = ROOT / "docs" / "results" / "task_closed_loop.json"
        out.write_text(json.dumps(summary, indent=2) + "\n")
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(summary, indent=2) + "\n")
    common.emit(summary)


if __name__ == "__main__":
    main()
