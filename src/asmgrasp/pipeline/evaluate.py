"""The paper's evaluation (section 4), paired: every planner variant on the same novel parts, poses,
candidates and noise draws.

Novel parts: part ``i`` of the family under seed ``EVAL_SEED_BASE + S``; training parts come from
seeds below ``EVAL_SEED_BASE`` (every seed this project's commands accept), so the two sets are
disjoint whatever S is. Trial ``t`` of part ``i`` uses one trial seed for every variant: the part
lies at the same pose, the robot's errors are the same draws, and the planners choose from the same
candidates. Two oracles choose among the first ``oracle_candidates`` of those candidates:

* ``oracle`` simulates each on the trial's own draw with the true displacement and keeps the truly
  best outcome (lifted first, then the task's measure): it knows the very draw it executes, which
  no predictor can, so it is an upper bound that no planner reaches.
* ``oracle_model`` simulates each under an *independent* draw of the noise (same pose and image;
  the part's density and friction and the execution error drawn afresh), picks by that outcome,
  and executes the pick on the trial's own draw with the simulated displacement as its estimate:
  what a perfect model of the outcome, which cannot know this draw's unknowns, would reach. The
  honest target for a planner. With ``oracle_draws`` M > 1 it simulates each candidate under M
  independent draws, ranks by the mean over them of the task's graded success (the fraction of the
  family's IQN thresholds met, the objective the cascade estimates), ties by the mean measure, and
  corrects by the mean displacement of the lifted draws: a perfect model of the *expected*
  outcome. ``oracle_pool = "survivors"`` takes its K candidates from GQN's survivors in Q_G order
  (the pool the cascade ranks) instead of the first K sampled.

``verify`` K > 0 adds the variant ``verified`` (:mod:`asmgrasp.planner.verify`): the full
cascade's K best checked in simulation under ``verify_draws`` independent draws (redraws from
``VERIFY_REDRAW``, apart from the oracles' and the floor's), the best expected outcome executed on
the trial's own draw. ``oracles = False`` leaves the two oracles out (the other rows are the same).

``floor_draws`` F > 0 re-runs each variant's executed grasp under F more independent draws: the
spread of the displacement over those draws and the executed one is what no predictor of that grasp
can know, so ``floor_rmse_mm`` beside each variant's ``rmse_mm`` says how far its estimates are from
the best any model could do on the grasps it chose.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.errors import SettingError
from asmgrasp.models.io import FAMILIES, load_models
from asmgrasp.parts import FAMILIES as PART_FAMILIES
from asmgrasp.parts import generate_part
from asmgrasp.parts.registry import EVAL_SEED_BASE
from asmgrasp.pipeline import oracles as oracles  # the oracles registered as specs
from asmgrasp.pipeline.config import EvalConfig, eval_cells, world_perception
from asmgrasp.pipeline.summary import summarise
from asmgrasp.pipeline.trials import Trial
from asmgrasp.planner.cascade import PlanConfig, Planner
from asmgrasp.planner.run import Planning
from asmgrasp.planner.spec import SPECS, PlanOptions, PlanSpec, get_spec, register_spec
from asmgrasp.planner.verify import runners_up_for
from asmgrasp.tasks import task_for


def part_files(cfg: EvalConfig) -> list[Path]:
    """The part files of ``cfg.family`` in ``cfg.parts_dir``, sorted by name."""
    from asmgrasp.parts.files import load_part

    root = Path(cfg.parts_dir or "")
    if not root.is_dir():
        raise SettingError("EvalConfig", "parts_dir", f"{str(root)!r} is not a directory")
    files = [f for f in sorted(root.glob("*.json")) if load_part(f).family == cfg.family]
    if not files:
        raise SettingError("EvalConfig", "parts_dir", f"{str(root)!r} holds no {cfg.family} part files (*.json)")
    return files


def trial_seed(cfg: EvalConfig, part: int, trial: int) -> int:
    return int(
        np.random.SeedSequence([cfg.seed, 0xE7A1, FAMILIES.index(cfg.family), part, trial]).generate_state(1, np.uint64)[0]
        >> np.uint64(1)
    )


def graded_success(family: str, r: Any) -> float:
    """The fraction of the family's IQN thresholds an insertion met (0 when it did not lift or
    insert): what the cascade's expected task success estimates (:meth:`asmgrasp.tasks.Task.graded`)."""
    return task_for(family).graded(r)


