"""The page's round trip: ``POST /plan/view`` for a generated part, as the page asks it.

Starts ``asmgrasp serve`` (shipped models), keeps a generated part of each family
(``POST /meshes/generated``, index 0, seed 0), plans each once to warm up, then posts
``/plan/view`` (1,000 candidates, no verification: the page's defaults) ``--requests`` times per
family, one at a time, and ``/plan`` as many times for comparison. Prints, last, one JSON line:
per family and overall the round trip's p50 and p95 (ms, measured by the client: what a person
waits for, less the browser's drawing), the server's own ``timings_ms.view`` (the scene and the
picture) and the same for ``/plan`` (the plan alone), and the answer's size (bytes). Run:
``.venv/bin/python benchmarks/view_latency.py [--requests 20]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 1)


def main() -> None:
    from asmgrasp.service.launch import start_server

    parser = common.parser(__doc__)
    parser.add_argument("--requests", type=int, default=20, help="requests per family and route (default 20)")
    common.add(parser, families=("bracket,gear,shape", "comma-separated (default bracket,gear,shape)"))
    args = parser.parse_args()
    proc, url = start_server()
    out: dict[str, dict[str, float]] = {}
    trips: list[float] = []
    try:
        with httpx.Client(base_url=url, timeout=120) as c:
            for family in args.families.split(","):
                kept = c.post("/meshes/generated", json={"family": family, "index": 0, "seed": 0}).json()
                body = {"mesh_id": kept["mesh_id"], "family": family, "units": "m", "candidates": 1000, "verify": 0}
                c.post("/plan/view", json=body).raise_for_status()  # warm-up: the part parsed and kept
                view, drawn, plain, size = [], [], [], 0
                for k in range(args.requests):
                    t0 = time.perf_counter()
                    r = c.post("/plan/view", json={**body, "seed": k})
                    view.append((time.perf_counter() - t0) * 1e3)
                    r.raise_for_status()
                    drawn.append(r.json()["timings_ms"]["view"])
                    size = len(r.content)
                    t0 = time.perf_counter()
                    c.post("/plan", json={**body, "seed": k}).raise_for_status()
                    plain.append((time.perf_counter() - t0) * 1e3)
                trips += view
                out[family] = {
                    "view_p50_ms": _pct(view, 50),
                    "view_p95_ms": _pct(view, 95),
                    "drawing_p50_ms": _pct(drawn, 50),
                    "plan_p50_ms": _pct(plain, 50),
                    "answer_bytes": size,
                }
                print(family, out[family], flush=True)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    common.emit({"requests": args.requests, "view_p50_ms": _pct(trips, 50), "view_p95_ms": _pct(trips, 95), "families": out})


if __name__ == "__main__":
    main()
