"""How long a user's CAD mesh takes: file to first plan (empty cache) and again (from the cache),
and the plan's latency on its pieces.

Parts (``tests/cad_meshes.py``): the chamfered hex nut, the 24-tooth spur gear with a hub, and a
62 mm chamfered gear of ~50,000 faces (``fine_gear``). Per part: ``asmgrasp plan --mesh`` run as a
user runs it (a fresh process, ``--insertion-frame auto``, the shipped models) with an empty cache
and then again, wall-clock seconds each; then, in this process, the pieces and the planner's p50 /
p90 over ``--plans`` plans (1000 candidates, one thread). Prints one JSON line last.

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

    import torch
    from tests import cad_meshes

    from asmgrasp.parts.cad import load_mesh_part
    from asmgrasp.planner.cascade import PlanConfig, Planner, load_models
    from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
    from asmgrasp.types import Pose

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=30)
    args = ap.parse_args()
    torch.set_num_threads(1)
    work = Path(tempfile.mkdtemp(prefix="asmgrasp_cadtime_"))
    models = load_models()
    out = {}
    for name, builder in (("hex_nut", "hex_nut"), ("spur_gear", "spur_gear"), ("fine_gear", "fine_gear")):
        path = getattr(cad_meshes, builder)(work / f"{name}.stl")
        env = {**os.environ, "ASMGRASP_CACHE": str(work / f"cache_{name}"), "OMP_NUM_THREADS": "1"}
        cmd = [sys.executable, "-m", "asmgrasp.cli", "plan", "--mesh", str(path), "--family", "gear", "--units", "mm", "--json"]
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            runs.append(round(time.perf_counter() - t0, 2))
        part, _ = load_mesh_part(path, "gear", "auto", units="mm", cache_dir=work / f"cache_{name}")
        planner = Planner(models, part, PlanConfig())
        pose = Pose.planar(0.0, 0.0, 0.3)
        depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(pose, pose.apply(np.asarray(part.geometric_center))[:2])
        ms = [planner.plan(depth, pose, "full", np.random.default_rng(k)).timings_ms["total"] for k in range(args.plans)]
        row = {
            "faces": len(__import__("trimesh").load(path).faces),
            "pieces": len(part.pieces),
            "decomposition": part.params["decomposition"],
            "height_error_mm": round(1e3 * part.params["height_error"][part.params["decomposition"]][0], 4),
            "bore_mm": round(1e3 * part.params["bore"], 3),
            "clear_bore_mm": round(1e3 * part.params["clear_bore"], 3),
            "file_to_plan_s": runs[0],
            "cached_file_to_plan_s": runs[1],
            "plan_ms_p50": round(float(np.percentile(ms, 50)), 1),
            "plan_ms_p90": round(float(np.percentile(ms, 90)), 1),
        }
        out[name] = row
        print(f"{name:10s} {json.dumps(row)}", flush=True)
    print(json.dumps({"plans": args.plans, "parts": out}))


if __name__ == "__main__":
    main()
