"""The closed-loop evaluation on a user's assembly (``asmgrasp evaluate --task TASK_DIR``).

Every trial places the part where its seed says, samples the planner's candidates once and runs,
paired on that trial's draws (the same part pose, density, friction and execution error):

* ``random``: a random candidate, no correction (task-agnostic grasping);
* ``random_gdn``: the same grasp corrected by GDN's predicted displacement;
* ``random_true``: the same grasp corrected by its true displacement (a perfect GDN);
* ``full``: the cascade's plan (GQN -> GDN -> IQN), corrected by GDN;
* ``verified``: the cascade's best ``verify`` grasps checked in this fixture's simulation
  (``verify_draws`` draws each) and the best taken (:func:`asmgrasp.planner.verify.verified_plan`);
* with ``observe``: ``full_observed`` (full's grasp) and ``observed`` (verified's grasp, else full's),
  the insertion corrected by the in-hand view of the held part (:class:`asmgrasp.planner.observe.Observer`:
  the centre and the yaw; GDN's prediction where the view is refused).

Per variant: the seated rate and the lateral error at first contact (mm), with 95% bootstrap
intervals; paired differences against ``random``. Parts: the task's own, or every part of the
task's family in ``parts_dir`` (each fitted to the fixture).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.config import is_integer_in
from asmgrasp.errors import InputError

VARIANTS = ("random", "random_gdn", "random_true", "full", "verified", "full_observed", "observed")


@dataclass(frozen=True)
class TaskEvalConfig:
    """A task evaluation's settings (defaults run in minutes on a laptop)."""

    trials: int = 40  # per part
    seed: int = 0
    candidates: int = 1000
    verify: int = 4  # 0: no verified variant
    verify_draws: int = 4
    noise: str = "default"
    adapted: bool = True  # plan with the task's adapted IQN where ``asmgrasp adapt`` wrote one
    observe: bool = False  # the in-hand view's variants (full_observed, observed)
    search: str | None = None  # the search where the part stops above the seat (None: the task's own; tasks.Search.parse)
    world: str | None = None  # the cell the trials execute in (a preset or a TOML file; None: the default cell)

    def __post_init__(self) -> None:
        from asmgrasp import bounds

        for key, value, lo, hi in (("trials", self.trials, 1, 100_000), ("candidates", self.candidates, 1, 100_000)):
            if not is_integer_in(value, lo, hi):
                raise InputError(f"--{key} must be an integer in [{lo}, {hi}], got {value!r}")
        if self.verify:
            bounds.VERIFY.check(self.verify, "--verify")
        bounds.VERIFY_DRAWS.check(self.verify_draws, "--verify-draws")
        if not is_integer_in(self.seed, 0):
            raise InputError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if self.search is not None:
            from asmgrasp.tasks import Search

            Search.parse(str(self.search))
        if self.world is not None:
            from asmgrasp.cell import get_cell

            get_cell(self.world)
        if not isinstance(self.observe, bool):
            raise InputError(f"--observe must be true or false, got {self.observe!r}")


def trial_seed(cfg: TaskEvalConfig, part: int, trial: int) -> int:
    return int(np.random.SeedSequence([cfg.seed, 0x7A5C, part, trial]).generate_state(1, np.uint64)[0] >> np.uint64(1))


def planner_for(task: Any, part: Any, models_dir: str | None, candidates: int, runners_up: int, adapted: bool = True) -> Any:
    """The cascade for ``part`` with the shipped (or given) networks, and the task's adapted IQN when it has one."""
    from asmgrasp.models.io import load_models
    from asmgrasp.planner.cascade import Planner
    from asmgrasp.planner.config import PlanConfig

    models = load_models(models_dir)
    if adapted and task.directory is not None and (task.directory / "adapted").is_dir():
        from asmgrasp.pipeline.adapt import adapted_models

        models = adapted_models(models, task)
    return Planner(models, part, PlanConfig(candidates=candidates, runners_up=runners_up))


def _row(variant: str, part: int, trial: int, seed: int, r: Any, grasp: Any) -> dict[str, Any]:
    """One trial's row of one variant: the grasp, the estimate it corrected by and the outcome."""
    return {
        "variant": variant,
        "part": part,
        "trial": trial,
        "seed": seed,
        "grasp": grasp.as_array().tolist(),
        "estimate": r.estimate.as_array().tolist(),
        "lifted": bool(r.lifted),
        "inserted": bool(r.inserted),
        "seated": bool(r.inserted and r.best),
        "lateral_mm": None if r.error is None else float(r.error) * 1e3,
        "search_s": r.search_s if r.attempts else 0.0,
        "err_mm": float(np.linalg.norm((r.estimate.as_array() - r.displacement.as_array())[:3]) * 1e3) if r.lifted else None,
    }


