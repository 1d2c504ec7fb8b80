"""``asmgrasp evaluate``, ``reproduce`` and ``export``: measuring the planner, the whole pipeline, ONNX."""

from __future__ import annotations

import argparse
from pathlib import Path

from asmgrasp.cli.base import command, integer, refuse_ignored, refuse_orphans, setting_arguments, settings_from, typed
from asmgrasp.parts.registry import family_names_text
from asmgrasp.pipeline.config import EvalConfig

#: The settings of :class:`EvalConfig` that ``asmgrasp evaluate`` takes as options.
EVAL_SETTINGS = (
    "family",
    "parts",
    "parts_dir",
    "trials",
    "seed",
    "candidates",
    "oracle_candidates",
    "oracle_draws",
    "oracle_pool",
    "floor_draws",
    "verify",
    "verify_draws",
    "verify_robust",
    "observe",
    "search",
    "oracles",
    "pose_error",
    "cell",
    "world",
    "allow_other_gripper",
)
#: The settings whose options only shape another's: the verification's and the oracles'.
EVAL_PARENTS = {
    "verify_draws": "verify",
    "verify_robust": "verify",
    "oracle_candidates": "oracles",
    "oracle_draws": "oracles",
    "oracle_pool": "oracles",
}
#: What ``evaluate --task`` does not take (its trials, verification and view are the task's
#: :class:`asmgrasp.pipeline.task_eval.TaskEvalConfig`): refused where given, never dropped.
TASK_IGNORES = (
    "parts",
    "oracle_candidates",
    "oracle_draws",
    "oracle_pool",
    "floor_draws",
    "verify_robust",
    "oracles",
    "pose_error",
    "cell",
    "allow_other_gripper",
)


