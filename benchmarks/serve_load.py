"""A bounded load test of the planning service on loopback.

Starts ``asmgrasp serve`` (shipped models), uploads a 50 mm gear blank, then ``--clients``
concurrent clients post /plan (1,000 candidates) for ``--seconds``; a request is lost if it fails or
answers other than 200. Prints, last, one JSON line with ``requests``, ``lost``, ``p50_ms``,
``p95_ms``, ``rss_mb_before`` and ``rss_mb_after`` (the server's resident memory after the upload and
after the load). Run: ``.venv/bin/python benchmarks/serve_load.py [--clients 20 --seconds 30]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    import trimesh

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    from asmgrasp.service.launch import start_server

    proc, url = start_server()
    try:
        mesh = trimesh.creation.annulus(r_min=3.15, r_max=25, height=10, sections=48)
        mesh.apply_translation([0, 0, 5])
        with tempfile.TemporaryDirectory() as tmp:
            mesh.export(Path(tmp) / "ring.stl")
            data = (Path(tmp) / "ring.stl").read_bytes()
        mesh_id = httpx.post(f"{url}/meshes", files={"file": ("ring.stl", data)}, data={"units": "mm"}, timeout=60).json()[
            "mesh_id"
        ]
        body = {"mesh_id": mesh_id, "family": "gear", "insertion_frame": [0, 0, 0], "pose": [0.0, 0.0, 0.3], "units": "mm"}
        httpx.post(f"{url}/plan", json=body, timeout=60)  # warm-up
        before = _rss_mb(proc.pid)
        times: list[float] = []
        lost = [0]
        lock = threading.Lock()
        stop = time.monotonic() + args.seconds

        def client(k: int) -> None:
            with httpx.Client(timeout=120) as c:
                n = 0
                while time.monotonic() < stop:
                    t0 = time.perf_counter()
                    try:
                        ok = c.post(f"{url}/plan", json={**body, "seed": k * 100000 + n}).status_code == 200
                    except httpx.HTTPError:
                        ok = False
                    dt = (time.perf_counter() - t0) * 1e3
                    with lock:
                        if ok:
                            times.append(dt)
                        else:
                            lost[0] += 1
                    n += 1

        threads = [threading.Thread(target=client, args=(k,)) for k in range(args.clients)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        after = _rss_mb(proc.pid)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    t = np.array(times)
    print(
        json.dumps(
            {
                "clients": args.clients,
                "seconds": args.seconds,
                "requests": len(t) + lost[0],
                "lost": lost[0],
                "p50_ms": round(float(np.percentile(t, 50)), 1) if len(t) else None,
                "p95_ms": round(float(np.percentile(t, 95)), 1) if len(t) else None,
                "rss_mb_before": round(before, 1),
                "rss_mb_after": round(after, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