def plan_options(cfg: EvalConfig) -> PlanOptions:
    """The plan request every trial's specs share: the evaluation's candidates and verification
    (one thread: a worker is one core)."""
    return PlanOptions(
        candidates=cfg.candidates,
        verify=cfg.verify,
        verify_draws=cfg.verify_draws,
        verify_robust=cfg.verify_robust,
        verify_workers=1,
        observe=cfg.observe,
        search=cfg.search,
        allow_other_gripper=cfg.allow_other_gripper,
    )


def evaluated_specs(cfg: EvalConfig, run: Planning, names: Collection[str] | None = None) -> list[PlanSpec]:
    """The registered specs this evaluation runs, in the reports' order: those ``run`` can plan
    (:meth:`Planning.available`) and, with ``cfg.oracles``, the oracles; with ``names``, only those
    of them named there (default: every registered spec)."""
    chosen = [s for s in SPECS.values() if names is None or s.name in names]
    return [s for s in chosen if run.available(s) or (cfg.oracles and s.needs == "truth")]


def available_variants(cfg: EvalConfig, models: Any) -> list[str]:
    """The names of the specs an evaluation under ``cfg`` with ``models`` runs (oracles included)."""
    part = generate_part(PART_FAMILIES[cfg.family], EVAL_SEED_BASE + cfg.seed, 0)
    cell, _ = eval_cells(cfg)
    planner = Planner(models, part, PlanConfig(candidates=1), cell, cfg.allow_other_gripper)
    run = Planning(planner, plan_options(cfg), seen=(None, None))  # type: ignore[arg-type]
    return [s.name for s in evaluated_specs(cfg, run)]


def evaluate_part(args: tuple[Any, ...]) -> list[dict[str, Any]]:
    """Every trial of eval part ``index`` (generated, or the part file given), every spec; rows of
    outcomes. ``args``: the config, the models directory, the index, the part file or None, and
    optionally the parent's specs (a spawned worker registers those its imports did not: a variant
    registered in the caller's script) and the names of the specs to run (None, the default: every
    one :func:`evaluated_specs` gives)."""
    import torch

    from asmgrasp.parts.files import load_part
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.tasks import task_of, with_search

    cfg, models_dir, index, source = args[:4]
    names = args[5] if len(args) > 5 else None
    for spec in args[4] if len(args) > 4 else ():
        if spec.name not in SPECS:
            register_spec(spec)
    torch.set_num_threads(1)
    part = load_part(source) if source else generate_part(PART_FAMILIES[cfg.family], EVAL_SEED_BASE + cfg.seed, index)
    cell, world = eval_cells(cfg)
    options = plan_options(cfg)
    plan_config = PlanConfig(candidates=cfg.candidates, runners_up=runners_up_for(cfg.verify))
    planner = Planner(load_models(models_dir, cell), part, plan_config, cell, cfg.allow_other_gripper)
    task = with_search(task_of(part), cfg.search)  # the search (--search) every trial and verification makes
    sim = InsertionSimulator(part, cell=world, task=task)  # where the trials execute
    # what the planner's verification simulates: the cell it assumes (the same simulator when the world is it)
    assumed = sim if world.digest() == cell.digest() else InsertionSimulator(part, cell=cell, task=task)
    perception = world_perception(cfg, world)
    rows = []
    for t in range(cfg.trials):
        seed = trial_seed(cfg, index, t)
        pose, depth = sim.table_view(seed, cfg.noise)
        estimated = perception.pose_error != "exact"
        seen = (pose, depth) if not estimated else estimated_view(sim, part, pose, seed, perception)
        # the part checked where the robot believes it lies, in the cell the planner assumes
        run = Planning(
            planner, options, seed=seed, seen=seen, simulator=assumed, noise=cfg.noise, at=seen[0] if estimated else None
        )
        trial = Trial(cfg, part, sim, index, t, seed, (seen[0] if estimated else None, pose))
        for spec in evaluated_specs(cfg, run, names):
            rows.extend(trial.rows(spec, run))
    return rows


