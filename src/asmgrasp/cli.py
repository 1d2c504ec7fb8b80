"""The ``asmgrasp`` command: parse, call the library, print. Errors become one line and exit 2."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from asmgrasp import __version__
from asmgrasp.errors import AsmgraspError
from asmgrasp.parts.part import Part


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (``--help`` still shows the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"asmgrasp: error: {message} (see {self.prog} --help)\n")


class _Terminated(BaseException):
    """SIGTERM, raised so that cleanup handlers run like on Ctrl-C."""


#: Whether this run got SIGTERM: the exception raised in the handler can reach ``main`` as another
#: one (NumPy turns an exception raised inside its structured-array comparison into a TypeError).
_SIGTERM_SEEN: list[bool] = [False]


def _on_sigterm(signum: int, frame: object) -> None:
    _SIGTERM_SEEN[0] = True
    raise _Terminated


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="asmgrasp", description="Robust, precise, task-oriented grasps for assembly.")
    parser.add_argument("--version", action="version", version=f"asmgrasp {__version__}")
    stages = parser.add_subparsers(
        dest="stage", required=True, metavar="{parts,fixtures,sim,collect,data,train,plan,evaluate,reproduce,export,serve,demo}"
    )

    parts = stages.add_parser("parts", help="generate and show procedural parts").add_subparsers(dest="cmd", required=True)
    gen = parts.add_parser("generate", help="generate parts of one family into a directory")
    gen.add_argument("--family", required=True, help="bracket, gear or shape")
    gen.add_argument("--count", required=True, type=_int, help="number of parts")
    gen.add_argument("--seed", required=True, type=_int, help="seed of the part set")
    gen.add_argument("--start", type=_int, default=0, help="index of the first part (default 0)")
    gen.add_argument("--out", required=True, help="output directory")
    gen.add_argument("--config", help="TOML file overriding the family's generation ranges")
    gen.add_argument("--quiet", action="store_true", help="no progress bar")
    imp = parts.add_parser(
        "import",
        help="make a part of a CAD mesh once (repaired, framed, decomposed): JSON, STL and MJCF files like generated ones",
    )
    imp.add_argument("mesh", help="the CAD mesh (.stl, .obj, .ply) lying on its bottom face")
    imp.add_argument("--family", required=True, help="bracket, gear or shape (the task it is for)")
    _mesh_arguments(imp, prefix="")
    imp.add_argument("--out", required=True, help="the parts directory to write into")
    show = parts.add_parser("show", help="draw a contact sheet of the parts in a directory")
    show.add_argument("dir", help="directory of part files")
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--max", type=_int, default=24, help="draw at most this many parts (default 24)")

    fixtures = stages.add_parser("fixtures", help="the assembly fixtures").add_subparsers(dest="cmd", required=True)
    fgen = fixtures.add_parser("generate", help="write the peg board, the corners and slots for shapes")
    fgen.add_argument("--out", required=True, help="output directory")
    fgen.add_argument("--shape", action="append", default=[], help="a shape part file to make slots for (repeatable)")
    fshow = fixtures.add_parser("show", help="draw the fixtures")
    fshow.add_argument("--out", required=True, help="PNG file to write")
    fshow.add_argument("--shape", help="a shape part file whose slots to draw")

    sim = stages.add_parser("sim", help="simulate grasp and insertion trials").add_subparsers(dest="cmd", required=True)
    for name, text in (
        ("grasp", "run one grasp trial"),
        ("insert", "run one grasp, then insert the part into its fixture"),
        ("show", "draw pictures of one grasp trial (with --estimate: of an insertion)"),
    ):
        cmd = sim.add_parser(name, help=text)
        if name == "insert":
            what = cmd.add_mutually_exclusive_group(required=True)
            what.add_argument("--part", help="a part file (<family>_<i>.json)")
            what.add_argument("--mesh", help="a CAD mesh (.stl, .obj, .ply) lying on its bottom face")
            cmd.add_argument("--family", help="with --mesh: bracket, gear or shape")
            _mesh_arguments(cmd)
        else:
            cmd.add_argument("--part", required=True, help="a part file (<family>_<i>.json)")
        cmd.add_argument("--grasp", required=True, help="GX,GY,GZ,GTHETA: m from the geometric centre, rad")
        cmd.add_argument("--seed", required=True, type=_int, help="trial seed")
        cmd.add_argument("--noise", default="default", help="noise model (default: default)")
        if name != "grasp":
            cmd.add_argument(
                "--estimate",
                required=name == "insert",
                help="the displacement estimate that corrects the in-hand pose: zero, true, or DX,DY,DZ,DTHETA (m, rad)",
            )
        if name == "show":
            cmd.add_argument("--out", required=True, help="PNG file to write")
        else:
            cmd.add_argument("--json", action="store_true", help="print one JSON object")

    collect = stages.add_parser("collect", help="collect the grasp or the insertion dataset").add_subparsers(
        dest="cmd", required=True
    )
    for name, text in (
        ("grasps", "grasp trials (for GQN and GDN)"),
        ("insertions", "insertion trials of grasps that lift (for IQN)"),
    ):
        cmd = collect.add_parser(name, help=text)
        src = cmd.add_mutually_exclusive_group(required=True)
        src.add_argument("--parts", help="a directory of part files")
        src.add_argument("--generate", help="FAMILY:N,...: generate the first N parts of each family under --seed")
        cmd.add_argument("--trials-per-part", required=True, type=_int, help="records per part")
        cmd.add_argument("--seed", required=True, type=_int, help="the dataset's seed")
        cmd.add_argument("--out", required=True, help="the dataset directory (run the same command again to resume)")
        cmd.add_argument("--workers", type=_int, default=None, help="processes (default: all cores)")
        cmd.add_argument("--backend", default="local", help="local (processes, default) or ray")
        cmd.add_argument("--address", help="a Ray cluster's address (default: start a local one)")
        cmd.add_argument("--noise", default="default", help="noise model (default: default)")
        cmd.add_argument("--no-progress", action="store_true", help="no progress bar")
        cmd.add_argument("--append", action="store_true", help="extend an existing dataset by the parts it lacks")
        if name == "insertions":
            cmd.add_argument("--estimate", default="true", help="zero, true, or a GDN MODEL_DIR (default: true)")
    data = stages.add_parser("data", help="inspect datasets").add_subparsers(dest="cmd", required=True)
    stats = data.add_parser("stats", help="summary and plots of a dataset")
    stats.add_argument("dataset", help="the dataset directory")
    stats.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    stats.add_argument("--out", help="directory for the plots (default: DATASET.stats beside it)")
    stats.add_argument(
        "--verify", action="store_true", help="check every chunk's bytes against its unit's checksum (reads the dataset)"
    )

    train = stages.add_parser("train", help="train GQN, GDN or IQN on a dataset").add_subparsers(dest="cmd", required=True)
    for name, text in (
        ("gqn", "lift quality"),
        ("gdn", "post-grasp displacement"),
        ("iqn", "insertion quality (one per family)"),
    ):
        cmd = train.add_parser(name, help=text)
        cmd.add_argument("--data", required=True, help="a dataset (grasps for GQN and GDN, insertions for IQN)")
        cmd.add_argument("--out", required=True, help="the model directory (run the same command again to resume)")
        cmd.add_argument("--family", help="bracket, gear or shape (IQN: required; GQN/GDN: only that family)")
        cmd.add_argument("--init", help="a trained GQN's directory to initialise the convolution filters from")
        cmd.add_argument("--epochs", type=_int, default=30)
        cmd.add_argument("--batch", type=_int, default=128)
        cmd.add_argument("--lr", type=float, default=1e-3)
        cmd.add_argument("--patience", type=_int, default=6, help="epochs without a better validation loss before stopping")
        cmd.add_argument("--seed", type=_int, default=0)
        cmd.add_argument("--device", default="cpu", help="cpu, cuda or auto")
        if name == "iqn":
            cmd.add_argument("--mode", default="curriculum", help="curriculum (the paper), direct (final threshold) or ordinal")
        if name == "gdn":
            cmd.add_argument(
                "--uncertainty",
                action=argparse.BooleanOptionalAction,
                default=True,
                help="also predict a variance per component (Gaussian NLL; the default; --no-uncertainty: the paper's MSE)",
            )
        cmd.add_argument("--no-progress", action="store_true")

    plan = stages.add_parser("plan", help="plan a grasp for a part with the cascade GQN -> GDN -> IQN")
    what = plan.add_mutually_exclusive_group(required=True)
    what.add_argument("--part", help="a part file")
    what.add_argument("--mesh", help="a CAD mesh (.stl, .obj, .ply) lying on its bottom face")
    _mesh_arguments(plan)
    plan.add_argument("--pose", help="with --mesh: X,Y,YAW where the part lies on the table (m, rad; default 0,0,0)")
    plan.add_argument("--family", required=True, help="bracket, gear or shape (the task)")
    plan.add_argument("--models", help="a models directory (default: the shipped models)")
    plan.add_argument("--seed", type=_int, default=0, help="where the part lies (as trial SEED places it) and the candidates")
    plan.add_argument(
        "--variant", default="full", help="full (default: ranked by Q_G x Q_I), full_qi, confident, gqn_gdn, gqn_only or random"
    )
    plan.add_argument("--candidates", type=_int, default=1000)
    plan.add_argument("--onnx", help="run the networks on ONNX Runtime from this export directory instead")
    plan.add_argument("--json", action="store_true", help="print the plan as one JSON object")
    plan.add_argument("--out", help="PNG: the plan and the runners-up on the depth image, with the masks")

    ev = stages.add_parser("evaluate", help="the paper's evaluation on novel parts, every planner variant paired")
    ev.add_argument("--models", help="a models directory (default: the shipped models)")
    ev.add_argument("--family", required=True, help="bracket, gear or shape")
    ev.add_argument("--parts", type=_int, default=500, help="novel parts generated for the evaluation (default 500)")
    ev.add_argument("--parts-dir", help="evaluate on the parts of --family in this directory instead (e.g. parts import's)")
    ev.add_argument("--trials", type=_int, default=200, help="placements per part (default 200)")
    ev.add_argument("--seed", type=_int, default=0)
    ev.add_argument("--candidates", type=_int, default=1000)
    ev.add_argument("--oracle-candidates", type=_int, default=50, help="K: the candidates the oracles simulate (default 50)")
    ev.add_argument(
        "--oracle-draws",
        type=_int,
        default=1,
        help="independent draws per candidate for oracle_model: M > 1 ranks by the mean graded success over them and "
        "corrects by their mean displacement, a perfect model of the expected outcome (default 1)",
    )
    ev.add_argument(
        "--oracle-pool",
        default="candidates",
        help="where the oracles' K come from: candidates (the first K sampled) or survivors (GQN's first K, "
        "the pool the cascade ranks; default candidates)",
    )
    ev.add_argument(
        "--floor-draws",
        type=_int,
        default=0,
        help="re-run each chosen grasp under this many more draws: the displacement floor on the chosen grasps (default 0)",
    )
    ev.add_argument("--out", required=True, help="the report directory")
    ev.add_argument("--pose-error", action="store_true", help="plan on a pose estimate within 5 mm / 5 deg (the paper's robot)")
    ev.add_argument("--workers", type=_int, default=None)
    ev.add_argument("--no-progress", action="store_true")

    rep = stages.add_parser("reproduce", help="generate, collect, train, collect, train, evaluate, report: one command")
    rep.add_argument("--scale", required=True, help="tiny (minutes), small (about an hour) or paper")
    rep.add_argument("--out", required=True, help="the run directory (run again to resume)")
    rep.add_argument("--seed", type=_int, default=0)
    rep.add_argument("--workers", type=_int, default=None)
    rep.add_argument("--no-progress", action="store_true")

    exp = stages.add_parser("export", help="export the networks to ONNX and check them against PyTorch")
    exp.add_argument("--models", help="a models directory (default: the shipped models)")
    exp.add_argument("--onnx", required=True, help="the output directory")

    from asmgrasp.service.launch import add_serve_arguments

    add_serve_arguments(stages.add_parser("serve", help="the planning service (HTTP; OpenAPI at /openapi.json)"))

    demo = stages.add_parser(
        "demo", help="the main job on its embedded default: parts, fixtures, a grasp and an insertion trial each, pictures"
    )
    demo.add_argument("--out", default="runs/demo", help="output directory (default runs/demo)")
    demo.add_argument("--count", type=_int, default=8, help="parts per family (default 8)")
    demo.add_argument("--seed", type=_int, default=0, help="seed (default 0)")
    return parser


def _parts_generate(args: argparse.Namespace) -> None:
    from asmgrasp.parts.batch import family_config, generate_to_dir
    from asmgrasp.parts.registry import get_family

    get_family(args.family)  # unknown family: fail before reading the config
    cfg = family_config(args.family, args.config)
    summary = generate_to_dir(args.family, args.count, args.seed, args.out, start=args.start, config=cfg, progress=not args.quiet)
    print(summary.line())


def _parts_import(args: argparse.Namespace) -> None:
    from asmgrasp.parts.batch import ensure_writable_dir
    from asmgrasp.parts.files import write_part

    out = ensure_writable_dir(args.out)
    part = _load_mesh(args, args.mesh)
    path = write_part(part, out)
    f = part.insertion_frame
    print(
        f"{part.name}: a {part.family} of {len(part.pieces)} convex pieces ({part.params['decomposition']}), insertion frame "
        f"{', '.join(f'{1e3 * v:.3f}' for v in f.position)} mm, yaw {f.yaw:.4f} rad (part frame) -> {path} (and .stl, .xml)"
    )


def _parts_show(args: argparse.Namespace) -> None:
    from asmgrasp.errors import InputError
    from asmgrasp.io import check_output_file
    from asmgrasp.parts.batch import load_dir
    from asmgrasp.parts.render import contact_sheet

    if args.max < 1:
        raise InputError(f"--max must be at least 1, got {args.max}")
    out = check_output_file(args.out)
    parts = load_dir(args.dir)
    out = contact_sheet(parts[: args.max], out)
    print(f"drew {min(len(parts), args.max)} of {len(parts)} part(s) to {out}")


def _load_shapes(files: Sequence[str]) -> list[Part]:
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part

    shapes = [load_part(f) for f in files]
    for f, s in zip(files, shapes, strict=True):
        if s.family != "shape":
            raise InputError(f"--shape {f!r} is a {s.family}, expected a shape part")
    return shapes


def _fixtures_generate(args: argparse.Namespace) -> None:
    from asmgrasp.parts import fixtures as fx
    from asmgrasp.parts.batch import ensure_writable_dir

    shapes = _load_shapes(args.shape)
    out = ensure_writable_dir(args.out)
    made = [fx.peg_board(), fx.corners()] + [fx.slots(s) for s in shapes]
    for f in made:
        fx.write_fixture(f, out)
    print(f"wrote {', '.join(f.name for f in made)} to {out}")


def _fixtures_show(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_output_file
    from asmgrasp.parts import fixtures as fx
    from asmgrasp.parts.render import fixtures_sheet

    out = check_output_file(args.out)
    shapes = _load_shapes([args.shape] if args.shape else [])
    made = [fx.peg_board(), fx.corners()] + [fx.slots(s) for s in shapes]
    print(f"drew {len(made)} fixture(s) to {fixtures_sheet(made, out)}")


def _demo(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_output_dir
    from asmgrasp.parts import fixtures as fx
    from asmgrasp.parts.batch import generate_to_dir
    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name
    from asmgrasp.parts.render import contact_sheet, fixtures_sheet

    root = check_output_dir(args.out)
    shapes: list[Part] = []
    for family in ("bracket", "gear", "shape"):
        summary = generate_to_dir(family, args.count, args.seed, root / "parts" / family)
        print(summary.line())
        parts = [load_part(summary.out / f"{part_name(family, i)}.json") for i in range(args.count)]  # just these
        print(f"  picture: {contact_sheet(parts, root / f'{family}_sheet.png')}")
        print(_table(parts))
        shapes = parts if family == "shape" else shapes
    shape = shapes[0]
    made = [fx.peg_board(), fx.corners(), fx.slots(shape)]
    print(f"fixtures picture: {fixtures_sheet(made, root / 'fixtures.png')}")
    _demo_trials(root, args.count)
    from asmgrasp.pipeline.reproduce import reproduce

    print("the whole pipeline at its tiny scale (asmgrasp reproduce --scale tiny):")
    reproduce("tiny", root / "reproduce", args.seed, 0, False)


def _demo_trials(root: Path, count: int) -> None:
    """A grasp trial on each family's first part: centred, closing across its narrower side."""
    import math

    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name
    from asmgrasp.sim.render import trial_picture
    from asmgrasp.sim.trial import GraspSimulator
    from asmgrasp.types import Grasp

    for family in ("bracket", "gear", "shape"):
        part = load_part(root / "parts" / family / f"{part_name(family, 0)}.json")
        theta = 0.0 if part.size[0] <= part.size[1] else -math.pi / 2
        result = GraspSimulator(part).run(Grasp(0.0, 0.0, 0.0, theta), seed=0)
        print(
            f"grasp trial on {part.name}: lifted={result.lifted} valid={result.valid}, displacement "
            f"{result.displacement.text()} "
            f"-> {trial_picture(part, result, root / f'trial_{family}.png')}"
        )
    _demo_insertions(root)


