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
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.errors import SettingError
from asmgrasp.models.io import FAMILIES, load_models
from asmgrasp.parts.registry import EVAL_SEED_BASE
from asmgrasp.pipeline.config import EvalConfig, eval_cells, world_perception
from asmgrasp.pipeline.summary import summarise
from asmgrasp.planner.cascade import PLANNED, PlanConfig, Planner
from asmgrasp.planner.verify import runners_up_for, verified_plan, verify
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


def _outcome(family: str, r: Any) -> float:
    """The task's measure, lower is better (mm; inf: not inserted): :meth:`asmgrasp.tasks.Task.measure`."""
    return task_for(family).measure(r)


def _row(family: str, variant: str, part: int, trial: int, seed: int, grasp: Any, estimate: Any, r: Any) -> dict[str, Any]:
    pred, true = estimate.as_array(), r.displacement.as_array()
    return {
        "variant": variant,
        "part": part,
        "trial": trial,
        "seed": seed,
        "grasp": grasp.as_array().tolist(),
        "lifted": bool(r.lifted),
        "inserted": bool(r.inserted),
        "err_mm": float(np.linalg.norm(pred[:3] - true[:3]) * 1e3) if r.lifted else None,
        "err_deg": float(abs(math.degrees(math.remainder(pred[3] - true[3], 2 * math.pi)))) if r.lifted else None,
        "error_mm": None if r.error is None else float(r.error) * 1e3,
        "best": r.best,
        "measure": _outcome(family, r),
        "near_frame": None,
        "estimate": pred.tolist(),
        "displacement": true.tolist(),
    }


def available_variants(models: Any) -> list[str]:
    """The planner variants these models can run (``confident`` needs a GDN that predicts its spread)."""
    return [v for v in PLANNED if v != "confident" or models.gdn.config.uncertainty]


def evaluate_part(args: tuple[EvalConfig, str | None, int, str | None]) -> list[dict[str, Any]]:
    """Every trial of eval part ``index`` (generated, or the part file given), every variant; rows of outcomes."""
    import torch

    from asmgrasp.parts import FAMILIES as PART_FAMILIES
    from asmgrasp.parts import generate_part
    from asmgrasp.parts.files import load_part
    from asmgrasp.sim.insert import InsertionSimulator

    cfg, models_dir, index, source = args
    torch.set_num_threads(1)
    part = load_part(source) if source else generate_part(PART_FAMILIES[cfg.family], EVAL_SEED_BASE + cfg.seed, index)
    cell, world = eval_cells(cfg)
    plan_config = PlanConfig(candidates=cfg.candidates, runners_up=runners_up_for(cfg.verify))
    planner = Planner(load_models(models_dir, cell), part, plan_config, cell, cfg.allow_other_gripper)
    sim = InsertionSimulator(part, cell=world)  # where the trials execute
    # what the planner's verification simulates: the cell it assumes (the same simulator when the world is it)
    assumed = sim if world.digest() == cell.digest() else InsertionSimulator(part, cell=cell)
    perception = world_perception(cfg, world)
    planned = available_variants(planner.models)
    frame_local = np.asarray(part.insertion_frame.position)
    rows = []
    for t in range(cfg.trials):
        seed = trial_seed(cfg, index, t)
        pose, depth = sim.observe(seed, cfg.noise)
        grasps = planner.candidates(np.random.default_rng(np.random.SeedSequence([seed, 0xCA4D])))
        frame = pose.apply(frame_local)[:2]
        estimated = perception.pose_error != "exact"
        seen_pose, seen_depth = (pose, depth) if not estimated else _estimated(sim, part, pose, seed, perception)
        plans = planner.plan_variants(seen_depth, seen_pose, planned, grasps=grasps)  # the networks run once for all
        if cfg.verify:  # the part checked where the robot believes it lies, in the cell the planner assumes
            at = seen_pose if estimated else None
            plans["verified"] = verified_plan(plans["full"], assumed, seed, cfg.verify, cfg.verify_draws, cfg.noise, at)
            if cfg.verify_robust != "mean":
                plans["verified_robust"] = replace(
                    verified_plan(plans["full"], assumed, seed, cfg.verify, cfg.verify_draws, cfg.noise, at, cfg.verify_robust),
                    variant="verified_robust",
                )
        inserted: dict[bytes, Any] = {}  # variants that chose the same grasp and correction: simulated once
        for variant, plan in plans.items():
            g = _executed(part, plan.best.grasp, seen_pose, pose)
            key = np.concatenate([g.as_array(), plan.estimate.as_array()]).tobytes()
            if key not in inserted:
                inserted[key] = sim.insert(g, plan.estimate, seed, cfg.noise, belief=seen_pose if estimated else None)
            r = inserted[key]
            row = _row(cfg.family, variant, index, t, seed, g, plan.estimate, r)
            where = pose.apply(np.asarray(part.geometric_center) + g.as_array()[:3])[:2]
            row["near_frame"] = bool(np.hypot(*(where - frame)) < 0.02)
            rows.append(row)
        if cfg.floor_draws:
            for row in rows[-len(plans) :]:
                row["floor_var_mm2"] = _floor_variance(sim, row, seed, cfg)
        if cfg.observe:  # the chosen grasp again, its insertion corrected by the in-hand view
            chosen = plans.get("verified", plans["full"])
            poses = (seen_pose if estimated else None, pose)
            rows.append(_observed_row(cfg, part, sim, chosen, (index, t, seed), poses))
            if "verified_robust" in plans:  # verified_robust's grasp (with robust "observed": chosen for the view)
                rows.append(_observed_row(cfg, part, sim, plans["verified_robust"], (index, t, seed), poses, "observed_robust"))
        if cfg.oracles:
            rows.extend(_oracle_rows(cfg, planner, sim, index, t, seed, (seen_pose, seen_depth), grasps))
    return rows


