"""``benchmarks/serve_load.py --flood``: a flood of cheap and expensive plans at the service
(:func:`flood`; what it prints: the module ``benchmarks.serve_load``'s docstring)."""

from __future__ import annotations

import argparse
import multiprocessing
import threading
import time
from typing import Any

import httpx
import numpy as np

from benchmarks import common


def _ring_upload() -> bytes:
    """The load test's part: a 50 mm gear blank (an annulus of 48 sections, 10 mm high), binary STL in mm."""
    import trimesh

    mesh = trimesh.creation.annulus(r_min=3.15, r_max=25, height=10, sections=48)
    mesh.apply_translation([0, 0, 5])
    return bytes(mesh.export(file_type="stl"))


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 1) if values else None


#: The flood's two kinds of request (beside the ring's mesh id and frame): a cheap plan and the most
#: expensive one the service's fields allow.
FLOOD_KINDS = {"cheap": {"candidates": 1000, "verify": 0}, "expensive": {"candidates": 20000, "verify": 16, "verify_draws": 16}}


def _flood_client(url: str, body: dict[str, object], k: int, args: argparse.Namespace, out: list[dict[str, object]]) -> None:
    """One client: until the flood's end, a request (expensive with ``--expensive-share``, seeded by
    ``k``) after another, pausing ``--pause-s`` after a 503; each answer's kind, status, latency and Retry-After."""
    rng = np.random.default_rng(k)
    stop = time.monotonic() + args.seconds
    with httpx.Client(base_url=url, timeout=args.budget_s + 60) as c:
        n = 0
        while time.monotonic() < stop:
            kind = "expensive" if rng.random() < args.expensive_share else "cheap"
            t0 = time.perf_counter()
            try:
                r = c.post("/plan", json={**body, **FLOOD_KINDS[kind], "seed": k * 100_000 + n})
                status, retry = r.status_code, r.headers.get("retry-after")
            except httpx.HTTPError:
                status, retry = 0, None
            out.append({"kind": kind, "status": status, "s": time.perf_counter() - t0, "retry_after": retry})
            n += 1
            if status == 503:
                time.sleep(args.pause_s)


def _flood_summary(answers: list[dict[str, object]], health: list[float], budget_s: float) -> dict[str, object]:
    """The flood's JSON line: health latency, the answers by status, each answer's latency beside
    the budget, and whether every one was a 200 or a 503 with a Retry-After, within the budget."""

    def ok(a: dict[str, object]) -> bool:
        retry = str(a["retry_after"] or "")
        good = a["status"] == 200 or (a["status"] == 503 and retry.isdigit() and int(retry) >= 1)
        return good and float(a["s"]) <= budget_s  # type: ignore[arg-type]

    by = {kind: [a for a in answers if a["kind"] == kind] for kind in FLOOD_KINDS}
    ms = {k: [float(a["s"]) * 1e3 for a in v if a["status"] == 200] for k, v in by.items()}  # type: ignore[arg-type]
    refused = [float(a["s"]) * 1e3 for a in answers if a["status"] == 503]  # type: ignore[arg-type]
    retries = [int(str(a["retry_after"])) for a in answers if a["status"] == 503 and str(a["retry_after"]).isdigit()]
    return {
        "health_p50_ms": _pct(health, 50),
        "health_p99_ms": _pct(health, 99),
        "health_max_ms": round(max(health), 1) if health else None,
        "health_polls": len(health),
        "requests": len(answers),
        "status_200": sum(a["status"] == 200 for a in answers),
        "status_503": len(refused),
        "status_other": sum(a["status"] not in (200, 503) for a in answers),
        "by_kind": {k: {"sent": len(v), "200": sum(a["status"] == 200 for a in v)} for k, v in by.items()},
        "ok_ms": {k: {"p50": _pct(v, 50), "p99": _pct(v, 99), "max": _pct(v, 100)} for k, v in ms.items()},
        "refused_ms": {"p50": _pct(refused, 50), "p99": _pct(refused, 99), "max": _pct(refused, 100)},
        "retry_after_s": [min(retries), max(retries)] if retries else None,
        "budget_s": budget_s,
        "worst_latency_over_budget": round(max(float(a["s"]) for a in answers) / budget_s, 3) if answers else None,  # type: ignore[arg-type]
        "every_request_answered_within_budget": all(ok(a) for a in answers),
        "answers_200": sorted([a["kind"][0], round(float(a["s"]), 2)] for a in answers if a["status"] == 200),  # type: ignore[arg-type, index]
    }


def _poll_health(url: str, every_s: float, stop: Any, out: Any) -> None:
    """``GET /health`` every ``every_s`` until ``stop``, in a process of its own (the clients' threads
    would otherwise share its interpreter); its latencies (ms) sent down ``out``."""
    times: list[float] = []
    with httpx.Client(base_url=url, timeout=60) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            c.get("/health").raise_for_status()
            times.append((time.perf_counter() - t0) * 1e3)
            time.sleep(every_s)
    out.send(times)


def flood(args: argparse.Namespace) -> None:
    """``--flood``: ``--clients`` clients send cheap and expensive plans (:data:`FLOOD_KINDS`) for
    ``--seconds`` at a server started with ``--budget-s`` (and ``--max-in-flight`` / ``--max-waiting``
    where given), while one more polls ``/health`` every ``--health-every-s``."""
    from asmgrasp.service.launch import start_server

    extra = ["--budget-s", str(args.budget_s)]
    for flag, value in (("--max-in-flight", args.max_in_flight), ("--max-waiting", args.max_waiting)):
        extra += [flag, str(value)] if value is not None else []
    proc, url = start_server(*extra)
    answers: list[dict[str, object]] = []
    try:
        with httpx.Client(base_url=url, timeout=120) as c:
            mesh_id = c.post("/meshes", files={"file": ("ring.stl", _ring_upload())}, data={"units": "mm"}).json()["mesh_id"]
            body = {"mesh_id": mesh_id, "family": "gear", "insertion_frame": [0, 0, 0], "pose": [0.0, 0.0, 0.3], "units": "mm"}
            c.post("/plan", json=body).raise_for_status()  # warm-up: the part parsed and kept
        ctx = multiprocessing.get_context("fork")  # before the clients' threads
        stop, (mine, theirs) = ctx.Event(), ctx.Pipe()
        poller = ctx.Process(target=_poll_health, args=(url, args.health_every_s, stop, theirs))
        poller.start()
        clients = [threading.Thread(target=_flood_client, args=(url, body, k, args, answers)) for k in range(args.clients)]
        for t in clients:
            t.start()
        for t in clients:
            t.join()
        stop.set()
        health = mine.recv()
        poller.join()
        queue = httpx.get(f"{url}/health", timeout=60).json()["queue"]
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    summary = _flood_summary(answers, health, args.budget_s)
    common.emit(
        {"clients": args.clients, "seconds": args.seconds, "expensive_share": args.expensive_share, **summary, "queue": queue}
    )
