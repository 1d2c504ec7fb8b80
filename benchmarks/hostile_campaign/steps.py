"""The steps a case's setup is made of (``["chmod", "ro", "555"]``), run in the case's workspace after
the inputs it ``uses`` were copied there; paths are relative to the workspace, ``{W}`` in a link's
target is the workspace. Three steps run the command line first (an imported ring, a trained
network, a filled cache)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

from .builders import JSON_EDITS, STEPS, TEXT_EDITS, json_edit, step, text_edit
from .meshes import ring_mesh
from .paths import ASMGRASP, NO_PROGRESS


def run_tool(argv: list[str], cwd: Path, env: dict[str, str], timeout: float = 600.0) -> None:
    """Run ``argv`` (the command line building an input); its failure stops the campaign."""
    res = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise SystemExit(f"building the inputs failed: {' '.join(argv)}\n{res.stderr[-3000:]}")


def run_setup(ws: Path, steps: list[list[Any]]) -> None:
    """Every step of a case's setup, in order."""
    for name, *args in steps:
        STEPS[name](ws, *args)


@step("put")
def put(ws: Path, files: dict[str, bytes | str]) -> None:
    """Write ``files`` (relative paths: bytes or text)."""
    for rel, data in files.items():
        p = ws / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data.encode() if isinstance(data, str) else data)


@step("png")
def png(ws: Path, rel: str) -> None:
    """A real (tiny) PNG picture at ``rel``."""
    from PIL import Image

    Image.new("RGB", (4, 4), (200, 30, 30)).save(ws / rel)


@step("symlink")
def symlink(ws: Path, rel: str, target: str) -> None:
    p = ws / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(target.replace("{W}", str(ws)), p)


@step("hardlink")
def hardlink(ws: Path, rel: str, target: str) -> None:
    os.link(ws / target, ws / rel)


@step("mkfifo")
def mkfifo(ws: Path, rel: str) -> None:
    os.mkfifo(ws / rel)


@step("mkdir")
def mkdir(ws: Path, rel: str) -> None:
    (ws / rel).mkdir(parents=True, exist_ok=True)


@step("chmod")
def chmod(ws: Path, rel: str, mode: str) -> None:
    """``mode``: octal digits ("555", "000")."""
    os.chmod(ws / rel, int(mode, 8))


@step("remove")
def remove(ws: Path, rel: str) -> None:
    p = ws / rel
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink()


@step("rename")
def rename(ws: Path, src: str, dst: str) -> None:
    os.replace(ws / src, ws / dst)


@step("swap")
def swap(ws: Path, a: str, b: str) -> None:
    tmp = ws / (a + ".swap")
    os.replace(ws / a, tmp)
    os.replace(ws / b, ws / a)
    os.replace(tmp, ws / b)


@step("truncate")
def truncate(ws: Path, rel: str, size: int) -> None:
    with open(ws / rel, "r+b") as fh:
        fh.truncate(size)


@step("append")
def append(ws: Path, rel: str, data: bytes) -> None:
    with open(ws / rel, "ab") as fh:
        fh.write(data)


def copy_path(s: Path, d: Path) -> None:
    """``s`` (a file, or a tree with its links kept) copied to ``d``."""
    if s.is_dir():
        shutil.copytree(s, d, symlinks=True)
    else:
        d.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(s, d)


@step("copy")
def copy(ws: Path, src: str, dst: str) -> None:
    copy_path(ws / src, ws / dst)


@step("merge")
def merge(ws: Path, src: str, dst: str) -> None:
    """The files of directory ``src`` copied into ``dst`` (its marker left out)."""
    for p in (ws / src).iterdir():
        if p.name != ".asmgrasp":
            shutil.copy2(p, ws / dst / p.name)


@step("flip_byte")
def flip_byte(ws: Path, rel: str) -> None:
    """The middle byte of ``rel`` inverted."""
    p = ws / rel
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


@step("edit_json")
def edit_json(ws: Path, rel: str, edit: str, *args: Any) -> None:
    """The JSON file ``rel`` rewritten by the edit ``edit`` (:data:`JSON_EDITS`)."""
    p = ws / rel
    p.write_text(json.dumps(JSON_EDITS[edit](json.loads(p.read_text()), *args)))


@step("edit_text")
def edit_text(ws: Path, rel: str, edit: str, *args: Any) -> None:
    """The text file ``rel`` rewritten by the edit ``edit`` (:data:`TEXT_EDITS`: text or bytes)."""
    p = ws / rel
    new = TEXT_EDITS[edit](p.read_text(), *args)
    p.write_bytes(new if isinstance(new, bytes) else new.encode())


def _cache_env(ws: Path) -> dict[str, str]:
    return dict(os.environ, ASMGRASP_CACHE=str(ws.parent.parent / "cache"))