def _observed_row(
    cfg: EvalConfig,
    part: Any,
    sim: Any,
    plan: Any,
    trial: tuple[int, int, int],
    poses: tuple[Any, Any],
    variant: str = "observed",
) -> dict[str, Any]:
    """Trial ``trial`` (part, trial, seed)'s row of ``observed``: ``plan``'s grasp, the insertion
    corrected by the in-hand view (:class:`asmgrasp.planner.observe.Observer`; ``plan``'s estimate
    where the view is refused); ``poses``: the believed pose before the grasp (None: the truth)
    and the true one."""
    from asmgrasp.planner.observe import Observer, estimate_json

    index, t, seed = trial
    belief, pose = poses
    g = _executed(part, plan.best.grasp, belief or pose, pose)
    observer = Observer(sim, part, plan.estimate, seed, belief)
    r = sim.insert(g, observer, seed, cfg.noise, belief=belief)
    row = _row(cfg.family, variant, index, t, seed, g, r.estimate, r)
    said = estimate_json(observer.last)
    row.update(
        {
            "observed": said["view"],
            "view_inliers": said["inliers"],
            "view_spread_mm": said["spread_mm"],
            "view_s": observer.seconds,
        }
    )
    return row


def _oracle_rows(
    cfg: EvalConfig, planner: Any, sim: Any, index: int, t: int, seed: int, seen: tuple[Any, Any], grasps: list[Any]
) -> list[dict[str, Any]]:
    """Trial ``t``'s rows of oracle_model and oracle."""
    rows = []
    pool = _oracle_pool(cfg, planner, seen[1], seen[0], grasps)
    best = None
    for k, g in pool:
        r = sim.insert(g, "true", seed, cfg.noise)
        key = (0 if r.lifted else 1, _outcome(cfg.family, r), k)
        if best is None or key < best[0]:
            best = (key, g, r)
    assert best is not None
    g, estimate = _oracle_model_pick(cfg, sim, pool, seed)
    executed = sim.insert(g, estimate, seed, cfg.noise)
    rows.append(_row(cfg.family, "oracle_model", index, t, seed, g, estimate, executed))
    if cfg.floor_draws:
        rows[-1]["floor_var_mm2"] = _floor_variance(sim, rows[-1], seed, cfg)
    _, g, r = best
    rows.append(_row(cfg.family, "oracle", index, t, seed, g, r.displacement, r))
    return rows


#: The redraw index of the independent draw ``oracle_model`` simulates (any fixed number); with
#: ``oracle_draws`` M it takes M consecutive indices from here.
ORACLE_MODEL_REDRAW = 1
#: The first redraw index of the floor's draws (apart from the oracle's).
FLOOR_REDRAW = 1000


