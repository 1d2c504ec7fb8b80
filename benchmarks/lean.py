"""The paired evaluation, lean: through the evaluation's own code (``evaluate_part``: the same
seeds, poses, candidates, draws), with only the variants a benchmark needs (:data:`LEAN`, verified
and oracle_model) and the oracle that knows the draw left out (a bracket's insertion costs ~0.2 s,
and those are 14 of an evaluation's 40 insertions per trial). Used by ``benchmarks/mismatch.py``
and ``benchmarks/cell_networks.py``."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

#: The variants the benchmark plans (the evaluation's others are not needed here and cost an insertion each).
LEAN = ["gqn_only", "full"]


def _lean_oracle(cfg: Any, planner: Any, sim: Any, index: int, t: int, seed: int, seen: Any, grasps: list[Any]) -> list[Any]:
    """oracle_model's row alone (the evaluation's ``_oracle_rows`` without the oracle that knows the draw)."""
    import asmgrasp.pipeline.evaluate as ev

    pool = ev._oracle_pool(cfg, planner, seen[1], seen[0], grasps)
    g, estimate = ev._oracle_model_pick(cfg, sim, pool, seed)
    return [ev._row(cfg.family, "oracle_model", index, t, seed, g, estimate, sim.insert(g, estimate, seed, cfg.noise))]


def _lean_part(job: tuple[Any, str | None, int]) -> list[dict[str, Any]]:
    """One part's trials as ``asmgrasp evaluate`` runs them (the same seeds, poses, candidates, draws
    and code), with only the variants of :data:`LEAN`, verified and oracle_model."""
    import asmgrasp.pipeline.evaluate as ev

    ev.available_variants = lambda models: list(LEAN)  # type: ignore[assignment]
    ev._oracle_rows = _lean_oracle  # type: ignore[assignment]
    cfg, models, index = job
    return ev.evaluate_part((cfg, models, index, None))


def evaluate_lean(cfg: Any, models: str | None, out: Path, workers: int) -> dict[str, Any]:
    """The paired evaluation of ``cfg`` (an ``EvalConfig``) over its parts in ``workers`` processes,
    lean (see :func:`_lean_part`); writes ``out``/metrics.json and trials.jsonl (resumable: done when
    they are there with this config)."""
    import asmgrasp.pipeline.evaluate  # noqa: F401  (registers the evaluation's specs, the oracles too: summarise reports those)
    from asmgrasp.pipeline.summary import summarise
    from asmgrasp.pool import pool_context

    done = out / "metrics.json"
    if done.is_file() and json.loads(done.read_text())["config"] == json.loads(json.dumps(asdict(cfg), default=str)):
        return dict(json.loads(done.read_text()))
    jobs = [(cfg, models, i) for i in range(cfg.parts)]
    rows: list[dict[str, Any]] = []
    with pool_context().Pool(max(1, min(workers or os.cpu_count() or 1, len(jobs)))) as pool:
        for part_rows in pool.imap(_lean_part, jobs):
            rows += part_rows
    m = summarise(cfg, rows)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "trials.jsonl", "w") as fh:
        fh.writelines(json.dumps(r, default=str) + "\n" for r in rows)
    done.write_text(json.dumps(m, indent=1, default=str))
    return m
