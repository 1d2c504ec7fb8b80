"""A part's files: writing its .stl, .xml and .json, and loading it back, checked.

See :mod:`asmgrasp.parts.part` for what each file holds. The JSON is written last, so its
presence marks a complete part; loading checks the family against the registry and every field
(:meth:`Part.from_json`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.errors import InputError
from asmgrasp.io import check_regular_file, write_atomic
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.mjcf import part_mjcf
from asmgrasp.parts.part import Part, json_bytes, read_stl, stl_bytes
from asmgrasp.parts.registry import FAMILIES


def part_from_json(data: dict[str, Any], mesh: TriMesh) -> Part:
    """A part from its JSON object and mesh, its family one of the registry's."""
    family = data.get("family")
    if not isinstance(family, str) or family not in FAMILIES:
        raise InputError(f"part family {family!r} is not one of {', '.join(FAMILIES)}")
    return Part.from_json(data, mesh)


def check_part_target(
    name: str, sha256: str, out_dir: Path, source: str | os.PathLike[str] | None = None, force: bool = False
) -> None:
    """Refuse to write the part ``name`` (made from a mesh of digest ``sha256``) into ``out_dir``
    over the mesh it is made from, over anything of its names that is not a file, or (without
    ``force``) over a part of the same name made from another mesh; a part made again from the same
    mesh file is replaced."""
    out_dir = Path(out_dir)
    targets = [out_dir / f"{name}.{ext}" for ext in ("stl", "xml", "json")]
    for t in targets:
        if t.is_symlink() or (t.exists() and not t.is_file()):
            raise InputError(f"{str(t)!r} is not a regular file; refusing to write part {name!r} over it")
        if source is not None and t.exists() and os.path.samefile(t, source):
            raise InputError(f"{str(t)!r} is the mesh being imported; give another --out or --name")
    existing = out_dir / f"{name}.json"
    if existing.exists() and not force:
        try:
            old = json.loads(existing.read_bytes())
            same = isinstance(old, dict) and old.get("params", {}).get("sha256") == sha256
        except (OSError, ValueError, AttributeError, RecursionError):
            same = False
        if not same:
            raise InputError(
                f"{str(existing)!r} is already a part made from another mesh; give --name to keep both or --force to replace it"
            )


def write_part(part: Part, out_dir: Path) -> Path:
    """Write the part's .stl, .xml and (last) .json into ``out_dir``; returns the JSON path."""
    out_dir = Path(out_dir)
    write_atomic(out_dir / f"{part.name}.stl", stl_bytes(part.mesh, part.name))
    write_atomic(out_dir / f"{part.name}.xml", part_mjcf(part).encode("utf-8"))
    path = out_dir / f"{part.name}.json"
    write_atomic(path, json_bytes(part.to_json()))
    return path


def load_part(path: str | os.PathLike[str]) -> Part:
    """Load a part from its JSON file (the mesh from the STL beside it)."""
    p = Path(path)
    if p.suffix != ".json":
        raise InputError(f"a part file must be a .json file, got {str(p)!r}")
    check_regular_file(p, "part file")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"part file {str(p)!r} does not exist") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise InputError(f"part file {str(p)!r} is not JSON: {str(exc)[:200]}") from None
    if not isinstance(data, dict) or "pieces" not in data:
        raise InputError(f"{str(p)!r} is not a part file: expected a JSON object with 'pieces'")
    mesh_name = data.get("mesh", p.with_suffix(".stl").name)
    if not isinstance(mesh_name, str) or not _plain_name(mesh_name) or not mesh_name.lower().endswith(".stl"):
        raise InputError(
            f"part file {str(p)!r}: its mesh {mesh_name!r} must be the name of an .stl file beside it (no directories)"
        )
    mjcf = data.get("mjcf", p.with_suffix(".xml").name)
    if not isinstance(mjcf, str) or not _plain_name(mjcf) or not mjcf.lower().endswith(".xml"):
        raise InputError(f"part file {str(p)!r}: its mjcf {mjcf!r} must be the name of an .xml file beside it (no directories)")
    mesh_path = p.with_name(mesh_name)
    if not mesh_path.is_file():
        raise InputError(f"part file {str(p)!r}: its mesh {str(mesh_path)!r} is missing")
    mesh = read_stl(mesh_path)
    try:
        with np.errstate(all="ignore"):  # overflows and NaNs are refused below, not warned of
            return part_from_json(data, mesh)
    except InputError as exc:
        raise InputError(f"part file {str(p)!r}: {exc}") from None


def _plain_name(name: str) -> bool:
    """A file name with no directory part, no parent reference and nothing a shell or a path could misread."""
    return bool(name) and name not in (".", "..") and "/" not in name and "\\" not in name and "\x00" not in name