def _demo_insertions(root: Path) -> None:
    """An insertion per family: the first of the paper's random grasps on part 0 that lifts and
    leaves the part flat in the hand (a tilt is what the 4-DOF displacement does not describe),
    its in-hand pose corrected by the true displacement and by none."""
    import math

    import numpy as np

    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.render import insertion_picture
    from asmgrasp.sim.trial import sample_grasps

    for family in ("bracket", "gear", "shape"):
        part = load_part(root / "parts" / family / f"{part_name(family, 0)}.json")
        sim = InsertionSimulator(part)
        for k, grasp in enumerate(sample_grasps(part, 60, np.random.default_rng(0))):
            true = sim.insert(grasp, "true", k)
            if true.inserted and true.grasp.tilt < math.radians(2.0):
                break
        else:
            print(f"insertion on {part.name}: none of 60 random grasps lifted it flat")
            continue
        zero = sim.insert(grasp, "zero", k)
        print(
            f"insertion on {part.name} (random grasp {k}): true estimate {true.outcome}, zero estimate {zero.outcome} "
            f"-> {insertion_picture(part, true, sim.fixture, root / f'insert_{family}.png')}"
        )


def _numbers(text: str, counts: tuple[int, ...]) -> tuple[float, ...] | None:
    """Comma-separated finite numbers, as many as one of ``counts``; None if not."""
    import math

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        return None
    return values if len(values) in counts and all(math.isfinite(v) for v in values) else None