def evaluate_part(args: tuple[TaskEvalConfig, str, str | None, str | None, int, int, int]) -> list[dict[str, Any]]:
    """Trials ``first`` to ``last`` (exclusive) of one part, every variant (a worker's job)."""
    import torch

    from asmgrasp.parts.files import load_part
    from asmgrasp.planner.run import Planning
    from asmgrasp.planner.spec import PlanOptions
    from asmgrasp.planner.verify import runners_up_for
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.tasks import with_search
    from asmgrasp.tasks.assembly import load_task, task_part
    from asmgrasp.types import Displacement

    cfg, task_dir, part_file, models_dir, index, first, last = args
    torch.set_num_threads(1)
    task = with_search(load_task(task_dir), cfg.search)
    part = load_part(part_file) if part_file else task_part(task_dir)
    planner = planner_for(task, part, models_dir, cfg.candidates, runners_up_for(cfg.verify), cfg.adapted)
    sim = InsertionSimulator(part, task=task, cell=cfg.world)  # where the trials execute (the planner assumes the default cell)
    assumed = sim if cfg.world is None else InsertionSimulator(part, task=task)  # what its verification simulates
    options = PlanOptions(candidates=cfg.candidates, verify=cfg.verify, verify_draws=cfg.verify_draws, verify_workers=1)
    rows = []
    for t in range(first, last):
        seed = trial_seed(cfg, index, t)
        pose, depth = sim.table_view(seed, cfg.noise)
        run = Planning(planner, options, seed=seed, seen=(pose, depth), task=task, simulator=assumed, noise=cfg.noise, at=None)
        grasps = run.grasps
        pick = grasps[int(np.random.default_rng(np.random.SeedSequence([seed, 0x4A4D])).integers(len(grasps)))]
        gdn = Displacement.of_row(planner.score(depth, pose, [pick], stages=2)["gdn_world"][0])
        runs: dict[str, tuple[Any, Any]] = {"random": (pick, "zero"), "random_gdn": (pick, gdn), "random_true": (pick, "true")}
        for name in ("full", "verified") if cfg.verify else ("full",):
            chosen = run.plan(name)
            runs[name] = (chosen.best.grasp, chosen.estimate)
        for variant, (g, est) in runs.items():
            rows.append(_row(variant, index, t, seed, sim.insert(g, est, seed, cfg.noise), g))
        if cfg.observe:
            rows += observed_rows(run, sim, part, index, t, seed, cfg)
    return rows


def observed_rows(run: Any, sim: Any, part: Any, index: int, t: int, seed: int, cfg: TaskEvalConfig) -> list[dict[str, Any]]:
    """Trial ``t``'s rows of the in-hand view's variants: ``full_observed`` (full's grasp) and
    ``observed`` (verified's grasp where the run verifies, else full's), each inserted with the
    correction the view of the held part gives (the plan's prediction where the view is refused)."""
    from asmgrasp.planner.observe import Observer, estimate_json

    bases = {"full_observed": "full", "observed": "verified" if cfg.verify else "full"}
    rows = []
    for variant, base in bases.items():
        plan = run.plan(base, observed=True)  # from the grasps whose fingers clear the fixture (planner/reach.py)
        observer = Observer(sim, part, plan.estimate, seed)
        r = sim.insert(plan.best.grasp, observer, seed, cfg.noise)
        row = _row(variant, index, t, seed, r, plan.best.grasp)
        row.update({"observed": estimate_json(observer.last)["view"], "view_s": observer.seconds})
        rows.append(row)
    return rows


