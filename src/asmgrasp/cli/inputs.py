"""Parsing what a user types: numbers, grasps, estimates, and a user's CAD mesh with its options."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, fields
from typing import Any

from asmgrasp.cli.base import integer
from asmgrasp.errors import InputError
from asmgrasp.parts.part import Part


def numbers(text: str, counts: tuple[int, ...]) -> tuple[float, ...] | None:
    """Comma-separated finite numbers, as many as one of ``counts``; None if not."""
    import math

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        return None
    return values if len(values) in counts and all(math.isfinite(v) for v in values) else None


def floats(flag: str, text: str, counts: tuple[int, ...], alternative: str = "") -> tuple[float, ...]:
    from asmgrasp.errors import InputError

    values = numbers(text, counts)
    if values is None:
        what = f"{' or '.join(str(c) for c in counts)} finite comma-separated numbers" + (
            f" {alternative}" if alternative else ""
        )
        raise InputError(f"{flag} must be {what}, got {text!r}")
    return values


def parse_grasp(text: str) -> object:
    from asmgrasp.errors import InputError
    from asmgrasp.types import Grasp

    values = numbers(text, (4,))
    if values is None:
        raise InputError(f"--grasp must be 4 finite numbers GX,GY,GZ,GTHETA (m, m, m, rad), got {text!r}")
    from asmgrasp import bounds as b

    b.check_vector(values, (b.GRASP_OFFSET,) * 3 + (b.ANGLE,), "--grasp", ("GX", "GY", "GZ", "GTHETA"))
    return Grasp.wrapped(*values)


def parse_estimate(text: str) -> object:
    from asmgrasp.errors import InputError
    from asmgrasp.types import Displacement, wrap_angle

    if text in ("zero", "true"):
        return text
    values = numbers(text, (4,))
    if values is None:
        raise InputError(f"--estimate must be zero, true or 4 finite numbers DX,DY,DZ,DTHETA (m, m, m, rad), got {text!r}")
    from asmgrasp import bounds as b

    b.check_vector(values, (b.DISPLACEMENT,) * 3 + (b.ANGLE,), "--estimate", ("DX", "DY", "DZ", "DTHETA"))
    return Displacement(values[0], values[1], values[2], wrap_angle(values[3]))


#: The largest file of a transform read (a 4 x 4 matrix is a few hundred bytes).
MAX_TRANSFORM_FILE = 64 * 1024


def parse_transform(flag: str, text: str) -> Any:
    """A rigid transform as typed: ``x,y,z,qx,qy,qz,qw`` inline (m; a unit quaternion in ROS's order
    x, y, z, w), or a JSON file holding a 4 x 4 matrix as a list of rows (or an object with one as
    ``matrix``, or the 7 numbers); an :class:`asmgrasp.types.Pose`, checked a rotation. One line
    naming ``flag`` otherwise."""
    import json
    from pathlib import Path

    from asmgrasp.io import check_regular_file
    from asmgrasp.planner.robot import pose_from_values

    inline = numbers(text, (7,))
    if inline is not None:
        return pose_from_values(inline, flag)
    what = "x,y,z,qx,qy,qz,qw (m, a unit quaternion) or a JSON file holding a 4 x 4 matrix as a list of rows"
    path = Path(text)
    if not path.is_file():
        raise InputError(f"{flag} must be {what}, got {text!r}")
    check_regular_file(path, f"{flag} file")
    try:
        if path.stat().st_size > MAX_TRANSFORM_FILE:
            raise InputError(f"{flag} file {text!r} is larger than {MAX_TRANSFORM_FILE // 1024} KiB; expected a 4 x 4 matrix")
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        raise InputError(f"{flag} file {text!r} is not JSON; expected {what}") from None
    except OSError as exc:
        raise InputError(f"{flag} file {text!r} cannot be read: {exc.strerror or exc}") from None
    if isinstance(data, dict) and "matrix" in data:
        data = data["matrix"]
    if not isinstance(data, list):
        raise InputError(f"{flag} file {text!r} must hold {what}, got a {type(data).__name__}")
    return pose_from_values(data, flag)


#: The options of a user's mesh and their defaults (None on the parser, so that one given with a
#: part file, where it would be ignored, is refused).
MESH_DEFAULTS: dict[str, object] = {
    "insertion_frame": "auto",
    "units": "m",
    "bore": None,
    "decompose": "auto",
    "concavity": 0.05,
    "tolerance": 0.05,
    "coacd_budget": 60.0,
    "max_faces": 1_000_000,
    "body": None,
}


def mesh_arguments(cmd: argparse.ArgumentParser, prefix: str = "with --mesh: ") -> None:
    """The options of a user's mesh, shared by ``sim insert --mesh``, ``plan --mesh`` and ``parts import``."""
    cmd.add_argument(
        "--insertion-frame",
        help=f"{prefix}X,Y,Z[,YAW] in the mesh's coordinates and units, or auto (default: a gear's bore axis, a "
        "bracket's 90 degree corner, a shape's centre of mass; printed)",
    )
    cmd.add_argument("--units", help=f"{prefix}the mesh's units, m or mm (default m)")
    cmd.add_argument("--bore", type=float, help=f"{prefix}a gear's bore diameter in mm (default: measured)")
    cmd.add_argument(
        "--decompose",
        help=f"{prefix}slice (layers of convex pieces), coacd (CoACD's convex hulls) or auto (default: slices, and "
        "CoACD too where they are more than 0.05 mm off the mesh seen from above)",
    )
    cmd.add_argument("--concavity", type=float, help=f"{prefix}CoACD's threshold (default 0.05)")
    cmd.add_argument("--tolerance", type=float, help=f"{prefix}how far (mm) simplified cross-sections may stray (default 0.05)")
    cmd.add_argument("--coacd-budget", type=float, help=f"{prefix}seconds CoACD may take (default 60)")
    cmd.add_argument("--max-faces", type=integer, help=f"{prefix}refuse a mesh of more triangles (default 1000000)")
    cmd.add_argument(
        "--body", help=f"{prefix}which of several separate bodies is the part: largest or N, largest first (default: refuse)"
    )