def _parse_grasp(text: str) -> object:
    from asmgrasp.errors import InputError
    from asmgrasp.types import Grasp

    values = _numbers(text, (4,))
    if values is None:
        raise InputError(f"--grasp must be 4 finite numbers GX,GY,GZ,GTHETA (m, m, m, rad), got {text!r}")
    from asmgrasp import bounds as b

    b.check_vector(values, (b.GRASP_OFFSET,) * 3 + (b.ANGLE,), "--grasp", ("GX", "GY", "GZ", "GTHETA"))
    return Grasp.wrapped(*values)


def _sim_trial(args: argparse.Namespace) -> tuple[Part, object, object]:
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part
    from asmgrasp.sim.noise import get_noise_model
    from asmgrasp.sim.trial import GraspSimulator

    grasp = _parse_grasp(args.grasp)
    noise = get_noise_model(args.noise)
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    part = load_part(args.part)
    return part, GraspSimulator(part).run(grasp, args.seed, noise), noise  # type: ignore[arg-type]


def _sim_grasp(args: argparse.Namespace) -> None:
    import json

    _, result, _ = _sim_trial(args)
    data = result.to_json()  # type: ignore[attr-defined]
    if args.json:
        print(json.dumps(data))
        return
    print(
        f"lifted={data['lifted']} valid={data['valid']} ({data['reason']}); displacement "
        f"{result.displacement.text(2)}; "  # type: ignore[attr-defined]
        f"tilt {data['tilt'] * 57.29578:.2f} deg"
    )


