"""Where a cell comes from: a preset (``asmgrasp/cells/*.toml``, each citing its datasheet, and
the presets of the directories ``ASMGRASP_CELLS`` names), a TOML file, a table of values, or the
record a dataset, model or plan keeps; each checked, every bad key or value refused in one line
naming it.

A preset is one TOML file, ``NAME.toml``, whose cell is named ``NAME``: in the package's
``cells/`` (shipped) or in a directory of ``ASMGRASP_CELLS`` (``os.pathsep``-separated, read at each
use: a user's own presets beside the shipped ones). Every list of presets (``asmgrasp cell list``,
``--cell``'s, the service's ``GET /cells`` and its schema) is :func:`presets`."""

from __future__ import annotations

import dataclasses
import os
from functools import cache
from pathlib import Path
from typing import Any

from asmgrasp.cell.model import OPTIONAL_SECTIONS, SECTIONS, Cell, build_section
from asmgrasp.errors import ConfigError, InputError

#: Where the shipped presets lie (package data): one TOML file per preset, named after it.
PRESETS_DIR = Path(__file__).parents[1] / "cells"
#: The environment variable naming more directories of presets (``os.pathsep``-separated).
PRESETS_ENV = "ASMGRASP_CELLS"
#: The cell every command uses unless told otherwise (today's constants: results are unchanged).
DEFAULT_CELL = "franka_hand"
#: The largest TOML cell file read (a cell is a few hundred bytes).
MAX_CELL_FILE = 64 * 1024


def cell_from_dict(data: Any, source: str = "") -> Cell:
    """A cell from the tables of a TOML file (or :meth:`Cell.to_json`'s output), checked: every
    unknown key, missing key or bad value is refused in one line naming it."""
    if not isinstance(data, dict):
        raise ConfigError(f"a cell must be a table, got {type(data).__name__}")
    allowed = ("name", "description", *SECTIONS)
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ConfigError(f"cell has no key {unknown[0]!r}; expected one of {', '.join(allowed)}")
    for key in ("name", *SECTIONS):
        if key not in data and key not in OPTIONAL_SECTIONS:
            raise ConfigError(f"cell.{key} is missing")
    sections = {k: build_section(cls, data[k], f"cell.{k}") for k, cls in SECTIONS.items() if k in data}
    return Cell(name=data["name"], description=data.get("description", ""), source=source, **sections)


def preset_dirs() -> tuple[Path, ...]:
    """The directories of presets: the package's, then those ``ASMGRASP_CELLS`` names (read now)."""
    extra = tuple(Path(d).expanduser() for d in os.environ.get(PRESETS_ENV, "").split(os.pathsep) if d.strip())
    for d in extra:
        if not d.is_dir():
            raise InputError(f"{PRESETS_ENV} names {str(d)!r}, which is not a directory (of preset cells: NAME.toml files)")
    return (PRESETS_DIR, *extra)


def preset_files() -> dict[str, Path]:
    """Each preset's file, by name (its file's stem); a name in two directories is refused."""
    found: dict[str, Path] = {}
    for d in preset_dirs():
        for path in sorted(d.glob("*.toml")):
            if path.stem in found:
                both = f"{str(found[path.stem])!r} and {str(path)!r}"
                raise InputError(f"preset {path.stem!r} is both {both}; a name is one preset's")
            found[path.stem] = path
    return found


def presets() -> list[str]:
    """The preset cells' names: the shipped ones and those of ``ASMGRASP_CELLS``' directories."""
    return sorted(preset_files())


def _preset(name: str) -> Cell:
    return _preset_file(preset_files()[name])


@cache
def _preset_file(path: Path) -> Cell:
    """The preset in ``path``, checked as a cell file is, and named after it (its ``source``: the name)."""
    cell = load_cell_file(path)
    if cell.name != path.stem:
        raise InputError(
            f"preset file {str(path)!r} names its cell {cell.name!r}; a preset's cell is named after its file ({path.stem!r})"
        )
    return dataclasses.replace(cell, source=path.stem)


def load_cell_file(path: str | Path) -> Cell:
    """A cell from a TOML file (refused in one line naming the file and what is wrong)."""
    import tomllib

    from asmgrasp.io import check_regular_file

    p = Path(path)
    if p.exists():
        check_regular_file(p, "cell file")
    try:
        if p.stat().st_size > MAX_CELL_FILE:
            raise InputError(f"cell file {str(p)!r} is larger than {MAX_CELL_FILE // 1024} KiB; a cell is a few hundred bytes")
        text = p.read_text(encoding="utf-8-sig")  # a byte-order mark (Windows editors write one) is not TOML's: dropped
    except FileNotFoundError:
        raise InputError(f"cell {str(p)!r} is neither a preset ({', '.join(presets())}) nor a file") from None
    except IsADirectoryError:
        raise InputError(f"cell file {str(p)!r} is a directory; expected a TOML file") from None
    except UnicodeDecodeError:
        raise InputError(f"cell file {str(p)!r} is not UTF-8 text; expected a TOML file") from None
    except OSError as exc:
        raise InputError(f"cell file {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"cell file {str(p)!r} is not valid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"cell file {str(p)!r} is nested too deeply; a cell file is four flat tables") from None
    try:
        return cell_from_dict(data, str(p))
    except ConfigError as exc:
        raise InputError(f"cell file {str(p)!r}: {exc}") from None


def get_cell(spec: str | Cell | None = None) -> Cell:
    """A cell from a preset's name or a TOML file's path (None: the default, ``franka_hand``)."""
    if isinstance(spec, Cell):
        return spec
    if spec is None:
        spec = DEFAULT_CELL
    if not isinstance(spec, str) or not spec:
        raise InputError(f"cell must be a preset name ({', '.join(presets())}) or a TOML file, got {spec!r}")
    if spec in presets():
        return _preset(spec)
    if "/" not in spec and not spec.endswith(".toml"):
        raise InputError(f"unknown cell {spec!r}; expected a preset ({', '.join(presets())}) or a TOML file")
    return load_cell_file(spec)


def default_cell() -> Cell:
    """The default cell (the Franka Hand on a Franka Panda; today's constants)."""
    return get_cell(DEFAULT_CELL)


def cell_from_record(record: Any) -> Cell:
    """The cell a dataset, model or plan recorded (:meth:`Cell.record`); a record without one is
    from before cells existed: the default cell, whose values were the constants then."""
    if record is None:
        return default_cell()
    if not isinstance(record, dict) or "values" not in record:
        raise InputError(f"a recorded cell must hold its values, got {str(record)[:120]!r}")
    return cell_from_dict(record["values"], str(record.get("name", "")))