def _evaluate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--models", help="a models directory (default: the shipped models)")
    setting_arguments(p, EvalConfig, EVAL_SETTINGS)
    p.add_argument(
        "--task",
        help="a task directory (asmgrasp tasks import): the closed loop on the user's own fixture, random vs random "
        "corrected by GDN vs by the true displacement vs planned (and verified with --verify K), paired; its part, or "
        "--parts-dir's of its family",
    )
    p.add_argument("--out", required=True, help="the report directory")
    p.add_argument("--workers", type=integer, default=None, help="processes (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _reproduce_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scale", required=True, help="tiny (minutes), small (about an hour), medium (about 1.5 h) or paper")
    p.add_argument("--out", required=True, help="the run directory (run again to resume)")
    p.add_argument("--seed", type=integer, default=0, help="the run's seed (default 0)")
    p.add_argument("--workers", type=integer, default=None, help="processes (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from asmgrasp.cli.inputs import cell_arguments

    cell_arguments(p, "the cell the run collects, trains, plans and evaluates in")


def _export_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--models", help="a models directory (default: the shipped models for --cell's gripper)")
    p.add_argument("--onnx", required=True, help="the output directory")
    from asmgrasp.cli.inputs import cell_arguments

    cell_arguments(p, "the cell the networks must have been trained for (checked; the export records it)")


@command("evaluate", None, "the paper's evaluation on novel parts, every planner variant paired", _evaluate_arguments)
def evaluate_variants(args: argparse.Namespace) -> None:
    from asmgrasp.errors import InputError
    from asmgrasp.pipeline.evaluate import evaluate

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.task is not None:
        return _evaluate_task(args)
    if args.family is None:
        raise InputError(f"evaluate needs --family ({family_names_text()}) or --task (a task directory)")
    cfg = EvalConfig(**settings_from(args, EvalConfig, EVAL_SETTINGS))
    refuse_orphans(cfg, typed(vars(args)), EVAL_PARENTS)
    if cfg.parts_dir is not None and "parts" in typed(vars(args)):
        raise InputError("--parts does nothing with --parts-dir (every --family part file in it is evaluated): give one")
    from asmgrasp.io import claim_output_dir, mark_output_dir

    out = claim_output_dir(args.out, "report")
    m = evaluate(cfg, args.models, out, args.workers or 0, not args.no_progress)
    mark_output_dir(out, "report")
    from asmgrasp.tasks import task_for

    task = task_for(args.family).metric.key
    for v, r in m["variants"].items():
        rmse = f"rmse {r['rmse_mm']:.1f} mm {r['rmse_deg']:.1f} deg"
        if "floor_rmse_mm" in r:
            rmse += f" (floor {r['floor_rmse_mm']:.1f} mm)"
        print(f"  {v:9s} lift {r['lift_rate']:.3f}  {rmse}  {task} {r[task]:.3f}  (n {r['n']})")
    print(f"report: {Path(args.out) / 'report.md'}")


def _evaluate_task(args: argparse.Namespace) -> None:
    import os

    from asmgrasp.errors import InputError
    from asmgrasp.io import claim_output_dir, mark_output_dir
    from asmgrasp.pipeline.task_eval import TaskEvalConfig, evaluate_task
    from asmgrasp.tasks.assembly import load_task, task_part

    task = load_task(args.task)
    task_part(args.task)  # a task without its part is refused before any work
    if args.family is not None and args.family != task.family:
        raise InputError(f"--family {args.family!r} does not match --task {args.task!r}, which assembles {task.family}s")
    # each value checked as evaluate checks it (--verify-robust bogus refused as plan refuses it), then what --task ignores
    given = EvalConfig(**{**settings_from(args, EvalConfig, EVAL_SETTINGS), "family": task.family})
    refuse_ignored(typed(vars(args)), TASK_IGNORES, "evaluate --task")
    refuse_orphans(given, typed(vars(args)), EVAL_PARENTS)
    trials = args.trials if "trials" in typed(vars(args)) else TaskEvalConfig.trials  # a task's default, not evaluate's 200
    cfg = TaskEvalConfig(
        trials,
        args.seed,
        args.candidates,
        args.verify,
        args.verify_draws,
        observe=bool(args.observe),
        search=args.search,
        world=args.world,
    )
    out = claim_output_dir(args.out, "report")
    m = evaluate_task(args.task, args.parts_dir, args.models, cfg, out, args.workers or os.cpu_count() or 1, not args.no_progress)
    mark_output_dir(out, "report")
    print(f"task {m['task']}: {m['parts']} part(s) x {cfg.trials} trials, clearance {m['clearance_mm']:.3f} mm")
    for v, r in m["variants"].items():
        lo, hi = r["seated_rate_ci"]
        print(
            f"  {v:12s} seated {r['seated_rate']:.2f} [{lo:.2f}, {hi:.2f}]  lateral error {r['lateral_mm_mean']:.2f} mm  "
            f"minus random: seated {r['seated_minus_random']:+.2f} {_interval(r['seated_minus_random_ci'])}, "
            f"lateral {r['lateral_minus_random_mm']:+.2f} mm {_interval(r['lateral_minus_random_ci'])}"
        )
    print(f"report: {out / 'metrics.json'}")


def _interval(ci: list[float]) -> str:
    return f"[{ci[0]:+.2f}, {ci[1]:+.2f}]"


@command("reproduce", None, "generate, collect, train, collect, train, evaluate, report: one command", _reproduce_arguments)
def reproduce_run(args: argparse.Namespace) -> None:
    from asmgrasp.io import claim_output_dir, mark_output_dir
    from asmgrasp.pipeline.reproduce import reproduce

    if args.cell is not None:
        from asmgrasp.cell import get_cell

        get_cell(args.cell)  # a bad cell is named before any work
    out = claim_output_dir(args.out, "run")
    reproduce(args.scale, out, args.seed, args.workers or 0, not args.no_progress, cell=args.cell)
    mark_output_dir(out, "run")


@command("export", None, "export the networks to ONNX and check them against PyTorch", _export_arguments)
def export(args: argparse.Namespace) -> None:
    from asmgrasp.cli.inputs import cell_of
    from asmgrasp.io import claim_output_dir, mark_output_dir
    from asmgrasp.models.export import export_onnx
    from asmgrasp.models.io import load_models, shipped_models_dir
    from asmgrasp.planner.cascade import cell_record

    cell = cell_of(args.cell)
    models = args.models or shipped_models_dir(cell)
    if args.cell is not None:
        cell_record(load_models(models), cell)  # another gripper's networks: refused
    out = claim_output_dir(args.onnx, "onnx", "--onnx")
    report = export_onnx(models, out)
    mark_output_dir(out, "onnx")
    for name, r in report.items():
        check = f"onnxruntime vs PyTorch: max |diff| {r['max_abs_diff']:.2e} of {r['output_scale']:.2f}"
        print(f"  {name:12s} -> {r['file']}  ({check})")