def _mesh_arguments(cmd: argparse.ArgumentParser, prefix: str = "with --mesh: ") -> None:
    """The options of a user's mesh, shared by ``sim insert --mesh``, ``plan --mesh`` and ``parts import``."""
    cmd.add_argument(
        "--insertion-frame",
        default="auto",
        help=f"{prefix}X,Y,Z[,YAW] in the mesh's coordinates and units, or auto (default: a gear's bore axis, a "
        "bracket's 90 degree corner, a shape's centre of mass; printed)",
    )
    cmd.add_argument("--units", default="m", help=f"{prefix}the mesh's units, m or mm (default m)")
    cmd.add_argument("--bore", type=float, help=f"{prefix}a gear's bore diameter in mm (default: measured)")
    cmd.add_argument(
        "--decompose",
        default="auto",
        help=f"{prefix}slice (layers of convex pieces), coacd (CoACD's convex hulls) or auto (default: slices, and "
        "CoACD too where they are more than 0.05 mm off the mesh seen from above)",
    )
    cmd.add_argument("--concavity", type=float, default=0.05, help=f"{prefix}CoACD's threshold (default 0.05)")
    cmd.add_argument(
        "--tolerance", type=float, default=0.05, help=f"{prefix}how far (mm) simplified cross-sections may stray (default 0.05)"
    )
    cmd.add_argument("--coacd-budget", type=float, default=60.0, help=f"{prefix}seconds CoACD may take (default 60)")


