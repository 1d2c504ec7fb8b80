"""The robot cells as the service sees them: a request's ``cell_toml`` read into a cell (a 400
naming what is wrong), and ``GET /cells``' list of the presets and the default."""

from __future__ import annotations

from typing import Any

from fastapi import HTTPException

from asmgrasp.cell import Cell, cell_from_dict, get_cell, presets
from asmgrasp.errors import ConfigError


def cell_from_toml(text: str) -> Cell:
    """The cell of a request's ``cell_toml``, or a 400 in one line: where the TOML breaks, or the key
    that is unknown, missing or bad (``cell_from_dict``'s message)."""
    import tomllib

    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))  # a byte-order mark (Windows editors write one) is not TOML's
    except tomllib.TOMLDecodeError as exc:
        raise HTTPException(400, f"cell_toml is not valid TOML: {exc}") from None
    except RecursionError:
        raise HTTPException(400, "cell_toml is nested too deeply; a cell file is four flat tables") from None
    try:
        return cell_from_dict(data)
    except ConfigError as exc:
        raise HTTPException(400, f"cell_toml: {exc}") from None


def cell_list(default: Cell) -> dict[str, Any]:
    """``GET /cells``: each preset's summary, description and gripper's dimensions (what the 3D view
    draws), and which is the server's default (listed too where it came from a file, not a preset)."""
    from asmgrasp.service.view import gripper_dimensions

    def entry(cell: Cell, preset: bool) -> dict[str, Any]:
        summary = cell.summary()
        dims = gripper_dimensions(cell.gripper)
        is_default = summary["digest"] == default.digest()
        return {**summary, "description": cell.description, "dimensions": dims, "preset": preset, "default": is_default}

    listed = [entry(get_cell(name), True) for name in presets()]
    if not any(e["default"] for e in listed):
        listed.append(entry(default, False))  # a file's cell: a request gets it by naming no cell
    return {"cells": listed, "default": default.name}
