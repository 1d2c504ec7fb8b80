"""A fresh service's first plan beside a warm one's (issue 40), from an empty cache.

Per round (``--rounds``, default 2): a new, empty ``ASMGRASP_CACHE`` (no ONNX export, no part
decomposed), ``asmgrasp serve`` started (``startup_s``: until ``/health`` answers), then, as the
page does, ``POST /meshes/generated`` and ``POST /plan/view`` for part 0 of ``--family`` (the
first plan: ``first_s``), the same for part 1 (a new part on the now warm server: ``new_s``, the
warm reference, which imports its mesh as the first did) and ``/plan/view`` of part 1 again
(``again_s``: the part cached too). The server is stopped between rounds. Each round runs the
server as started by default (it plans one generated gear before it answers: ``warm``) and with
``--no-warm-up`` (``cold``: what a first plan cost before), one after the other. Prints, last, one
JSON line: per arm and round those times, their medians, and ``first_over_new`` (the target: at
most 2).

    .venv/bin/python benchmarks/first_plan.py [--rounds 2 --family gear]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*


def _plan_part(c: httpx.Client, family: str, index: int) -> tuple[float, str, Any]:
    """``/meshes/generated`` then ``/plan/view`` of part ``index``: seconds, its mesh id and frame."""
    t0 = time.perf_counter()
    r = c.post("/meshes/generated", json={"family": family, "index": index, "seed": 0})
    r.raise_for_status()
    made = r.json()
    _view(c, family, made["mesh_id"], made["insertion_frame"])
    return time.perf_counter() - t0, made["mesh_id"], made["insertion_frame"]


def _view(c: httpx.Client, family: str, mesh_id: str, frame: Any) -> None:
    body = {"mesh_id": mesh_id, "family": family, "units": "m", "insertion_frame": frame, "seed": 0}
    r = c.post("/plan/view", json=body)
    if r.status_code != 200:
        raise SystemExit(f"/plan/view answered {r.status_code}: {r.text[:300]}")


def one_round(family: str, *extra: str) -> dict[str, float]:
    from asmgrasp.service.launch import start_server

    with tempfile.TemporaryDirectory() as cache:
        os.environ["ASMGRASP_CACHE"] = cache  # the server inherits it: nothing exported, nothing decomposed
        t0 = time.perf_counter()
        proc, url = start_server(*extra, timeout_s=300.0)
        startup = time.perf_counter() - t0
        try:
            with httpx.Client(base_url=url, timeout=300) as c:
                first, _, _ = _plan_part(c, family, 0)
                new, mesh_id, frame = _plan_part(c, family, 1)
                t1 = time.perf_counter()
                _view(c, family, mesh_id, frame)
                again = time.perf_counter() - t1
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    return {"startup_s": startup, "first_s": first, "new_s": new, "again_s": again}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--family", default="gear")
    args = ap.parse_args()
    arms: dict[str, list[dict[str, float]]] = {"warm": [], "cold": []}
    for k in range(args.rounds):
        for arm, extra in (("warm", ()), ("cold", ("--no-warm-up",))):
            arms[arm].append(one_round(args.family, *extra))
            print(f"round {k} {arm}: " + ", ".join(f"{n} {v:.2f}" for n, v in arms[arm][-1].items()), file=sys.stderr)
    out: dict[str, Any] = {"benchmark": "first_plan", "family": args.family, "cores": os.cpu_count()}
    for arm, rounds in arms.items():
        med = {n: float(np.median([r[n] for r in rounds])) for n in rounds[0]}
        out[arm] = {"rounds": rounds, "median": med, "first_over_new": med["first_s"] / med["new_s"]}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
