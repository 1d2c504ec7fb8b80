"""``asmgrasp plan``: a grasp for a part (generated or a user's mesh) from the cascade."""

from __future__ import annotations

import argparse
from typing import Any

from asmgrasp.cli.base import command, integer, setting_arguments
from asmgrasp.cli.inputs import (
    cell_arguments,
    cell_of,
    floats,
    load_mesh,
    mesh_arguments,
    refuse_mesh_options,
    task_argument,
    task_of,
    task_part,
)
from asmgrasp.planner.config import PlanConfig


def _plan_arguments(p: argparse.ArgumentParser) -> None:
    what = p.add_mutually_exclusive_group()
    what.add_argument("--part", help="a part file")
    what.add_argument("--mesh", help="a CAD mesh (.stl, .obj, .ply) lying on its bottom face")
    mesh_arguments(p)
    task_argument(p)
    p.add_argument("--pose", help="with --mesh: X,Y,YAW where the part lies on the table (m, rad; default 0,0,0)")
    p.add_argument("--family", help="bracket, gear or shape (the task; default with --task: the task's)")
    p.add_argument("--models", help="a models directory (default: the shipped models)")
    p.add_argument("--seed", type=integer, default=0, help="where the part lies (as trial SEED places it) and the candidates")
    p.add_argument(
        "--variant", default="full", help="full (default: ranked by Q_G x Q_I), full_qi, confident, gqn_gdn, gqn_only or random"
    )
    setting_arguments(p, PlanConfig, ("candidates",))
    p.add_argument(
        "--verify",
        type=integer,
        default=0,
        metavar="K",
        help="check the full cascade's best K grasps in simulation (the part where it lies, under --verify-draws "
        "draws of its unknown density, friction and execution error) and take the one that inserts best "
        "(variant verified; 0: no check, the default)",
    )
    p.add_argument("--verify-draws", type=integer, default=4, metavar="M", help="draws per checked grasp (default 4)")
    p.add_argument(
        "--verify-workers",
        type=integer,
        default=None,
        metavar="N",
        help="simulate N draws at once, on N copies of the simulator in threads (default: this machine's cores)",
    )
    p.add_argument(
        "--verify-robust",
        default="mean",
        help="how the draws score a grasp: mean (default), quantile (their lower quartile first), widened "
        "(draws over the cell's unknowns widened: slipperier pads, a wider density range, twice the robot's errors) "
        "or observed (each draw's insertion corrected by its in-hand view: a grasp chosen for the view; with --observe)",
    )
    p.add_argument(
        "--observe",
        action="store_true",
        help="then execute the plan in simulation with the insertion corrected by the in-hand view (the held part "
        "seen by the cell's in-hand camera and its mesh registered; the prediction kept where the view is refused) "
        "and report the observed displacement beside the predicted one (variant observed)",
    )
    p.add_argument("--onnx", help="run the networks on ONNX Runtime from this export directory instead")
    cell_arguments(p, "the cell the plan is for (its gripper, robot and camera; the verification runs in it)")
    p.add_argument(
        "--allow-other-gripper",
        action="store_true",
        help="plan with networks trained for another gripper geometry (refused without it; the plan names both)",
    )
    p.add_argument("--json", action="store_true", help="print the plan as one JSON object")
    p.add_argument("--out", help="PNG: the plan and the runners-up on the depth image, with the masks")


def _check_plan_options(args: argparse.Namespace) -> None:
    """What can be refused before any work: the family, and --verify with its variant and range."""
    from asmgrasp import bounds
    from asmgrasp.errors import InputError
    from asmgrasp.parts.registry import FAMILIES

    if not args.part and not args.mesh and not args.task:
        raise InputError("plan needs --part (a part file), --mesh (a CAD mesh) or --task (a task directory and its part)")
    if args.family is None and not args.task:
        raise InputError("plan needs --family (bracket, gear or shape) unless --task gives it")
    if args.family is not None and args.family not in FAMILIES:
        raise InputError(f"--family must be one of {', '.join(FAMILIES)}, got {args.family!r}")
    if args.verify and args.variant != "full":
        raise InputError(f"--verify checks the full cascade's plan; got --variant {args.variant!r}")
    bounds.VERIFY.check(args.verify, "--verify")
    bounds.VERIFY_DRAWS.check(args.verify_draws, "--verify-draws")
    if args.verify_workers is not None:
        bounds.VERIFY_WORKERS.check(args.verify_workers, "--verify-workers")


