"""How long a user's CAD mesh takes: file to first plan (empty cache) and again (from the cache),
and the plan's latency on its pieces against a generated gear's in the same run.

Parts (``tests/cad_meshes.py``): the chamfered hex nut, the 24-tooth spur gear with a hub, and a
62 mm chamfered gear of ~50,000 faces (``fine_gear``). Per part:

* ``asmgrasp plan --mesh`` run as a user runs it (a fresh process, ``--insertion-frame auto``, the
  shipped models, torch on one thread) with an empty cache and then again: wall-clock seconds,
  which include the process's start (Python, torch, the models: ~2 s here);
* in this process: the mesh loaded with an empty cache (``load_s``) and from it (``cached_load_s``),
  and the planner's p50 / p90 over ``--plans`` plans (1000 candidates; the depth image rendered
  once), beside a generated gear's (seed 5, index 0), all with torch's default threads.

Prints one JSON line last.

Run: ``.venv/bin/python benchmarks/cad_timing.py [--plans 30]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.cad_meshes


def main() -> None:
    import os

    from tests import cad_meshes

    from asmgrasp.cad import load_mesh_part
    from asmgrasp.models.io import load_models
    from asmgrasp.planner.cascade import PlanConfig, Planner
    from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
    from asmgrasp.types import Pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=30)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="asmgrasp_cadtime_"))
    models = load_models()
    out: dict[str, dict[str, object]] = {}

    def latency(part: object) -> tuple[float, float]:
        planner = Planner(models, part, PlanConfig())  # type: ignore[arg-type]
        pose = Pose.planar(0.0, 0.0, 0.3)
        centre = pose.apply(np.asarray(part.geometric_center))[:2]  # type: ignore[attr-defined]
        depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(pose, centre)  # type: ignore[attr-defined]
        planner.plan(depth, pose, "full", np.random.default_rng(99))  # warm
        ms = [planner.plan(depth, pose, "full", np.random.default_rng(k)).timings_ms["total"] for k in range(args.plans)]
        return round(float(np.percentile(ms, 50)), 1), round(float(np.percentile(ms, 90)), 1)

    from asmgrasp.parts import generate_part
    from asmgrasp.parts.registry import FAMILIES

    p50, p90 = latency(generate_part(FAMILIES["gear"], 5, 0))
    out["generated_gear"] = {"plan_ms_p50": p50, "plan_ms_p90": p90}
    print(f"generated_gear {json.dumps(out['generated_gear'])}", flush=True)
    for name, builder in (("hex_nut", "hex_nut"), ("spur_gear", "spur_gear"), ("fine_gear", "fine_gear")):
        path = getattr(cad_meshes, builder)(work / f"{name}.stl")
        env = {**os.environ, "ASMGRASP_CACHE": str(work / f"cli_cache_{name}"), "OMP_NUM_THREADS": "1"}
        cmd = [sys.executable, "-m", "asmgrasp.cli", "plan", "--mesh", str(path), "--family", "gear", "--units", "mm", "--json"]
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            runs.append(round(time.perf_counter() - t0, 2))
        t0 = time.perf_counter()
        part, _ = load_mesh_part(path, "gear", "auto", units="mm", cache_dir=work / f"cache_{name}")
        load_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        load_mesh_part(path, "gear", "auto", units="mm", cache_dir=work / f"cache_{name}")
        cached_s = time.perf_counter() - t0
        p50, p90 = latency(part)
        row = {
            "faces": len(__import__("trimesh").load(path).faces),
            "pieces": len(part.pieces),
            "decomposition": part.params["decomposition"],
            "height_error_mm": round(1e3 * part.params["height_error"][part.params["decomposition"]][0], 4),
            "bore_mm": round(1e3 * part.params["bore"], 3),
            "clear_bore_mm": round(1e3 * part.params["clear_bore"], 3),
            "cli_file_to_plan_s": runs[0],
            "cli_cached_file_to_plan_s": runs[1],
            "load_s": round(load_s, 2),
            "cached_load_s": round(cached_s, 3),
            "plan_ms_p50": p50,
            "plan_ms_p90": p90,
        }
        out[name] = row
        print(f"{name:10s} {json.dumps(row)}", flush=True)
    print(json.dumps({"plans": args.plans, "parts": out}))


if __name__ == "__main__":
    main()
