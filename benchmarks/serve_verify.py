"""A verified plan's latency through the service, with and without the queue's free slots lent to
its simulators (issue 40: the service verifying on its cores).

Two servers of the same code run side by side: one with ``--max-in-flight 1`` (no slot is free
to lend: the verification runs on the plan's own thread, as before 2026-12-25) and one with
``--max-in-flight 2`` (an idle server lends its second slot: two simulators in threads). Both get
the same ring-shaped gear (48 sections, a 6.3 mm bore: the tests' ring) and the same ``--plans``
verified plans (``verify`` K, ``verify_draws`` M, ``--schedule``; seeds 0, 1, ...), one at a time,
alternated between the servers; the first plan of each (it builds the simulators) is not counted.
Prints, last, one JSON line: per server the p50 round trip and the p50 of the plan's own
``timings_ms.verify``, the slots lent, and the ratio of the two servers' verification times.

    .venv/bin/python benchmarks/serve_verify.py [--plans 8 --verify 4 --verify-draws 4 --schedule halving]
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def main() -> None:
    import httpx
    import trimesh
    from tqdm import tqdm

    from asmgrasp.service.launch import start_server

    ap = common.parser(__doc__)
    common.add(ap, verify=(4, "K (default 4)"), verify_draws=(4, "M (default 4)"))
    ap.add_argument("--plans", type=int, default=8, help="verified plans per server, the first not counted (default 8)")
    ap.add_argument("--schedule", default="halving", help="the verification's schedule: all or halving (default halving)")
    args = ap.parse_args()
    if args.plans < 2:
        raise SystemExit(f"--plans must be at least 2 (the first builds the simulators and is not counted), got {args.plans}")
    with tempfile.TemporaryDirectory(prefix="asmgrasp_serve_verify_") as tmp:
        os.environ["ASMGRASP_CACHE"] = str(Path(tmp) / "cache")  # the servers' own, empty
        mesh = trimesh.creation.annulus(r_min=3.15, r_max=25, height=10, sections=48)
        mesh.apply_translation([0, 0, 5])
        path = Path(tmp) / "ring.stl"
        mesh.export(path)
        servers = {name: start_server("--max-in-flight", str(slots)) for name, slots in (("one_slot", 1), ("two_slots", 2))}
        try:
            ids = {}
            for name, (_, url) in servers.items():
                r = httpx.post(f"{url}/meshes", files={"file": ("ring.stl", path.read_bytes())}, data={"units": "mm"}, timeout=60)
                r.raise_for_status()
                ids[name] = r.json()["mesh_id"]
            trips: dict[str, list[float]] = {n: [] for n in servers}
            checks: dict[str, list[float]] = {n: [] for n in servers}
            for k in tqdm(range(args.plans), desc="plans", file=sys.stderr):
                for name in list(servers) if k % 2 else list(reversed(servers)):
                    body = {
                        "mesh_id": ids[name],
                        "family": "gear",
                        "units": "mm",
                        "seed": k,
                        "verify": args.verify,
                        "verify_draws": args.verify_draws,
                        "verify_schedule": args.schedule,
                    }
                    t0 = time.perf_counter()
                    r = httpx.post(f"{servers[name][1]}/plan", json=body, timeout=300)
                    r.raise_for_status()
                    if k:
                        trips[name].append((time.perf_counter() - t0) * 1e3)
                        checks[name].append(r.json()["timings_ms"]["verify"])
            out: dict[str, Any] = {"config": vars(args)}
            for name, (_, url) in servers.items():
                out[name] = {
                    "round_trip_p50_ms": round(statistics.median(trips[name]), 1),
                    "verify_p50_ms": round(statistics.median(checks[name]), 1),
                    "lent": httpx.get(f"{url}/health").json()["queue"]["lent"],
                }
            out["verify_ratio"] = round(out["two_slots"]["verify_p50_ms"] / out["one_slot"]["verify_p50_ms"], 3)
        finally:
            for proc, _ in servers.values():
                proc.terminate()
                proc.wait(timeout=10)
    common.emit(out)


if __name__ == "__main__":
    main()