def _load_mesh(args: argparse.Namespace, mesh: str | None = None) -> Part:
    """The part of ``--mesh``; what was repaired, its frame and how it was decomposed go to stderr."""
    from asmgrasp.parts.cad import load_mesh_part

    path = mesh or args.mesh
    bore = None if args.bore is None else args.bore * 1e-3
    frame: tuple[float, ...] | str = "auto"
    if args.insertion_frame.strip() != "auto":
        frame = _floats("--insertion-frame", args.insertion_frame, (3, 4), "or auto")
    part, repairs = load_mesh_part(
        path,
        args.family,
        frame,
        args.units,
        bore=bore,
        decompose=args.decompose,
        concavity=args.concavity,
        tolerance=args.tolerance * 1e-3,
        coacd_budget=args.coacd_budget,
        progress=True,
    )
    print(f"{path}: " + "; ".join(repairs), file=sys.stderr)
    return part


def _floats(flag: str, text: str, counts: tuple[int, ...], alternative: str = "") -> tuple[float, ...]:
    from asmgrasp.errors import InputError

    values = _numbers(text, counts)
    if values is None:
        what = f"{' or '.join(str(c) for c in counts)} finite comma-separated numbers" + (
            f" {alternative}" if alternative else ""
        )
        raise InputError(f"{flag} must be {what}, got {text!r}")
    return values