def _oracle_pool(cfg: EvalConfig, planner: Any, depth: np.ndarray, pose: Any, grasps: list[Any]) -> list[tuple[int, Any]]:
    """oracle_model's and oracle's K candidates with their indices: the first K sampled, or GQN's
    first K survivors (:meth:`Planner.survivors`: the pool the cascade ranks, best Q_G first)."""
    if cfg.oracle_pool == "candidates":
        return list(enumerate(grasps[: cfg.oracle_candidates]))
    keep = planner.survivors(planner.score(depth, pose, grasps, stages=1)["q_g"])
    return [(int(i), grasps[int(i)]) for i in keep[: cfg.oracle_candidates]]


def graded_success(family: str, r: Any) -> float:
    """The fraction of the family's IQN thresholds an insertion met (0 when it did not lift or
    insert): what the cascade's expected task success estimates (:meth:`asmgrasp.tasks.Task.graded`)."""
    return task_for(family).graded(r)


def _oracle_model_pick(cfg: EvalConfig, sim: Any, pool: list[tuple[int, Any]], seed: int) -> tuple[Any, Any]:
    """oracle_model's grasp and estimate: the pool's best by its outcome under independent draws."""
    if cfg.oracle_draws > 1:  # a perfect model of the expected outcome (the verification's choice)
        v = verify(sim, [g for _, g in pool], seed, cfg.noise, cfg.oracle_draws, ORACLE_MODEL_REDRAW, [k for k, _ in pool])
        return v.grasp, v.estimate
    best: tuple[Any, Any, Any] | None = None
    for k, g in pool:  # the oracle: one draw, lifted first, then the measure
        m = sim.insert(g, "true", seed, cfg.noise, redraw=ORACLE_MODEL_REDRAW)
        key = (0 if m.lifted else 1, _outcome(cfg.family, m), k)
        if best is None or key < best[0]:
            best = (key, g, m.displacement)
    assert best is not None
    return best[1], best[2]


def _floor_variance(sim: Any, row: dict[str, Any], seed: int, cfg: EvalConfig) -> float | None:
    """The sample variance (mm^2, summed over x, y, z) of the displacement of the row's grasp over
    the executed draw and ``floor_draws`` independent ones (lifted draws only; None under two)."""
    from asmgrasp.types import Grasp

    if not row["lifted"]:
        return None
    g = Grasp(*row["grasp"])
    d = [np.asarray(row["displacement"])]
    for j in range(cfg.floor_draws):
        r = sim.run(g, seed, cfg.noise, redraw=FLOOR_REDRAW + j)
        if r.lifted:
            d.append(r.displacement.as_array())
    if len(d) < 2:
        return None
    x = np.array(d)[:, :3] * 1e3
    return float(x.var(axis=0, ddof=1).sum())


def _estimated(sim: Any, part: Any, pose: Any, seed: int, perception: Any) -> tuple[Any, np.ndarray]:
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


def _executed(part: Any, grasp: Any, seen: Any, true: Any) -> Any:
    """The grasp the robot executes on the true part when it planned ``grasp`` on the part at ``seen``."""
    from asmgrasp.types import Grasp

    if seen is true:
        return grasp
    centre = np.asarray(part.geometric_center)
    world = seen.apply(centre + grasp.as_array()[:3])
    local = true.rotation_matrix().T @ (world - np.asarray(true.position)) - centre
    return Grasp.wrapped(float(local[0]), float(local[1]), float(local[2]), seen.yaw + grasp.gtheta - true.yaw)


def evaluate(cfg: EvalConfig, models_dir: str | None, out: Path, workers: int = 0, progress: bool = True) -> dict[str, Any]:
    """Run the evaluation, write ``out/metrics.json``, ``out/trials.jsonl``, ``out/report.md`` and figures."""
    from tqdm import tqdm

    from asmgrasp.planner.cascade import cell_record

    cell, _ = eval_cells(cfg)
    cell_record(load_models(models_dir, cell), cell, cfg.allow_other_gripper)  # a clear error before any work
    workers = workers or os.cpu_count() or 1
    if cfg.parts_dir:
        jobs: list[tuple[EvalConfig, str | None, int, str | None]] = [
            (cfg, models_dir, i, str(f)) for i, f in enumerate(part_files(cfg))
        ]
    else:
        jobs = [(cfg, models_dir, i, None) for i in range(cfg.parts)]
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

    write_report(out, metrics, rows, models_dir)
    return metrics