def _views(rows: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Per observed variant: how often the view was trusted (``ok``) and each reason it was refused."""
    out: dict[str, dict[str, int]] = {}
    for r in rows:
        if "observed" in r:
            said = out.setdefault(r["variant"], {})
            said[r["observed"]] = said.get(r["observed"], 0) + 1
    return out


def _ci(values: np.ndarray, seed: int) -> list[float]:
    from asmgrasp.pipeline.summary import bootstrap_ci

    return bootstrap_ci(values, seed=seed) if len(values) else [math.nan, math.nan]


def summarize(rows: list[dict[str, Any]], cfg: TaskEvalConfig) -> dict[str, Any]:
    """Per variant: seated rate and lateral error with intervals; paired differences against ``random``."""
    by: dict[str, dict[tuple[int, int], dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(r["variant"], {})[(r["part"], r["trial"])] = r
    keys = sorted(by["random"])
    out: dict[str, Any] = {}
    for v, got in by.items():
        seated = np.array([got[k]["seated"] for k in keys], float)
        lateral = np.array([got[k]["lateral_mm"] for k in keys if got[k]["lateral_mm"] is not None], float)
        base = np.array([by["random"][k]["seated"] for k in keys], float)
        both = [k for k in keys if got[k]["lateral_mm"] is not None and by["random"][k]["lateral_mm"] is not None]
        diff = np.array([got[k]["lateral_mm"] - by["random"][k]["lateral_mm"] for k in both], float)
        out[v] = {
            "trials": len(keys),
            "lift_rate": float(np.mean([got[k]["lifted"] for k in keys])),
            "seated_rate": float(seated.mean()),
            "seated_rate_ci": _ci(seated, cfg.seed),
            "lateral_mm_mean": float(lateral.mean()) if len(lateral) else math.nan,
            "lateral_mm_ci": _ci(lateral, cfg.seed),
            "seated_minus_random": float((seated - base).mean()),
            "seated_minus_random_ci": _ci(seated - base, cfg.seed),
            "lateral_minus_random_mm": float(diff.mean()) if len(diff) else math.nan,
            "lateral_minus_random_ci": _ci(diff, cfg.seed),
        }
    return out


def evaluate_task(
    task_dir: str | Path,
    parts_dir: str | Path | None,
    models_dir: str | None,
    cfg: TaskEvalConfig,
    out: Path | None = None,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """The evaluation of the task in ``task_dir`` (see the module docstring); writes ``metrics.json``
    and ``trials.jsonl`` into ``out`` when given. Returns the metrics."""
    from tqdm import tqdm

    from asmgrasp.io import write_atomic
    from asmgrasp.tasks import with_search
    from asmgrasp.tasks.assembly import load_task

    task = load_task(task_dir)
    files: list[str | None] = [None]
    if parts_dir is not None:
        from asmgrasp.parts.files import load_part

        root = Path(parts_dir)
        if not root.is_dir():
            raise InputError(f"--parts-dir {str(root)!r} is not a directory")
        files = [str(f) for f in sorted(root.glob("*.json")) if load_part(f).family == task.family]
        if not files:
            raise InputError(f"--parts-dir {str(root)!r} holds no {task.family} part files (*.json)")
    chunk = max(1, min(10, math.ceil(cfg.trials / max(workers, 1))))
    jobs = [
        (cfg, str(task_dir), f, models_dir, i, t, min(t + chunk, cfg.trials))
        for i, f in enumerate(files)
        for t in range(0, cfg.trials, chunk)
    ]
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(files) * cfg.trials, unit="trial", disable=not progress)
    if workers > 1 and len(jobs) > 1:
        from asmgrasp.pool import init_worker, pool_context

        with pool_context().Pool(min(workers, len(jobs)), initializer=init_worker) as pool:
            for job, got in zip(jobs, pool.imap(evaluate_part, jobs), strict=True):
                rows += got
                bar.update(job[6] - job[5])
    else:
        for job in jobs:
            rows += evaluate_part(job)
            bar.update(job[6] - job[5])
    bar.close()
    metrics = {
        "task": task.name,
        "family": task.family,
        "parts": len(files),
        "config": asdict(cfg),
        "clearance_mm": task.clearance * 1e3,
        "thresholds_mm": [t * 1e3 for t in task.thresholds],
        "adapted_iqn": bool(cfg.adapted and task.directory is not None and (Path(task.directory) / "adapted").is_dir()),
        "search": with_search(task, cfg.search).search.to_json(),
        "search_s_mean": {
            v: float(np.mean([r["search_s"] for r in rows if r["variant"] == v]))
            for v in VARIANTS
            if any(r["variant"] == v for r in rows)
        },
        "variants": summarize(rows, cfg),
        "observed_views": _views(rows),
        "units": "lateral error: mm at the part's first contact with the fixture",
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "trials.jsonl", "".join(json.dumps(r) + "\n" for r in rows).encode())
        write_atomic(out / "metrics.json", json.dumps(metrics, indent=2).encode())
    return metrics
