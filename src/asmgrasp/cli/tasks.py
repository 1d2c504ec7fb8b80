"""``asmgrasp tasks ...``: a user's own assembly, their part into their fixture, as a task directory."""

from __future__ import annotations

import argparse
import math
import sys

from asmgrasp.cli.base import command, integer, stage


def _import_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "fixture", help="the fixture's mesh (.stl, .obj, .ply) standing on its bottom face, the part's mating feature on top"
    )
    p.add_argument("--part", required=True, help="the part file (asmgrasp parts import or generate) that goes into it")
    p.add_argument("--out", required=True, help="the task directory to write")
    p.add_argument(
        "--frame",
        default="auto",
        help="the mating frame (where the part's insertion frame goes when seated): auto (the hole, shaft, pins or pocket "
        "nearest the centre that the part fits) or X,Y,Z[,YAW] in the fixture file's coordinates and units (default auto)",
    )
    p.add_argument("--units", default="m", help="the fixture mesh's units, m or mm (default m)")
    p.add_argument(
        "--depth",
        type=float,
        help="how far (mm) the part's bottom goes below the entrance to be seated (default: to the feature's floor)",
    )
    p.add_argument(
        "--depth-tolerance",
        type=float,
        default=1.0,
        help="seated: the insertion frame at most this (mm) above its seat's height (default 1)",
    )
    p.add_argument(
        "--axis-tolerance", type=float, default=3.0, help="seated: the part's axis within this (degrees) of vertical (default 3)"
    )
    p.add_argument(
        "--lateral-tolerance",
        type=float,
        default=1.0,
        help="seated: within the clearance plus this (mm) of the mating axis (default 1)",
    )
    p.add_argument("--hold", action="store_true", help="judge the part held in the hand (default: released and settled)")
    p.add_argument("--decompose", default="auto", help="the fixture's pieces: slice, coacd or auto (default auto)")
    p.add_argument("--max-faces", type=integer, help="refuse a fixture mesh of more triangles (default 1000000)")
    p.add_argument("--name", help="the task's name (default: the fixture file's stem)")


stage("tasks", "a user's own assembly: their part into their fixture")


@command(
    "tasks", "import", "make a task of a fixture mesh and a part: the mating frame, the seat, the success test", _import_arguments
)
def tasks_import(args: argparse.Namespace) -> None:
    from pathlib import Path

    from asmgrasp.cad.fixture import FixtureSettings, import_task, write_task
    from asmgrasp.cli.inputs import floats
    from asmgrasp.io import check_regular_file, claim_output_dir, mark_output_dir
    from asmgrasp.parts.files import load_part
    from asmgrasp.tasks.assembly import Success

    out = claim_output_dir(args.out, "task")  # refused before the import; created only after it
    check_regular_file(args.part, "part file")
    part = load_part(args.part)
    frame: str | tuple[float, ...] = "auto" if args.frame.strip() == "auto" else floats("--frame", args.frame, (3, 4), "or auto")
    success = Success(
        args.depth_tolerance * 1e-3, math.radians(args.axis_tolerance), args.lateral_tolerance * 1e-3, not args.hold
    )
    settings = FixtureSettings(
        frame, args.units, None if args.depth is None else args.depth * 1e-3, args.name, success, args.decompose, args.max_faces
    )
    task, spec, report = import_task(args.fixture, part, settings, str(Path(args.part).name))
    for line in report:
        print(f"  {line}", file=sys.stderr)
    path = write_task(task, spec, part, out)
    mark_output_dir(out, "task")
    s = spec["seat"]
    print(
        f"task {task.name}: a {part.family} ({part.name}) into {spec['feature']['description']}; mating frame "
        f"{', '.join(f'{1e3 * v:.3f}' for v in s['frame'][:3])} mm (fixture frame), clearance {1e3 * s['clearance']:.3f} mm "
        f"-> {path} (and frames.png)"
    )


def _adapt_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", required=True, help="the task directory (asmgrasp tasks import); its adapted IQN goes into adapted/")
    p.add_argument(
        "--trials", type=integer, required=True, help="insertions of random lifted grasps, corrected by GDN, to collect"
    )
    p.add_argument("--seed", type=integer, default=0, help="the collection's seed (default 0)")
    p.add_argument(
        "--epochs", type=integer, default=60, help="training epochs (default 60; the best on held-out examples is kept)"
    )
    p.add_argument("--models", help="the models to adapt from (default: the shipped ones)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


@command("adapt", None, "adapt the planner to a task: collect insertions in its fixture, train its IQN", _adapt_arguments)
def adapt_task(args: argparse.Namespace) -> None:
    from asmgrasp.pipeline.adapt import AdaptConfig, adapt
    from asmgrasp.tasks.assembly import load_task

    cfg = AdaptConfig(trials=args.trials, seed=args.seed, epochs=args.epochs)
    task = load_task(args.task)  # a bad directory is refused before any work
    r = adapt(args.task, cfg, args.models, not args.quiet)
    print(
        f"adapted task {task.name}: {r['insertions']} insertions of {r['trials']} trials (seated {r['seated_rate']:.2f}, lateral "
        f"error {r['lateral_mm_mean']:.2f} mm); IQN from {r['from']}: held-out loss {r['held_loss_initial']:.3f} -> "
        f"{r['held_loss']:.3f} (epoch {r['best_epoch']}) -> {args.task}/adapted"
    )