def _part_and_task(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    """The part (of --part, --mesh or --task), where --mesh's lies (else None: where trial --seed
    drops it), and the task."""
    from asmgrasp import bounds
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part

    pose = None
    if args.mesh:
        from asmgrasp.types import Pose

        x, y, yaw = floats("--pose", args.pose or "0,0,0", (3,))
        bounds.check_vector((x, y, yaw), (bounds.TABLE, bounds.TABLE, bounds.ANGLE), "--pose", ("X", "Y", "YAW"))
        part = load_mesh(args)
        pose = Pose.planar(x, y, yaw)
    elif args.part:
        refuse_mesh_options(args)
        part = load_part(args.part)
    else:
        refuse_mesh_options(args, "--task")
        part = task_part(args.task)
    task = task_of(args)
    args.family = args.family or part.family
    if task is not None and task.family != part.family:
        raise InputError(f"--task {args.task!r} assembles {task.family}s; the part is a {part.family}")
    if args.family != part.family:
        raise InputError(f"--family {args.family!r} does not match the part, a {part.family}")
    return part, pose, task


@command("plan", None, "plan a grasp for a part with the cascade GQN -> GDN -> IQN", _plan_arguments)
def plan(args: argparse.Namespace) -> None:
    import json

    import numpy as np

    from asmgrasp import api
    from asmgrasp.io import check_picture_file

    out = check_picture_file(args.out) if args.out else None
    _check_plan_options(args)
    part, pose, task = _part_and_task(args)
    cell = cell_of(args)
    models = api.load_models(args.models, cell, onnx=args.onnx, task=task)  # type: ignore[arg-type]
    planned = api.plan(
        part,
        models,
        cell=cell,  # type: ignore[arg-type]
        seed=args.seed,
        pose=pose,
        variant=args.variant,
        candidates=args.candidates,
        verify=args.verify,
        verify_draws=args.verify_draws,
        verify_robust=args.verify_robust,
        workers=args.verify_workers,
        task=task,
        other_gripper=args.allow_other_gripper,
    )
    plan, planner, depth, pose = planned.plan, planned.planner, planned.depth, planned.pose
    if out is not None:
        from asmgrasp.sim.render import plan_picture

        plan_picture(part, depth, pose, plan, out, planner.cell.gripper)
    observed = _observed(planned, args.seed, task) if args.observe else None
    if args.json:
        extra = {} if task is None else {"task": task.name}
        named = {"part": part.name, "family": part.family, **extra, "models": planner.models.source}
        print(json.dumps({**named, **planned.to_json(), **({"observed": observed} if observed else {})}))
        return
    g, b = plan.best.grasp, plan.best
    if plan.verification is not None:
        best = plan.verification["outcomes"][0]
        print(
            f"verified: {plan.verification['checked']} grasps x {plan.verification['draws']} draws; took the cascade's "
            f"#{plan.verification['cascade_rank'] + 1} (graded success {best['graded_success']:.2f}, lifted "
            f"{best['lift_rate']:.0%} of the draws)"
        )
    scores = f"Q_G {b.quality:.3f}"
    if b.insertion is not None:
        scores += f", Q_I {b.insertion:.3f}, expected success {b.expected_success:.3f}"
    spread = "" if b.spread is None else f" (std {1e3 * float(np.linalg.norm(b.spread[:3])):.1f} mm)"
    print(
        f"{part.name}: grasp {g.gx * 1e3:.1f}, {g.gy * 1e3:.1f}, {g.gz * 1e3:.1f} mm, {g.gtheta:.3f} rad; {scores}; "
        f"predicted displacement {plan.estimate.text()}{spread}; {plan.timings_ms['total']:.1f} ms"
        + (f" -> {out}" if out else "")
    )
    if observed:
        seen = observed["displacement"]
        print(
            f"observed in the hand ({observed['view']}): {seen[0] * 1e3:.1f}, {seen[1] * 1e3:.1f}, {seen[2] * 1e3:.1f} mm, "
            f"{np.degrees(seen[3]):.1f} deg; simulated insertion: {observed['outcome']}"
        )


def _observed(planned: Any, seed: int, task: Any) -> dict[str, Any]:
    """``plan --observe``: the plan executed in simulation (trial ``seed``'s draws), its insertion
    corrected by the in-hand view; what the view gave and how the insertion went."""
    from asmgrasp import api
    from asmgrasp.planner.observe import estimate_json

    result, seen = api.observe(planned, seed, task=task)
    said = estimate_json(seen)
    return {
        "view": said["view"],
        "trusted": said["trusted"],
        "view_inliers": said["inliers"],
        "displacement": result.estimate.as_array().tolist(),
        "true_displacement": result.displacement.as_array().tolist(),
        "lifted": bool(result.lifted),
        "outcome": result.outcome,
        "units": "m, rad; the displacement the insertion corrected by (the view's, or the prediction's where refused)",
    }