@dataclass(frozen=True)
class MeshOptions:
    """The options of a user's mesh as given on the command line (None: not given; its default
    is :data:`MESH_DEFAULTS`'), and the part's ``name``."""

    insertion_frame: str | None = None
    units: str | None = None
    bore: float | None = None
    decompose: str | None = None
    concavity: float | None = None
    tolerance: float | None = None
    coacd_budget: float | None = None
    max_faces: int | None = None
    body: str | None = None
    name: str | None = None

    @classmethod
    def given(cls, values: dict[str, Any]) -> MeshOptions:
        """The mesh options among a command's parsed ``values`` (``vars(args)``)."""
        return cls(**{f.name: values.get(f.name) for f in fields(cls)})

    def value(self, key: str) -> Any:
        """The option ``key`` as given, else its default."""
        value = getattr(self, key)
        return MESH_DEFAULTS[key] if value is None else value

    def refuse(self, given: str = "--part", pose: str | None = None) -> None:
        """Refuse the mesh options (and ``--pose``) when the part comes from a part file, which
        has its own frame and pieces: they would be ignored."""
        named = {key: getattr(self, key) for key in MESH_DEFAULTS}
        for dest, value in {**named, "pose": pose}.items():
            if value is not None:
                flag = "--" + dest.replace("_", "-")
                raise InputError(
                    f"{flag} is for --mesh; a part file ({given}) has its own frame and pieces, so {flag} would be ignored"
                )


def mesh_part_name(mesh: str, name: str | None) -> str:
    """The name a part imported from ``mesh`` gets (``--name`` checked, or the file's stem)."""
    from asmgrasp.cad.load import part_name_of

    return part_name_of(mesh, name)


def load_mesh(path: str, family: str | None, mesh: MeshOptions, said: list[str] | None = None) -> Part:
    """The part of the mesh at ``path`` with ``mesh``'s options; what was repaired, its frame and
    how it was decomposed go to stderr (or into ``said``, for a verb that says it once its work has
    been done: a refusal after the import is then its one line)."""
    from asmgrasp.cad import load_mesh_part

    bore = None if mesh.bore is None else mesh.bore * 1e-3
    frame: tuple[float, ...] | str = "auto"
    text = str(mesh.value("insertion_frame"))
    if text.strip() != "auto":
        frame = floats("--insertion-frame", text, (3, 4), "or auto")
    body: str | int | None = mesh.body
    if body is not None and body != "largest":
        try:
            body = int(body)
        except ValueError:
            raise InputError(f"--body must be largest or a body's number (1 = the largest), got {body!r}") from None
    part, repairs = load_mesh_part(
        path,
        family or "",
        frame,
        mesh.value("units"),
        bore=bore,
        decompose=mesh.value("decompose"),
        concavity=mesh.value("concavity"),
        tolerance=mesh.value("tolerance") * 1e-3,
        coacd_budget=mesh.value("coacd_budget"),
        name=mesh.name,
        progress=True,
        max_faces=mesh.value("max_faces"),
        body=body,
    )
    line = f"{path}: " + "; ".join(repairs)
    if said is None:
        print(line, file=sys.stderr)
    else:
        said.append(line)
    return part


def cell_arguments(p: argparse.ArgumentParser, what: str = "the cell the trials run in") -> None:
    """``--cell NAME|FILE``: a preset or a TOML cell file (``asmgrasp cell list``)."""
    p.add_argument(
        "--cell",
        default=None,
        metavar="NAME|FILE",
        help=f"{what}: a preset (asmgrasp cell list) or a TOML cell file (default: franka_hand)",
    )


def cell_of(name: str | None) -> Any:
    """The :class:`asmgrasp.cell.Cell` that ``--cell`` names (a preset or a TOML file); the default cell without one."""
    from asmgrasp.cell import get_cell

    return get_cell(name)


def task_argument(cmd: argparse.ArgumentParser) -> None:
    cmd.add_argument(
        "--task",
        help="a task directory (asmgrasp tasks import): the user's own fixture instead of the family's (default: its part)",
    )


def task_of(directory: str | None) -> Any:
    """The :class:`~asmgrasp.tasks.assembly.AssemblyTask` in the ``--task`` directory (None without it)."""
    if directory is None:
        return None
    from asmgrasp.tasks.assembly import load_task

    return load_task(directory)


def task_part(directory: str) -> Part:
    from asmgrasp.tasks.assembly import task_part as part_of

    return part_of(directory)
