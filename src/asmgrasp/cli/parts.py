"""``asmgrasp parts ...`` and ``asmgrasp fixtures ...``: procedural parts, users' meshes, fixtures."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from asmgrasp.cli.base import command, integer, stage
from asmgrasp.cli.inputs import MeshOptions, load_mesh, mesh_arguments, mesh_part_name
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import family_choices_text, family_names_text


def _generate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--family", required=True, help=family_choices_text())
    p.add_argument("--count", required=True, type=integer, help="number of parts")
    p.add_argument("--seed", required=True, type=integer, help="seed of the part set")
    p.add_argument("--start", type=integer, default=0, help="index of the first part (default 0)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--config", help="TOML file overriding the family's generation ranges")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--force", action="store_true", help="replace parts of the same names made with another seed or config")


def _import_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mesh", help="the CAD mesh (.stl, .obj, .ply) lying on its bottom face")
    p.add_argument("--family", required=True, help=f"{family_names_text()} (the task it is for)")
    mesh_arguments(p, prefix="")
    p.add_argument("--out", required=True, help="the parts directory to write into")
    p.add_argument("--name", help="the part's name (default: the mesh file's stem)")
    p.add_argument("--force", action="store_true", help="replace a part of the same name made from another mesh")


def _sha256(path: str) -> str:
    import hashlib

    from asmgrasp.cad.load import read_mesh_bytes

    return hashlib.sha256(read_mesh_bytes(Path(path))).hexdigest()


def _show_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="directory of part files")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--max", type=integer, default=24, help="draw at most this many parts (default 24)")


def _fixtures_generate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--shape", action="append", default=[], help="a shape part file to make slots for (repeatable)")


def _fixtures_show_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="PNG file to write")
    p.add_argument("--shape", help="a shape part file whose slots to draw")


stage("parts", "generate and show procedural parts")
stage("fixtures", "the assembly fixtures")


@command("parts", "generate", "generate parts of one family into a directory", _generate_arguments)
def parts_generate(args: argparse.Namespace) -> None:
    from asmgrasp.parts.directory import family_config, generate_to_dir
    from asmgrasp.parts.registry import get_family

    get_family(args.family)  # unknown family: fail before reading the config
    cfg = family_config(args.family, args.config)
    summary = generate_to_dir(
        args.family, args.count, args.seed, args.out, start=args.start, config=cfg, progress=not args.quiet, force=args.force
    )
    print(summary.line())


@command(
    "parts",
    "import",
    "make a part of a CAD mesh once (repaired, framed, decomposed): JSON, STL and MJCF files like generated ones",
    _import_arguments,
)
def parts_import(args: argparse.Namespace) -> None:
    from asmgrasp.io import claim_output_dir, mark_output_dir
    from asmgrasp.parts.directory import ensure_writable_dir
    from asmgrasp.parts.files import check_part_target, write_part

    claim_output_dir(args.out, "parts")  # refused before the import; created only after it
    check_part_target(mesh_part_name(args.mesh, args.name), _sha256(args.mesh), Path(args.out), args.mesh, args.force)
    part = load_mesh(args.mesh, args.family, MeshOptions.given(vars(args)))
    out = ensure_writable_dir(args.out)
    path = write_part(part, out)
    mark_output_dir(out, "parts")
    f = part.insertion_frame
    print(
        f"{part.name}: a {part.family} of {len(part.pieces)} convex pieces ({part.params['decomposition']}), insertion frame "
        f"{', '.join(f'{1e3 * v:.3f}' for v in f.position)} mm, yaw {f.yaw:.4f} rad (part frame) -> {path} (and .stl, .xml)"
    )


@command("parts", "show", "draw a contact sheet of the parts in a directory", _show_arguments)
def parts_show(args: argparse.Namespace) -> None:
    from asmgrasp.errors import InputError
    from asmgrasp.io import check_picture_file
    from asmgrasp.parts.directory import load_dir
    from asmgrasp.parts.render import contact_sheet

    if args.max < 1:
        raise InputError(f"--max must be at least 1, got {args.max}")
    out = check_picture_file(args.out)
    parts = load_dir(args.dir)
    out = contact_sheet(parts[: args.max], out)
    print(f"drew {min(len(parts), args.max)} of {len(parts)} part(s) to {out}")


def load_shapes(files: Sequence[str]) -> list[Part]:
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part

    shapes = [load_part(f) for f in files]
    for f, s in zip(files, shapes, strict=True):
        if s.family != "shape":
            raise InputError(f"--shape {f!r} is a {s.family}, expected a shape part")
    return shapes


@command("fixtures", "generate", "write the peg board, the corners and slots for shapes", _fixtures_generate_arguments)
def fixtures_generate(args: argparse.Namespace) -> None:
    from asmgrasp.parts import fixtures as fx
    from asmgrasp.parts.directory import ensure_writable_dir

    shapes = load_shapes(args.shape)
    out = ensure_writable_dir(args.out, "fixtures")
    made = [fx.peg_board(), fx.corners()] + [fx.slots(s) for s in shapes]
    for f in made:
        fx.write_fixture(f, out)
    from asmgrasp.io import mark_output_dir

    mark_output_dir(out, "fixtures")
    print(f"wrote {', '.join(f.name for f in made)} to {out}")


@command("fixtures", "show", "draw the fixtures", _fixtures_show_arguments)
def fixtures_show(args: argparse.Namespace) -> None:
    from asmgrasp.io import check_picture_file
    from asmgrasp.parts import fixtures as fx
    from asmgrasp.parts.render import fixtures_sheet

    out = check_picture_file(args.out)
    shapes = load_shapes([args.shape] if args.shape else [])
    made = [fx.peg_board(), fx.corners()] + [fx.slots(s) for s in shapes]
    print(f"drew {len(made)} fixture(s) to {fixtures_sheet(made, out)}")