def _parse_estimate(text: str) -> object:
    from asmgrasp.errors import InputError
    from asmgrasp.types import Displacement, wrap_angle

    if text in ("zero", "true"):
        return text
    values = _numbers(text, (4,))
    if values is None:
        raise InputError(f"--estimate must be zero, true or 4 finite numbers DX,DY,DZ,DTHETA (m, m, m, rad), got {text!r}")
    from asmgrasp import bounds as b

    b.check_vector(values, (b.DISPLACEMENT,) * 3 + (b.ANGLE,), "--estimate", ("DX", "DY", "DZ", "DTHETA"))
    return Displacement(values[0], values[1], values[2], wrap_angle(values[3]))


def _sim_insertion(args: argparse.Namespace) -> tuple[Part, object, object]:
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.noise import get_noise_model

    grasp = _parse_grasp(args.grasp)
    estimate = _parse_estimate(args.estimate)
    noise = get_noise_model(args.noise)
    if args.seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {args.seed}")
    if getattr(args, "mesh", None):
        if not args.family:
            raise InputError("--mesh needs --family (bracket, gear or shape)")
        part = _load_mesh(args)
    else:
        part = load_part(args.part)
    sim = InsertionSimulator(part)
    return part, sim.insert(grasp, estimate, args.seed, noise), sim.fixture  # type: ignore[arg-type]


def _sim_insert(args: argparse.Namespace) -> None:
    import json

    _, result, _ = _sim_insertion(args)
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


