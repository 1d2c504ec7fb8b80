"""Model files read checked: their bytes (a regular file, within a size limit) and the JSON object
a config holds, every failure an InputError naming the file, its text on one line; and the JSON
encoding the configs are written with."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.errors import InputError

MAX_JSON_FILE = 16 * 2**20  # a model's config.json is a few kB

_JSON_TYPES = {list: "list", str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


def one_line(text: object, limit: int = 300) -> str:
    """An exception's text on one line (messages are one line), at most ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def read_bytes(path: Path, limit: int | None = None) -> bytes:
    """The bytes of a model file (a regular file; ``limit``: at most that many bytes), else InputError."""
    from asmgrasp.io import check_regular_file

    check_regular_file(path, "model file")
    try:
        if limit is not None and path.stat().st_size > limit:
            raise InputError(f"{str(path)!r} is {path.stat().st_size} bytes, more than a model file's {limit}")
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{str(path)!r} is missing") from None
    except OSError as exc:
        raise InputError(f"cannot read {str(path)!r}: {one_line(exc.strerror or exc)}") from None


def read_json_object(path: Path) -> dict[str, Any]:
    """A JSON file that must hold an object (a model's or an ONNX export's config)."""
    data = read_bytes(path, MAX_JSON_FILE)
    try:
        value = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{str(path)!r} is damaged: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        what = "empty" if not data.strip() else f"{exc.msg} (line {exc.lineno} column {exc.colno})"
        raise InputError(f"{str(path)!r} is not valid JSON: {what}") from None
    except RecursionError:
        raise InputError(f"{str(path)!r} is not valid JSON: nested too deeply") from None
    if not isinstance(value, dict):
        raise InputError(f"{str(path)!r} holds a JSON {_JSON_TYPES.get(type(value), 'value')}, expected an object")
    return value


def json_default(value: Any) -> Any:
    """``json.dumps``'s ``default``: NumPy scalars as numbers, anything else as its text."""
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return str(value)
