"""``asmgrasp sim ...``: one grasp trial, one insertion, their pictures."""

from __future__ import annotations

import argparse
import functools

from asmgrasp.cli.base import command, integer, stage
from asmgrasp.cli.inputs import (
    MeshOptions,
    cell_arguments,
    cell_of,
    load_mesh,
    mesh_arguments,
    parse_estimate,
    parse_grasp,
    task_argument,
    task_of,
    task_part,
)
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import family_names_text


def _trial_arguments(p: argparse.ArgumentParser, name: str) -> None:
    if name in ("insert", "show"):
        what = p.add_mutually_exclusive_group()
        what.add_argument("--part", help="a part file (<family>_<i>.json)")
        what.add_argument("--mesh", help="a CAD mesh (.stl, .obj, .ply) lying on its bottom face")
        task_argument(p)
        p.add_argument("--family", help=f"{family_names_text()} (with --mesh: the task; with --part: checked against it)")
        mesh_arguments(p)
    else:
        p.add_argument("--part", required=True, help="a part file (<family>_<i>.json)")
    p.add_argument("--grasp", required=True, help="GX,GY,GZ,GTHETA: m from the geometric centre, rad")
    p.add_argument("--seed", required=True, type=integer, help="trial seed")
    p.add_argument("--noise", default="default", help="noise model: default (the cell's unknowns) or exact (none)")
    cell_arguments(p)
    if name != "grasp":
        p.add_argument(
            "--estimate",
            required=name == "insert",
            help="the displacement estimate that corrects the in-hand pose: zero, true, or DX,DY,DZ,DTHETA (m, rad)",
        )
    if name == "show":
        p.add_argument("--out", required=True, help="PNG file to write")
    else:
        p.add_argument("--json", action="store_true", help="print one JSON object")


stage("sim", "simulate grasp and insertion trials")


def sim_trial(args: argparse.Namespace) -> tuple[Part, object, object]:
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part
    from asmgrasp.sim.noise import get_noise_model
    from asmgrasp.sim.trial import GraspSimulator

    grasp = parse_grasp(args.grasp)
    cell = cell_of(args.cell)
    noise = get_noise_model(args.noise, cell)
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    if not getattr(args, "part", None):
        raise InputError("a grasp trial needs --part (a part file); --mesh and --task go with --estimate (an insertion)")
    if getattr(args, "task", None):
        raise InputError("--task goes with --estimate (an insertion into the task's fixture); a grasp trial has no fixture")
    part = load_part(args.part)
    sim = GraspSimulator(part, cell=cell)
    return part, sim.run(grasp, args.seed, noise), sim  # type: ignore[arg-type]


@command("sim", "grasp", "run one grasp trial", functools.partial(_trial_arguments, name="grasp"))
def sim_grasp(args: argparse.Namespace) -> None:
    import json

    _, result, _ = sim_trial(args)
    data = result.to_json()  # type: ignore[attr-defined]
    if args.json:
        print(json.dumps(data))
        return
    print(
        f"lifted={data['lifted']} valid={data['valid']} ({data['reason']}); displacement "
        f"{result.displacement.text(2)}; "  # type: ignore[attr-defined]
        f"tilt {data['tilt'] * 57.29578:.2f} deg"
    )


def sim_insertion(args: argparse.Namespace) -> tuple[Part, object, object]:
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.noise import get_noise_model

    grasp = parse_grasp(args.grasp)
    estimate = parse_estimate(args.estimate)
    cell = cell_of(args.cell)
    noise = get_noise_model(args.noise, cell)
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    task = task_of(args.task)
    if not args.part and not getattr(args, "mesh", None) and task is None:
        raise InputError("an insertion needs --part (a part file), --mesh (a CAD mesh) or --task (a task directory)")
    if task is not None and not args.part and not getattr(args, "mesh", None):
        MeshOptions.given(vars(args)).refuse("--task", getattr(args, "pose", None))
        part = task_part(args.task)
    elif getattr(args, "mesh", None):
        from asmgrasp.parts.registry import FAMILIES

        if not args.family:
            raise InputError(f"--mesh needs --family ({family_names_text()})")
        if args.family not in FAMILIES:
            raise InputError(f"--family must be one of {', '.join(FAMILIES)}, got {args.family!r}")
        part = load_mesh(args.mesh, args.family, MeshOptions.given(vars(args)))
    else:
        MeshOptions.given(vars(args)).refuse("--part", getattr(args, "pose", None))
        part = load_part(args.part)
        if getattr(args, "family", None) is not None and args.family != part.family:
            raise InputError(f"--family {args.family!r} does not match the part {str(args.part)!r}, a {part.family}")
    sim = InsertionSimulator(part, cell=cell, task=task)
    return part, sim.insert(grasp, estimate, args.seed, noise), sim  # type: ignore[arg-type]


@command(
    "sim", "insert", "run one grasp, then insert the part into its fixture", functools.partial(_trial_arguments, name="insert")
)
def sim_insert(args: argparse.Namespace) -> None:
    import json

    _, result, _ = sim_insertion(args)
    data = result.to_json()  # type: ignore[attr-defined]
    if args.json:
        print(json.dumps(data))
        return
    outcome = result.outcome  # type: ignore[attr-defined]
    if data.get("precision_mm") is not None:
        outcome += f" (precision {data['precision_mm']:.2f} mm)"
    print(
        f"lifted={data['lifted']} inserted={data['inserted']} valid={data['valid']} ({data['reason']}); displacement "
        f"{result.displacement.text(2)}; estimate "  # type: ignore[attr-defined]
        f"{data['estimate_source']}; {outcome}"
    )


@command(
    "sim",
    "show",
    "draw pictures of one grasp trial (with --estimate: of an insertion)",
    functools.partial(_trial_arguments, name="show"),
)
def sim_show(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_picture_file
    from asmgrasp.sim.render import insertion_picture, trial_picture

    out = check_picture_file(args.out)
    if args.estimate is not None:
        part, result, sim = sim_insertion(args)
        drawn = insertion_picture(part, result, sim.fixture, out, sim.scene.fixture_origin, sim.gripper)  # type: ignore[attr-defined]
        print(f"drew insertion to {drawn}")
        return
    part, result, sim = sim_trial(args)
    print(f"drew trial to {trial_picture(part, result, out, sim.gripper)}")  # type: ignore[arg-type, attr-defined]
