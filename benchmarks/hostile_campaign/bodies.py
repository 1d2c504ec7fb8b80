"""Files and bodies for the cases that are not meshes: a cell file edited, nested brackets, an XML
entity bomb, a safetensors header, multipart and raw HTTP requests written by hand."""

from __future__ import annotations

import gzip as _gzip
import json
from collections.abc import Callable
from typing import Any

from .builders import builder, on_request
from .paths import ROOT

CELL = ROOT / "src" / "asmgrasp" / "cells" / "franka_hand.toml"


@builder("cell_toml")
def cell_toml(replace: list[list[str]] | None = None, newline: str = "\n", before: str | None = None, every: bool = False) -> str:
    """The franka_hand preset's TOML with each (old, new) of ``replace`` done once (``every``: every
    occurrence, unchecked), its line ends ``newline``, or cut before the text ``before``."""
    text = CELL.read_text()
    for old, new in replace or []:
        if every:
            text = text.replace(old, new)
            continue
        if old not in text:
            raise SystemExit(f"the cell file has no {old!r}")
        text = text.replace(old, new, 1)
    if before is not None:
        text = text.split(before)[0]
    return text.replace("\n", newline) if newline != "\n" else text


@builder("encode")
def encode(text: str, codec: str) -> bytes:
    return text.encode(codec)


@builder("deep")
def deep(n: int) -> str:
    """``n`` brackets opened and closed."""
    return "[" * n + "]" * n


@builder("deep_list")
def deep_list(n: int) -> Any:
    """``n`` lists nested, as a value."""
    return json.loads(deep(n))


@builder("xml_bomb")
def xml_bomb() -> str:
    ents = ['<!ENTITY a0 "ha">'] + [f'<!ENTITY a{i} "{("&a" + str(i - 1) + ";") * 10}">' for i in range(1, 10)]
    return '<?xml version="1.0"?>\n<!DOCTYPE m [' + "".join(ents) + "]>\n<mujoco>&a9;</mujoco>\n"


@builder("safetensors")
def safetensors(length: int, header: bytes = b"") -> bytes:
    """A safetensors file's start: the header's length (8 bytes, little-endian) saying ``length``, then ``header``."""
    return length.to_bytes(8, "little") + header


@builder("numbered")
def numbered(template: str, n: int) -> str:
    """``template`` formatted with i = 0 .. n-1, joined."""
    return "".join(template.format(i=i) for i in range(n))


@builder("half")
def half(data: bytes | str) -> bytes | str:
    """The first half of ``data`` (a body cut off)."""
    return data[: len(data) // 2]


@builder("gzip")
def gzip(data: bytes) -> bytes:
    return _gzip.compress(data)


def _b(v: bytes | str) -> bytes:
    return v if isinstance(v, bytes) else v.encode()


@builder("multipart")
def multipart(
    fields: list[list[Any]] | None = None,
    numbered: dict[str, Any] | None = None,
    boundary: str = "hostileboundary",
) -> bytes:
    """A multipart body by hand: (name, filename or None, data, content type or None) parts, then
    ``numbered["n"]`` more whose name and filename are formatted with i (``{"name": "f{i}",
    "filename": null, "data": "x", "ctype": null, "n": 5000}``)."""
    parts = [tuple(f) for f in fields or []]
    if numbered is not None:
        fn = numbered.get("filename")
        parts += [
            (numbered["name"].format(i=i), None if fn is None else fn.format(i=i), numbered["data"], numbered.get("ctype"))
            for i in range(numbered["n"])
        ]
    out = b""
    for name, filename, data, ctype in parts:
        disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename is not None else "")
        out += f"--{boundary}\r\nContent-Disposition: {disp}\r\n".encode()
        if ctype:
            out += f"Content-Type: {ctype}\r\n".encode()
        out += b"\r\n" + _b(data) + b"\r\n"
    return out + f"--{boundary}--\r\n".encode()


@builder("http_request")
def http_request(
    method: str, path: str, headers: dict[str, str] | None = None, body: bytes | str = b"", length: int | None = None
) -> bytes:
    """An HTTP/1.1 request's bytes (Host and Connection: close first; a Content-Length when there is
    a body, or ``length`` when given)."""
    body = _b(body)
    head = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", "Connection: close"]
    for k, v in (headers or {}).items():
        head.append(f"{k}: {v}")
    if body or length is not None:
        head.append(f"Content-Length: {len(body) if length is None else length}")
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


@on_request("chunked")
def chunked(fill: Callable[[Any], Any], method: str, path: str, headers: dict[str, str], body: bytes) -> bytes:
    """``body`` (its placeholders filled) sent as one chunk."""
    data = fill(body)
    return http_request(method, path, headers) + f"{len(data):x}\r\n".encode() + data + b"\r\n0\r\n\r\n"


@on_request("filled")
def filled(fill: Callable[[Any], Any], method: str, path: str, headers: dict[str, str], body: bytes) -> bytes:
    """A request whose body has its placeholders filled before its Content-Length is counted."""
    return http_request(method, path, headers, fill(body))