@step("imported_ring")
def imported_ring(ws: Path, out: str = "out") -> None:
    """The good ring imported into ``out`` first (through the command line, as ``ring``)."""
    ring_mesh().export(ws / "orig.stl")
    args = [ASMGRASP, "parts", "import", str(ws / "orig.stl"), "--family", "gear", "--units", "mm", "--out", str(ws / out)]
    run_tool([*args, "--name", "ring"], ws, _cache_env(ws), timeout=120)
    os.unlink(ws / "orig.stl")


@step("fixtures_made")
def fixtures_made(ws: Path) -> None:
    """The fixtures generated into fx/ first."""
    run_tool([ASMGRASP, "fixtures", "generate", "--out", str(ws / "fx")], ws, dict(os.environ), timeout=120)


@step("trained")
def trained(ws: Path, kind: str = "gqn", data: str = "ds", out: str = "m", extra: list[str] | None = None) -> None:
    """``kind`` trained on ``data`` into ``out`` for one epoch first (through the command line)."""
    args = [ASMGRASP, "train", kind, "--data", str(ws / data), "--out", str(ws / out), "--epochs", "1", NO_PROGRESS]
    run_tool([*args, *(extra or [])], ws, _cache_env(ws), timeout=300)


@step("poisoned_cache")
def poisoned_cache(ws: Path, dirs: bool = False) -> None:
    """A cache at cache/ filled (an import of ring.stl) and then every file in it damaged: its
    bytes replaced, or (``dirs``) it made a directory."""
    env = dict(os.environ, ASMGRASP_CACHE=str(ws / "cache"))
    args = [ASMGRASP, "parts", "import", str(ws / "ring.stl"), "--family", "gear", "--units", "mm", "--out", str(ws / "tmp_out")]
    run_tool(args, ws, env, timeout=120)
    shutil.rmtree(ws / "tmp_out")
    for p in sorted((ws / "cache").rglob("*")):
        if p.is_file():
            if dirs:
                p.unlink()
                p.mkdir()
            else:
                p.write_bytes(b"PK\x03\x04 poisoned" + bytes(200))


# --- edits of a JSON file's object (given the object, return the new one) ---------------------------


def _at(o: Any, path: str | None) -> list[Any]:
    """The objects at ``path`` in ``o`` ("a.b", "0" a list's first, "*" every element)."""
    found = [o]
    for key in path.split(".") if path else []:
        if key == "*":
            found = [x for f in found for x in f]
            continue
        found = [f[int(key)] if isinstance(f, list) else f[key] for f in found]
    return found


@json_edit("set")
def set_values(o: Any, values: dict[str, Any], at: str | None = None) -> Any:
    """``values`` set in the object at ``at`` (default: the top)."""
    for target in _at(o, at):
        target.update(values)
    return o


@json_edit("delete")
def delete(o: Any, key: str) -> Any:
    o.pop(key, None)
    return o


@json_edit("bbox_inverted")
def bbox_inverted(o: Any) -> Any:
    """A part's bounding box with its min and max swapped."""
    o["bbox"] = {"min": o["bbox"]["max"], "max": o["bbox"]["min"]}
    return o


@json_edit("append_like_last")
def append_like_last(o: list[Any], values: dict[str, Any]) -> list[Any]:
    """A list with a copy of its last element appended, ``values`` set in it."""
    return [*o, {**o[-1], **values}]


@json_edit("first_two_names_swapped")
def first_two_names_swapped(o: list[Any]) -> list[Any]:
    """A list of its first two elements, their names swapped."""
    return [{**o[0], "name": o[1]["name"]}, {**o[1], "name": o[0]["name"]}]


@json_edit("keep_first")
def keep_first(o: list[Any]) -> list[Any]:
    return o[:1]


@json_edit("zero_checksums")
def zero_checksums(o: Any) -> Any:
    """A dataset unit's marker whose files' checksums are all zeros."""
    o["files"] = {k: [v[0], "0" * 64] for k, v in o["files"].items()}
    return o


# --- edits of a text file (given the text, return the new text or bytes) -----------------------------


@text_edit("half")
def half(t: str) -> str:
    return t[: len(t) // 2]


@text_edit("sub")
def sub(t: str, pattern: str, repl: str) -> str:
    """Every match of the regular expression ``pattern`` replaced."""
    return re.sub(pattern, repl, t)


@text_edit("prepend")
def prepend(t: str, text: str) -> str:
    return text + t


@text_edit("append")
def append_text(t: str, text: str) -> str:
    return t + text


@text_edit("encode")
def encode(t: str, codec: str) -> bytes:
    return t.encode(codec)


@text_edit("reopen")
def reopen(t: str, opening: str) -> str:
    """The first character (an object's ``{``) replaced by ``opening``."""
    return opening + t.lstrip()[1:]


@text_edit("pad_before_end")
def pad_before_end(t: str, n: int) -> str:
    """The last character replaced by ``n`` spaces and a ``}``."""
    return t[:-1] + " " * n + "}"
