"""``asmgrasp tasks ...``: a user's own assembly, their part into their fixture, as a task directory."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from asmgrasp.cli.base import command, integer, stage


def _import_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "fixture",
        help="the fixture's mesh (.stl, .obj, .ply) standing on its bottom face, the part's mating feature on top "
        "(or in a side: --axis)",
    )
    p.add_argument("--part", required=True, help="the part file (asmgrasp parts import or generate) that goes into it")
    p.add_argument("--out", required=True, help="the task directory to write")
    p.add_argument(
        "--frame",
        default="auto",
        help="the mating frame (where the part's insertion frame goes when seated): auto (the hole, shaft, pins or pocket "
        "the part fits, the tightest of several; equal fits are refused, listed: choose with --feature or --near) "
        "or X,Y,Z[,YAW] in the fixture file's coordinates and units (default auto)",
    )
    p.add_argument("--units", default="m", help="the fixture mesh's units, m or mm (default m)")
    p.add_argument(
        "--axis",
        default="down",
        help="the way the part goes in, in the fixture file's axes: down (default: a feature found from above) or level, "
        "+x, -x, +y, -y or X,Y,0 (a socket in a wall, found along the axis, or at --frame X,Y,Z: the part, lying as it "
        "lay, is pushed in with its insertion frame's x along the axis)",
    )
    p.add_argument(
        "--feature",
        type=integer,
        help="the mating feature to seat the part in: its number in `asmgrasp tasks features FIXTURE` (default: the one "
        "the part fits; several that fit it equally are refused, listed)",
    )
    p.add_argument(
        "--near",
        help="X,Y in the fixture file's coordinates and units: the mating feature nearest that point (instead of --feature)",
    )
    p.add_argument(
        "--depth",
        type=float,
        help="how far (mm) the part's bottom goes below the entrance to be seated (default: to the feature's floor; "
        "with a level --axis: how far its leading end goes in past the socket's entrance, default to its end)",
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
    p.add_argument(
        "--search",
        default="none",
        help="what the robot does where the part stops on the fixture above its seat, written into the task's success "
        "test: none (default) or spiral[:radius=0.002,pitch=0.00025,force=1,speed=0.01,time=4] (m, N, m/s, s; a "
        "compliant spiral search under that force until the part drops in); plan/evaluate --search override it",
    )
    p.add_argument("--decompose", default="auto", help="the fixture's pieces: slice, coacd or auto (default auto)")
    p.add_argument("--max-faces", type=integer, help="refuse a fixture mesh of more triangles (default 1000000)")
    p.add_argument("--name", help="the task's name (default: the fixture file's stem)")
    p.add_argument(
        "--force", action="store_true", help="replace the task --out holds when it was made of another fixture or part"
    )


stage("tasks", "a user's own assembly: their part into their fixture")


@command(
    "tasks", "import", "make a task of a fixture mesh and a part: the mating frame, the seat, the success test", _import_arguments
)
def tasks_import(args: argparse.Namespace) -> None:
    from pathlib import Path

    from asmgrasp.cad.fixture import FixtureSettings, import_task, write_task
    from asmgrasp.cli.inputs import floats
    from asmgrasp.errors import InputError
    from asmgrasp.io import check_regular_file, claim_output_dir, mark_output_dir
    from asmgrasp.parts.files import load_part
    from asmgrasp.tasks.assembly import Success
    from asmgrasp.tasks.side import parse_axis

    out = claim_output_dir(args.out, "task")  # refused before the import; created only after it
    check_regular_file(args.part, "part file")
    part = load_part(args.part)
    frame: str | tuple[float, ...] = "auto" if args.frame.strip() == "auto" else floats("--frame", args.frame, (3, 4), "or auto")
    if not isinstance(frame, str) and len(frame) == 4 and not abs(frame[3]) <= 2 * math.pi:
        raise InputError(f"--frame's yaw must be a turn within [-6.2832, 6.2832] rad (one turn either way), got {frame[3]:g}")
    from asmgrasp.tasks import Search

    success = Success(
        args.depth_tolerance * 1e-3,
        math.radians(args.axis_tolerance),
        args.lateral_tolerance * 1e-3,
        not args.hold,
        Search.parse(args.search),
    )
    near = None if args.near is None else floats("--near", args.near, (2,))
    settings = FixtureSettings(
        frame,
        args.units,
        None if args.depth is None else args.depth * 1e-3,
        args.name,
        success,
        args.decompose,
        args.max_faces,
        args.feature,
        None if near is None else (near[0], near[1]),
        parse_axis(args.axis),
    )
    task, spec, report = import_task(args.fixture, part, settings, str(Path(args.part).name))
    _may_replace(out, spec, args.force)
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


def _features_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("fixture", help="the fixture's mesh (.stl, .obj, .ply) standing on its bottom face")
    p.add_argument("--units", default="m", help="the fixture mesh's units, m or mm (default m)")
    p.add_argument("--part", help="a part file (asmgrasp parts import): whether it fits each feature, with what clearance")
    p.add_argument(
        "--depth", type=float, help="with --part: seat it this far (mm) below each entrance (default: on the floor or a shoulder)"
    )
    p.add_argument("--decompose", default="slice", help="the fixture's pieces: slice, coacd or auto (default slice)")
    p.add_argument("--max-faces", type=integer, help="refuse a fixture mesh of more triangles (default 1000000)")
    p.add_argument("--json", action="store_true", help="the features as one JSON object")


@command(
    "tasks",
    "features",
    "list a fixture mesh's mating features (holes, slots, shafts, pins, pockets), numbered for tasks import --feature",
    _features_arguments,
)
def tasks_features(args: argparse.Namespace) -> None:
    import json

    from asmgrasp.cad.fixture import FixtureSettings, feature_rows
    from asmgrasp.io import check_regular_file
    from asmgrasp.parts.files import load_part

    part = None
    if args.depth is not None and args.part is None:
        from asmgrasp.errors import InputError

        raise InputError("--depth is how far the part sits in a feature: give --part too (the fit is the part's)")
    if args.part is not None:
        check_regular_file(args.part, "part file")
        part = load_part(args.part)
    settings = FixtureSettings(
        units=args.units,
        depth=None if args.depth is None else args.depth * 1e-3,
        decompose=args.decompose,
        max_faces=args.max_faces,
    )
    rows, report = feature_rows(args.fixture, part=part, settings=settings)
    if args.json:
        print(json.dumps({"fixture": args.fixture, "units": "mm, in the fixture file's coordinates", "features": rows}))
        return
    for line in report:
        print(f"  {line}", file=sys.stderr)
    print(f"{len(rows)} mating feature(s) of {args.fixture} (mm, in the file's coordinates; choose one with --feature N):")
    for r in rows:
        axis = "round" if r["axis_deg"] is None else f"axis {r['axis_deg']:.1f} deg"
        deep = f"height {r['height_mm']:.2f}" if "height_mm" in r else f"depth {r['depth_mm']:.2f}"
        line = (
            f"  {r['index']:>2}  {r['kind']:<6} at ({r['centre_mm'][0]:.2f}, {r['centre_mm'][1]:.2f}), {axis}, {r['size']}, "
            f"{deep} (entrance {r['entrance_mm']:.2f}, floor {r['floor_mm']:.2f})"
        )
        if r["shoulders"]:
            line += ", shoulders " + ", ".join(f"{s['width_mm']:.2f} wide at {s['z_mm']:.2f}" for s in r["shoulders"])
        if "fits" in r:
            clearance = "does not take it" if r["clearance_mm"] is None else f"{r['clearance_mm']:.3f} mm"
            line += (
                f"; the part: fits, clearance {clearance} on its {r['rests_on']}"
                if r["fits"]
                else f"; the part: no ({clearance})"
            )
        print(line)


def _may_replace(out: Any, spec: dict[str, Any], force: bool) -> None:
    """Refuse, without ``--force``, to write over a task that is not this import's own: one made of
    another fixture or part, or with another seat, success test or name, or one holding what a rerun
    would lose (its ``adapted/``, files of the user's). A rerun of the very same import writes it
    again; the task is replaced whole (``write_task``)."""
    import json

    from asmgrasp.errors import InputError
    from asmgrasp.io import MARKER
    from asmgrasp.parts.part import json_bytes

    old = out / "task.json"
    if force or not old.is_file():
        return
    try:
        was = json.loads(old.read_bytes())
        now = json.loads(json_bytes(spec))
        listed = set(was["files"]) | {"task.json", MARKER}
        skip = ("files", "digest", "report")  # the report: the import's log, its times
        same = {k: v for k, v in was.items() if k not in skip} == {k: v for k, v in now.items() if k not in skip}
        extra = sorted(p.name for p in out.iterdir() if p.name not in listed)
        name = str(was.get("name"))
    except (ValueError, KeyError, TypeError, AttributeError, OSError):
        same, extra, name = False, [], "a damaged task"
    if not same:
        what = (
            "made of another fixture or part"
            if not _same_inputs(was if name != "a damaged task" else {}, spec)
            else ("imported with other settings")
        )
        raise InputError(f"--out {str(out)!r} holds task {name!r}, {what}; give --force to replace it, or another directory")
    if extra:
        raise InputError(
            f"--out {str(out)!r} holds task {name!r} with {', '.join(extra)} beside it, which a new import would "
            "remove; give --force to replace it, or another directory"
        )


def _same_inputs(was: dict[str, Any], spec: dict[str, Any]) -> bool:
    """Whether a task's ``task.json`` was made of the same fixture and part as ``spec``."""
    try:
        return bool(was["fixture"]["sha256"] == spec["fixture"]["sha256"] and was["part"]["key"] == spec["part"]["key"])
    except (KeyError, TypeError):
        return False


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
    p.add_argument(
        "--observe",
        action="store_true",
        help="collect with each insertion corrected by the in-hand view (as plan --observe executes; GDN's prediction "
        "where a view is refused): the adapted IQN judges grasps for the view",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


@command("adapt", None, "adapt the planner to a task: collect insertions in its fixture, train its IQN", _adapt_arguments)
def adapt_task(args: argparse.Namespace) -> None:
    from asmgrasp.pipeline.adapt import AdaptConfig, adapt
    from asmgrasp.tasks.assembly import load_task

    cfg = AdaptConfig(trials=args.trials, seed=args.seed, epochs=args.epochs, observe=args.observe)
    task = load_task(args.task)  # a bad directory is refused before any work
    r = adapt(args.task, cfg, args.models, not args.quiet)
    print(
        f"adapted task {task.name}: {r['insertions']} insertions of {r['trials']} trials (seated {r['seated_rate']:.2f}, lateral "
        f"error {r['lateral_mm_mean']:.2f} mm); IQN from {r['from']}: held-out loss {r['held_loss_initial']:.3f} -> "
        f"{r['held_loss']:.3f} (epoch {r['best_epoch']}) -> {args.task}/adapted"
    )