def estimated_view(sim: Any, part: Any, pose: Any, seed: int, perception: Any) -> tuple[Any, np.ndarray]:
    """A pose estimate of ``pose`` with ``perception``'s error (drawn from the trial's seed: uniform
    over the disc of radius ``pose_xy`` and within ``pose_yaw``, or Gaussian with those sigmas) and
    the depth image rendered from it, as the paper's robot rendered its image from the estimated pose."""
    from asmgrasp.sim.depth import PlaneDepthCamera
    from asmgrasp.types import Pose

    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x90E5]))
    if perception.pose_error == "uniform":
        r, a = perception.pose_xy * math.sqrt(rng.random()), rng.uniform(0, 2 * math.pi)
        dyaw = rng.uniform(-perception.pose_yaw, perception.pose_yaw)
    else:  # gaussian: each horizontal axis and the yaw with their sigmas
        dx, dy = rng.normal(0.0, perception.pose_xy, 2) if perception.pose_xy else (0.0, 0.0)
        r, a = math.hypot(dx, dy), math.atan2(dy, dx)
        dyaw = rng.normal(0.0, perception.pose_yaw) if perception.pose_yaw else 0.0
    q = np.asarray(pose.quaternion)
    turn = np.array([math.cos(dyaw / 2), 0.0, 0.0, math.sin(dyaw / 2)])
    w1, x1, y1, z1 = turn
    w2, x2, y2, z2 = q
    quat = (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )
    position = (pose.position[0] + r * math.cos(a), pose.position[1] + r * math.sin(a), pose.position[2])
    est = Pose(position, (float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])))
    camera = sim.camera if isinstance(sim.camera, PlaneDepthCamera) else PlaneDepthCamera(part.pieces, sim.config.depth)
    centre = est.apply(np.asarray(part.geometric_center))[:2]
    return est, camera.render(est, centre)


def evaluate(
    cfg: EvalConfig,
    models_dir: str | None,
    out: Path,
    workers: int = 0,
    progress: bool = True,
    specs: Collection[str] | None = None,
) -> dict[str, Any]:
    """Run the evaluation, write ``out/metrics.json``, ``out/trials.jsonl``, ``out/report.md`` and
    figures. ``specs``: the names of the registered specs to run, each where the run can plan it
    (:func:`evaluated_specs`; default: every registered spec); an unknown name is refused."""
    from tqdm import tqdm

    from asmgrasp.planner.cascade import cell_record

    cell, _ = eval_cells(cfg)
    cell_record(load_models(models_dir, cell), cell, cfg.allow_other_gripper)  # a clear error before any work
    workers = workers or os.cpu_count() or 1
    names = None if specs is None else tuple(get_spec(name).name for name in specs)
    registered = tuple(SPECS.values())
    if cfg.parts_dir:
        jobs: list[tuple[Any, ...]] = [(cfg, models_dir, i, str(f), registered, names) for i, f in enumerate(part_files(cfg))]
    else:
        jobs = [(cfg, models_dir, i, None, registered, names) for i in range(cfg.parts)]
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), unit="part", disable=not progress)
    if workers == 1:
        for job in jobs:
            rows += evaluate_part(job)
            bar.update(1)
    else:
        from asmgrasp.pool import pool_context

        with pool_context().Pool(min(workers, len(jobs))) as pool:
            for part_rows in pool.imap(evaluate_part, jobs):
                rows += part_rows
                bar.update(1)
    bar.close()
    metrics = summarise(cfg, rows)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=str))
    with open(out / "trials.jsonl", "w") as fh:
        for r in rows:
            fh.write(json.dumps(r, default=str) + "\n")
    from asmgrasp.pipeline.report import write_report

    write_report(out, metrics, rows, models_dir, [str(j[3]) for j in jobs] if cfg.parts_dir else None)
    return metrics
