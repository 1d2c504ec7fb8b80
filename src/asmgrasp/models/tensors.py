"""Safetensors files read checked: the header's layout (its length, its JSON, every tensor's dtype,
shape and data offsets covering the data without gaps or overlaps) before any tensor is loaded, so
that a damaged file raises InputError naming it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from asmgrasp.errors import InputError
from asmgrasp.models.files import one_line, read_bytes

#: Bytes per element of the safetensors dtypes; the weights of a network are floating-point.
SAFETENSORS_DTYPES = {
    "F64": 8, "F32": 4, "F16": 2, "BF16": 2,
    "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U64": 8, "U32": 4, "U16": 2, "U8": 1, "BOOL": 1,
}  # fmt: skip
FLOAT_DTYPES = ("F64", "F32", "F16", "BF16")
MAX_SAFETENSORS_HEADER = 100_000_000  # the safetensors library's own limit


def safetensors_header(data: bytes, path: Path, floats: bool = True) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Each tensor's (dtype, shape) from a safetensors file's bytes, after checking the layout: an
    8-byte little-endian header length, a JSON header that fits in the file, and tensors whose
    data_offsets lie in the data, match dtype x shape and cover it without gaps or overlaps.
    ``floats``: every tensor must be floating-point (a network's weights)."""

    def bad(what: str) -> InputError:
        return InputError(f"{str(path)!r} is damaged: {what}")

    if len(data) < 8:
        raise bad(
            f"{len(data)} byte{'' if len(data) == 1 else 's'}, too short for a safetensors file (an 8-byte header length first)"
        )
    size = int.from_bytes(data[:8], "little")
    if size > len(data) - 8:
        why = "truncated?" if size <= MAX_SAFETENSORS_HEADER else "not safetensors, or its first bytes are damaged"
        raise bad(f"its header length claims {size} bytes, but only {len(data) - 8} follow it ({why})")
    if size > MAX_SAFETENSORS_HEADER:
        raise bad(f"its header length claims {size} bytes, more than safetensors allows ({MAX_SAFETENSORS_HEADER})")
    try:
        header = json.loads(data[8 : 8 + size].decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise bad(f"its header is not JSON (not UTF-8 at byte {8 + exc.start})") from None
    except json.JSONDecodeError as exc:
        raise bad(f"its header is not JSON ({exc.msg} at byte {8 + exc.pos})") from None
    except RecursionError:
        raise bad("its header is not JSON (nested too deeply)") from None
    if not isinstance(header, dict) or not data[8:9] == b"{":
        raise bad("its header is not a JSON object")
    room = len(data) - 8 - size
    out: dict[str, tuple[str, tuple[int, ...]]] = {}
    spans: list[tuple[int, int, str]] = []
    for name, entry in header.items():
        if name == "__metadata__":
            if not isinstance(entry, dict) or not all(isinstance(v, str) for v in entry.values()):
                raise bad("its __metadata__ is not an object of strings")
            continue
        if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
            raise bad(f"tensor {name!r} is not described by dtype, shape and data_offsets")
        dtype, shape, offsets = entry["dtype"], entry["shape"], entry["data_offsets"]
        if dtype not in SAFETENSORS_DTYPES or (floats and dtype not in FLOAT_DTYPES):
            allowed = " or ".join(FLOAT_DTYPES if floats else SAFETENSORS_DTYPES)
            raise bad(f"tensor {name!r} has dtype {dtype!r}, expected {allowed}")
        if not isinstance(shape, list) or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape):
            raise bad(f"tensor {name!r} has shape {shape!r}, expected a list of sizes")
        if (
            not isinstance(offsets, list)
            or len(offsets) != 2
            or not all(isinstance(o, int) and not isinstance(o, bool) for o in offsets)
            or not 0 <= offsets[0] <= offsets[1]
        ):
            raise bad(f"tensor {name!r} has data_offsets {offsets!r}, expected [begin, end]")
        begin, end = offsets
        if end > room:
            raise bad(f"tensor {name!r} ends at byte {end} of the data, which has {room} bytes (truncated?)")
        nbytes = SAFETENSORS_DTYPES[dtype] * math.prod(shape)
        if end - begin != nbytes:
            raise bad(f"tensor {name!r} has {end - begin} bytes, but {dtype} {shape} needs {nbytes}")
        spans.append((begin, end, name))
        out[name] = (dtype, tuple(shape))
    at = 0
    for begin, end, name in sorted(spans):
        if begin != at:
            raise bad(f"tensor {name!r} starts at byte {begin} of the data, expected {at} (a gap or an overlap)")
        at = end
    if at != room:
        raise bad(f"{room - at} bytes follow its last tensor")
    return out


def load_tensors(data: bytes, path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load

    try:
        return load(data)
    except Exception as exc:  # a failure the checks above missed: still the file's fault
        raise InputError(f"{str(path)!r} is damaged: {one_line(exc)}") from None


def read_safetensors(path: Path, floats: bool = True) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file, checked first (:func:`safetensors_header`)."""
    data = read_bytes(path)
    safetensors_header(data, path, floats)
    return load_tensors(data, path)