def _sim_show(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_output_file
    from asmgrasp.sim.render import insertion_picture, trial_picture

    out = check_output_file(args.out)
    if args.estimate is not None:
        part, result, fixture = _sim_insertion(args)
        print(f"drew insertion to {insertion_picture(part, result, fixture, out)}")
        return
    part, result, _ = _sim_trial(args)
    print(f"drew trial to {trial_picture(part, result, out)}")  # type: ignore[arg-type]


def _table(parts: Sequence[Part]) -> str:
    rows = ["  name           size x*y*z (mm)     volume (cm^3)  pieces  resamples"]
    for p in parts:
        s = p.size * 1e3
        rows.append(
            f"  {p.name:<14} {s[0]:5.1f} x{s[1]:5.1f} x{s[2]:5.1f}  {p.volume * 1e6:12.2f}  {len(p.pieces):6d}  {p.resamples:9d}"
        )
    return "\n".join(rows)


def _collect(args: argparse.Namespace) -> None:
    from asmgrasp.data.collect import CollectSpec, collect, parse_generate
    from asmgrasp.io import check_output_dir

    check_output_dir(args.out)

    spec = CollectSpec(
        kind=args.cmd,
        seed=args.seed,
        trials_per_part=args.trials_per_part,
        generate=parse_generate(args.generate) if args.generate else (),
        parts_dir=args.parts,
        noise=args.noise,
        estimate=getattr(args, "estimate", "true"),
    )
    if args.workers is not None and args.workers < 1:
        from asmgrasp.errors import InputError

        raise InputError(f"--workers must be at least 1, got {args.workers}")

    def warn(message: str) -> None:
        print(f"warning: {message}", file=sys.stderr)

    from asmgrasp.pipeline.estimates import estimate_model

    summary = collect(
        spec,
        Path(args.out),
        args.workers or 0,
        args.backend,
        args.address,
        not args.no_progress,
        warn,
        args.append,
        estimate_model(spec.estimate),
    )
    print(summary.line())


def _data_stats(args: argparse.Namespace) -> None:
    import json

    from asmgrasp.data.stats import plots, summary, text
    from asmgrasp.data.store import Dataset, done_units
    from asmgrasp.io import check_output_dir

    ds = Dataset(args.dataset)
    damage = ds.damaged(deep=args.verify)
    if damage:
        from asmgrasp.errors import InputError

        raise InputError(ds.describe_damage(damage))
    if args.verify:
        print(f"verified: every chunk of the {len(done_units(ds.path))} complete unit(s) matches its checksum", file=sys.stderr)
    out = check_output_dir(args.out) if args.out else ds.path.with_name(ds.path.name + ".stats")
    if not args.json and not args.out:
        check_output_dir(out)
    s = summary(ds)
    if args.json:
        print(json.dumps(s))
        return
    print(text(s))
    for p in plots(ds, s, out):
        print(f"  picture: {p}")


def _plan(args: argparse.Namespace) -> None:
    import json

    import numpy as np

    from asmgrasp.errors import InputError
    from asmgrasp.io import check_output_file
    from asmgrasp.models.io import load_models
    from asmgrasp.parts.files import load_part
    from asmgrasp.planner.cascade import PlanConfig, Planner
    from asmgrasp.sim.trial import GraspSimulator

    out = check_output_file(args.out) if args.out else None
    pose = depth = None
    if args.mesh:
        from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
        from asmgrasp.types import Pose

        part = _load_mesh(args)
        x, y, yaw = _floats("--pose", args.pose or "0,0,0", (3,))
        from asmgrasp import bounds

        bounds.check_vector((x, y, yaw), (bounds.TABLE, bounds.TABLE, bounds.ANGLE), "--pose", ("X", "Y", "YAW"))
        pose = Pose.planar(x, y, yaw)
        depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(pose, pose.apply(np.asarray(part.geometric_center))[:2])
    else:
        part = load_part(args.part)
    if args.family != part.family:
        raise InputError(f"--family {args.family!r} does not match the part, a {part.family}")
    if args.onnx:
        from asmgrasp.models.export import load_onnx_models

        models = load_onnx_models(args.onnx)
    else:
        models = load_models(args.models)
    planner = Planner(models, part, PlanConfig(candidates=args.candidates))
    if pose is None or depth is None:
        pose, depth = GraspSimulator(part).observe(args.seed)
    plan = planner.plan(depth, pose, args.variant, np.random.default_rng(np.random.SeedSequence([args.seed, 7])))
    if out is not None:
        from asmgrasp.sim.render import plan_picture

        plan_picture(part, depth, pose, plan, out)
    if args.json:
        print(json.dumps({"part": part.name, "family": part.family, "models": planner.models.source, **plan.to_json()}))
        return
    g, b = plan.best.grasp, plan.best
    scores = f"Q_G {b.quality:.3f}"
    if b.insertion is not None:
        scores += f", Q_I {b.insertion:.3f}, expected success {b.expected_success:.3f}"
    spread = "" if b.spread is None else f" (std {1e3 * float(np.linalg.norm(b.spread[:3])):.1f} mm)"
    print(
        f"{part.name}: grasp {g.gx * 1e3:.1f}, {g.gy * 1e3:.1f}, {g.gz * 1e3:.1f} mm, {g.gtheta:.3f} rad; {scores}; "
        f"predicted displacement {plan.estimate.text()}{spread}; {plan.timings_ms['total']:.1f} ms"
        + (f" -> {out}" if out else "")
    )


def _evaluate(args: argparse.Namespace) -> None:
    from asmgrasp.errors import InputError
    from asmgrasp.pipeline.evaluate import EvalConfig, evaluate

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    cfg = EvalConfig(
        args.family,
        args.parts,
        args.trials,
        args.seed,
        args.candidates,
        args.oracle_candidates,
        pose_error=args.pose_error,
        parts_dir=args.parts_dir,
        oracle_draws=args.oracle_draws,
        oracle_pool=args.oracle_pool,
        floor_draws=args.floor_draws,
    )
    from asmgrasp.io import check_output_dir

    m = evaluate(cfg, args.models, check_output_dir(args.out), args.workers or 0, not args.no_progress)
    from asmgrasp.tasks import task_for

    task = task_for(args.family).metric.key
    for v, r in m["variants"].items():
        rmse = f"rmse {r['rmse_mm']:.1f} mm {r['rmse_deg']:.1f} deg"
        if "floor_rmse_mm" in r:
            rmse += f" (floor {r['floor_rmse_mm']:.1f} mm)"
        print(f"  {v:9s} lift {r['lift_rate']:.3f}  {rmse}  {task} {r[task]:.3f}  (n {r['n']})")
    print(f"report: {Path(args.out) / 'report.md'}")


def _reproduce(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_output_dir
    from asmgrasp.pipeline.reproduce import reproduce

    reproduce(args.scale, check_output_dir(args.out), args.seed, args.workers or 0, not args.no_progress)


def _export(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_output_dir
    from asmgrasp.models.export import export_onnx
    from asmgrasp.models.io import shipped_models_dir

    report = export_onnx(args.models or shipped_models_dir(), check_output_dir(args.onnx, "--onnx"))
    for name, r in report.items():
        check = f"onnxruntime vs PyTorch: max |diff| {r['max_abs_diff']:.2e} of {r['output_scale']:.2f}"
        print(f"  {name:12s} -> {r['file']}  ({check})")


def _serve(args: argparse.Namespace) -> None:
    from asmgrasp.service.launch import serve

    serve(args)


def _train(args: argparse.Namespace) -> None:
    import json

    from asmgrasp.models.train import TrainConfig, train

    cfg = TrainConfig(
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        patience=args.patience,
        seed=args.seed,
        mode=getattr(args, "mode", "curriculum"),
        uncertainty=getattr(args, "uncertainty", True),
    )
    from asmgrasp.io import check_output_dir

    check_output_dir(args.out)
    from asmgrasp.data.store import Dataset
    from asmgrasp.errors import InputError

    if args.cmd == "iqn" and not args.family:
        raise InputError("train iqn needs --family (bracket, gear or shape): one IQN per family")
    if args.init:
        from asmgrasp.models.io import load_model

        load_model(args.init)  # a damaged --init is named before the dataset is read
    data = Dataset(args.data)
    damage = data.damaged()
    if damage:
        raise InputError(data.describe_damage(damage))
    metrics = train(args.cmd, args.data, args.out, args.family, args.init, cfg, args.device, not args.no_progress)
    if not metrics:  # a DDP process other than rank 0
        return
    keep = {k: v for k, v in metrics.items() if k not in ("history", "calibration", "curve", "per_family", "stages")}
    print(f"{args.cmd} -> {args.out}: {json.dumps(keep)}")


_COMMANDS = {
    ("parts", "generate"): _parts_generate,
    ("parts", "show"): _parts_show,
    ("parts", "import"): _parts_import,
    ("fixtures", "generate"): _fixtures_generate,
    ("fixtures", "show"): _fixtures_show,
    ("sim", "grasp"): _sim_grasp,
    ("sim", "insert"): _sim_insert,
    ("collect", "grasps"): _collect,
    ("collect", "insertions"): _collect,
    ("data", "stats"): _data_stats,
    ("plan", None): _plan,
    ("evaluate", None): _evaluate,
    ("reproduce", None): _reproduce,
    ("export", None): _export,
    ("serve", None): _serve,
    ("train", "gqn"): _train,
    ("train", "gdn"): _train,
    ("train", "iqn"): _train,
    ("sim", "show"): _sim_show,
    ("demo", None): _demo,
}


_KEPT = {
    None: "nothing of the unfinished batch was kept",
    "collect": "the dataset keeps every part finished: run the same command to resume",
}


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """Every option string, in every subcommand, that takes a value."""
    out: set[str] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _value_options(sub)
        elif action.option_strings and action.nargs != 0:
            out |= set(action.option_strings)
    return out


def _negative_values(argv: list[str], parser: argparse.ArgumentParser) -> list[str]:
    """``--flag -0.03,0,0.005`` as ``--flag=-0.03,0,0.005``: argparse takes a value that starts with
    a minus sign for an option unless it is one plain number."""
    import re

    options = _value_options(parser)
    out: list[str] = []
    skip = False
    for k, token in enumerate(argv):
        if skip:
            skip = False
            continue
        if token in options and k + 1 < len(argv) and re.match(r"^-\.?\d", argv[k + 1]):
            out.append(f"{token}={argv[k + 1]}")
            skip = True
        else:
            out.append(token)
    return out


def _check_numbers(args: argparse.Namespace) -> None:
    """Every numeric option against its range (:data:`asmgrasp.bounds.CLI`), before any work."""
    from asmgrasp.bounds import CLI

    for dest, bound in CLI.items():
        value = getattr(args, dest, None)
        if isinstance(value, int | float) and not isinstance(value, bool):  # collect --parts is a directory
            bound.check(value, "--" + dest.replace("_", "-"))


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_negative_values(list(sys.argv[1:] if argv is None else argv), parser))
    _SIGTERM_SEEN[0] = False
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        try:
            _check_numbers(args)
            _COMMANDS[(args.stage, getattr(args, "cmd", None))](args)
        except Exception:
            if _SIGTERM_SEEN[0]:  # the termination, transformed on its way up
                raise _Terminated from None
            raise
    except AsmgraspError as exc:
        print(f"asmgrasp: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (| head): stop quietly
        sys.stderr.close()
        return 0
    except OSError as exc:  # a write that failed mid-run (the disk filled, a directory vanished): one line, not a traceback
        where = f" {exc.filename!r}" if exc.filename else ""
        print(f"asmgrasp: error: cannot read or write{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"asmgrasp: interrupted; {_KEPT.get(args.stage, _KEPT[None])}", file=sys.stderr)
        return 130
    except _Terminated:
        print(f"asmgrasp: terminated; {_KEPT.get(args.stage, _KEPT[None])}", file=sys.stderr)
        return 143
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
