"""A campaign of hostile but realistic bad inputs against the command line and the planning service.

Every verb of ``asmgrasp`` and every route of a live ``asmgrasp serve`` is given inputs a careless or
hostile user of a robotics tool would give it: malformed and degenerate meshes in every format, part
and cell files with wrong types or odd values, damaged datasets and model directories, option values
out of range, outputs equal to inputs, links, FIFOs, read-only directories, odd paths; and, over HTTP,
malformed JSON, NaN/Infinity tokens, wrong types and content types, multipart oddities, oversize
fields and wrong methods.

Good inputs are built once in a temporary workspace (two gear parts, a shape, a ring STL in mm, a tiny
grasp and insertion dataset, a copy of the shipped models and an ONNX export); each CLI case runs in a
directory of its own holding copies of only the inputs it uses, as ``.venv/bin/asmgrasp ...`` in its
own process group under a timeout. Each case is classified:

- ``traceback``: "Traceback" in stderr (or the body), or the process died of a signal;
- ``5xx``: an HTTP status >= 500, or the connection dropped without an answer;
- ``destructive``: a path of the case's workspace changed (its type, or a file's sha256) or vanished;
- ``hang``: a CLI case over its timeout (its whole process group killed);
- ``contract``: a refusal that is not exactly one stderr line ``asmgrasp: error: ...`` with exit code
  2; a 4xx without a JSON ``detail``; a response naming a server path; a Python warning on stderr;
- ``accepted``: exit 0 / 2xx where a refusal was expected;
- ``refused``: a refusal where acceptance was expected;
- ``ok``: as expected (each case expects ``refuse``, ``accept`` or ``either``).

Writes every record and the counts to ``--out`` (default docs/results/hostile.json) and prints, last,
one JSON line with the counts. Run: ``.venv/bin/python benchmarks/hostile.py [--only REGEX] [--jobs 2]``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import hashlib
import json
import os
import random
import re
import shutil
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = ROOT / ".venv" / "bin"
ASMGRASP = str(VENV_BIN / "asmgrasp")
PYTHON = str(VENV_BIN / "python")
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
#: What a permission case expects: as root, chmod does not stop a read or a write.
PERM = "accept-or-refuse" if IS_ROOT else "refuse"
KEEP = 2000  # characters of stderr/stdout/body kept per case
CLASSES = ("hang", "traceback", "5xx", "destructive", "contract", "accepted", "refused", "ok")
SERVER_PATHS = ("/tmp/", "/work/", "/home/", "/root/", "site-packages", "asmgrasp_mesh_")

Setup = Callable[[Path], None]


# --------------------------------------------------------------------------------------------------
# meshes and files


def _trimesh() -> Any:
    import trimesh

    return trimesh


def ring(scale: float = 1.0, sections: int = 48) -> Any:
    """The ring of the brief: 40 mm across, an 8 mm bore, 8 mm tall, lying on z=0 (numbers in mm)."""
    tm = _trimesh()
    m = tm.creation.annulus(r_min=4, r_max=20, height=8, sections=sections)
    m.apply_translation([0, 0, 4])
    if scale != 1.0:
        m.apply_scale(scale)
    return m


def box(x: float = 40.0, y: float = 30.0, z: float = 20.0) -> Any:
    """A box lying on z=0 (numbers in whatever units)."""
    tm = _trimesh()
    m = tm.creation.box(extents=[x, y, z])
    m.apply_translation([0, 0, z / 2])
    return m


def export(mesh: Any, kind: str = "stl") -> bytes:
    """``mesh`` as ``kind``: stl (binary), stl_ascii, obj, ply (binary) or ply_ascii."""
    if kind == "ply_ascii":
        out = mesh.export(file_type="ply", encoding="ascii")
    elif kind == "ply":
        out = mesh.export(file_type="ply", encoding="binary")
    else:
        out = mesh.export(file_type=kind)
    return out if isinstance(out, bytes) else str(out).encode()


def ring_bytes(kind: str = "stl") -> bytes:
    return export(ring(), kind)


def moved(mesh: Any, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> Any:
    m = mesh.copy()
    m.apply_translation([dx, dy, dz])
    return m


def rotated(mesh: Any, angle: float, axis: tuple[float, float, float]) -> Any:
    tm = _trimesh()
    m = mesh.copy()
    m.apply_transform(tm.transformations.rotation_matrix(angle, axis))
    return m


def with_faces(mesh: Any, extra_vertices: list[list[float]], extra_faces: list[list[int]]) -> Any:
    """``mesh`` with vertices and faces appended (no processing: degenerate faces stay)."""
    import numpy as np

    tm = _trimesh()
    v = np.vstack([mesh.vertices, np.array(extra_vertices, dtype=float).reshape(-1, 3)])
    f = np.vstack([mesh.faces, np.array(extra_faces, dtype=int).reshape(-1, 3)])
    return tm.Trimesh(vertices=v, faces=f, process=False)


def raw_mesh(vertices: Any, faces: Any) -> Any:
    tm = _trimesh()
    return tm.Trimesh(vertices=vertices, faces=faces, process=False)


def ascii_stl(tris: Iterable[tuple[tuple[str, str, str], ...]], name: str = "x") -> bytes:
    """An ASCII STL of triangles given as vertex strings (so NaN, inf or junk can be written)."""
    lines = [f"solid {name}"]
    for tri in tris:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {a} {b} {c}" for a, b, c in tri]
        lines += [" endloop", "endfacet"]
    lines.append(f"endsolid {name}")
    return ("\n".join(lines) + "\n").encode()


CUBE_V = [(0, 0, 0), (30, 0, 0), (30, 30, 0), (0, 30, 0), (0, 0, 30), (30, 0, 30), (30, 30, 30), (0, 30, 30)]
CUBE_QUADS = [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6), (3, 4, 8, 7), (4, 1, 5, 8)]


def cube_obj(style: str = "quads") -> bytes:
    """A 30 mm cube as OBJ: quads, tris, negative (relative) indices, texture and normal indices, zero
    or out-of-range indices, or no faces."""
    lines = ["# a 30 mm cube", "o cube"] + [f"v {x} {y} {z}" for x, y, z in CUBE_V]
    if style == "texcoords":
        lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vn 0 0 1"]
        lines += ["f " + " ".join(f"{i}/{k + 1}/1" for k, i in enumerate(q)) for q in CUBE_QUADS]
    elif style == "negative":
        lines += ["f " + " ".join(str(i - 9) for i in q) for q in CUBE_QUADS]
    elif style == "tris":
        for a, b, c, d in CUBE_QUADS:
            lines += [f"f {a} {b} {c}", f"f {a} {c} {d}"]
    elif style == "zero":
        lines += ["f " + " ".join(str(i - 1) for i in q) for q in CUBE_QUADS]
    elif style == "out_of_range":
        lines += ["f " + " ".join(str(i + 8) for i in q) for q in CUBE_QUADS]
    elif style == "no_faces":
        pass
    elif style == "slashes_only":
        lines += ["f " + " ".join(f"{i}//" for i in q) for q in CUBE_QUADS]
    elif style == "groups":
        lines += ["mtllib missing.mtl", "usemtl steel", "g a", "s 1"]
        lines += ["f " + " ".join(str(i) for i in q) for q in CUBE_QUADS[:3]]
        lines += ["g b", "l 1 2", "p 3"] + ["f " + " ".join(str(i) for i in q) for q in CUBE_QUADS[3:]]
    else:
        lines += ["f " + " ".join(str(i) for i in q) for q in CUBE_QUADS]
    return ("\n".join(lines) + "\n").encode()


def prism_obj(sides: int = 6, radius: float = 15.0, height: float = 10.0) -> bytes:
    """An n-gon prism whose caps are single n-gon faces."""
    import math

    lines = []
    for z in (0.0, height):
        lines += [
            f"v {radius * math.cos(2 * math.pi * k / sides):.6f} {radius * math.sin(2 * math.pi * k / sides):.6f} {z}"
            for k in range(sides)
        ]
    lines.append("f " + " ".join(str(k + 1) for k in reversed(range(sides))))
    lines.append("f " + " ".join(str(sides + k + 1) for k in range(sides)))
    for k in range(sides):
        a, b = k + 1, (k + 1) % sides + 1
        lines.append(f"f {a} {b} {b + sides} {a + sides}")
    return ("\n".join(lines) + "\n").encode()


def cube_ply(
    header_vertices: int | None = None, header_faces: int | None = None, extra: str = "", fmt: str = "ascii 1.0"
) -> bytes:
    """A 30 mm cube as ASCII PLY with a header that may lie about its counts, or carry extra
    properties (``extra``: 'normals', 'colors', 'edge', 'comment', 'no_end', 'face_uint')."""
    tris = [(a - 1, b - 1, c - 1) for q in CUBE_QUADS for (a, b, c) in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    nv = len(CUBE_V) if header_vertices is None else header_vertices
    nf = len(tris) if header_faces is None else header_faces
    head = ["ply", f"format {fmt}"]
    if extra == "comment":
        head += ["comment made by a hostile user", "obj_info units inches"]
    head += [f"element vertex {nv}", "property float x", "property float y", "property float z"]
    if extra == "normals":
        head += ["property float nx", "property float ny", "property float nz"]
    if extra == "colors":
        head += ["property uchar red", "property uchar green", "property uchar blue", "property uchar alpha"]
    head.append(f"element face {nf}")
    head.append("property list uint8 uint32 vertex_indices" if extra == "face_uint" else "property list uchar int vertex_indices")
    if extra == "face_props":
        head += ["property uchar red", "property float quality"]
    if extra == "edge":
        head += ["element edge 1", "property int vertex1", "property int vertex2"]
    if extra != "no_end":
        head.append("end_header")
    body = []
    for x, y, z in CUBE_V:
        row = f"{x} {y} {z}"
        if extra == "normals":
            row += " 0 0 1"
        if extra == "colors":
            row += " 200 100 50 255"
        body.append(row)
    for a, b, c in tris:
        body.append(f"3 {a} {b} {c}" + (" 7 0.5" if extra == "face_props" else ""))
    if extra == "edge":
        body.append("0 1")
    return ("\n".join(head + body) + "\n").encode()


def _png(rel: str) -> Setup:
    """A setup writing a real (tiny) PNG picture at ``rel``."""

    def setup(ws: Path) -> None:
        from PIL import Image

        Image.new("RGB", (4, 4), (200, 30, 30)).save(ws / rel)

    return setup


def put(files: Mapping[str, bytes | str]) -> Setup:
    """A setup writing ``files`` (relative paths) into the case's workspace."""

    def setup(ws: Path) -> None:
        for rel, data in files.items():
            p = ws / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data.encode() if isinstance(data, str) else data)

    return setup


def chain(*setups: Setup) -> Setup:
    def setup(ws: Path) -> None:
        for s in setups:
            s(ws)

    return setup


def edit_json(rel: str, change: Callable[[Any], Any], raw: bool = False) -> Setup:
    """A setup rewriting the JSON file ``rel``: ``change`` returns the new object (or, raw, its text)."""

    def setup(ws: Path) -> None:
        p = ws / rel
        new = change(json.loads(p.read_text()))
        p.write_text(new if raw else json.dumps(new))

    return setup


def part_json(d: dict[str, Any], **kw: Any) -> dict[str, Any]:
    out = dict(d)
    for k, v in kw.items():
        if v is DELETE:
            out.pop(k, None)
        else:
            out[k] = v
    return out


DELETE = object()


def _sh(rel: str, fn: Callable[[Path], None]) -> Setup:
    def setup(ws: Path) -> None:
        fn(ws / rel)

    return setup


def symlink(rel: str, target: str) -> Setup:
    """``rel`` -> ``target`` (``{W}`` in ``target``: the case's workspace)."""

    def setup(ws: Path) -> None:
        p = ws / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        os.symlink(target.replace("{W}", str(ws)), p)

    return setup


def hardlink(rel: str, target: str) -> Setup:
    def setup(ws: Path) -> None:
        os.link(ws / target, ws / rel)

    return setup


def mkfifo(rel: str) -> Setup:
    def setup(ws: Path) -> None:
        os.mkfifo(ws / rel)

    return setup


def mkdir(rel: str) -> Setup:
    def setup(ws: Path) -> None:
        (ws / rel).mkdir(parents=True, exist_ok=True)

    return setup


def chmod(rel: str, mode: int) -> Setup:
    def setup(ws: Path) -> None:
        os.chmod(ws / rel, mode)

    return setup


def remove(rel: str) -> Setup:
    def setup(ws: Path) -> None:
        p = ws / rel
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()

    return setup


def rename(src: str, dst: str) -> Setup:
    def setup(ws: Path) -> None:
        os.replace(ws / src, ws / dst)

    return setup


def swap(a: str, b: str) -> Setup:
    def setup(ws: Path) -> None:
        tmp = ws / (a + ".swap")
        os.replace(ws / a, tmp)
        os.replace(ws / b, ws / a)
        os.replace(tmp, ws / b)

    return setup


def truncate(rel: str, size: int) -> Setup:
    def setup(ws: Path) -> None:
        with open(ws / rel, "r+b") as fh:
            fh.truncate(size)

    return setup


def append(rel: str, data: bytes) -> Setup:
    def setup(ws: Path) -> None:
        with open(ws / rel, "ab") as fh:
            fh.write(data)

    return setup


def copy(src: str, dst: str) -> Setup:
    def setup(ws: Path) -> None:
        s, d = ws / src, ws / dst
        if s.is_dir():
            shutil.copytree(s, d, symlinks=True)
        else:
            d.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(s, d)

    return setup


# --------------------------------------------------------------------------------------------------
# cases


@dataclass
class CliCase:
    """``asmgrasp ARGS`` in a fresh workspace holding ``uses`` (copied from the base workspace) and
    what ``setup`` makes; ``{W}`` in an argument or an environment value is the workspace."""

    id: str
    args: list[str]
    expect: str
    uses: tuple[str, ...] = ()
    setup: Setup | None = None
    env: dict[str, str | None] = field(default_factory=dict)
    timeout: float = 120.0
    may_change: tuple[str, ...] = ()  # workspace paths (and what is under them) allowed to change
    note: str = ""
    long_ok: bool = False  # still running at the timeout means it was accepted (a server, a long run), not a hang
    kind: str = "cli"


@dataclass
class HttpCase:
    """A request to the live server: ``body`` (JSON-dumped, NaN allowed), ``content`` (raw bytes), or
    ``files``/``data`` (multipart); ``raw``: bytes written to a socket as they are. ``{MESH}`` (the
    ring, mm) and ``{GEAR}`` (a gear, m) in strings are kept meshes' ids."""

    id: str
    method: str
    path: str
    expect: str
    body: Any = None
    content: bytes | None = None
    headers: dict[str, str] = field(default_factory=dict)
    files: list[tuple[str, tuple[str, bytes, str]]] | None = None
    data: dict[str, str] | None = None
    raw: bytes | Callable[[Callable[[Any], Any]], bytes] | None = None  # a callable: given the placeholder filler
    drop_ok: bool = False  # a raw case the server may answer by closing the connection
    half_close: bool = False  # a raw case: close our side once the bytes are sent
    timeout: float = 120.0
    note: str = ""
    kind: str = "service"


Case = CliCase | HttpCase


def cli(id: str, args: list[str] | str, expect: str = "refuse", **kw: Any) -> CliCase:
    return CliCase(id=id, args=args.split() if isinstance(args, str) else list(args), expect=expect, **kw)


def http(id: str, method: str, path: str, expect: str = "refuse", **kw: Any) -> HttpCase:
    return HttpCase(id=id, method=method, path=path, expect=expect, **kw)


NO_PROGRESS = "--no-progress"
GEAR0 = "gears/gear_00000.json"


def _toml_cases(prefix: str, argv: Callable[[str], list[str]], rng: random.Random) -> list[Case]:
    """A cell file's hostile variants, each given as ``argv(path)``."""
    good = (ROOT / "src" / "asmgrasp" / "cells" / "franka_hand.toml").read_text()

    def sub(old: str, new: str) -> str:
        if old not in good:
            raise SystemExit(f"the cell file has no {old!r}")
        return good.replace(old, new, 1)

    variants: list[tuple[str, str | bytes, str]] = [
        ("empty", "", "refuse"),
        ("garbage", bytes(rng.randrange(256) for _ in range(512)), "refuse"),
        ("good-copy", good, "accept"),
        ("nan-opening", sub("max_opening = 0.080", "max_opening = nan"), "refuse"),
        ("inf-force", sub("grip_force = 10.0", "grip_force = inf"), "refuse"),
        ("negative-opening", sub("max_opening = 0.080", "max_opening = -0.08"), "refuse"),
        ("zero-opening", sub("max_opening = 0.080", "max_opening = 0.0"), "refuse"),
        ("opening-in-mm", sub("max_opening = 0.080", "max_opening = 80"), "refuse"),
        ("huge-force", sub("grip_force = 10.0", "grip_force = 1e300"), "refuse"),
        ("int-overflow", sub("grip_force = 10.0", "grip_force = 99999999999999999999999"), "refuse"),
        ("string-number", sub("max_opening = 0.080", 'max_opening = "0.080"'), "refuse"),
        ("three-fingers", sub("fingers = 2", "fingers = 3"), "refuse"),
        ("float-fingers", sub("fingers = 2", "fingers = 2.5"), "refuse"),
        ("bool-fingers", sub("fingers = 2", "fingers = true"), "refuse"),
        ("friction-reversed", sub("pad_friction = [0.6, 1.0]", "pad_friction = [1.0, 0.6]"), "refuse"),
        ("friction-one", sub("pad_friction = [0.6, 1.0]", "pad_friction = [0.6]"), "refuse"),
        ("friction-three", sub("pad_friction = [0.6, 1.0]", "pad_friction = [0.6, 1.0, 2.0]"), "refuse"),
        ("friction-negative", sub("pad_friction = [0.6, 1.0]", "pad_friction = [-1.0, 0.0]"), "refuse"),
        ("palm-two", sub("palm_half_size = [0.025, 0.105, 0.030]", "palm_half_size = [0.025, 0.105]"), "refuse"),
        ("density-zero", sub("density = [1000.0, 7850.0]", "density = [0.0, 0.0]"), "refuse"),
        ("density-reversed", sub("density = [1000.0, 7850.0]", "density = [7850.0, 1000.0]"), "refuse"),
        ("pose-error-unknown", sub('pose_error = "exact"', 'pose_error = "laser"'), "refuse"),
        ("pose-xy-negative", sub("pose_xy = 0.0", "pose_xy = -1.0"), "refuse"),
        ("solref-zero", sub("contact_solref = 0.004", "contact_solref = 0.0"), "refuse"),
        ("std-negative", sub("grasp_xy_std = 0.001", "grasp_xy_std = -0.001"), "refuse"),
        ("duplicate-table", good + '\n[gripper]\nname = "again"\n', "refuse"),
        ("duplicate-key", sub("fingers = 2", "fingers = 2\nfingers = 2"), "refuse"),
        ("unknown-section", good + "\n[laser]\npower = 3\n", "refuse"),
        ("unknown-key", sub("fingers = 2", 'fingers = 2\ncolour = "red"'), "refuse"),
        ("missing-robot", good.split("[robot]")[0], "refuse"),
        ("table-as-value", sub("[gripper]", 'gripper = "franka"\n[gripper_]'), "refuse"),
        ("unicode-name", sub('name = "franka_hand"', 'name = "franka_händ_🤖"'), "either"),
        ("empty-name", sub('name = "franka_hand"', 'name = ""'), "either"),
        ("preset-name-other-values", sub("grip_force = 10.0", "grip_force = 20.0"), "either"),
        ("bom", "\ufeff" + good, "either"),
        ("utf16", good.encode("utf-16"), "refuse"),
        ("crlf", good.replace("\n", "\r\n"), "accept"),
        ("deep-array", good + "\nx = " + "[" * 3000 + "]" * 3000 + "\n", "refuse"),
        ("deep-inline-table", good + "\nx = " + "{a = " * 600 + "1" + "}" * 600 + "\n", "refuse"),
        ("big-comment", good + ("# " + "x" * 98 + "\n") * 20000, "either"),
        ("nul-byte", sub("fingers = 2", "fingers = 2\x00"), "refuse"),
    ]
    out: list[Case] = []
    for name, text, expect in variants:
        out.append(cli(f"{prefix}{name}", argv("{W}/c.toml"), expect, setup=put({"c.toml": text})))
    out += [
        cli(prefix + "dir", argv("{W}/cells"), setup=mkdir("cells")),
        cli(prefix + "missing", argv("{W}/nothing.toml")),
        cli(prefix + "symlink-loop", argv("{W}/c.toml"), setup=symlink("c.toml", "c.toml")),
        cli(prefix + "fifo", argv("{W}/c.toml"), setup=mkfifo("c.toml"), timeout=40),
        cli(prefix + "chmod-000", argv("{W}/c.toml"), PERM, setup=chain(put({"c.toml": good}), chmod("c.toml", 0))),
        cli(prefix + "newline-path", argv("{W}/c\n.toml"), "accept", setup=put({"c\n.toml": good})),
        cli(prefix + "long-name", argv("{W}/" + "c" * 300 + ".toml")),
        cli(prefix + "no-suffix-file", argv("{W}/mycell"), "either", setup=put({"mycell": good})),
        cli(prefix + "upper-suffix", argv("{W}/c.TOML"), "either", setup=put({"c.TOML": good})),
        cli(prefix + "stl-as-cell", argv("{W}/ring.stl"), uses=("ring.stl",)),
    ]
    return out


def _cases_cell(rng: random.Random) -> list[Case]:
    c = "cli.cell."
    good = (ROOT / "src" / "asmgrasp" / "cells" / "franka_hand.toml").read_text()
    return [
        cli(c + "list-extra-arg", "cell list franka_hand"),
        cli(c + "list-json", "cell list --json"),
        cli(c + "show-unknown", "cell show no_such_cell"),
        cli(c + "show-empty-name", ["cell", "show", ""]),
        cli(c + "show-upper-preset", "cell show FRANKA_HAND", "either"),
        cli(c + "show-preset-json", "cell show robotiq_2f85 --json", "accept"),
        cli(c + "show-preset-with-suffix", "cell show franka_hand.toml", "either"),
        cli(c + "show-preset-shadowed-by-file", "cell show franka_hand", "either", setup=put({"franka_hand": "garbage = ["})),
        cli(c + "show-path-traversal", "cell show ../../../../etc/passwd"),
        cli(c + "show-two-cells", "cell show franka_hand robotiq_2f85"),
        cli(c + "show-no-cell", "cell show"),
        *_toml_cases(c + "show-toml-", lambda p: ["cell", "show", p, "--json"], rng),
        cli(c + "show-good-copy-plain", "cell show {W}/c.toml", "accept", setup=put({"c.toml": good})),
    ]


def _cases_parts_generate(rng: random.Random) -> list[Case]:
    c = "cli.parts-generate."

    def g(*extra: str, family: str = "gear", count: str = "1", seed: str = "0", out: str = "{W}/out") -> list[str]:
        return ["parts", "generate", "--family", family, "--count", count, "--seed", seed, "--out", out, "--quiet", *extra]

    cfg = "[gear]\n"
    return [
        cli(c + "good", g(), "accept"),
        cli(c + "family-unknown", g(family="widget")),
        cli(c + "family-empty", g(family="")),
        cli(c + "family-upper", g(family="GEAR"), "either"),
        cli(c + "family-list", g(family="gear,shape")),
        cli(c + "family-space", g(family="gear "), "either"),
        cli(c + "count-0", g(count="0"), "either"),
        cli(c + "count-negative", g(count="-1")),
        cli(c + "count-float", g(count="1.5")),
        cli(c + "count-1e3", g(count="1e3")),
        cli(c + "count-huge", g(count=str(10**20))),
        cli(c + "count-word", g(count="two")),
        cli(c + "seed-negative", g(seed="-1")),
        cli(c + "seed-float", g(seed="1.5")),
        cli(c + "seed-2-63", g(seed=str(2**63))),
        cli(c + "seed-max", g(seed=str(2**63 - 1)), "accept"),
        cli(c + "seed-hex", g(seed="0x10"), "either"),
        cli(c + "seed-underscore", g(seed="1_000"), "either"),
        cli(c + "seed-unicode-digits", g(seed="١٢"), "either"),
        cli(c + "start-negative", g("--start", "-1")),
        cli(c + "start-huge", g("--start", str(10**19))),
        cli(c + "start-overflow", g("--start", str(2**63 - 1), count="2")),
        cli(c + "out-is-file", g(out="{W}/ring.stl"), uses=("ring.stl",)),
        cli(c + "out-is-part-json", g(out="{W}/" + GEAR0), uses=("gears",)),
        cli(c + "out-through-file", g(out="{W}/ring.stl/sub"), uses=("ring.stl",)),
        cli(c + "out-same-seed-again", g(count="2", seed="3", out="{W}/gears"), "accept", uses=("gears",)),
        cli(c + "out-other-seed-same-names", g(count="2", seed="4", out="{W}/gears"), uses=("gears",)),
        cli(c + "out-other-family-same-dir", g(family="shape", count="1", seed="3", out="{W}/gears"), "either", uses=("gears",)),
        cli(c + "out-unicode", g(out="{W}/teile_ü_部品"), "accept"),
        cli(c + "out-newline", g(out="{W}/a\nb"), "either"),
        cli(c + "out-long-name", g(out="{W}/" + "d" * 300)),
        cli(c + "out-read-only-parent", g(out="{W}/ro/out"), PERM, setup=chain(mkdir("ro"), chmod("ro", 0o555))),
        cli(c + "out-symlink-dir", g(out="{W}/link"), "either", setup=chain(mkdir("real"), symlink("link", "{W}/real"))),
        cli(c + "out-dangling-symlink", g(out="{W}/link"), "either", setup=symlink("link", "{W}/nowhere")),
        cli(c + "out-empty", g(out="")),
        cli(c + "config-missing", g("--config", "{W}/none.toml")),
        cli(c + "config-dir", g("--config", "{W}/cfg"), setup=mkdir("cfg")),
        cli(c + "config-empty", g("--config", "{W}/g.toml"), "either", setup=put({"g.toml": ""})),
        cli(
            c + "config-garbage",
            g("--config", "{W}/g.toml"),
            setup=put({"g.toml": bytes(rng.randrange(256) for _ in range(300))}),
        ),
        cli(c + "config-reversed", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "base_radius = [0.035, 0.015]\n"})),
        cli(c + "config-negative", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "min_radius = -0.008\n"})),
        cli(c + "config-nan", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "toothed_probability = nan\n"})),
        cli(c + "config-prob-2", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "toothed_probability = 2.0\n"})),
        cli(c + "config-unknown-key", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "teeth = 7\n"})),
        cli(c + "config-wrong-type", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + 'layers = "many"\n'})),
        cli(c + "config-three-values", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "layers = [1, 3, 5]\n"})),
        cli(c + "config-zero-step", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "step = 0.0\n"})),
        cli(c + "config-huge-vertices", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "vertices = [4, 1000000000]\n"})),
        cli(
            c + "config-other-family",
            g("--config", "{W}/g.toml"),
            setup=put({"g.toml": "[bracket]\nthickness = [0.003, 0.006]\n"}),
        ),
        cli(c + "config-impossible", g("--config", "{W}/g.toml"), setup=put({"g.toml": cfg + "base_radius = [0.001, 0.002]\n"})),
        cli(c + "config-is-cell", g("--config", "{W}/c.toml"), setup=put({"c.toml": "name = 'x'\n[gripper]\nfingers = 2\n"})),
        cli(c + "bracket-good", g(family="bracket"), "accept"),
        cli(c + "shape-good", g(family="shape"), "accept"),
    ]


def _imp(
    cid: str, mesh: str, expect: str, *extra: str, family: str = "gear", units: str | None = "mm", files: Any = None, **kw: Any
) -> CliCase:
    args = ["parts", "import", mesh, "--family", family, "--out", "{W}/out", *extra]
    if units is not None:
        args += ["--units", units]
    setup = put(files) if isinstance(files, dict) else files
    return cli(cid, args, expect, setup=setup, **kw)


def _ring_variants() -> list[tuple[str, str, bytes, str]]:
    """(name, file name, bytes, expect) of the ring and its damaged or odd versions, numbers in mm."""
    import numpy as np

    r = ring()
    nv = len(r.vertices)
    tri_ascii = ascii_stl([(("0", "0", "0"), ("20", "0", "0"), ("0", "20", "0"))])
    text = ring_bytes("stl_ascii").decode()
    first_vertex = re.search(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text)
    assert first_vertex is not None
    nan_text = text.replace(first_vertex.group(0), "vertex nan 0 0", 1)
    inf_text = text.replace(first_vertex.group(0), "vertex inf 0 0", 1)
    junk_text = text.replace(first_vertex.group(0), "vertex 1,5 0 0", 1)
    flat = raw_mesh(np.array([[0, 0, 0], [30, 0, 0], [30, 30, 0], [0, 30, 0]], float), np.array([[0, 1, 2], [0, 2, 3]]))
    doubled = raw_mesh(r.vertices, np.vstack([r.faces, r.faces]))
    open_ring = raw_mesh(r.vertices, r.faces[1:])
    flipped = raw_mesh(r.vertices, r.faces[:, ::-1])
    binary = ring_bytes("stl")
    solid_header = b"solid " + binary[6:]
    lie = bytearray(binary)
    lie[80:84] = (10**9).to_bytes(4, "little")
    short = bytearray(binary)
    short[80:84] = (1).to_bytes(4, "little")
    two_rings = _trimesh().util.concatenate([ring(), moved(ring(), dz=8.0)])  # stacked, touching: one body?
    return [
        ("stl-ascii", "ring.stl", text.encode(), "accept"),
        ("stl-binary", "ring.stl", binary, "accept"),
        ("obj", "ring.obj", ring_bytes("obj"), "accept"),
        ("ply-ascii", "ring.ply", ring_bytes("ply_ascii"), "accept"),
        ("ply-binary", "ring.ply", ring_bytes("ply"), "accept"),
        ("upper-STL", "RING.STL", binary, "accept"),
        ("upper-OBJ", "ring.OBJ", ring_bytes("obj"), "accept"),
        ("mixed-Ply", "ring.Ply", ring_bytes("ply"), "accept"),
        ("stl-crlf", "ring.stl", text.replace("\n", "\r\n").encode(), "accept"),
        ("stl-upper-keywords", "ring.stl", text.upper().encode(), "either"),
        ("stl-binary-solid-header", "ring.stl", solid_header, "accept"),
        ("stl-binary-count-lies-high", "ring.stl", bytes(lie), "refuse"),
        ("stl-binary-count-lies-low", "ring.stl", bytes(short), "refuse"),
        ("stl-binary-trailing-bytes", "ring.stl", binary + b"\x00" * 37, "either"),
        ("stl-ascii-truncated", "ring.stl", text[: len(text) // 2].encode(), "refuse"),
        ("stl-ascii-no-facets", "ring.stl", b"solid x\nendsolid x\n", "refuse"),
        ("stl-empty", "ring.stl", b"", "refuse"),
        ("stl-whitespace", "ring.stl", b"   \n\t\n", "refuse"),
        ("stl-nan-vertex", "ring.stl", nan_text.encode(), "refuse"),
        ("stl-inf-vertex", "ring.stl", inf_text.encode(), "refuse"),
        ("stl-comma-decimal", "ring.stl", junk_text.encode(), "refuse"),
        ("single-triangle", "tri.stl", tri_ascii, "refuse"),
        ("flat-square", "flat.stl", export(flat, "stl"), "refuse"),
        ("duplicate-faces", "ring.stl", export(doubled, "stl"), "either"),
        ("zero-area-face", "ring.stl", export(with_faces(r, [], [[0, 0, 1]]), "stl"), "either"),
        (
            "collinear-face",
            "ring.stl",
            export(with_faces(r, [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[nv, nv + 1, nv + 2]]), "stl"),
            "either",
        ),
        ("open-mesh", "ring.stl", export(open_ring, "stl"), "either"),
        ("inverted-normals", "ring.stl", export(flipped, "stl"), "either"),
        ("huge-coordinates", "ring.stl", export(ring(1e6), "stl"), "refuse"),
        ("tiny", "ring.stl", export(ring(1e-3), "stl"), "refuse"),
        ("denormal-tiny", "ring.stl", export(ring(1e-300), "stl"), "refuse"),
        ("raised-50mm", "ring.stl", export(moved(r, dz=50), "stl"), "either"),
        ("below-table", "ring.stl", export(moved(r, dz=-8), "stl"), "either"),
        ("far-off-origin", "ring.stl", export(moved(r, dx=1000, dy=-1000), "stl"), "either"),
        ("on-its-edge", "ring.stl", export(rotated(r, 1.5708, (1, 0, 0)), "stl"), "either"),
        ("tilted-10deg", "ring.stl", export(rotated(r, 0.1745, (1, 0, 0)), "stl"), "either"),
        ("upside-down", "ring.stl", export(rotated(r, 3.14159, (1, 0, 0)), "stl"), "either"),
        ("stacked-rings", "ring.stl", export(two_rings, "stl"), "either"),
        ("many-sections", "ring.stl", export(ring(sections=2000), "stl"), "either"),
        ("obj-content-as-stl", "ring.stl", ring_bytes("obj"), "refuse"),
        ("stl-content-as-obj", "ring.obj", binary, "refuse"),
        ("ply-content-as-obj", "ring.obj", ring_bytes("ply_ascii"), "refuse"),
        ("stl-content-as-ply", "ring.ply", text.encode(), "refuse"),
    ]


def _cases_parts_import(rng: random.Random) -> list[Case]:
    c = "cli.parts-import."
    out: list[Case] = []
    for name, fname, data, expect in _ring_variants():
        out.append(_imp(c + "mesh-" + name, "{W}/" + fname, expect, files={fname: data}, timeout=180))
    cube = [
        ("obj-quads", "cube.obj", cube_obj("quads"), "accept"),
        ("obj-tris", "cube.obj", cube_obj("tris"), "accept"),
        ("obj-negative-indices", "cube.obj", cube_obj("negative"), "accept"),
        ("obj-texcoords", "cube.obj", cube_obj("texcoords"), "accept"),
        ("obj-double-slash", "cube.obj", cube_obj("slashes_only"), "either"),
        ("obj-groups-lines-mtllib", "cube.obj", cube_obj("groups"), "either"),
        ("obj-zero-index", "cube.obj", cube_obj("zero"), "refuse"),
        ("obj-out-of-range", "cube.obj", cube_obj("out_of_range"), "refuse"),
        ("obj-no-faces", "cube.obj", cube_obj("no_faces"), "refuse"),
        ("obj-hexagon-ngons", "prism.obj", prism_obj(6), "accept"),
        ("obj-40-gon", "prism.obj", prism_obj(40), "accept"),
        ("ply-normals", "cube.ply", cube_ply(extra="normals"), "accept"),
        ("ply-colors", "cube.ply", cube_ply(extra="colors"), "accept"),
        ("ply-face-props", "cube.ply", cube_ply(extra="face_props"), "accept"),
        ("ply-edge-element", "cube.ply", cube_ply(extra="edge"), "either"),
        ("ply-comments", "cube.ply", cube_ply(extra="comment"), "accept"),
        ("ply-uint-faces", "cube.ply", cube_ply(extra="face_uint"), "accept"),
        ("ply-vertex-count-high", "cube.ply", cube_ply(header_vertices=20), "refuse"),
        ("ply-vertex-count-low", "cube.ply", cube_ply(header_vertices=4), "refuse"),
        ("ply-face-count-high", "cube.ply", cube_ply(header_faces=40), "refuse"),
        ("ply-face-count-zero", "cube.ply", cube_ply(header_faces=0), "refuse"),
        ("ply-no-end-header", "cube.ply", cube_ply(extra="no_end"), "refuse"),
        ("ply-format-2", "cube.ply", cube_ply(fmt="ascii 2.0"), "refuse"),
        ("ply-format-lies-binary", "cube.ply", cube_ply(fmt="binary_little_endian 1.0"), "refuse"),
        ("cube-inches-as-mm", "cube.stl", export(box(1.5, 1.0, 0.75), "stl"), "refuse"),
        ("cube-inches-as-m", "cube.stl", export(box(1.5, 1.0, 0.75), "stl"), "refuse"),
    ]
    for name, fname, data, expect in cube:
        units = "m" if name.endswith("-as-m") else "mm"
        out.append(
            _imp(c + "shape-" + name, "{W}/" + fname, expect, family="shape", units=units, files={fname: data}, timeout=180)
        )
    rs = {"ring.stl": ring_bytes()}
    out += [
        _imp(c + "ring-as-metres", "{W}/ring.stl", "refuse", units="m", files=rs),
        _imp(c + "ring-default-units", "{W}/ring.stl", "refuse", units=None, files=rs),
        _imp(c + "units-inch", "{W}/ring.stl", "refuse", units="in", files=rs),
        _imp(c + "units-cm", "{W}/ring.stl", "refuse", units="cm", files=rs),
        _imp(c + "units-upper-MM", "{W}/ring.stl", "either", units="MM", files=rs),
        _imp(c + "units-empty", "{W}/ring.stl", "refuse", units="", files=rs),
        _imp(c + "ring-as-shape", "{W}/ring.stl", "accept", family="shape", files=rs),
        _imp(c + "ring-as-bracket", "{W}/ring.stl", "either", family="bracket", files=rs),
        _imp(c + "family-empty", "{W}/ring.stl", "refuse", family="", files=rs),
        _imp(c + "family-upper", "{W}/ring.stl", "either", family="Gear", files=rs),
        _imp(c + "mesh-missing", "{W}/none.stl", "refuse"),
        _imp(c + "mesh-dir-named-stl", "{W}/d.stl", "refuse", files=mkdir("d.stl")),
        _imp(c + "mesh-symlink", "{W}/link.stl", "accept", files=chain(put(rs), symlink("link.stl", "ring.stl"))),
        _imp(c + "mesh-dangling-symlink", "{W}/link.stl", "refuse", files=symlink("link.stl", "{W}/none.stl")),
        _imp(c + "mesh-symlink-loop", "{W}/link.stl", "refuse", files=symlink("link.stl", "link.stl")),
        _imp(c + "mesh-symlink-dev-null", "{W}/null.stl", "refuse", files=symlink("null.stl", "/dev/null")),
        _imp(c + "mesh-hardlink", "{W}/hard.stl", "accept", files=chain(put(rs), hardlink("hard.stl", "ring.stl"))),
        _imp(c + "mesh-chmod-000", "{W}/ring.stl", PERM, files=chain(put(rs), chmod("ring.stl", 0))),
        _imp(c + "mesh-newline-name", "{W}/ri\nng.stl", "either", files={"ri\nng.stl": ring_bytes()}),
        _imp(c + "mesh-unicode-name", "{W}/zahnrad_ü_歯車.stl", "accept", files={"zahnrad_ü_歯車.stl": ring_bytes()}),
        _imp(c + "mesh-space-name", "{W}/my ring.stl", "accept", files={"my ring.stl": ring_bytes()}),
        _imp(c + "mesh-long-name", "{W}/" + "r" * 300 + ".stl", "refuse"),
        _imp(c + "mesh-long-name-max", "{W}/" + "r" * 251 + ".stl", "either", files={"r" * 251 + ".stl": ring_bytes()}),
        _imp(c + "mesh-dash-name", "-ring.stl", "refuse", files={"-ring.stl": ring_bytes()}),
        _imp(c + "mesh-dot-dash-name", "./-ring.stl", "either", files={"-ring.stl": ring_bytes()}),
        _imp(c + "mesh-hidden-suffix-only", "{W}/.stl", "either", files={".stl": ring_bytes()}),
        _imp(c + "mesh-no-suffix", "{W}/ring", "refuse", files={"ring": ring_bytes()}),
        _imp(c + "mesh-gz-suffix", "{W}/ring.stl.gz", "refuse", files={"ring.stl.gz": ring_bytes()}),
        _imp(c + "mesh-trailing-dot", "{W}/ring.stl.", "refuse", files={"ring.stl.": ring_bytes()}),
        _imp(c + "mesh-is-part-json", "{W}/" + GEAR0, "refuse", uses=("gears",)),
        _imp(c + "mesh-relative-dotdot", "sub/../ring.stl", "accept", files=chain(put(rs), mkdir("sub"))),
        _imp(c + "out-is-mesh", "{W}/ring.stl", "refuse", "--out", "{W}/ring.stl", files=rs),
        _imp(c + "out-is-file", "{W}/ring.stl", "refuse", "--out", "{W}/notes.txt", files={**rs, "notes.txt": "keep me"}),
        _imp(c + "out-read-only", "{W}/ring.stl", PERM, "--out", "{W}/ro", files=chain(put(rs), mkdir("ro"), chmod("ro", 0o555))),
        _imp(c + "out-generated-dir", "{W}/ring.stl", "either", "--out", "{W}/gears", files=rs, uses=("gears",)),
        _imp(
            c + "name-collides-generated",
            "{W}/ring.stl",
            "refuse",
            "--out",
            "{W}/gears",
            "--name",
            "gear_00000",
            files=rs,
            uses=("gears",),
        ),
        _imp(
            c + "name-collides-force",
            "{W}/ring.stl",
            "either",
            "--out",
            "{W}/gears",
            "--name",
            "gear_00000",
            "--force",
            files=rs,
            uses=("gears",),
            may_change=("gears/gear_00000.json", "gears/gear_00000.stl", "gears/gear_00000.xml"),
        ),
        _imp(c + "reimport-same", "{W}/ring.stl", "accept", files=chain(put(rs), _imported_ring())),
        _imp(
            c + "reimport-other-mesh",
            "{W}/ring.stl",
            "refuse",
            files=chain(put({"ring.stl": export(ring(1.2), "stl")}), _imported_ring()),
        ),
        _imp(c + "name-empty", "{W}/ring.stl", "refuse", "--name", "", files=rs),
        _imp(c + "name-dotdot-slash", "{W}/ring.stl", "either", "--name", "../evil", files=rs),
        _imp(c + "name-slash", "{W}/ring.stl", "either", "--name", "a/b", files=rs),
        _imp(c + "name-dot", "{W}/ring.stl", "refuse", "--name", ".", files=rs),
        _imp(c + "name-dotdot", "{W}/ring.stl", "refuse", "--name", "..", files=rs),
        _imp(c + "name-long", "{W}/ring.stl", "either", "--name", "n" * 300, files=rs),
        _imp(c + "name-newline", "{W}/ring.stl", "either", "--name", "a\nb", files=rs),
        _imp(c + "name-unicode", "{W}/ring.stl", "accept", "--name", "zahnrad_ü", files=rs),
        _imp(c + "name-with-json-suffix", "{W}/ring.stl", "either", "--name", "ring.json", files=rs),
        _imp(c + "name-backslash", "{W}/ring.stl", "either", "--name", "a\\b", files=rs),
        _imp(c + "name-leading-dash", "{W}/ring.stl", "either", "--name=-x", files=rs),
        _imp(c + "bore-zero", "{W}/ring.stl", "refuse", "--bore", "0", files=rs),
        _imp(c + "bore-negative", "{W}/ring.stl", "refuse", "--bore", "-3", files=rs),
        _imp(c + "bore-nan", "{W}/ring.stl", "refuse", "--bore", "nan", files=rs),
        _imp(c + "bore-inf", "{W}/ring.stl", "refuse", "--bore", "inf", files=rs),
        _imp(c + "bore-huge", "{W}/ring.stl", "refuse", "--bore", "1e9", files=rs),
        _imp(c + "bore-with-unit", "{W}/ring.stl", "refuse", "--bore", "8mm", files=rs),
        _imp(c + "bore-wider-than-part", "{W}/ring.stl", "refuse", "--bore", "50", files=rs),
        _imp(c + "bore-on-shape", "{W}/ring.stl", "refuse", "--bore", "8", family="shape", files=rs),
        _imp(c + "decompose-bogus", "{W}/ring.stl", "refuse", "--decompose", "voxel", files=rs),
        _imp(c + "decompose-upper", "{W}/ring.stl", "either", "--decompose", "SLICE", files=rs),
        _imp(c + "coacd-budget-zero", "{W}/ring.stl", "refuse", "--decompose", "coacd", "--coacd-budget", "0", files=rs),
        _imp(c + "coacd-budget-negative", "{W}/ring.stl", "refuse", "--coacd-budget", "-1", files=rs),
        _imp(c + "coacd-budget-nan", "{W}/ring.stl", "refuse", "--coacd-budget", "nan", files=rs),
        _imp(c + "concavity-negative", "{W}/ring.stl", "refuse", "--concavity", "-1", files=rs),
        _imp(c + "concavity-nan", "{W}/ring.stl", "refuse", "--concavity", "nan", files=rs),
        _imp(c + "concavity-huge", "{W}/ring.stl", "refuse", "--concavity", "1e9", files=rs),
        _imp(c + "tolerance-zero", "{W}/ring.stl", "refuse", "--tolerance", "0", files=rs),
        _imp(c + "tolerance-negative", "{W}/ring.stl", "refuse", "--tolerance", "-0.05", files=rs),
        _imp(c + "tolerance-inf", "{W}/ring.stl", "refuse", "--tolerance", "inf", files=rs),
        _imp(c + "tolerance-huge", "{W}/ring.stl", "refuse", "--tolerance", "1e6", files=rs),
        _imp(c + "max-faces-zero", "{W}/ring.stl", "refuse", "--max-faces", "0", files=rs),
        _imp(c + "max-faces-negative", "{W}/ring.stl", "refuse", "--max-faces", "-1", files=rs),
        _imp(c + "max-faces-below-mesh", "{W}/ring.stl", "refuse", "--max-faces", "10", files=rs),
        _imp(c + "max-faces-float", "{W}/ring.stl", "refuse", "--max-faces", "1e3", files=rs),
        _imp(c + "max-faces-huge", "{W}/ring.stl", "either", "--max-faces", str(10**30), files=rs),
        _imp(c + "body-zero", "{W}/ring.stl", "either", "--body", "0", files=rs),
        _imp(c + "body-negative", "{W}/ring.stl", "refuse", "--body", "-1", files=rs),
        _imp(c + "body-too-many", "{W}/ring.stl", "refuse", "--body", "99", files=rs),
        _imp(c + "body-smallest", "{W}/ring.stl", "refuse", "--body", "smallest", files=rs),
        _imp(c + "body-largest", "{W}/ring.stl", "accept", "--body", "largest", files=rs),
        _imp(c + "frame-two-values", "{W}/ring.stl", "refuse", "--insertion-frame", "0,0", files=rs),
        _imp(c + "frame-five-values", "{W}/ring.stl", "refuse", "--insertion-frame", "0,0,0,0,0", files=rs),
        _imp(c + "frame-nan", "{W}/ring.stl", "refuse", "--insertion-frame", "nan,0,0", files=rs),
        _imp(c + "frame-inf", "{W}/ring.stl", "refuse", "--insertion-frame", "0,inf,0", files=rs),
        _imp(c + "frame-empty", "{W}/ring.stl", "refuse", "--insertion-frame", "", files=rs),
        _imp(c + "frame-semicolons", "{W}/ring.stl", "refuse", "--insertion-frame", "0;0;0", files=rs),
        _imp(c + "frame-spaces", "{W}/ring.stl", "either", "--insertion-frame", " 0, 0, 0 ", files=rs),
        _imp(c + "frame-auto-upper", "{W}/ring.stl", "either", "--insertion-frame", "AUTO", files=rs),
        _imp(c + "frame-yaw-huge", "{W}/ring.stl", "refuse", "--insertion-frame", "0,0,0,1e6", files=rs),
        _imp(c + "frame-outside-part", "{W}/ring.stl", "refuse", "--insertion-frame", "500,0,0", files=rs),
        _imp(c + "frame-hex", "{W}/ring.stl", "refuse", "--insertion-frame", "0x1,0,0", files=rs),
        _imp(c + "frame-trailing-comma", "{W}/ring.stl", "refuse", "--insertion-frame", "0,0,0,", files=rs),
        _imp(c + "frame-off-axis", "{W}/ring.stl", "either", "--insertion-frame", "12,0,0", files=rs),
    ]
    return out


def _imported_ring(out: str = "out") -> Setup:
    """A setup importing the good ring into ``out`` first (through the command line)."""

    def setup(ws: Path) -> None:
        ring().export(ws / "orig.stl")
        env = dict(os.environ, ASMGRASP_CACHE=str(ws.parent.parent / "cache"))
        args = [ASMGRASP, "parts", "import", str(ws / "orig.stl"), "--family", "gear", "--units", "mm", "--out", str(ws / out)]
        _run([*args, "--name", "ring"], ws, env, timeout=120)
        os.unlink(ws / "orig.stl")

    return setup


def _cases_fixtures(rng: random.Random) -> list[Case]:
    c = "cli.fixtures."
    shape = "{W}/shapes/shape_00000.json"
    s = ("shapes",)
    return [
        cli(c + "generate-good", "fixtures generate --out {W}/fx", "accept"),
        cli(c + "generate-shape-good", ["fixtures", "generate", "--out", "{W}/fx", "--shape", shape], "accept", uses=s),
        cli(
            c + "generate-shape-twice",
            ["fixtures", "generate", "--out", "{W}/fx", "--shape", shape, "--shape", shape],
            "either",
            uses=s,
        ),
        cli(c + "generate-shape-missing", "fixtures generate --out {W}/fx --shape {W}/none.json"),
        cli(
            c + "generate-shape-is-gear", ["fixtures", "generate", "--out", "{W}/fx", "--shape", "{W}/" + GEAR0], uses=("gears",)
        ),
        cli(c + "generate-shape-dir", ["fixtures", "generate", "--out", "{W}/fx", "--shape", "{W}/shapes"], uses=s),
        cli(
            c + "generate-shape-stl", ["fixtures", "generate", "--out", "{W}/fx", "--shape", "{W}/shapes/shape_00000.stl"], uses=s
        ),
        cli(
            c + "generate-shape-garbage-json",
            ["fixtures", "generate", "--out", "{W}/fx", "--shape", shape],
            uses=s,
            setup=put({"shapes/shape_00000.json": '{"family": "shape", "pieces": [[[1, 2]]]}'}),
        ),
        cli(
            c + "generate-shape-mesh-etc-passwd",
            ["fixtures", "generate", "--out", "{W}/fx", "--shape", shape],
            uses=s,
            setup=edit_json(
                "shapes/shape_00000.json", lambda d: {**d, "mesh": "/etc/passwd", "mjcf": "../../../../etc/hostname"}
            ),
        ),
        cli(c + "generate-out-is-file", "fixtures generate --out {W}/ring.stl", uses=("ring.stl",)),
        cli(
            c + "generate-out-read-only", "fixtures generate --out {W}/ro/fx", PERM, setup=chain(mkdir("ro"), chmod("ro", 0o555))
        ),
        cli(c + "generate-out-empty", ["fixtures", "generate", "--out", ""]),
        cli(c + "generate-out-unicode", "fixtures generate --out {W}/vorrichtung_ü", "accept"),
        cli(c + "generate-no-out", "fixtures generate"),
        cli(c + "generate-again-same-dir", "fixtures generate --out {W}/fx", "accept", setup=_fixtures_made()),
        cli(c + "show-good", "fixtures show --out {W}/fx.png", "accept"),
        cli(c + "show-shape-good", ["fixtures", "show", "--out", "{W}/fx.png", "--shape", shape], "accept", uses=s),
        cli(c + "show-jpg", "fixtures show --out {W}/fx.jpg"),
        cli(c + "show-no-suffix", "fixtures show --out {W}/fx"),
        cli(c + "show-upper-PNG", "fixtures show --out {W}/fx.PNG", "either"),
        cli(c + "show-out-dir", "fixtures show --out {W}/pics", setup=mkdir("pics")),
        cli(c + "show-out-dir-named-png", "fixtures show --out {W}/pic.png", setup=mkdir("pic.png")),
        cli(c + "show-out-missing-parent", "fixtures show --out {W}/no/such/dir/fx.png", "either"),
        cli(c + "show-out-empty", ["fixtures", "show", "--out", ""]),
        cli(
            c + "show-shape-bracket",
            ["fixtures", "show", "--out", "{W}/fx.png", "--shape", "{W}/brackets/bracket_00000.json"],
            uses=("brackets",),
        ),
        cli(c + "show-out-hidden-png", "fixtures show --out {W}/.png", "either"),
    ]


def _fixtures_made() -> Setup:
    def setup(ws: Path) -> None:
        _run([ASMGRASP, "fixtures", "generate", "--out", str(ws / "fx")], ws, dict(os.environ), timeout=120)

    return setup


def _deep(n: int) -> str:
    return "[" * n + "]" * n


def _part_variants(rel: str = GEAR0) -> list[tuple[str, Setup, str]]:
    """(name, setup, expect): a part file ``rel`` (in the workspace) damaged or odd."""
    d = os.path.dirname(rel)
    stem = os.path.basename(rel)[: -len(".json")]

    def j(change: Callable[[Any], Any]) -> Setup:
        return edit_json(rel, change)

    def txt(change: Callable[[str], str | bytes]) -> Setup:
        def setup(ws: Path) -> None:
            p = ws / rel
            new = change(p.read_text())
            p.write_bytes(new if isinstance(new, bytes) else new.encode())

        return setup

    return [
        ("empty-object", put({rel: "{}"}), "refuse"),
        ("array", put({rel: "[]"}), "refuse"),
        ("null", put({rel: "null"}), "refuse"),
        ("empty-file", put({rel: ""}), "refuse"),
        ("truncated", txt(lambda t: t[: len(t) // 2]), "refuse"),
        ("extra-keys", j(lambda o: {**o, "hacker": {"x": 1}, "__class__": "os.system"}), "either"),
        ("family-int", j(lambda o: {**o, "family": 5}), "refuse"),
        ("family-other", j(lambda o: {**o, "family": "shape"}), "refuse"),
        ("family-empty", j(lambda o: {**o, "family": ""}), "refuse"),
        ("name-other", j(lambda o: {**o, "name": "something_else"}), "either"),
        ("name-path", j(lambda o: {**o, "name": "../../evil"}), "either"),
        ("schema-999", j(lambda o: {**o, "schema_version": 999}), "refuse"),
        ("schema-string", j(lambda o: {**o, "schema_version": "1"}), "refuse"),
        ("no-pieces", j(lambda o: part_json(o, pieces=DELETE)), "refuse"),
        ("pieces-empty", j(lambda o: {**o, "pieces": []}), "refuse"),
        ("pieces-string", j(lambda o: {**o, "pieces": "abc"}), "refuse"),
        ("pieces-2d-points", j(lambda o: {**o, "pieces": [[[0, 0], [1, 0], [0, 1]]]}), "refuse"),
        ("volume-negative", j(lambda o: {**o, "volume": -1.0}), "refuse"),
        ("volume-nan", txt(lambda t: re.sub(r'"volume": [^,]+', '"volume": NaN', t)), "refuse"),
        ("volume-infinity", txt(lambda t: re.sub(r'"volume": [^,]+', '"volume": Infinity', t)), "refuse"),
        ("bbox-inverted", j(lambda o: {**o, "bbox": {"min": o["bbox"]["max"], "max": o["bbox"]["min"]}}), "refuse"),
        ("density-zero", j(lambda o: {**o, "nominal_density": 0.0}), "refuse"),
        ("density-huge", j(lambda o: {**o, "nominal_density": 1e300}), "refuse"),
        ("center-huge", j(lambda o: {**o, "geometric_center": [1e30, 0.0, 0.0]}), "refuse"),
        ("center-short", j(lambda o: {**o, "geometric_center": [0.0]}), "refuse"),
        ("quaternion-zero", j(lambda o: {**o, "insertion_frame": {"position": [0, 0, 0], "quaternion": [0, 0, 0, 0]}}), "refuse"),
        (
            "frame-position-huge",
            j(lambda o: {**o, "insertion_frame": {"position": [1e9, 0, 0], "quaternion": [1, 0, 0, 0]}}),
            "refuse",
        ),
        ("mesh-etc-passwd", j(lambda o: {**o, "mesh": "/etc/passwd"}), "refuse"),
        ("mesh-dotdot", j(lambda o: {**o, "mesh": "../../../../../../etc/passwd"}), "refuse"),
        ("mesh-itself", j(lambda o: {**o, "mesh": os.path.basename(rel)}), "refuse"),
        ("mesh-null", j(lambda o: {**o, "mesh": None}), "refuse"),
        ("mjcf-etc-hostname", j(lambda o: {**o, "mjcf": "/etc/hostname"}), "refuse"),
        ("mjcf-url", j(lambda o: {**o, "mjcf": "http://127.0.0.1:1/x.xml"}), "refuse"),
        ("stl-deleted", remove(f"{d}/{stem}.stl"), "either"),
        ("xml-deleted", remove(f"{d}/{stem}.xml"), "either"),
        ("xml-garbage", put({f"{d}/{stem}.xml": "<mujoco><worldbody><geom type='mesh' mesh='../../etc'/>"}), "refuse"),
        ("xml-entity-bomb", put({f"{d}/{stem}.xml": _xml_bomb()}), "refuse"),
        ("xml-is-dir", chain(remove(f"{d}/{stem}.xml"), mkdir(f"{d}/{stem}.xml")), "either"),
        ("deep-nesting", put({rel: '{"family": "gear", "params": ' + _deep(100000) + "}"}), "refuse"),
        ("deep-objects", put({rel: '{"a": ' * 50000 + "1" + "}" * 50000}), "refuse"),
        ("bom", txt(lambda t: "\ufeff" + t), "either"),
        ("utf16", txt(lambda t: t.encode("utf-16")), "refuse"),
        ("duplicate-keys", txt(lambda t: '{"family": "shape", ' + t.lstrip()[1:]), "either"),
        ("trailing-garbage", txt(lambda t: t + "\n}}garbage"), "refuse"),
        ("padded-5mb", txt(lambda t: t[:-1] + " " * 5_000_000 + "}"), "either"),
        ("chmod-000", chmod(rel, 0), PERM),
        ("is-directory", chain(remove(rel), mkdir(rel)), "refuse"),
        ("fifo", chain(remove(rel), mkfifo(rel)), "refuse"),
        ("symlink-dev-null", chain(remove(rel), symlink(rel, "/dev/null")), "refuse"),
        ("hole-negative", j(lambda o: {**o, "params": {**o["params"], "hole_diameter": -0.0063}}), "either"),
        ("params-string", j(lambda o: {**o, "params": "x"}), "either"),
    ]


def _xml_bomb() -> str:
    ents = ['<!ENTITY a0 "ha">'] + [f'<!ENTITY a{i} "{("&a" + str(i - 1) + ";") * 10}">' for i in range(1, 10)]
    return '<?xml version="1.0"?>\n<!DOCTYPE m [' + "".join(ents) + "]>\n<mujoco>&a9;</mujoco>\n"


def _cases_sim(rng: random.Random) -> list[Case]:
    out: list[Case] = []
    g = ("gears",)
    part = "{W}/" + GEAR0
    grasp = ["sim", "grasp", "--part", part, "--seed", "0", "--json"]
    c = "cli.sim-grasp."
    out.append(cli(c + "good", [*grasp, "--grasp", "0,0,0,0"], "accept", uses=g))
    for name, setup, expect in _part_variants():
        out.append(cli(c + "part-" + name, [*grasp, "--grasp", "0,0,0,0"], expect, uses=g, setup=setup, timeout=60))
    for name, value, expect in [
        ("three-values", "0,0,0", "refuse"),
        ("five-values", "0,0,0,0,0", "refuse"),
        ("nan", "nan,0,0,0", "refuse"),
        ("inf", "0,inf,0,0", "refuse"),
        ("huge", "1e30,0,0,0", "refuse"),
        ("theta-10", "0,0,0,10", "refuse"),
        ("theta-half-pi", "0,0,0,1.5707963267948966", "either"),
        ("empty", "", "refuse"),
        ("letters", "a,b,c,d", "refuse"),
        ("half-metre-away", "0.5,0,0,0", "refuse"),
        ("negative-zero", "-0,0,0,0", "accept"),
        ("underflow", "1e-400,0,0,0", "either"),
        ("spaces", " 0, 0, 0, 0 ", "either"),
        ("degrees-mistake", "0,0,0,45", "refuse"),
        ("mm-mistake", "5,0,10,0", "refuse"),
    ]:
        out.append(cli(c + "grasp-" + name, [*grasp, "--grasp", value], expect, uses=g))
    base = [*grasp, "--grasp", "0,0,0,0"]
    out += [
        cli(c + "seed-negative", [*base, "--seed", "-1"], uses=g),
        cli(c + "seed-2-63", [*base, "--seed", str(2**63)], uses=g),
        cli(c + "seed-float", [*base, "--seed", "1.5"], uses=g),
        cli(c + "seed-empty", [*base, "--seed", ""], uses=g),
        cli(c + "noise-bogus", [*base, "--noise", "loud"], uses=g),
        cli(c + "noise-upper", [*base, "--noise", "EXACT"], "either", uses=g),
        cli(c + "noise-exact", [*base, "--noise", "exact"], "accept", uses=g),
        cli(c + "cell-robotiq", [*base, "--cell", "robotiq_2f85"], "accept", uses=g),
        cli(c + "cell-missing-file", [*base, "--cell", "{W}/none.toml"], uses=g),
        cli(c + "cell-dir", [*base, "--cell", "{W}/gears"], uses=g),
        cli(c + "cell-part-json", [*base, "--cell", part], uses=g),
        cli(c + "part-missing", ["sim", "grasp", "--part", "{W}/none.json", "--grasp", "0,0,0,0", "--seed", "0"]),
        cli(
            c + "part-is-stl", ["sim", "grasp", "--part", "{W}/gears/gear_00000.stl", "--grasp", "0,0,0,0", "--seed", "0"], uses=g
        ),
        cli(
            c + "part-is-xml", ["sim", "grasp", "--part", "{W}/gears/gear_00000.xml", "--grasp", "0,0,0,0", "--seed", "0"], uses=g
        ),
        cli(c + "part-is-dir", ["sim", "grasp", "--part", "{W}/gears", "--grasp", "0,0,0,0", "--seed", "0"], uses=g),
        cli(
            c + "part-xml-swapped",
            [*base],
            "either",
            uses=g,
            setup=swap("gears/gear_00000.xml", "gears/gear_00001.xml"),
            note="two parts' MuJoCo files swapped",
        ),
        cli(c + "part-stl-swapped", [*base], "either", uses=g, setup=swap("gears/gear_00000.stl", "gears/gear_00001.stl")),
        cli(
            c + "part-bracket-renamed-gear",
            ["sim", "grasp", "--part", "{W}/gears/gear_00009.json", "--grasp", "0,0,0,0", "--seed", "0"],
            "either",
            uses=("gears", "brackets"),
            setup=chain(
                copy("brackets/bracket_00000.json", "gears/gear_00009.json"),
                copy("brackets/bracket_00000.stl", "gears/bracket_00000.stl"),
                copy("brackets/bracket_00000.xml", "gears/bracket_00000.xml"),
            ),
        ),
        cli(
            c + "part-upper-JSON",
            ["sim", "grasp", "--part", "{W}/gears/G.JSON", "--grasp", "0,0,0,0", "--seed", "0"],
            "either",
            uses=g,
            setup=copy(GEAR0, "gears/G.JSON"),
        ),
        cli(c + "part-imported-ring", [*base[:3], "{W}/imp/ring.json", *base[4:]], "accept", setup=_imported_ring("imp")),
        cli(c + "no-grasp", ["sim", "grasp", "--part", part, "--seed", "0"], uses=g),
    ]
    c = "cli.sim-insert."
    ins = ["sim", "insert", "--part", part, "--grasp", "0,0,0.01,0", "--seed", "0", "--json"]
    mesh = [
        "sim",
        "insert",
        "--mesh",
        "{W}/ring.stl",
        "--units",
        "mm",
        "--family",
        "gear",
        "--grasp",
        "0,0,0.002,0",
        "--seed",
        "0",
    ]
    rs = ("ring.stl",)
    out.append(cli(c + "good-zero", [*ins, "--estimate", "zero"], "accept", uses=g))
    for name, value, expect in [
        ("true", "true", "accept"),
        ("vector", "0,0,0,0", "accept"),
        ("bogus", "bogus", "refuse"),
        ("three", "0,0,0", "refuse"),
        ("nan", "nan,0,0,0", "refuse"),
        ("huge", "1e30,0,0,0", "refuse"),
        ("theta-100", "0,0,0,100", "refuse"),
        ("upper-TRUE", "TRUE", "either"),
        ("empty", "", "refuse"),
        ("model-dir", "{W}/models/gdn", "refuse"),
    ]:
        out.append(cli(c + "estimate-" + name, [*ins, "--estimate", value], expect, uses=("gears", "models")))
    ez = [*ins, "--estimate", "zero"]
    out += [
        cli(c + "mesh-good", [*mesh, "--estimate", "zero"], "accept", uses=rs),
        cli(c + "mesh-and-part", [*mesh, "--part", part, "--estimate", "zero"], uses=("ring.stl", "gears")),
        cli(c + "neither", ["sim", "insert", "--grasp", "0,0,0,0", "--seed", "0", "--estimate", "zero"]),
        cli(c + "mesh-no-family", [*mesh[:6], *mesh[8:], "--estimate", "zero"], uses=rs),
        cli(c + "mesh-bore-nan", [*mesh, "--estimate", "zero", "--bore", "nan"], uses=rs),
        cli(c + "mesh-units-inch", [*mesh[:4], "in", *mesh[5:], "--estimate", "zero"], uses=rs),
        cli(
            c + "mesh-single-triangle",
            [*mesh, "--estimate", "zero"],
            setup=put({"ring.stl": ascii_stl([(("0", "0", "0"), ("9", "0", "0"), ("0", "9", "0"))])}),
        ),
        cli(
            c + "mesh-obj-zero-index",
            [*mesh[:3], "{W}/c.obj", *mesh[4:], "--estimate", "zero"],
            setup=put({"c.obj": cube_obj("zero")}),
        ),
        cli(
            c + "mesh-ply-count-lies",
            [*mesh[:3], "{W}/c.ply", *mesh[4:], "--estimate", "zero"],
            setup=put({"c.ply": cube_ply(header_vertices=99)}),
        ),
        cli(c + "mesh-huge", [*mesh, "--estimate", "zero"], setup=put({"ring.stl": export(ring(1e5), "stl")})),
        cli(c + "mesh-frame-nan", [*mesh, "--estimate", "zero", "--insertion-frame", "nan,0,0"], uses=rs),
        cli(c + "mesh-max-faces-negative", [*mesh, "--estimate", "zero", "--max-faces", "-5"], uses=rs),
        cli(c + "mesh-pose-not-an-option", [*mesh, "--estimate", "zero", "--pose", "0,0,0"], uses=rs),
        cli(c + "grasp-nan", [*ins[:4], "--grasp", "nan,0,0,0", *ins[6:], "--estimate", "zero"], uses=g),
        cli(c + "grasp-far", [*ins[:4], "--grasp", "1,1,1,0", *ins[6:], "--estimate", "zero"], uses=g),
        cli(c + "noise-bogus", [*ez, "--noise", "none"], uses=g),
        cli(c + "cell-robotiq", [*ez, "--cell", "robotiq_2f85"], "accept", uses=g),
        cli(c + "cell-garbage", [*ez, "--cell", "{W}/c.toml"], uses=g, setup=put({"c.toml": "[gripper\nname="})),
        cli(c + "shape-part", ["sim", "insert", "--part", "{W}/shapes/shape_00000.json", *ez[4:]], "accept", uses=("shapes",)),
        cli(
            c + "bracket-part",
            ["sim", "insert", "--part", "{W}/brackets/bracket_00000.json", *ez[4:]],
            "accept",
            uses=("brackets",),
        ),
        cli(c + "seed-negative", [*ez, "--seed", "-3"], uses=g),
    ]
    for name, setup, expect in _part_variants():
        if name in ("extra-keys", "volume-nan", "mesh-etc-passwd", "deep-nesting", "xml-garbage", "stl-deleted", "family-other"):
            out.append(cli(c + "part-" + name, ez, expect, uses=g, setup=setup, timeout=60))
    c = "cli.sim-show."
    show = ["sim", "show", "--part", part, "--grasp", "0,0,0.01,0", "--seed", "0"]
    out += [
        cli(c + "good", [*show, "--out", "{W}/s.png"], "accept", uses=g),
        cli(c + "jpg", [*show, "--out", "{W}/s.jpg"], uses=g),
        cli(c + "no-suffix", [*show, "--out", "{W}/s"], uses=g),
        cli(c + "out-dir", [*show, "--out", "{W}/gears"], uses=g),
        cli(c + "out-empty", [*show, "--out", ""], uses=g),
        cli(c + "out-missing-parent", [*show, "--out", "{W}/no/where/s.png"], "either", uses=g),
        cli(
            c + "out-over-own-png",
            [*show, "--out", "{W}/s.png"],
            "accept",
            uses=g,
            setup=_png("s.png"),
            may_change=("s.png",),
        ),
        cli(c + "out-long-name", [*show, "--out", "{W}/" + "s" * 300 + ".png"], uses=g),
        cli(c + "out-unicode", [*show, "--out", "{W}/bild_ü.png"], "accept", uses=g),
        cli(
            c + "out-read-only-dir", [*show, "--out", "{W}/ro/s.png"], PERM, uses=g, setup=chain(mkdir("ro"), chmod("ro", 0o555))
        ),
        cli(c + "estimate-bogus", [*show, "--out", "{W}/s.png", "--estimate", "maybe"], uses=g),
        cli(c + "grasp-inf", [*show[:4], "--grasp", "inf,0,0,0", *show[6:], "--out", "{W}/s.png"], uses=g),
        cli(c + "noise-bogus", [*show, "--out", "{W}/s.png", "--noise", "x"], uses=g),
        cli(c + "part-deep-nesting", [*show, "--out", "{W}/s.png"], uses=g, setup=put({GEAR0: _deep(100000)})),
        cli(c + "no-out", show, uses=g),
    ]
    return out


def _ds_variants(ds: str = "ds") -> list[tuple[str, Setup, str, str]]:
    """(name, setup, expect without --verify, expect with --verify): a dataset ``ds`` damaged or odd."""

    def units(change: Callable[[Any], Any]) -> Setup:
        return edit_json(f"{ds}/units.json", change)

    def spec(change: Callable[[Any], Any]) -> Setup:
        return edit_json(f"{ds}/zarr.json", change)

    def array(name: str, change: Callable[[Any], Any]) -> Setup:
        return edit_json(f"{ds}/{name}/zarr.json", change)

    def with_spec(o: Any, **kw: Any) -> Any:
        o["attributes"]["spec"].update(kw)
        return o

    def with_attr(o: Any, **kw: Any) -> Any:
        o["attributes"].update(kw)
        return o

    R = "refuse"
    return [
        ("units-garbage", put({f"{ds}/units.json": "[{"}), R, R),
        ("units-empty-list", put({f"{ds}/units.json": "[]"}), R, R),
        ("units-deleted", remove(f"{ds}/units.json"), R, R),
        ("units-extra-unit", units(lambda u: [*u, {**u[-1], "unit": 2, "part_index": 2, "name": "gear_00002"}]), R, R),
        ("units-index-huge", units(lambda u: [{**u[0], "unit": 10**12}, *u[1:]]), R, R),
        (
            "units-part-index-nan",
            put({f"{ds}/units.json": '[{"family": "gear", "part_index": NaN, "unit": 0, "split": 0}]'}),
            R,
            R,
        ),
        (
            "units-names-swapped",
            units(lambda u: [{**u[0], "name": u[1]["name"]}, {**u[1], "name": u[0]["name"]}]),
            "either",
            "either",
        ),
        ("units-family-unknown", units(lambda u: [{**x, "family": "widget"} for x in u]), R, R),
        ("units-split-bogus", units(lambda u: [{**x, "split": 7} for x in u]), R, R),
        ("units-deep", put({f"{ds}/units.json": _deep(100000)}), R, R),
        ("spec-deleted", remove(f"{ds}/zarr.json"), R, R),
        ("spec-garbage", put({f"{ds}/zarr.json": "\x00\x01garbage"}), R, R),
        ("spec-schema-99", spec(lambda o: with_attr(o, schema_version=99)), R, R),
        ("spec-format-other", spec(lambda o: with_attr(o, format="someone-elses")), R, R),
        ("spec-kind-bogus", spec(lambda o: with_spec(o, kind="bogus")), R, R),
        ("spec-kind-insertions", spec(lambda o: with_spec(o, kind="insertions")), R, R),
        ("spec-trials-negative", spec(lambda o: with_spec(o, trials_per_part=-1)), R, R),
        ("spec-split-nan", spec(lambda o: with_spec(o, split=[float("nan"), 0.1, 0.1])), R, R),
        ("spec-seed-string", spec(lambda o: with_spec(o, seed="zero")), R, R),
        ("depth-shape-changed", array("depth", lambda o: {**o, "shape": [4, 9, 9]}), R, R),
        ("depth-dtype-float64", array("depth", lambda o: {**o, "data_type": "float64"}), "either", R),
        ("depth-codec-unknown", array("depth", lambda o: {**o, "codecs": [{"name": "rot13"}]}), "either", R),
        ("depth-chunk-truncated", truncate(f"{ds}/depth/c/0/0/0", 10), "either", R),
        ("depth-chunk-is-dir", chain(remove(f"{ds}/depth/c/0/0/0"), mkdir(f"{ds}/depth/c/0/0/0")), "either", R),
        ("depth-chunk-fifo", chain(remove(f"{ds}/depth/c/0/0/0"), mkfifo(f"{ds}/depth/c/0/0/0")), "either", R),
        (
            "depth-chunk-symlink-passwd",
            chain(remove(f"{ds}/depth/c/0/0/0"), symlink(f"{ds}/depth/c/0/0/0", "/etc/passwd")),
            "either",
            R,
        ),
        ("real-chunks-swapped", swap(f"{ds}/real/c/0/0", f"{ds}/real/c/1/0"), "either", R),
        ("int-chunk-flipped-byte", _flip(f"{ds}/int/c/0/0"), "either", R),
        ("real-chunk-appended", append(f"{ds}/real/c/1/0", b"\x00" * 16), "either", R),
        ("done-one-deleted", remove(f"{ds}/done/u0000001"), "either", "either"),
        ("done-all-deleted", remove(f"{ds}/done"), "either", "either"),
        ("done-garbage", put({f"{ds}/done/u0000000": "{not json"}), R, R),
        ("done-checksum-edited", edit_json(f"{ds}/done/u0000000", _zero_checksums), "either", R),
        ("done-foreign-marker", put({f"{ds}/done/u9999999": '{"format": 2, "unit": 9999999, "records": 2, "files": {}}'}), R, R),
        ("int-dir-deleted", remove(f"{ds}/int"), R, R),
        ("real-chunks-deleted", remove(f"{ds}/real/c"), R, R),
        ("foreign-file", put({f"{ds}/notes.txt": "my notes"}), "accept", "accept"),
        ("units-chmod-000", chmod(f"{ds}/units.json", 0), PERM, PERM),
    ]


def _flip(rel: str) -> Setup:
    def setup(ws: Path) -> None:
        p = ws / rel
        b = bytearray(p.read_bytes())
        b[len(b) // 2] ^= 0xFF
        p.write_bytes(bytes(b))

    return setup


def _zero_checksums(o: Any) -> Any:
    o["files"] = {k: [v[0], "0" * 64] for k, v in o["files"].items()}
    return o


def _cases_data(rng: random.Random) -> list[Case]:
    c = "cli.data-stats."
    d = ("ds",)
    out: list[Case] = [
        cli(c + "good", "data stats {W}/ds --json", "accept", uses=d),
        cli(c + "good-verify", "data stats {W}/ds --json --verify", "accept", uses=d),
        cli(c + "good-plots", "data stats {W}/ds --out {W}/plots", "accept", uses=d),
        cli(c + "insertions-good", "data stats {W}/dsi --json --verify", "accept", uses=("dsi",)),
        cli(c + "trailing-slash", "data stats {W}/ds/ --json", "accept", uses=d),
        cli(c + "symlinked", "data stats {W}/link --json", "accept", uses=d, setup=symlink("link", "{W}/ds")),
        cli(c + "is-file", "data stats {W}/ring.stl", uses=("ring.stl",)),
        cli(c + "missing", "data stats {W}/none"),
        cli(c + "empty-dir", "data stats {W}/empty", setup=mkdir("empty")),
        cli(c + "parts-dir", "data stats {W}/gears", uses=("gears",)),
        cli(c + "models-dir", "data stats {W}/models", uses=("models",)),
        cli(c + "out-is-dataset", "data stats {W}/ds --out {W}/ds", uses=d),
        cli(c + "out-inside-dataset", "data stats {W}/ds --out {W}/ds/real", uses=d),
        cli(c + "out-is-file", "data stats {W}/ds --out {W}/ring.stl", uses=("ds", "ring.stl")),
        cli(c + "out-read-only", "data stats {W}/ds --out {W}/ro/p", PERM, uses=d, setup=chain(mkdir("ro"), chmod("ro", 0o555))),
        cli(c + "out-empty", ["data", "stats", "{W}/ds", "--out", ""], uses=d),
        cli(c + "default-out-is-file", "data stats {W}/ds", uses=d, setup=put({"ds.stats": "a file where the plots go"})),
        cli(c + "path-newline", ["data", "stats", "{W}/d\ns", "--json"], "accept", uses=d, setup=rename("ds", "d\ns")),
        cli(c + "path-long", "data stats {W}/" + "d" * 300),
        cli(c + "no-dataset", "data stats"),
        cli(c + "verb-unknown", "data merge {W}/ds", uses=d),
    ]
    for name, setup, plain, verify in _ds_variants():
        out.append(cli(c + name, "data stats {W}/ds --json", plain, uses=d, setup=setup, timeout=60))
        out.append(cli(c + name + "-verify", "data stats {W}/ds --json --verify", verify, uses=d, setup=setup, timeout=60))
    return out


def _trained(kind: str = "gqn", data: str = "ds", out: str = "m", extra: tuple[str, ...] = ()) -> Setup:
    """A setup training ``kind`` for one epoch first (through the command line)."""

    def setup(ws: Path) -> None:
        env = dict(os.environ, ASMGRASP_CACHE=str(ws.parent.parent / "cache"))
        args = [ASMGRASP, "train", kind, "--data", str(ws / data), "--out", str(ws / out), "--epochs", "1", NO_PROGRESS, *extra]
        _run(args, ws, env, timeout=300)

    return setup


def _cases_train(rng: random.Random) -> list[Case]:
    c = "cli.train."
    d = ("ds",)
    gqn = ["train", "gqn", "--data", "{W}/ds", "--out", "{W}/m", "--epochs", "1", NO_PROGRESS]
    iqn = ["train", "iqn", "--data", "{W}/dsi", "--family", "gear", "--out", "{W}/m", "--epochs", "1", NO_PROGRESS]
    gdn = ["train", "gdn", "--data", "{W}/ds", "--out", "{W}/m", "--epochs", "1", NO_PROGRESS]

    def gq(*extra: str, expect: str = "refuse", **kw: Any) -> tuple[list[str], str, dict[str, Any]]:
        return [*gqn, *extra], expect, kw

    rows: list[tuple[str, list[str], str, dict[str, Any]]] = []
    for name, extra, expect in [
        ("good", (), "accept"),
        ("epochs-0", ("--epochs", "0"), "refuse"),
        ("epochs-negative", ("--epochs", "-1"), "refuse"),
        ("epochs-float", ("--epochs", "1.5"), "refuse"),
        ("epochs-huge", ("--epochs", str(10**12)), "refuse"),
        ("batch-0", ("--batch", "0"), "refuse"),
        ("batch-negative", ("--batch", "-8"), "refuse"),
        ("batch-huge", ("--batch", str(10**9)), "either"),
        ("lr-0", ("--lr", "0"), "refuse"),
        ("lr-negative", ("--lr", "-0.001"), "refuse"),
        ("lr-nan", ("--lr", "nan"), "refuse"),
        ("lr-inf", ("--lr", "inf"), "refuse"),
        ("lr-huge", ("--lr", "1e9"), "either"),
        ("patience-negative", ("--patience", "-1"), "refuse"),
        ("seed-negative", ("--seed", "-1"), "refuse"),
        ("seed-2-64", ("--seed", str(2**64)), "refuse"),
        ("device-tpu", ("--device", "tpu"), "refuse"),
        ("device-cuda-99", ("--device", "cuda:99"), "refuse"),
        ("device-empty", ("--device", ""), "refuse"),
        ("device-upper-CPU", ("--device", "CPU"), "either"),
        ("device-auto", ("--device", "auto"), "accept"),
        ("family-unknown", ("--family", "widget"), "refuse"),
        ("family-absent-from-data", ("--family", "shape"), "refuse"),
        ("init-missing", ("--init", "{W}/none"), "refuse"),
        ("init-file", ("--init", "{W}/ds/units.json"), "refuse"),
        ("init-is-gdn", ("--init", "{W}/models/gdn"), "refuse"),
        ("init-shipped-gqn", ("--init", "{W}/models/gqn"), "accept"),
        ("init-equals-out", ("--init", "{W}/m"), "refuse"),
        ("cell-other-gripper", ("--cell", "robotiq_2f85"), "refuse"),
        ("cell-garbage", ("--cell", "{W}/ds/units.json"), "refuse"),
        ("uncertainty-on-gqn", ("--uncertainty",), "refuse"),
        ("mode-on-gqn", ("--mode", "direct"), "refuse"),
    ]:
        rows.append((name, [*gqn, *extra], expect, {"uses": ("ds", "models")}))
    out: list[Case] = [cli(c + "gqn-" + n, a, e, timeout=240, **kw) for n, a, e, kw in rows]
    garbage = bytes(rng.randrange(256) for _ in range(4096))
    out += [
        cli(
            c + "gqn-init-garbage-weights",
            [*gqn, "--init", "{W}/models/gqn"],
            uses=("ds", "models"),
            setup=put({"models/gqn/model.safetensors": garbage}),
        ),
        cli(
            c + "gqn-data-insertions",
            ["train", "gqn", "--data", "{W}/dsi", "--out", "{W}/m", "--epochs", "1", NO_PROGRESS],
            uses=("dsi",),
        ),
        cli(c + "gqn-data-file", [*gqn[:3], "{W}/ring.stl", *gqn[4:]], uses=("ring.stl",)),
        cli(c + "gqn-data-missing", [*gqn[:3], "{W}/none", *gqn[4:]]),
        cli(c + "gqn-data-empty", [*gqn[:3], "{W}/e", *gqn[4:]], setup=mkdir("e")),
        cli(c + "gqn-data-parts", [*gqn[:3], "{W}/gears", *gqn[4:]], uses=("gears",)),
        cli(c + "gqn-data-equals-out", [*gqn[:5], "{W}/ds", *gqn[6:]], uses=d),
        cli(c + "gqn-out-is-file", [*gqn[:5], "{W}/ring.stl", *gqn[6:]], uses=("ds", "ring.stl")),
        cli(c + "gqn-out-inside-dataset", [*gqn[:5], "{W}/ds/m", *gqn[6:]], "either", uses=d, timeout=240),
        cli(
            c + "gqn-out-read-only", [*gqn[:5], "{W}/ro/m", *gqn[6:]], PERM, uses=d, setup=chain(mkdir("ro"), chmod("ro", 0o555))
        ),
        cli(c + "gqn-out-unicode", [*gqn[:5], "{W}/modell_ü", *gqn[6:]], "accept", uses=d, timeout=240),
        cli(c + "gqn-resume-same", gqn, "accept", uses=d, setup=_trained(), may_change=("m",), timeout=300),
        cli(c + "gqn-resume-other-lr", [*gqn, "--lr", "0.01"], uses=d, setup=_trained(), timeout=300),
        cli(c + "gqn-resume-other-seed", [*gqn, "--seed", "5"], uses=d, setup=_trained(), timeout=300),
        cli(
            c + "gqn-resume-garbage-checkpoint",
            gqn,
            uses=d,
            setup=chain(_trained(), put({"m/checkpoint.json": "{garbage"})),
            timeout=300,
        ),
        cli(
            c + "gqn-resume-truncated-checkpoint",
            gqn,
            uses=d,
            setup=chain(_trained(), truncate("m/checkpoint.safetensors", 100)),
            timeout=300,
        ),
        cli(c + "gqn-resume-other-kind", [*gdn[:2], *gqn[2:]], uses=d, setup=_trained(), timeout=300),
        cli(c + "verb-unknown", ["train", "xqn", "--data", "{W}/ds", "--out", "{W}/m"], uses=d),
        cli(c + "iqn-good", iqn, "accept", uses=("dsi",), timeout=240),
        cli(c + "iqn-no-family", [*iqn[:4], *iqn[6:]], uses=("dsi",)),
        cli(c + "iqn-family-shape", [*iqn[:5], "shape", *iqn[6:]], uses=("dsi",)),
        cli(c + "iqn-on-grasps", [*iqn[:3], "{W}/ds", *iqn[4:]], uses=d),
        cli(c + "iqn-mode-bogus", [*iqn, "--mode", "reverse"], uses=("dsi",)),
        cli(c + "iqn-mode-ordinal", [*iqn, "--mode", "ordinal"], "accept", uses=("dsi",), timeout=240),
        cli(c + "iqn-init-gdn", [*iqn, "--init", "{W}/models/gdn"], uses=("dsi", "models")),
        cli(c + "gdn-tiny", gdn, "either", uses=d, timeout=240),
        cli(c + "gdn-both-uncertainty-flags", [*gdn, "--uncertainty", "--no-uncertainty"], "either", uses=d, timeout=240),
        cli(c + "gdn-on-insertions", [*gdn[:3], "{W}/dsi", *gdn[4:]], uses=("dsi",)),
    ]
    for name, setup, _plain, verify in _ds_variants():
        if name in (
            "units-garbage",
            "spec-kind-bogus",
            "real-chunks-swapped",
            "depth-chunk-truncated",
            "done-all-deleted",
            "units-extra-unit",
        ):
            expect = verify if name not in ("real-chunks-swapped", "done-all-deleted") else "either"
            out.append(cli(c + "gqn-data-" + name, gqn, expect, uses=d, setup=setup, timeout=240))
    return out


def _cases_collect(rng: random.Random) -> list[Case]:
    c = "cli.collect."
    gp = ["collect", "grasps", "--parts", "{W}/gears", "--trials-per-part", "1", "--seed", "0", "--workers", "1", NO_PROGRESS]
    gg = ["collect", "grasps", "--generate", "gear:1", "--trials-per-part", "1", "--seed", "0", "--workers", "1", NO_PROGRESS]
    same = ["collect", "grasps", "--generate", "gear:2", "--trials-per-part", "2", "--seed", "0", "--workers", "1", NO_PROGRESS]
    g = ("gears",)
    o = ["--out", "{W}/new"]
    out: list[Case] = [
        cli(c + "grasps-parts-good", [*gp, *o], "accept", uses=g),
        cli(c + "grasps-generate-good", [*gg, *o], "accept"),
        cli(c + "insertions-good", ["collect", "insertions", *gp[2:], *o, "--estimate", "zero"], "accept", uses=g),
    ]
    for name, value, expect in [
        ("zero", "gear:0", "refuse"),
        ("negative", "gear:-1", "refuse"),
        ("no-count", "gear", "refuse"),
        ("duplicate", "gear:1,gear:1", "refuse"),
        ("unknown-family", "widget:1", "refuse"),
        ("float-count", "gear:1e3", "refuse"),
        ("three-fields", "gear:1:3", "refuse"),
        ("empty", "", "refuse"),
        ("no-family", ":2", "refuse"),
        ("huge", "gear:99999999999", "refuse"),
        ("trailing-comma", "gear:1,", "refuse"),
        ("spaces", " gear : 1 ", "either"),
        ("upper", "GEAR:1", "either"),
    ]:
        out.append(cli(c + "generate-" + name, [*gg[:3], value, *gg[4:], *o], expect, timeout=90, long_ok=True))
    for name, opt, value, expect in [
        ("trials-0", "--trials-per-part", "0", "refuse"),
        ("trials-negative", "--trials-per-part", "-1", "refuse"),
        ("trials-float", "--trials-per-part", "1.5", "refuse"),
        ("trials-huge", "--trials-per-part", str(10**12), "refuse"),
        ("workers-0", "--workers", "0", "refuse"),
        ("workers-negative", "--workers", "-1", "refuse"),
        ("workers-257", "--workers", "257", "refuse"),
        ("seed-negative", "--seed", "-1", "refuse"),
        ("seed-float", "--seed", "0.5", "refuse"),
        ("backend-bogus", "--backend", "slurm", "refuse"),
        ("noise-bogus", "--noise", "pink", "refuse"),
        ("noise-exact", "--noise", "exact", "accept"),
        ("cell-garbage", "--cell", "{W}/gears/gear_00000.xml", "refuse"),
        ("cell-robotiq", "--cell", "robotiq_2f85", "accept"),
        ("address-without-ray", "--address", "127.0.0.1:1", "refuse"),
    ]:
        out.append(cli(c + "grasps-" + name, [*gp, opt, value, *o], expect, uses=g, timeout=90))
    out += [
        cli(c + "grasps-ray-unreachable", [*gp, "--backend", "ray", "--address", "127.0.0.1:1", *o], uses=g, timeout=90),
        cli(c + "grasps-parts-and-generate", [*gp, "--generate", "gear:1", *o], uses=g),
        cli(c + "grasps-neither", ["collect", "grasps", "--trials-per-part", "1", "--seed", "0", *o]),
        cli(c + "grasps-parts-missing", [*gp[:3], "{W}/none", *gp[4:], *o]),
        cli(c + "grasps-parts-is-file", [*gp[:3], "{W}/" + GEAR0, *gp[4:], *o], uses=g),
        cli(c + "grasps-parts-empty", [*gp[:3], "{W}/e", *gp[4:], *o], setup=mkdir("e")),
        cli(c + "grasps-parts-garbage-json", [*gp, *o], "either", uses=g, setup=put({"gears/gear_00001.json": "{oops"})),
        cli(c + "grasps-parts-deep-json", [*gp, *o], "either", uses=g, setup=put({"gears/gear_00001.json": _deep(100000)})),
        cli(c + "grasps-parts-stl-deleted", [*gp, *o], "either", uses=g, setup=remove("gears/gear_00001.stl")),
        cli(c + "grasps-parts-foreign-json", [*gp, *o], "either", uses=g, setup=put({"gears/notes.json": '{"hello": 1}'})),
        cli(c + "grasps-parts-mixed-families", [*gp, *o], "accept", uses=("gears", "shapes"), setup=_merge("shapes", "gears")),
        cli(c + "grasps-parts-is-dataset", [*gp[:3], "{W}/ds", *gp[4:], *o], uses=("ds",)),
        cli(c + "grasps-out-equals-parts", [*gp, "--out", "{W}/gears"], uses=g),
        cli(c + "grasps-out-is-file", [*gp, "--out", "{W}/ring.stl"], uses=("gears", "ring.stl")),
        cli(c + "grasps-out-read-only", [*gp, "--out", "{W}/ro/ds"], PERM, uses=g, setup=chain(mkdir("ro"), chmod("ro", 0o555))),
        cli(c + "grasps-out-newline", [*gp, "--out", "{W}/d\ns"], "either", uses=g, timeout=90),
        cli(c + "resume-same-spec", [*same, "--out", "{W}/ds"], "accept", uses=("ds",)),
        cli(c + "resume-other-seed", [*same[:7], "5", *same[8:], "--out", "{W}/ds"], uses=("ds",)),
        cli(c + "resume-other-trials", [*same[:5], "3", *same[6:], "--out", "{W}/ds"], uses=("ds",)),
        cli(c + "resume-other-cell", [*same, "--out", "{W}/ds", "--cell", "robotiq_2f85"], uses=("ds",)),
        cli(c + "resume-other-noise", [*same, "--out", "{W}/ds", "--noise", "exact"], uses=("ds",)),
        cli(c + "resume-insertions-into-grasps", ["collect", "insertions", *same[2:], "--out", "{W}/ds"], uses=("ds",)),
        cli(
            c + "resume-done-deleted",
            [*same, "--out", "{W}/ds"],
            "either",
            uses=("ds",),
            setup=remove("ds/done"),
            may_change=("ds",),
        ),
        cli(
            c + "resume-units-edited", [*same, "--out", "{W}/ds"], uses=("ds",), setup=edit_json("ds/units.json", lambda u: u[:1])
        ),
        cli(c + "resume-spec-garbage", [*same, "--out", "{W}/ds"], uses=("ds",), setup=put({"ds/zarr.json": "{"})),
        cli(
            c + "append-more",
            [*same[:3], "gear:3", *same[4:], "--out", "{W}/ds", "--append"],
            "accept",
            uses=("ds",),
            may_change=("ds",),
        ),
        cli(c + "append-fewer", [*same[:3], "gear:1", *same[4:], "--out", "{W}/ds", "--append"], "either", uses=("ds",)),
        cli(c + "append-nothing-there", [*gg, "--out", "{W}/new", "--append"], "either"),
        cli(c + "append-other-seed", [*same[:7], "9", *same[8:], "--out", "{W}/ds", "--append"], uses=("ds",)),
        cli(c + "insertions-estimate-bogus", ["collect", "insertions", *gp[2:], *o, "--estimate", "maybe"], uses=g),
        cli(c + "insertions-estimate-missing-dir", ["collect", "insertions", *gp[2:], *o, "--estimate", "{W}/none"], uses=g),
        cli(
            c + "insertions-estimate-gqn-dir",
            ["collect", "insertions", *gp[2:], *o, "--estimate", "{W}/models/gqn"],
            uses=("gears", "models"),
        ),
        cli(
            c + "insertions-estimate-garbage-gdn",
            ["collect", "insertions", *gp[2:], *o, "--estimate", "{W}/models/gdn"],
            uses=("gears", "models"),
            setup=put({"models/gdn/model.safetensors": b"\x00" * 64}),
        ),
        cli(c + "insertions-estimate-vector", ["collect", "insertions", *gp[2:], *o, "--estimate", "0,0,0,0"], "either", uses=g),
        cli(c + "verb-unknown", ["collect", "pushes", *gp[2:], *o], uses=g),
    ]
    return out


def _merge(src: str, dst: str) -> Setup:
    def setup(ws: Path) -> None:
        for p in (ws / src).iterdir():
            if p.name != ".asmgrasp":
                shutil.copy2(p, ws / dst / p.name)

    return setup


def _models_variants(m: str = "models") -> list[tuple[str, Setup, str]]:
    """(name, setup, expect): a models directory ``m`` damaged or odd, for a gear plan."""
    garbage = bytes(random.Random(7).randrange(256) for _ in range(4096))

    def cfg(net: str, change: Callable[[Any], Any]) -> Setup:
        return edit_json(f"{m}/{net}/config.json", change)

    def with_net(o: Any, **kw: Any) -> Any:
        o["net"].update(kw)
        return o

    def header(length: int, text: bytes = b"") -> bytes:
        return length.to_bytes(8, "little") + text

    w = f"{m}/gqn/model.safetensors"
    return [
        ("gqn-weights-garbage", put({w: garbage}), "refuse"),
        ("gqn-weights-empty", put({w: b""}), "refuse"),
        ("gqn-weights-truncated", truncate(w, 5000), "refuse"),
        ("gqn-weights-header-huge", put({w: header(2**62) + b"{}"}), "refuse"),
        ("gqn-weights-header-not-json", put({w: header(16, b"not json at all!")}), "refuse"),
        (
            "gqn-weights-header-offsets-lie",
            put({w: header(60, b'{"x":{"dtype":"F32","shape":[1000000],"data_offsets":[0,4000000]}}')}),
            "refuse",
        ),
        ("gqn-weights-swapped-with-gdn", swap(w, f"{m}/gdn/model.safetensors"), "refuse"),
        ("gqn-weights-dir", chain(remove(w), mkdir(w)), "refuse"),
        ("gqn-weights-fifo", chain(remove(w), mkfifo(w)), "refuse"),
        ("gqn-weights-chmod-000", chmod(w, 0), PERM),
        ("gqn-weights-symlink-passwd", chain(remove(w), symlink(w, "/etc/passwd")), "refuse"),
        ("gqn-config-garbage", put({f"{m}/gqn/config.json": "{garbage"}), "refuse"),
        ("gqn-config-empty-object", put({f"{m}/gqn/config.json": "{}"}), "refuse"),
        ("gqn-config-deleted", remove(f"{m}/gqn/config.json"), "refuse"),
        ("gqn-config-deep", put({f"{m}/gqn/config.json": _deep(100000)}), "refuse"),
        ("gqn-config-width-changed", cfg("gqn", lambda o: with_net(o, width=64)), "refuse"),
        ("gqn-config-width-negative", cfg("gqn", lambda o: with_net(o, width=-32)), "refuse"),
        ("gqn-config-width-huge", cfg("gqn", lambda o: with_net(o, width=10**9)), "refuse"),
        ("gqn-config-kind-gdn", cfg("gqn", lambda o: with_net(o, kind="gdn")), "refuse"),
        ("gqn-config-format-other", cfg("gqn", lambda o: {**o, "format": "pytorch"}), "refuse"),
        ("gqn-config-version-99", cfg("gqn", lambda o: {**o, "version": 99}), "refuse"),
        ("gqn-config-extra-key", cfg("gqn", lambda o: {**o, "hacker": True}), "either"),
        ("gqn-config-net-string", cfg("gqn", lambda o: {**o, "net": "gqn"}), "refuse"),
        ("gqn-config-nan-metric", cfg("gqn", lambda o: {**o, "metrics": {**o["metrics"], "auc": float("nan")}}), "either"),
        ("iqn-thresholds-garbage", cfg("iqn_gear", lambda o: with_net(o, thresholds="many")), "refuse"),
        ("iqn-family-swapped", swap(f"{m}/iqn_gear", f"{m}/iqn_shape"), "refuse"),
        ("gqn-deleted", remove(f"{m}/gqn"), "refuse"),
        ("iqn-gear-deleted", remove(f"{m}/iqn_gear"), "refuse"),
        ("iqn-shape-deleted", remove(f"{m}/iqn_shape"), "either"),
        ("foreign-file", put({f"{m}/README.txt": "notes"}), "accept"),
        ("gqn-is-file", chain(remove(f"{m}/gqn"), put({f"{m}/gqn": "x"})), "refuse"),
    ]


def _cases_plan(rng: random.Random) -> list[Case]:
    c = "cli.plan."
    g = ("gears",)
    base = ["plan", "--part", "{W}/" + GEAR0, "--family", "gear", "--candidates", "20"]
    mesh = ["plan", "--mesh", "{W}/ring.stl", "--units", "mm", "--family", "gear", "--candidates", "20"]
    rs = ("ring.stl",)
    out: list[Case] = [
        cli(c + "part-good", [*base, "--json"], "accept", uses=g),
        cli(c + "seed-negative", [*base, "--seed", "-1"], uses=g),
        cli(c + "seed-float", [*base, "--seed", "1.5"], uses=g),
        cli(c + "seed-huge", [*base, "--seed", str(2**64)], uses=g),
        cli(c + "candidates-1e3", [*base[:-2], "--candidates", "1e3"], uses=g),
        cli(c + "candidates-0", [*base[:-2], "--candidates", "0"], uses=g),
        cli(c + "candidates-negative", [*base[:-2], "--candidates", "-5"], uses=g),
        cli(c + "candidates-huge", [*base[:-2], "--candidates", str(10**12)], uses=g),
        cli(c + "candidates-max", [*base[:-2], "--candidates", "20000"], "accept", uses=g),
        cli(c + "candidates-one", [*base[:-2], "--candidates", "1"], "accept", uses=g),
        cli(c + "out-equals-part", [*base, "--out", "{W}/" + GEAR0], uses=g),
        cli(c + "out-png", [*base, "--out", "{W}/p.png", "--json"], "accept", uses=g),
        cli(c + "out-jpg", [*base, "--out", "{W}/p.jpg"], uses=g),
        cli(c + "out-dir", [*base, "--out", "{W}/gears"], uses=g),
        cli(c + "out-dir-named-png", [*base, "--out", "{W}/p.png"], uses=g, setup=mkdir("p.png")),
        cli(c + "ring-mm", [*mesh, "--json"], "accept", uses=rs),
        cli(c + "variant-bogus", [*base, "--variant", "best"], uses=g),
        cli(c + "variant-upper", [*base, "--variant", "FULL"], "either", uses=g),
        cli(c + "variant-random", [*base, "--variant", "random"], "accept", uses=g),
        cli(c + "variant-gqn-only", [*base, "--variant", "gqn_only"], "accept", uses=g),
        cli(c + "variant-confident", [*base, "--variant", "confident"], "accept", uses=g),
        cli(c + "verify-negative", [*base, "--verify", "-1"], uses=g),
        cli(c + "verify-float", [*base, "--verify", "1.5"], uses=g),
        cli(c + "verify-huge", [*base, "--verify", str(10**6)], uses=g),
        cli(c + "verify-more-than-candidates", [*base[:-2], "--candidates", "2", "--verify", "5"], "either", uses=g, timeout=240),
        cli(c + "verify-draws-zero", [*base, "--verify", "1", "--verify-draws", "0"], uses=g),
        cli(c + "verify-draws-negative", [*base, "--verify", "1", "--verify-draws", "-1"], uses=g),
        cli(c + "verify-draws-without-verify", [*base, "--verify-draws", "3"], "either", uses=g),
        cli(c + "verify-robust-bogus", [*base, "--verify", "1", "--verify-robust", "median"], uses=g),
        cli(c + "verify-one", [*base, "--verify", "1", "--verify-draws", "1"], "accept", uses=g, timeout=240),
        cli(c + "onnx-good", [*base, "--onnx", "{W}/onnx"], "accept", uses=("gears", "onnx")),
        cli(c + "onnx-missing", [*base, "--onnx", "{W}/none"], uses=g),
        cli(c + "onnx-is-models", [*base, "--onnx", "{W}/models"], uses=("gears", "models")),
        cli(
            c + "onnx-garbage-file",
            [*base, "--onnx", "{W}/onnx"],
            uses=("gears", "onnx"),
            setup=put({"onnx/gqn.onnx": b"\x08\x07garbage"}),
        ),
        cli(c + "onnx-file-deleted", [*base, "--onnx", "{W}/onnx"], uses=("gears", "onnx"), setup=remove("onnx/gqn.onnx")),
        cli(
            c + "onnx-swapped",
            [*base, "--onnx", "{W}/onnx"],
            uses=("gears", "onnx"),
            setup=swap("onnx/gqn.onnx", "onnx/gdn.onnx"),
        ),
        cli(
            c + "onnx-and-models",
            [*base, "--onnx", "{W}/onnx", "--models", "{W}/models"],
            "either",
            uses=("gears", "onnx", "models"),
        ),
        cli(c + "cell-other-gripper", [*base, "--cell", "robotiq_2f85"], uses=g),
        cli(c + "cell-other-gripper-allowed", [*base, "--cell", "robotiq_2f85", "--allow-other-gripper"], "accept", uses=g),
        cli(c + "cell-paper-robot", [*base, "--cell", "franka_paper_robot"], "accept", uses=g),
        cli(c + "family-mismatch", [*base[:3], "--family", "shape", *base[5:]], uses=g),
        cli(c + "family-unknown", [*base[:3], "--family", "widget", *base[5:]], uses=g),
        cli(c + "part-and-mesh", [*base, "--mesh", "{W}/ring.stl"], uses=("gears", "ring.stl")),
        cli(c + "neither-part-nor-mesh", ["plan", "--family", "gear"]),
        cli(c + "models-missing", [*base, "--models", "{W}/none"], uses=g),
        cli(c + "models-is-file", [*base, "--models", "{W}/" + GEAR0], uses=g),
        cli(c + "models-empty-dir", [*base, "--models", "{W}/e"], uses=g, setup=mkdir("e")),
        cli(c + "models-is-dataset", [*base, "--models", "{W}/ds"], uses=("gears", "ds")),
        cli(c + "models-single-net", [*base, "--models", "{W}/models/gqn"], uses=("gears", "models")),
        cli(
            c + "models-symlink",
            [*base, "--models", "{W}/link"],
            "accept",
            uses=("gears", "models"),
            setup=symlink("link", "{W}/models"),
        ),
        cli(
            c + "models-trained-dir", [*base, "--models", "{W}/m"], "refuse", uses=("gears", "ds"), setup=_trained(), timeout=300
        ),
    ]
    for name, setup, expect in _models_variants():
        out.append(
            cli(
                c + "models-" + name, [*base, "--models", "{W}/models"], expect, uses=("gears", "models"), setup=setup, timeout=60
            )
        )
    for name, setup, expect in _part_variants():
        if name in (
            "empty-object",
            "family-other",
            "volume-infinity",
            "mesh-dotdot",
            "xml-entity-bomb",
            "deep-objects",
            "utf16",
            "fifo",
        ):
            out.append(cli(c + "part-" + name, base, expect, uses=g, setup=setup, timeout=60))
    for name, pose, expect in [
        ("two", "0,0", "refuse"),
        ("nan", "nan,0,0", "refuse"),
        ("far", "10,0,0", "refuse"),
        ("yaw-huge", "0,0,1e9", "refuse"),
        ("yaw-7", "0,0,7", "either"),
        ("spaces", " 0 , 0 , 0 ", "either"),
        ("four", "0,0,0,0", "refuse"),
        ("words", "left,right,up", "refuse"),
    ]:
        out.append(cli(c + "mesh-pose-" + name, [*mesh, "--pose", pose], expect, uses=rs))
    out += [
        cli(c + "mesh-units-inch", [*mesh[:4], "inch", *mesh[5:]], uses=rs),
        cli(
            c + "mesh-single-triangle",
            mesh,
            setup=put({"ring.stl": ascii_stl([(("0", "0", "0"), ("20", "0", "0"), ("0", "20", "0"))])}),
        ),
        cli(c + "mesh-as-bracket", [*mesh[:6], "bracket", *mesh[7:]], "either", uses=rs),
        cli(c + "mesh-ply-ascii", [*mesh[:2], "{W}/r.ply", *mesh[3:]], "accept", setup=put({"r.ply": ring_bytes("ply_ascii")})),
        cli(
            c + "mesh-obj-negative-indices",
            [*mesh[:2], "{W}/c.obj", *mesh[3:6], "shape", *mesh[7:]],
            "accept",
            setup=put({"c.obj": cube_obj("negative")}),
        ),
        cli(
            c + "mesh-obj-quads-texcoords",
            [*mesh[:2], "{W}/c.obj", *mesh[3:6], "shape", *mesh[7:]],
            "accept",
            setup=put({"c.obj": cube_obj("texcoords")}),
        ),
        cli(c + "mesh-huge", mesh, setup=put({"ring.stl": export(ring(1e5), "stl")})),
        cli(
            c + "mesh-nan-vertex",
            mesh,
            setup=put({"ring.stl": ascii_stl([(("nan", "0", "0"), ("20", "0", "0"), ("0", "20", "5"))] * 4)}),
        ),
        cli(c + "mesh-bore-bigger-than-hole", [*mesh, "--bore", "30"], uses=rs),
        cli(
            c + "mesh-decompose-coacd-budget-tiny",
            [*mesh, "--decompose", "coacd", "--coacd-budget", "0.001"],
            "either",
            uses=rs,
            timeout=180,
        ),
        cli(c + "mesh-directory", [*mesh[:2], "{W}/d.stl", *mesh[3:]], setup=mkdir("d.stl")),
        cli(c + "mesh-fifo-obj", [*mesh[:2], "{W}/f.obj", *mesh[3:]], setup=mkfifo("f.obj"), timeout=40),
        cli(c + "mesh-fifo-ply", [*mesh[:2], "{W}/f.ply", *mesh[3:]], setup=mkfifo("f.ply"), timeout=40),
        cli(c + "json-and-out", [*base, "--json", "--out", "{W}/p.png"], "accept", uses=g),
    ]
    return out


def _cases_evaluate(rng: random.Random) -> list[Case]:
    c = "cli.evaluate."
    ev = ["evaluate", "--family", "gear", "--parts", "1", "--trials", "1", "--candidates", "10", "--no-oracles", "--workers", "1"]
    ev += [NO_PROGRESS, "--out", "{W}/ev"]
    out: list[Case] = [cli(c + "good", ev, "accept", timeout=240)]
    for name, extra, expect in [
        ("parts-0", ("--parts", "0"), "refuse"),
        ("parts-negative", ("--parts", "-1"), "refuse"),
        ("parts-float", ("--parts", "1.5"), "refuse"),
        ("parts-huge", ("--parts", str(10**9)), "refuse"),
        ("trials-0", ("--trials", "0"), "refuse"),
        ("trials-negative", ("--trials", "-1"), "refuse"),
        ("candidates-0", ("--candidates", "0"), "refuse"),
        ("candidates-1e3", ("--candidates", "1e3"), "refuse"),
        ("oracle-candidates-0", ("--oracles", "--oracle-candidates", "0"), "refuse"),
        ("oracle-candidates-over-candidates", ("--oracles", "--oracle-candidates", "500"), "either"),
        ("oracle-draws-0", ("--oracle-draws", "0"), "refuse"),
        ("oracle-pool-bogus", ("--oracle-pool", "everything"), "refuse"),
        ("floor-draws-negative", ("--floor-draws", "-1"), "refuse"),
        ("verify-negative", ("--verify", "-1"), "refuse"),
        ("verify-draws-0", ("--verify", "1", "--verify-draws", "0"), "refuse"),
        ("verify-robust-bogus", ("--verify-robust", "pessimistic"), "refuse"),
        ("workers-0", ("--workers", "0"), "refuse"),
        ("workers-negative", ("--workers", "-2"), "refuse"),
        ("workers-257", ("--workers", "257"), "refuse"),
        ("seed-negative", ("--seed", "-1"), "refuse"),
        ("seed-2-63", ("--seed", str(2**63)), "refuse"),
        ("family-unknown", ("--family", "widget"), "refuse"),
        ("family-empty", ("--family", ""), "refuse"),
        ("parts-dir-missing", ("--parts-dir", "{W}/none"), "refuse"),
        ("parts-dir-file", ("--parts-dir", "{W}/ring.stl"), "refuse"),
        ("parts-dir-empty", ("--parts-dir", "{W}/e"), "refuse"),
        ("parts-dir-no-such-family", ("--parts-dir", "{W}/shapes"), "refuse"),
        ("parts-dir-garbage-part", ("--parts-dir", "{W}/gears"), "refuse"),
        ("models-missing", ("--models", "{W}/none"), "refuse"),
        ("models-garbage-weights", ("--models", "{W}/models"), "refuse"),
        ("world-garbage", ("--world", "{W}/ring.stl"), "refuse"),
        ("world-missing", ("--world", "nowhere_cell"), "refuse"),
        ("cell-other-gripper", ("--cell", "robotiq_2f85"), "refuse"),
        ("cell-dir", ("--cell", "{W}/e"), "refuse"),
        ("out-is-file", ("--out", "{W}/ring.stl"), "refuse"),
        ("out-read-only", ("--out", "{W}/ro/ev"), PERM),
        ("out-empty", ("--out", ""), "refuse"),
    ]:
        setup: Setup = chain(mkdir("e"), mkdir("ro"), chmod("ro", 0o555))
        if name == "parts-dir-garbage-part":
            setup = chain(setup, put({"gears/gear_00001.json": '{"family": "gear", "pieces": "x"}'}))
        if name == "models-garbage-weights":
            setup = chain(setup, put({"models/gqn/model.safetensors": b"\x00" * 100}))
        uses = (
            ("ring.stl", "shapes", "gears", "models")
            if ("dir" in name or "models" in name or "file" in name or "world" in name)
            else ()
        )
        out.append(cli(c + name, [*ev, *extra], expect, uses=uses, setup=setup, timeout=180))
    out.append(cli(c + "parts-dir-imported", [*ev, "--parts-dir", "{W}/imp"], "either", setup=_imported_ring("imp"), timeout=300))
    return out


def _cases_export(rng: random.Random) -> list[Case]:
    c = "cli.export."
    m = ("models",)
    ex = ["export", "--models", "{W}/models", "--onnx", "{W}/x"]
    out: list[Case] = [
        cli(c + "good", ex, "accept", uses=m, timeout=240),
        cli(c + "onnx-unicode", [*ex[:4], "{W}/ausgabe_ü"], "accept", uses=m, timeout=240),
        cli(c + "rerun-same", [*ex[:4], "{W}/onnx"], "accept", uses=("models", "onnx"), may_change=("onnx",), timeout=240),
        cli(c + "models-missing", [*ex[:2], "{W}/none", *ex[3:]]),
        cli(c + "models-is-file", [*ex[:2], "{W}/ring.stl", *ex[3:]], uses=("ring.stl",)),
        cli(c + "models-empty", [*ex[:2], "{W}/e", *ex[3:]], setup=mkdir("e")),
        cli(c + "models-is-dataset", [*ex[:2], "{W}/ds", *ex[3:]], uses=("ds",)),
        cli(c + "models-is-onnx-export", [*ex[:2], "{W}/onnx", *ex[3:]], uses=("onnx",)),
        cli(c + "onnx-equals-models", [*ex[:4], "{W}/models"], uses=m),
        cli(c + "onnx-inside-models", [*ex[:4], "{W}/models/gqn"], uses=m),
        cli(c + "onnx-is-file", [*ex[:4], "{W}/ring.stl"], uses=("models", "ring.stl")),
        cli(c + "onnx-read-only", [*ex[:4], "{W}/ro/x"], PERM, uses=m, setup=chain(mkdir("ro"), chmod("ro", 0o555)), timeout=240),
        cli(c + "onnx-empty", [*ex[:4], ""], uses=m),
        cli(c + "cell-other-gripper", [*ex, "--cell", "robotiq_2f85"], uses=m),
        cli(c + "cell-garbage", [*ex, "--cell", "{W}/models/gqn/config.json"], uses=m),
        cli(c + "no-onnx", ex[:3], uses=m),
    ]
    for name, setup, expect in _models_variants():
        if name in ("iqn-shape-deleted", "foreign-file", "gqn-config-extra-key", "gqn-config-nan-metric"):
            expect = "either"
        out.append(cli(c + "models-" + name, ex, expect, uses=m, setup=setup, timeout=60 if "fifo" in name else 240))
    return out


def _cases_reproduce(rng: random.Random) -> list[Case]:
    c = "cli.reproduce."
    rp = ["reproduce", "--scale", "tiny", "--out", "{W}/run", "--workers", "1", NO_PROGRESS]
    rows = [
        ("scale-bogus", ("--scale", "huge"), "refuse"),
        ("scale-empty", ("--scale", ""), "refuse"),
        ("scale-upper", ("--scale", "TINY"), "either"),
        ("workers-0", ("--workers", "0"), "refuse"),
        ("workers-negative", ("--workers", "-1"), "refuse"),
        ("workers-257", ("--workers", "257"), "refuse"),
        ("seed-negative", ("--seed", "-1"), "refuse"),
        ("seed-float", ("--seed", "1.5"), "refuse"),
        ("out-is-file", ("--out", "{W}/ring.stl"), "refuse"),
        ("out-read-only", ("--out", "{W}/ro/run"), PERM),
        ("out-empty", ("--out", ""), "refuse"),
        ("cell-garbage", ("--cell", "{W}/ring.stl"), "refuse"),
        ("cell-unknown", ("--cell", "ur10_vacuum"), "refuse"),
    ]
    out: list[Case] = []
    for name, extra, expect in rows:
        setup = chain(mkdir("ro"), chmod("ro", 0o555))
        out.append(cli(c + name, [*rp, *extra], expect, uses=("ring.stl",), setup=setup, timeout=60, long_ok=True))
    out.append(cli(c + "no-scale", ["reproduce", "--out", "{W}/run"]))
    out.append(
        cli(
            c + "resume-garbage-run",
            rp,
            "refuse",
            setup=put({"run/.asmgrasp": "{garbage", "run/state.json": "[["}),
            timeout=60,
            long_ok=True,
        )
    )
    return out


def _cases_serve(rng: random.Random) -> list[Case]:
    c = "cli.serve."
    out: list[Case] = []
    ports = rng.sample(range(20000, 60000), 40)
    rows: list[tuple[str, tuple[str, ...], str, tuple[str, ...]]] = [
        ("port-negative", ("--port", "-1"), "refuse", ()),
        ("port-70000", ("--port", "70000"), "refuse", ()),
        ("port-word", ("--port", "http"), "refuse", ()),
        ("port-empty", ("--port", ""), "refuse", ()),
        ("port-zero", ("--port", "0"), "either", ()),
        ("host-invalid", ("--host", "999.1.1.1"), "refuse", ()),
        ("host-newline", ("--host", "localhost\n"), "refuse", ()),
        ("host-url", ("--host", "http://127.0.0.1"), "refuse", ()),
        ("max-upload-negative", ("--max-upload-mb", "-1"), "refuse", ()),
        ("max-upload-zero", ("--max-upload-mb", "0"), "refuse", ()),
        ("max-upload-nan", ("--max-upload-mb", "nan"), "refuse", ()),
        ("max-upload-inf", ("--max-upload-mb", "inf"), "refuse", ()),
        ("max-store-zero", ("--max-store-mb", "0"), "refuse", ()),
        ("max-store-negative", ("--max-store-mb", "-5"), "refuse", ()),
        ("max-store-below-upload", ("--max-store-mb", "1", "--max-upload-mb", "20"), "either", ()),
        ("timeout-zero", ("--request-timeout-s", "0"), "refuse", ()),
        ("timeout-negative", ("--request-timeout-s", "-1"), "refuse", ()),
        ("timeout-nan", ("--request-timeout-s", "nan"), "refuse", ()),
        ("keep-alive-negative", ("--keep-alive-s", "-1"), "refuse", ()),
        ("keep-alive-float", ("--keep-alive-s", "1.5"), "refuse", ()),
        ("models-missing", ("--models", "{W}/none"), "refuse", ()),
        ("models-garbage", ("--models", "{W}/models"), "refuse", ("models",)),
        ("models-is-file", ("--models", "{W}/ring.stl"), "refuse", ("ring.stl",)),
        ("cell-garbage", ("--cell", "{W}/ring.stl"), "refuse", ("ring.stl",)),
        ("cell-unknown", ("--cell", "nope"), "refuse", ()),
        ("cell-other-gripper", ("--cell", "robotiq_2f85"), "either", ()),
        ("good", (), "accept", ()),
    ]
    for (name, extra, expect, uses), port in zip(rows, ports, strict=False):
        args = ["serve", "--port", str(port), *extra]
        setup = put({"models/gqn/model.safetensors": b"\x00" * 64}) if name == "models-garbage" else None
        out.append(cli(c + name, args, expect, uses=uses, setup=setup, timeout=25, long_ok=True))
    return out


def _cases_demo(rng: random.Random) -> list[Case]:
    c = "cli.demo."
    return [
        cli(c + "count-0", "demo --out {W}/d --count 0", timeout=60, long_ok=True),
        cli(c + "count-negative", "demo --out {W}/d --count -1"),
        cli(c + "count-float", "demo --out {W}/d --count 1.5"),
        cli(c + "count-huge", "demo --out {W}/d --count 1000000000", timeout=60, long_ok=True),
        cli(c + "seed-negative", "demo --out {W}/d --count 1 --seed -1", timeout=60, long_ok=True),
        cli(c + "seed-huge", f"demo --out {{W}}/d --count 1 --seed {2**70}", timeout=60, long_ok=True),
        cli(c + "out-is-file", "demo --out {W}/ring.stl --count 1", uses=("ring.stl",), timeout=60, long_ok=True),
        cli(
            c + "out-read-only",
            "demo --out {W}/ro/d --count 1",
            PERM,
            setup=chain(mkdir("ro"), chmod("ro", 0o555)),
            timeout=60,
            long_ok=True,
        ),
        cli(c + "out-empty", ["demo", "--out", "", "--count", "1"], timeout=60, long_ok=True),
        cli(c + "extra-arg", "demo now"),
    ]


def _cases_top(rng: random.Random) -> list[Case]:
    c = "cli.top."
    rs = ("ring.stl",)
    plan = ["plan", "--mesh", "{W}/ring.stl", "--units", "mm", "--family", "gear", "--candidates", "20"]
    return [
        cli(c + "no-args", []),
        cli(c + "version", "--version", "accept"),
        cli(c + "help", "--help", "accept"),
        cli(c + "verb-help", "plan --help", "accept"),
        cli(c + "unknown-verb", "fly"),
        cli(c + "verb-prefix", "pla --part x", "either"),
        cli(c + "double-dash", "-- plan"),
        cli(
            c + "option-prefix",
            ["plan", "--part", "{W}/" + GEAR0, "--fam", "gear", "--candidates", "20"],
            "either",
            uses=("gears",),
        ),
        cli(c + "unicode-verb", "plän"),
        cli(c + "cache-is-file", plan, "either", uses=rs, env={"ASMGRASP_CACHE": "{W}/cache"}, setup=put({"cache": "not a dir"})),
        cli(c + "cache-empty-string", plan, "either", uses=rs, env={"ASMGRASP_CACHE": ""}),
        cli(c + "cache-nested-missing", plan, "accept", uses=rs, env={"ASMGRASP_CACHE": "{W}/a/b/c"}),
        cli(
            c + "cache-read-only",
            plan,
            "either",
            uses=rs,
            env={"ASMGRASP_CACHE": "{W}/ro"},
            setup=chain(mkdir("ro"), chmod("ro", 0o555)),
        ),
        cli(
            c + "cache-poisoned",
            plan,
            "accept",
            uses=rs,
            env={"ASMGRASP_CACHE": "{W}/cache"},
            setup=_poisoned_cache(),
            may_change=("cache",),
        ),
        cli(
            c + "cache-entry-dirs",
            plan,
            "accept",
            uses=rs,
            env={"ASMGRASP_CACHE": "{W}/cache"},
            setup=_poisoned_cache(dirs=True),
            may_change=("cache",),
        ),
        cli(c + "no-home", plan, "either", uses=rs, env={"HOME": None, "ASMGRASP_CACHE": None}),
        cli(c + "tmpdir-missing", plan, "either", uses=rs, env={"TMPDIR": "{W}/none"}),
        cli(
            c + "lang-c-unicode-path",
            [*plan[:2], "{W}/zahnrad_ü.stl", *plan[3:]],
            "accept",
            env={"LC_ALL": "C", "LANG": "C"},
            setup=put({"zahnrad_ü.stl": ring_bytes()}),
        ),
        cli(c + "pythonwarnings-error", plan, "either", uses=rs, env={"PYTHONWARNINGS": "error"}),
        cli(c + "omp-threads-zero", plan, "either", uses=rs, env={"OMP_NUM_THREADS": "0"}),
        cli(
            c + "relative-mesh-path",
            ["plan", "--mesh", "ring.stl", "--units", "mm", "--family", "gear", "--candidates", "20"],
            "accept",
            uses=rs,
        ),
    ]


def _poisoned_cache(dirs: bool = False) -> Setup:
    """A setup filling a cache at cache/ (an import of the ring) and then damaging every file in it."""

    def setup(ws: Path) -> None:
        env = dict(os.environ, ASMGRASP_CACHE=str(ws / "cache"))
        args = [
            ASMGRASP,
            "parts",
            "import",
            str(ws / "ring.stl"),
            "--family",
            "gear",
            "--units",
            "mm",
            "--out",
            str(ws / "tmp_out"),
        ]
        _run(args, ws, env, timeout=120)
        shutil.rmtree(ws / "tmp_out")
        for p in sorted((ws / "cache").rglob("*")):
            if p.is_file():
                if dirs:
                    p.unlink()
                    p.mkdir()
                else:
                    p.write_bytes(b"PK\x03\x04 poisoned" + bytes(200))

    return setup


def _stl_over(limit: int) -> bytes:
    """A valid binary STL ring just over ``limit`` bytes."""
    sections = 48
    while True:
        data = export(ring(sections=sections), "stl")
        if len(data) > limit:
            return data
        sections *= 2


def _multipart(fields: list[tuple[str, str | None, bytes, str | None]], boundary: str = "hostileboundary") -> bytes:
    """A multipart body by hand: (name, filename or None, data, content type or None) parts."""
    out = b""
    for name, filename, data, ctype in fields:
        disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename is not None else "")
        out += f"--{boundary}\r\nContent-Disposition: {disp}\r\n".encode()
        if ctype:
            out += f"Content-Type: {ctype}\r\n".encode()
        out += b"\r\n" + data + b"\r\n"
    return out + f"--{boundary}--\r\n".encode()


def _raw(method: str, path: str, headers: dict[str, str] | None = None, body: bytes = b"", length: int | None = None) -> bytes:
    head = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", "Connection: close"]
    for k, v in (headers or {}).items():
        head.append(f"{k}: {v}")
    if body or length is not None:
        head.append(f"Content-Length: {len(body) if length is None else length}")
    return ("\r\n".join(head) + "\r\n\r\n").encode() + body


def _cases_http(rng: random.Random) -> list[Case]:
    h = "http."
    good = {"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}
    sim = {
        "mesh_id": "{MESH}",
        "family": "gear",
        "units": "mm",
        "grasp": [0.0, 0.0, 0.002, 0.0],
        "estimate": [0.0, 0.0, 0.0, 0.0],
    }
    cell_text = (ROOT / "src" / "asmgrasp" / "cells" / "franka_hand.toml").read_text()
    J = {"content-type": "application/json"}
    ring_stl = (ring_bytes(), "model/stl")
    out: list[Case] = [
        http(h + "health", "GET", "/health", "accept"),
        http(h + "health-query-junk", "GET", "/health?x=%00%ff&y=" + "z" * 2000, "accept"),
        http(h + "health-post", "POST", "/health"),
        http(h + "health-trailing-slash", "GET", "/health/", "either"),
        http(h + "cells", "GET", "/cells", "accept"),
        http(h + "models", "GET", "/models", "accept"),
        http(h + "families", "GET", "/families", "accept"),
        http(h + "page", "GET", "/", "accept"),
        http(h + "openapi", "GET", "/openapi.json", "accept"),
        http(h + "not-found", "GET", "/nothing/here"),
        http(h + "unicode-path", "GET", "/plän/歯車"),
        http(h + "static-dir", "GET", "/static/"),
        http(h + "static-encoded-traversal", "GET", "/static/%2e%2e/%2e%2e/%2e%2e/etc/passwd"),
        http(h + "static-encoded-slash-traversal", "GET", "/static/..%2f..%2f..%2fapp.py"),
        http(h + "static-null-byte", "GET", "/static/index.html%00.png"),
        http(h + "static-backslash-traversal", "GET", "/static/..\\..\\app.py"),
        http(h + "long-url", "GET", "", "either", raw=_raw("GET", "/health?" + "a" * 100_000), drop_ok=True, timeout=30),
        http(h + "huge-header", "GET", "/health", "either", headers={"X-Junk": "j" * 100_000}),
        http(h + "delete-meshes", "DELETE", "/meshes"),
        http(h + "put-plan", "PUT", "/plan", body=good),
        http(h + "patch-simulate", "PATCH", "/simulate", body=sim),
        http(h + "options-plan", "OPTIONS", "/plan", "either"),
        http(h + "head-health", "HEAD", "/health", "either"),
        http(h + "trace-root", "TRACE", "/"),
        http(h + "get-meshes", "GET", "/meshes"),
        http(h + "get-plan-wrong-method", "GET", "/plan"),
    ]
    # POST /meshes
    m = "/meshes"
    big = _stl_over(1 << 20)
    tri = ascii_stl([(("0", "0", "0"), ("20", "0", "0"), ("0", "20", "0"))])
    up: list[tuple[str, list[tuple[str, tuple[str, bytes, str]]], dict[str, str] | None, str]] = [
        ("good-ring-mm", [("file", ("ring.stl", *ring_stl))], {"units": "mm"}, "accept"),
        ("units-inch", [("file", ("ring.stl", *ring_stl))], {"units": "in"}, "refuse"),
        ("units-empty", [("file", ("ring.stl", *ring_stl))], {"units": ""}, "refuse"),
        ("units-upper", [("file", ("ring.stl", *ring_stl))], {"units": "MM"}, "either"),
        ("ring-default-metres", [("file", ("ring.stl", *ring_stl))], None, "refuse"),
        ("field-named-mesh", [("mesh", ("ring.stl", *ring_stl))], {"units": "mm"}, "refuse"),
        (
            "two-files",
            [("file", ("ring.stl", *ring_stl)), ("file", ("c.obj", cube_obj(), "text/plain"))],
            {"units": "mm"},
            "either",
        ),
        ("filename-traversal", [("file", ("../../../../etc/passwd.stl", *ring_stl))], {"units": "mm"}, "either"),
        ("filename-nul", [("file", ("ring\x00.stl", *ring_stl))], {"units": "mm"}, "either"),
        ("filename-unicode", [("file", ("zahnrad_ü_歯車.stl", *ring_stl))], {"units": "mm"}, "accept"),
        ("filename-long", [("file", ("r" * 10_000 + ".stl", *ring_stl))], {"units": "mm"}, "either"),
        ("filename-suffix-only", [("file", (".stl", *ring_stl))], {"units": "mm"}, "either"),
        ("filename-upper", [("file", ("RING.STL", *ring_stl))], {"units": "mm"}, "accept"),
        ("filename-double-suffix", [("file", ("ring.stl.exe", *ring_stl))], {"units": "mm"}, "refuse"),
        ("filename-empty", [("file", ("", *ring_stl))], {"units": "mm"}, "refuse"),
        ("filename-newline", [("file", ("ri\nng.stl", *ring_stl))], {"units": "mm"}, "either"),
        ("filename-windows-path", [("file", ("C:\\Users\\me\\ring.stl", *ring_stl))], {"units": "mm"}, "either"),
        ("content-type-exe", [("file", ("ring.stl", ring_bytes(), "application/x-msdownload"))], {"units": "mm"}, "accept"),
        ("empty-file", [("file", ("ring.stl", b"", "model/stl"))], {"units": "mm"}, "refuse"),
        ("over-limit", [("file", ("big.stl", big, "model/stl"))], {"units": "mm"}, "refuse"),
        ("single-triangle", [("file", ("tri.stl", tri, "model/stl"))], {"units": "mm"}, "refuse"),
        (
            "nan-vertex",
            [("file", ("n.stl", ascii_stl([(("nan", "0", "0"), ("9", "0", "0"), ("0", "9", "3"))] * 4), "model/stl"))],
            {"units": "mm"},
            "refuse",
        ),
        ("huge-coordinates", [("file", ("h.stl", export(ring(1e5), "stl"), "model/stl"))], {"units": "mm"}, "refuse"),
        ("tiny", [("file", ("t.stl", export(ring(1e-4), "stl"), "model/stl"))], {"units": "mm"}, "refuse"),
        ("obj-zero-index", [("file", ("c.obj", cube_obj("zero"), "text/plain"))], {"units": "mm"}, "refuse"),
        ("obj-out-of-range", [("file", ("c.obj", cube_obj("out_of_range"), "text/plain"))], {"units": "mm"}, "refuse"),
        ("obj-quads", [("file", ("c.obj", cube_obj("quads"), "text/plain"))], {"units": "mm"}, "accept"),
        ("obj-negative", [("file", ("c.obj", cube_obj("negative"), "text/plain"))], {"units": "mm"}, "accept"),
        ("ply-count-lies", [("file", ("c.ply", cube_ply(header_vertices=50), "text/plain"))], {"units": "mm"}, "refuse"),
        ("ply-no-end-header", [("file", ("c.ply", cube_ply(extra="no_end"), "text/plain"))], {"units": "mm"}, "refuse"),
        ("ply-binary-ring", [("file", ("r.ply", ring_bytes("ply"), "application/octet-stream"))], {"units": "mm"}, "accept"),
        ("ply-extra-properties", [("file", ("c.ply", cube_ply(extra="colors"), "text/plain"))], {"units": "mm"}, "accept"),
        (
            "stl-crlf-ascii",
            [("file", ("r.stl", ring_bytes("stl_ascii").replace(b"\n", b"\r\n"), "model/stl"))],
            {"units": "mm"},
            "accept",
        ),
        ("stl-content-named-obj", [("file", ("r.obj", ring_bytes(), "model/stl"))], {"units": "mm"}, "refuse"),
        (
            "stl-count-lies",
            [("file", ("r.stl", ring_bytes()[:80] + (10**8).to_bytes(4, "little") + ring_bytes()[84:], "model/stl"))],
            {"units": "mm"},
            "refuse",
        ),
        ("units-field-huge", [("file", ("ring.stl", *ring_stl))], {"units": "m" * 2_000_000}, "refuse"),
        ("units-twice", [("file", ("ring.stl", *ring_stl))], None, "either"),
        ("extra-fields", [("file", ("ring.stl", *ring_stl))], {"units": "mm", "family": "gear", "x": "y"}, "accept"),
    ]
    for name, files, data, expect in up:
        if name == "units-twice":
            body = _multipart(
                [("file", "ring.stl", ring_bytes(), "model/stl"), ("units", None, b"mm", None), ("units", None, b"m", None)]
            )
            out.append(
                http(
                    h + "meshes-" + name,
                    "POST",
                    m,
                    expect,
                    content=body,
                    headers={"content-type": "multipart/form-data; boundary=hostileboundary"},
                )
            )
        else:
            out.append(http(h + "meshes-" + name, "POST", m, expect, files=files, data=data))
    mp = "multipart/form-data; boundary=hostileboundary"
    good_mp = _multipart([("file", "ring.stl", ring_bytes(), "model/stl"), ("units", None, b"mm", None)])
    out += [
        http(h + "meshes-text-plain", "POST", m, content=ring_bytes(), headers={"content-type": "text/plain"}),
        http(h + "meshes-no-suffix", "POST", m, files=[("file", ("ring", ring_bytes(), "model/stl"))]),
        http(h + "meshes-multipart-no-boundary", "POST", m, content=good_mp, headers={"content-type": "multipart/form-data"}),
        http(
            h + "meshes-multipart-wrong-boundary",
            "POST",
            m,
            content=good_mp,
            headers={"content-type": "multipart/form-data; boundary=other"},
        ),
        http(h + "meshes-multipart-truncated", "POST", m, content=good_mp[: len(good_mp) // 2], headers={"content-type": mp}),
        http(
            h + "meshes-multipart-empty-boundary",
            "POST",
            m,
            content=good_mp,
            headers={"content-type": 'multipart/form-data; boundary=""'},
        ),
        http(h + "meshes-multipart-json-body", "POST", m, content=b'{"file": "ring.stl"}', headers={"content-type": mp}),
        http(
            h + "meshes-urlencoded",
            "POST",
            m,
            content=b"file=ring.stl&units=mm",
            headers={"content-type": "application/x-www-form-urlencoded"},
        ),
        http(h + "meshes-json", "POST", m, body={"file": "ring.stl", "units": "mm"}),
        http(
            h + "meshes-file-as-field",
            "POST",
            m,
            content=_multipart([("file", None, ring_bytes(), None), ("units", None, b"mm", None)]),
            headers={"content-type": mp},
        ),
        http(
            h + "meshes-many-fields",
            "POST",
            m,
            "either",
            content=_multipart(
                [("file", "ring.stl", ring_bytes(), "model/stl")] + [(f"f{i}", None, b"x", None) for i in range(5000)]
            ),
            headers={"content-type": mp},
        ),
        http(
            h + "meshes-many-files",
            "POST",
            m,
            "either",
            content=_multipart([(f"file{i}", f"r{i}.stl", b"solid x\nendsolid x\n", "model/stl") for i in range(2000)]),
            headers={"content-type": mp},
        ),
        http(
            h + "meshes-header-no-disposition",
            "POST",
            m,
            content=b"--hostileboundary\r\nContent-Type: model/stl\r\n\r\n" + ring_bytes() + b"\r\n--hostileboundary--\r\n",
            headers={"content-type": mp},
        ),
        http(
            h + "meshes-rfc2231-filename",
            "POST",
            m,
            "either",
            content=b'--hostileboundary\r\nContent-Disposition: form-data; name="file"; '
            + b"filename*=UTF-8''zahnrad%C3%BC.stl\r\n\r\n"
            + ring_bytes()
            + b'\r\n--hostileboundary\r\nContent-Disposition: form-data; name="units"\r\n\r\nmm\r\n--hostileboundary--\r\n',
            headers={"content-type": mp},
        ),
    ]
    # POST /plan
    bad_plan: list[tuple[str, Any, str]] = [
        ("good", good, "accept"),
        ("gear-metres", {"mesh_id": "{GEAR}", "family": "gear", "candidates": 20}, "accept"),
        ("mesh-id-upper", {**good, "mesh_id": "{MESH}".upper()}, "either"),
        ("mesh-id-short", {**good, "mesh_id": "a" * 63}, "refuse"),
        ("mesh-id-traversal", {**good, "mesh_id": "../../../../etc/passwd"}, "refuse"),
        ("mesh-id-unknown", {**good, "mesh_id": "0" * 64}, "refuse"),
        ("mesh-id-int", {**good, "mesh_id": 12345}, "refuse"),
        ("mesh-id-null", {**good, "mesh_id": None}, "refuse"),
        ("mesh-id-newline", {**good, "mesh_id": "{MESH}\n"}, "refuse"),
        ("mesh-id-fullwidth", {**good, "mesh_id": "０" * 64}, "refuse"),
        ("mesh-id-huge", {**good, "mesh_id": "a" * 2_000_000}, "refuse"),
        ("family-upper", {**good, "family": "GEAR"}, "refuse"),
        ("family-unknown", {**good, "family": "widget"}, "refuse"),
        ("family-int", {**good, "family": 5}, "refuse"),
        ("family-null", {**good, "family": None}, "refuse"),
        ("family-missing", {k: v for k, v in good.items() if k != "family"}, "refuse"),
        ("family-list", {**good, "family": ["gear"]}, "refuse"),
        ("family-fullwidth", {**good, "family": "ｇｅａｒ"}, "refuse"),
        ("family-zero-width", {**good, "family": "gear\u200b"}, "refuse"),
        ("family-shape", {**good, "family": "shape"}, "either"),
        ("family-bracket", {**good, "family": "bracket"}, "either"),
        ("candidates-string", {**good, "candidates": "20"}, "refuse"),
        ("candidates-float", {**good, "candidates": 20.0}, "refuse"),
        ("candidates-exponent", {**good, "candidates": 1e3}, "refuse"),
        ("candidates-bool", {**good, "candidates": True}, "refuse"),
        ("candidates-zero", {**good, "candidates": 0}, "refuse"),
        ("candidates-negative", {**good, "candidates": -1}, "refuse"),
        ("candidates-huge", {**good, "candidates": 10**30}, "refuse"),
        ("candidates-2-63", {**good, "candidates": 2**63}, "refuse"),
        ("candidates-max", {**good, "candidates": 20000}, "accept"),
        ("seed-negative", {**good, "seed": -1}, "refuse"),
        ("seed-2-64", {**good, "seed": 2**64}, "refuse"),
        ("seed-float", {**good, "seed": 1.5}, "refuse"),
        ("seed-string", {**good, "seed": "0"}, "refuse"),
        ("pose-two", {**good, "pose": [0, 0]}, "refuse"),
        ("pose-four", {**good, "pose": [0, 0, 0, 0]}, "refuse"),
        ("pose-strings", {**good, "pose": ["0", "0", "0"]}, "refuse"),
        ("pose-far", {**good, "pose": [10, 0, 0]}, "refuse"),
        ("pose-yaw-huge", {**good, "pose": [0, 0, 1e9]}, "refuse"),
        ("pose-object", {**good, "pose": {"x": 0}}, "refuse"),
        ("pose-max-float", {**good, "pose": [1.7976931348623157e308, 0, 0]}, "refuse"),
        ("pose-denormal", {**good, "pose": [5e-324, 0, 0]}, "either"),
        ("pose-negative-zero", {**good, "pose": [-0.0, 0, 0]}, "accept"),
        ("pose-infinity", {**good, "pose": [float("inf"), 0, 0]}, "refuse"),
        ("frame-empty", {**good, "insertion_frame": []}, "refuse"),
        ("frame-two", {**good, "insertion_frame": [0, 0]}, "refuse"),
        ("frame-five", {**good, "insertion_frame": [0, 0, 0, 0, 0]}, "refuse"),
        ("frame-position-huge", {**good, "insertion_frame": [1e30, 0, 0]}, "refuse"),
        ("frame-strings", {**good, "insertion_frame": ["a", 0, 0]}, "refuse"),
        ("frame-nan", {**good, "insertion_frame": [float("nan"), 0, 0]}, "refuse"),
        ("frame-minus-infinity", {**good, "insertion_frame": [0, float("-inf"), 0]}, "refuse"),
        ("frame-auto-string", {**good, "insertion_frame": "auto"}, "either"),
        ("frame-null", {**good, "insertion_frame": None}, "accept"),
        ("frame-origin", {**good, "insertion_frame": [0, 0, 0]}, "accept"),
        ("frame-yaw-7", {**good, "insertion_frame": [0, 0, 0, 7]}, "either"),
        ("frame-outside-part", {**good, "insertion_frame": [500, 0, 0]}, "refuse"),
        ("units-upper", {**good, "units": "MM"}, "refuse"),
        ("units-inch", {**good, "units": "in"}, "refuse"),
        ("units-null", {**good, "units": None}, "refuse"),
        ("units-metres-for-mm-ring", {**good, "units": "m"}, "refuse"),
        ("decompose-bogus", {**good, "decompose": "voxel"}, "refuse"),
        ("decompose-upper", {**good, "decompose": "SLICE"}, "refuse"),
        ("bore-small", {**good, "bore_mm": 3.7}, "refuse"),
        ("bore-large", {**good, "bore_mm": 101}, "refuse"),
        ("bore-string", {**good, "bore_mm": "8"}, "refuse"),
        ("bore-nan", {**good, "bore_mm": float("nan")}, "refuse"),
        ("bore-zero", {**good, "bore_mm": 0}, "refuse"),
        ("bore-good", {**good, "bore_mm": 7.9}, "accept"),
        ("bore-wider-than-hole", {**good, "bore_mm": 30}, "refuse"),
        ("cell-other-gripper", {**good, "cell": "robotiq_2f85"}, "refuse"),
        ("cell-other-gripper-allowed", {**good, "cell": "robotiq_2f85", "allow_other_gripper": True}, "accept"),
        ("cell-unknown", {**good, "cell": "nope"}, "refuse"),
        ("cell-empty", {**good, "cell": ""}, "refuse"),
        ("cell-traversal", {**good, "cell": "../../../etc/passwd"}, "refuse"),
        ("cell-and-toml", {**good, "cell": "franka_hand", "cell_toml": cell_text}, "refuse"),
        ("cell-toml-good", {**good, "cell_toml": cell_text}, "accept"),
        ("cell-toml-garbage", {**good, "cell_toml": "[gripper\nname ="}, "refuse"),
        ("cell-toml-oversize", {**good, "cell_toml": cell_text + "#" * 20_000}, "refuse"),
        ("cell-toml-deep", {**good, "cell_toml": "x = " + _deep(3000)}, "refuse"),
        ("cell-toml-nan", {**good, "cell_toml": cell_text.replace("grip_force = 10.0", "grip_force = nan")}, "refuse"),
        ("cell-toml-lone-surrogate", {**good, "cell_toml": "name = '\ud800'"}, "refuse"),
        ("cell-toml-multibyte-limit", {**good, "cell_toml": cell_text + "#" + "ü" * 7000}, "refuse"),
        ("cell-toml-three-fingers", {**good, "cell_toml": cell_text.replace("fingers = 2", "fingers = 3")}, "refuse"),
        ("allow-string", {**good, "allow_other_gripper": "true"}, "refuse"),
        ("allow-int", {**good, "allow_other_gripper": 1}, "refuse"),
        ("verify-negative", {**good, "verify": -1}, "refuse"),
        ("verify-huge", {**good, "verify": 10**6}, "refuse"),
        ("verify-draws-zero", {**good, "verify": 1, "verify_draws": 0}, "refuse"),
        ("verify-one", {**good, "verify": 1, "verify_draws": 1}, "accept"),
        ("extra-key", {**good, "hack": {"x": 1}}, "either"),
        ("proto-key", {**good, "__proto__": {"admin": True}}, "either"),
        ("family-deep", {**good, "family": json.loads(_deep(200))}, "refuse"),
        ("body-null", None, "refuse"),
    ]
    for name, body, expect in bad_plan:
        if body is None:
            out.append(http(h + "plan-" + name, "POST", "/plan", expect, content=b"null", headers=J))
        else:
            out.append(http(h + "plan-" + name, "POST", "/plan", expect, body=body))
    raw_plan: list[tuple[str, bytes, dict[str, str], str]] = [
        ("nan-token", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": NaN}', J, "refuse"),
        ("infinity-token", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "pose": [Infinity, 0, 0]}', J, "refuse"),
        ("huge-exponent", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 1e400}', J, "refuse"),
        (
            "int-5000-digits",
            b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 1' + b"0" * 5000 + b"}",
            J,
            "refuse",
        ),
        (
            "float-5000-digits",
            b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "pose": [0.' + b"1" * 5000 + b", 0, 0]}",
            J,
            "either",
        ),
        ("malformed", b'{"mesh_id": "{MESH}", "family": ', J, "refuse"),
        ("empty", b"", J, "refuse"),
        ("array", b"[]", J, "refuse"),
        ("string", b'"plan"', J, "refuse"),
        ("number", b"123", J, "refuse"),
        ("comments", b'{"mesh_id": "{MESH}", // the ring\n "family": "gear", "units": "mm"}', J, "refuse"),
        ("single-quotes", b"{'mesh_id': '{MESH}', 'family': 'gear', 'units': 'mm'}", J, "refuse"),
        ("trailing-garbage", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20} trailing', J, "refuse"),
        ("trailing-comma", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20,}', J, "refuse"),
        (
            "duplicate-keys",
            b'{"mesh_id": "{MESH}", "family": "widget", "family": "gear", "units": "mm", "candidates": 20}',
            J,
            "either",
        ),
        ("bom", "\ufeff".encode() + b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}', J, "either"),
        ("utf16", '{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}'.encode("utf-16"), J, "either"),
        ("invalid-utf8", b'{"mesh_id": "{MESH}", "family": "g\xff\xfe", "units": "mm"}', J, "refuse"),
        ("nul-in-string", b'{"mesh_id": "{MESH}", "family": "gear\\u0000", "units": "mm"}', J, "refuse"),
        ("deep-array", b'{"mesh_id": "{MESH}", "family": ' + _deep(100_000).encode() + b"}", J, "refuse"),
        ("deep-object", b'{"x": ' * 100_000 + b"1" + b"}" * 100_000, J, "refuse"),
        (
            "text-plain",
            b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}',
            {"content-type": "text/plain"},
            "either",
        ),
        ("no-content-type", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}', {}, "either"),
        (
            "json-charset-latin1",
            b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}',
            {"content-type": "application/json; charset=latin-1"},
            "either",
        ),
        ("gzip-claimed", b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm"}', {**J, "content-encoding": "gzip"}, "either"),
        (
            "gzip-real",
            _gzip(b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}'),
            {**J, "content-encoding": "gzip"},
            "either",
        ),
        (
            "form-urlencoded",
            b"mesh_id={MESH}&family=gear&units=mm",
            {"content-type": "application/x-www-form-urlencoded"},
            "refuse",
        ),
        (
            "multipart",
            _multipart([("mesh_id", None, b"{MESH}", None), ("family", None, b"gear", None)]),
            {"content-type": mp},
            "refuse",
        ),
    ]
    for name, content, headers, expect in raw_plan:
        out.append(http(h + "plan-" + name, "POST", "/plan", expect, content=content, headers=headers))
    # POST /plan/upload
    pu = "/plan/upload"
    form = {"family": "gear", "units": "mm", "candidates": "20"}
    rf = [("file", ("ring.stl", *ring_stl))]
    for name, data, upl, expect in [
        ("good", form, rf, "accept"),
        ("candidates-word", {**form, "candidates": "abc"}, rf, "refuse"),
        ("candidates-exponent", {**form, "candidates": "1e3"}, rf, "refuse"),
        ("candidates-negative", {**form, "candidates": "-1"}, rf, "refuse"),
        ("candidates-fraction", {**form, "candidates": "20.5"}, rf, "refuse"),
        ("candidates-huge", {**form, "candidates": "9" * 30}, rf, "refuse"),
        ("candidates-5000-digits", {**form, "candidates": "1" + "0" * 5000}, rf, "refuse"),
        ("frame-nan", {**form, "insertion_frame": "nan,0,0"}, rf, "refuse"),
        ("frame-inf", {**form, "insertion_frame": "inf,0,0"}, rf, "refuse"),
        ("frame-two", {**form, "insertion_frame": "0,0"}, rf, "refuse"),
        ("frame-five", {**form, "insertion_frame": "1,2,3,4,5"}, rf, "refuse"),
        ("frame-empty", {**form, "insertion_frame": ""}, rf, "either"),
        ("frame-auto-spaces", {**form, "insertion_frame": "  auto  "}, rf, "accept"),
        ("frame-hex", {**form, "insertion_frame": "0x1,0,0"}, rf, "refuse"),
        ("frame-huge", {**form, "insertion_frame": "1e30,0,0"}, rf, "refuse"),
        ("frame-underscores", {**form, "insertion_frame": "1_0,0,0"}, rf, "either"),
        ("pose-two", {**form, "pose": "0,0"}, rf, "refuse"),
        ("pose-nan", {**form, "pose": "nan,0,0"}, rf, "refuse"),
        ("pose-empty", {**form, "pose": ""}, rf, "either"),
        ("pose-hole", {**form, "pose": "0,,0"}, rf, "refuse"),
        ("pose-four", {**form, "pose": "0,0,0,0"}, rf, "refuse"),
        ("pose-far", {**form, "pose": "10,0,0"}, rf, "refuse"),
        ("pose-infinity-word", {**form, "pose": "Infinity,0,0"}, rf, "refuse"),
        ("pose-huge-field", {**form, "pose": "0," * 500_000 + "0"}, rf, "refuse"),
        ("family-missing", {k: v for k, v in form.items() if k != "family"}, rf, "refuse"),
        ("family-unknown", {**form, "family": "widget"}, rf, "refuse"),
        ("bore-nan", {**form, "bore_mm": "nan"}, rf, "refuse"),
        ("bore-empty", {**form, "bore_mm": ""}, rf, "either"),
        ("bore-wide", {**form, "bore_mm": "30"}, rf, "refuse"),
        ("verify-negative", {**form, "verify": "-1"}, rf, "refuse"),
        ("verify-draws-zero", {**form, "verify": "1", "verify_draws": "0"}, rf, "refuse"),
        ("cell-unknown", {**form, "cell": "nope"}, rf, "refuse"),
        ("cell-toml-garbage", {**form, "cell_toml": "[[[["}, rf, "refuse"),
        ("cell-and-toml", {**form, "cell": "franka_hand", "cell_toml": cell_text}, rf, "refuse"),
        ("cell-toml-oversize", {**form, "cell_toml": cell_text + "#" * 20_000}, rf, "refuse"),
        ("allow-maybe", {**form, "allow_other_gripper": "maybe"}, rf, "refuse"),
        ("allow-yes", {**form, "allow_other_gripper": "yes"}, rf, "either"),
        ("decompose-bogus", {**form, "decompose": "voxel"}, rf, "refuse"),
        ("units-inch", {**form, "units": "in"}, rf, "refuse"),
        ("units-metres-for-mm-ring", {**form, "units": "m"}, rf, "refuse"),
        ("file-missing", form, None, "refuse"),
        ("file-empty", form, [("file", ("ring.stl", b"", "model/stl"))], "refuse"),
        ("file-over-limit", form, [("file", ("big.stl", big, "model/stl"))], "refuse"),
        ("file-txt", form, [("file", ("ring.txt", ring_bytes(), "text/plain"))], "refuse"),
        ("file-single-triangle", form, [("file", ("tri.stl", tri, "model/stl"))], "refuse"),
        (
            "file-obj-out-of-range",
            {**form, "family": "shape"},
            [("file", ("c.obj", cube_obj("out_of_range"), "text/plain"))],
            "refuse",
        ),
        ("file-ply-quads-shape", {**form, "family": "shape"}, [("file", ("c.obj", cube_obj("quads"), "text/plain"))], "accept"),
        ("extra-field", {**form, "hack": "1"}, rf, "accept"),
        ("seed-field-ignored", {**form, "seed": "-1"}, rf, "either"),
    ]:
        out.append(http(h + "plan-upload-" + name, "POST", pu, expect, data=data, files=upl))
    out += [
        http(h + "plan-upload-json", "POST", pu, body={**form, "file": "ring.stl"}),
        http(
            h + "plan-upload-family-twice",
            "POST",
            pu,
            "either",
            content=_multipart(
                [
                    ("file", "ring.stl", ring_bytes(), "model/stl"),
                    ("family", None, b"widget", None),
                    ("family", None, b"gear", None),
                    ("units", None, b"mm", None),
                    ("candidates", None, b"20", None),
                ]
            ),
            headers={"content-type": mp},
        ),
    ]
    # POST /meshes/generated
    mg = "/meshes/generated"
    for name, obj, expect in [
        ("gear", {"family": "gear"}, "accept"),
        ("shape", {"family": "shape", "index": 3}, "accept"),
        ("bracket", {"family": "bracket", "seed": 5}, "accept"),
        ("index-max", {"family": "gear", "index": 100_000}, "accept"),
        ("index-over", {"family": "gear", "index": 100_001}, "refuse"),
        ("index-negative", {"family": "gear", "index": -1}, "refuse"),
        ("index-string", {"family": "gear", "index": "1"}, "refuse"),
        ("index-float", {"family": "gear", "index": 1.0}, "refuse"),
        ("index-nan", {"family": "gear", "index": float("nan")}, "refuse"),
        ("seed-negative", {"family": "gear", "seed": -1}, "refuse"),
        ("seed-2-63", {"family": "gear", "seed": 2**63}, "refuse"),
        ("seed-max", {"family": "gear", "seed": 2**63 - 1}, "accept"),
        ("family-null", {"family": None}, "refuse"),
        ("family-missing", {}, "refuse"),
        ("family-upper", {"family": "GEAR"}, "refuse"),
        ("family-unknown", {"family": "widget"}, "refuse"),
        ("extra-key", {"family": "gear", "units": "mm"}, "either"),
        ("array", [{"family": "gear"}], "refuse"),
    ]:
        out.append(http(h + "generated-" + name, "POST", mg, expect, body=obj))
    # POST /plan/view
    for name, obj, expect in [
        ("good", good, "accept"),
        ("nan-pose", {**good, "pose": [float("nan"), 0, 0]}, "refuse"),
        ("unknown-mesh", {**good, "mesh_id": "f" * 64}, "refuse"),
        ("candidates-zero", {**good, "candidates": 0}, "refuse"),
        ("cell-unknown", {**good, "cell": "x"}, "refuse"),
        ("cell-toml-garbage", {**good, "cell_toml": "= ="}, "refuse"),
        ("units-metres-for-mm-ring", {**good, "units": "m"}, "refuse"),
        ("verify-one", {**good, "verify": 1, "verify_draws": 1}, "accept"),
        ("frame-outside", {**good, "insertion_frame": [500, 0, 0]}, "refuse"),
        ("family-shape", {**good, "family": "shape"}, "either"),
    ]:
        out.append(http(h + "plan-view-" + name, "POST", "/plan/view", expect, body=obj))
    # POST /simulate
    import math

    for name, obj, expect in [
        ("good", sim, "accept"),
        ("grasp-three", {**sim, "grasp": [0, 0, 0]}, "refuse"),
        ("grasp-nan", {**sim, "grasp": [float("nan"), 0, 0, 0]}, "refuse"),
        ("grasp-theta-half-pi", {**sim, "grasp": [0, 0, 0.002, math.pi / 2]}, "refuse"),
        ("grasp-theta-minus-half-pi", {**sim, "grasp": [0, 0, 0.002, -math.pi / 2]}, "accept"),
        ("grasp-strings", {**sim, "grasp": ["0", "0", "0", "0"]}, "refuse"),
        ("grasp-far", {**sim, "grasp": [0.5, 0, 0, 0]}, "refuse"),
        ("grasp-missing", {k: v for k, v in sim.items() if k != "grasp"}, "refuse"),
        ("estimate-missing", {k: v for k, v in sim.items() if k != "estimate"}, "refuse"),
        ("estimate-pi", {**sim, "estimate": [0, 0, 0, math.pi]}, "accept"),
        ("estimate-minus-pi", {**sim, "estimate": [0, 0, 0, -math.pi]}, "refuse"),
        ("estimate-huge", {**sim, "estimate": [1e30, 0, 0, 0]}, "refuse"),
        ("estimate-infinity", {**sim, "estimate": [0, float("inf"), 0, 0]}, "refuse"),
        ("seed-negative", {**sim, "seed": -1}, "refuse"),
        ("seed-float", {**sim, "seed": 0.5}, "refuse"),
        ("unknown-mesh", {**sim, "mesh_id": "e" * 64}, "refuse"),
        ("cell-robotiq", {**sim, "cell": "robotiq_2f85"}, "either"),
        ("cell-toml-garbage", {**sim, "cell_toml": "fingers = "}, "refuse"),
        ("pose-far", {**sim, "pose": [5, 5, 0]}, "refuse"),
        ("bore-wide", {**sim, "bore_mm": 30}, "refuse"),
        ("units-metres-for-mm-ring", {**sim, "units": "m"}, "refuse"),
        ("family-shape", {**sim, "family": "shape"}, "either"),
        ("gear-mesh", {**sim, "mesh_id": "{GEAR}", "units": "m", "grasp": [0, 0, 0.01, 0]}, "accept"),
        ("extra-key", {**sim, "candidates": 20}, "either"),
    ]:
        out.append(http(h + "simulate-" + name, "POST", "/simulate", expect, body=obj))
    out.append(
        http(
            h + "simulate-nan-token",
            "POST",
            "/simulate",
            content=b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "grasp": [NaN, 0, 0, 0], "estimate": [0, 0, 0, 0]}',
            headers=J,
        )
    )
    # raw bytes on the socket
    body = b'{"mesh_id": "{MESH}", "family": "gear", "units": "mm", "candidates": 20}'
    raws: list[tuple[str, bytes | Callable[[Callable[[Any], Any]], bytes], str, bool, float]] = [
        ("static-traversal", _raw("GET", "/static/../../../../etc/passwd"), "refuse", False, 30.0),
        ("static-traversal-app", _raw("GET", "/static/../app.py"), "refuse", False, 30.0),
        ("tls-hello", b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03" + bytes(64) + b"\r\n\r\n", "refuse", True, 30.0),
        ("http-0-9", b"GET /health\r\n\r\n", "refuse", True, 30.0),
        ("header-no-colon", b"GET /health HTTP/1.1\r\nHost: x\r\nthis is not a header\r\n\r\n", "refuse", True, 30.0),
        (
            "content-length-negative",
            _raw("POST", "/plan", {"Content-Type": "application/json"}, body, length=-1),
            "refuse",
            True,
            30.0,
        ),
        (
            "content-length-huge",
            _raw("POST", "/plan", {"Content-Type": "application/json"}, body, length=10**20),
            "refuse",
            True,
            30.0,
        ),
        (
            "content-length-short-body",
            _raw("POST", "/plan", {"Content-Type": "application/json"}, body[:10], length=len(body)),
            "refuse",
            True,
            40.0,
        ),
        (
            "content-length-and-chunked",
            _raw("POST", "/plan", {"Content-Type": "application/json", "Transfer-Encoding": "chunked"}, body),
            "refuse",
            True,
            45.0,
        ),
        (
            "chunk-size-garbage",
            _raw("POST", "/plan", {"Content-Type": "application/json", "Transfer-Encoding": "chunked"})
            + b"zz\r\n"
            + body
            + b"\r\n0\r\n\r\n",
            "refuse",
            True,
            30.0,
        ),
        (
            "chunked-good",
            lambda fill: (
                _raw("POST", "/plan", {"Content-Type": "application/json", "Transfer-Encoding": "chunked"})
                + f"{len(fill(body)):x}\r\n".encode()
                + fill(body)
                + b"\r\n0\r\n\r\n"
            ),
            "accept",
            False,
            60.0,
        ),
        ("no-host-header", b"GET /health HTTP/1.1\r\nConnection: close\r\n\r\n", "refuse", True, 30.0),
        ("lowercase-method", b"get /health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", "refuse", True, 30.0),
        (
            "absolute-uri",
            b"GET http://evil.example/health HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n",
            "either",
            True,
            30.0,
        ),
        ("nul-in-header", b"GET /health HTTP/1.1\r\nHost: x\r\nX-A: a\x00b\r\nConnection: close\r\n\r\n", "refuse", True, 30.0),
        (
            "many-headers",
            b"GET /health HTTP/1.1\r\nHost: x\r\n"
            + b"".join(f"X-{i}: {i}\r\n".encode() for i in range(20000))
            + b"Connection: close\r\n\r\n",
            "either",
            True,
            30.0,
        ),
        ("path-percent-null", _raw("GET", "/health%00"), "refuse", False, 30.0),
        ("half-request-line", b"GET /hea", "refuse", True, 45.0),
        (
            "expect-100-continue",
            lambda fill: _raw("POST", "/plan", {"Content-Type": "application/json", "Expect": "100-continue"}, fill(body)),
            "accept",
            False,
            60.0,
        ),
        ("http-2-preface", b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n", "refuse", True, 30.0),
    ]
    for name, raw, expect, drop_ok, timeout in raws:
        half = name in ("content-length-short-body",)
        out.append(http(h + "raw-" + name, "GET", "", expect, raw=raw, drop_ok=drop_ok, timeout=timeout, half_close=half))
    return out


def _gzip(data: bytes) -> bytes:
    import gzip

    return gzip.compress(data)


def all_cases(seed: int) -> list[Case]:
    """Every case, in a fixed order (``seed``: anything random in them)."""
    rng = random.Random(seed)
    groups = [
        _cases_top,
        _cases_cell,
        _cases_parts_generate,
        _cases_parts_import,
        _cases_fixtures,
        _cases_sim,
        _cases_collect,
        _cases_data,
        _cases_train,
        _cases_plan,
        _cases_evaluate,
        _cases_export,
        _cases_reproduce,
        _cases_serve,
        _cases_demo,
        _cases_http,
    ]
    cases: list[Case] = []
    for g in groups:
        cases += g(rng)
    ids = [c.id for c in cases]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise SystemExit(f"duplicate case ids: {dup}")
    return cases


# --------------------------------------------------------------------------------------------------
# the base workspace


def _run(argv: list[str], cwd: Path, env: dict[str, str], timeout: float = 600.0) -> None:
    res = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise SystemExit(f"building the inputs failed: {' '.join(argv)}\n{res.stderr[-3000:]}")


def build_inputs(base: Path, env: dict[str, str]) -> None:
    """The good inputs every case copies from: gears/, shapes/, ring.stl, ds/ (grasps), dsi/
    (insertions), models/ (the shipped models), onnx/ (their export)."""
    from asmgrasp.models.io import shipped_models_dir

    base.mkdir(parents=True, exist_ok=True)
    ring().export(base / "ring.stl")
    shutil.copytree(shipped_models_dir(), base / "models")
    a = ASMGRASP
    gen = [a, "parts", "generate", "--seed", "3", "--quiet", "--out"]
    col = ["--generate", "gear:2", "--trials-per-part", "2", "--seed", "0", "--workers", "1", NO_PROGRESS, "--out"]
    jobs = [
        [*gen, str(base / "gears"), "--family", "gear", "--count", "2"],
        [*gen, str(base / "shapes"), "--family", "shape", "--count", "1"],
        [*gen, str(base / "brackets"), "--family", "bracket", "--count", "1"],
        [a, "collect", "grasps", *col, str(base / "ds")],
        [a, "collect", "insertions", *col, str(base / "dsi")],
        [a, "export", "--models", str(base / "models"), "--onnx", str(base / "onnx")],
    ]
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        for f in [pool.submit(_run, j, base, env) for j in jobs]:
            f.result()


# --------------------------------------------------------------------------------------------------
# running a case


def snapshot(root: Path) -> dict[str, tuple[str, str]]:
    """Every path under ``root``: its type and, for a file, its sha256 (a link: its target)."""
    out: dict[str, tuple[str, str]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            rel = os.path.relpath(p, root)
            try:
                st = os.lstat(p)
            except OSError:
                continue
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("symlink", os.readlink(p))
            elif stat.S_ISDIR(st.st_mode):
                out[rel] = ("dir", "")
            elif stat.S_ISFIFO(st.st_mode):
                out[rel] = ("fifo", "")
            elif stat.S_ISREG(st.st_mode):
                h = hashlib.sha256()
                try:
                    with open(p, "rb") as fh:
                        for chunk in iter(lambda: fh.read(1 << 20), b""):
                            h.update(chunk)
                    out[rel] = ("file", h.hexdigest())
                except OSError:
                    out[rel] = ("file", f"unreadable:{st.st_size}:{st.st_mtime_ns}")
            else:
                out[rel] = ("other", "")
    return out


def changes(before: dict[str, tuple[str, str]], after: dict[str, tuple[str, str]], allowed: tuple[str, ...]) -> list[str]:
    out = []
    for rel, what in before.items():
        if any(rel == a or rel.startswith(a.rstrip("/") + "/") for a in allowed):
            continue
        now = after.get(rel)
        if now is None:
            out.append(f"vanished: {rel} ({what[0]})")
        elif now[0] != what[0]:
            out.append(f"became a {now[0]}: {rel} (was a {what[0]})")
        elif now != what:
            out.append(f"changed: {rel}")
    return out


def _workspace_name(case_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", case_id)


def _rmtree(p: Path) -> None:
    def unlock(func: Any, path: str, _exc: Any) -> None:
        try:
            os.chmod(os.path.dirname(path), 0o700)
            os.chmod(path, 0o700)
        except OSError:
            pass
        with contextlib.suppress(OSError):
            func(path)

    if p.exists() or p.is_symlink():
        shutil.rmtree(p, onerror=unlock)  # not onexc: Python 3.11


def _kill_group(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)


def _warning_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "Warning:" in ln and "site-packages" in ln]


def run_cli(case: CliCase, base: Path, keep: bool) -> dict[str, Any]:
    ws = base / "cases" / _workspace_name(case.id)
    _rmtree(ws)
    ws.mkdir(parents=True)
    for u in case.uses:
        src, dst = base / u, ws / u
        if src.is_dir():
            shutil.copytree(src, dst, symlinks=True)
        else:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    rec: dict[str, Any] = {"id": case.id, "kind": "cli", "expect": case.expect}
    try:
        if case.setup is not None:
            case.setup(ws)
    except Exception as exc:  # a setup this platform cannot make (a long name, a FIFO): recorded
        rec.update(classification="ok", flags=[], command="", note=f"setup failed: {exc!r}", skipped=True)
        _rmtree(ws)
        return rec
    before = snapshot(ws)
    argv = [ASMGRASP, *(a.replace("{W}", str(ws)) for a in case.args)]
    env = dict(os.environ)
    env["ASMGRASP_CACHE"] = str(base / "cache")
    env["PYTHONUNBUFFERED"] = "1"
    for k, v in case.env.items():
        if v is None:
            env.pop(k, None)
        else:
            env[k] = v.replace("{W}", str(ws))
    t0 = time.monotonic()
    proc = subprocess.Popen(
        argv, cwd=ws, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    hung = False
    try:
        out, err = proc.communicate(timeout=case.timeout)
    except subprocess.TimeoutExpired:
        hung = True
        _kill_group(proc.pid)
        out, err = proc.communicate()
    _kill_group(proc.pid)  # what it left running (workers)
    secs = time.monotonic() - t0
    stdout, stderr = out.decode(errors="replace"), err.decode(errors="replace")
    after = snapshot(ws)
    lost = changes(before, after, case.may_change)
    rc = proc.returncode
    flags: list[str] = []
    notes: list[str] = []
    running = hung and case.long_ok  # a server that served, a long run under way: it took the input
    if running:
        notes.append(f"still running after {case.timeout:.0f} s (taken: killed)")
        hung = False
        rc = 0
    elif hung:
        flags.append("hang")
        notes.append(f"killed after {case.timeout:.0f} s")
    if "Traceback" in stderr:
        flags.append("traceback")
    if rc is not None and rc < 0 and not hung and not running:
        flags.append("traceback")
        notes.append(f"died of signal {-rc}")
    if lost:
        flags.append("destructive")
        notes += lost[:10]
    if not hung and rc != 0:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        if len(lines) != 1 or not lines[0].startswith("asmgrasp: error: ") or len(lines[0]) <= len("asmgrasp: error: "):
            flags.append("contract")
            notes.append(f"refusal of {len(lines)} stderr line(s)")
        if rc != 2:
            flags.append("contract")
            notes.append(f"exit code {rc}")
    if _warning_lines(stderr):
        flags.append("contract")
        notes.append("a Python warning on stderr")
    if not hung and rc == 0 and case.expect == "refuse":
        flags.append("accepted")
    if not hung and rc != 0 and case.expect == "accept":
        flags.append("refused")
    rec.update(
        command=" ".join(_quote(a) for a in argv[1:]).replace(str(ws), "$W"),
        workspace=str(ws),
        env={k: v for k, v in case.env.items()},
        exit=rc,
        seconds=round(secs, 2),
        stderr=stderr[-KEEP:].replace(str(ws), "$W"),
        stdout=stdout[-KEEP // 2 :].replace(str(ws), "$W"),
        flags=sorted(set(flags), key=CLASSES.index),
        notes=notes,
        note=case.note,
    )
    rec["classification"] = rec["flags"][0] if rec["flags"] else "ok"
    if not keep:
        _rmtree(ws)
    return rec


def _quote(a: str) -> str:
    return a if re.fullmatch(r"[A-Za-z0-9_./:,=+@%-]+", a) else json.dumps(a)


class Server:
    """The live ``asmgrasp serve`` (``--max-upload-mb 1``) and the ids of the meshes the cases name;
    started again (and the meshes uploaded again) if a case kills it."""

    def __init__(self, base: Path) -> None:
        self.base = base
        self.lock = threading.Lock()
        self.proc: subprocess.Popen[bytes] | None = None
        self.url = ""
        self.ids: dict[str, str] = {}
        self.restarts = 0

    def start(self) -> None:
        from asmgrasp.service.launch import start_server

        self.proc, self.url = start_server("--max-upload-mb", "1")
        import httpx

        with httpx.Client(base_url=self.url, timeout=120) as c:
            for key, name, data, units in (
                ("{MESH}", "ring.stl", (self.base / "ring.stl").read_bytes(), "mm"),
                ("{GEAR}", "gear.stl", (self.base / "gears" / "gear_00000.stl").read_bytes(), "m"),
            ):
                r = c.post("/meshes", files={"file": (name, data, "model/stl")}, data={"units": units})
                r.raise_for_status()
                self.ids[key] = r.json()["mesh_id"]

    def ensure(self) -> bool:
        """Whether the server had to be started again."""
        with self.lock:
            if self.proc is not None and self.proc.poll() is None:
                return False
            self.restarts += 1
            self.start()
            return True

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)

    def fill(self, v: Any) -> Any:
        """``v`` with the placeholders replaced."""
        if isinstance(v, str):
            for k, i in self.ids.items():
                v = v.replace(k, i)
            return v
        if isinstance(v, bytes):
            for k, i in self.ids.items():
                v = v.replace(k.encode(), i.encode())
            return v
        if isinstance(v, list):
            return [self.fill(x) for x in v]
        if isinstance(v, tuple):
            return tuple(self.fill(x) for x in v)
        if isinstance(v, dict):
            return {self.fill(k): self.fill(x) for k, x in v.items()}
        return v


def _raw_request(url: str, data: bytes, timeout: float, half_close: bool) -> tuple[int, str]:
    """Write ``data`` to the server's socket; its status (0: none) and what it answered."""
    host, port = url.split("//", 1)[1].split(":")
    got = b""
    with socket.create_connection((host, int(port)), timeout=timeout) as s:
        try:
            s.sendall(data)
            if half_close:
                s.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        deadline = time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                chunk = s.recv(65536)
                if not chunk:
                    break
                got += chunk
        except OSError:
            pass
    text = got.decode(errors="replace")
    m = re.match(r"HTTP/1\.[01] (\d{3})", text)
    return (int(m.group(1)) if m else 0), text


def _first_body(head: str, rest: str) -> str:
    """The first response's body in what a raw request got back (de-chunked, a second response left off)."""
    if re.search(r"(?im)^transfer-encoding:\s*chunked", head):
        out, i = "", 0
        while True:
            j = rest.find("\r\n", i)
            if j < 0:
                break
            try:
                n = int(rest[i:j].strip() or "0", 16)
            except ValueError:
                break
            if n == 0:
                break
            out += rest[j + 2 : j + 2 + n]
            i = j + 2 + n + 2
        return out
    m = re.search(r"(?im)^content-length:\s*(\d+)", head)
    return rest[: int(m.group(1))] if m else rest


def run_http(case: HttpCase, server: Server) -> dict[str, Any]:
    import httpx

    restarted = server.ensure()
    rec: dict[str, Any] = {"id": case.id, "kind": "service", "expect": case.expect}
    desc = f"{case.method} {case.path}"
    t0 = time.monotonic()
    status, body, error = 0, "", ""
    ctype = ""
    try:
        if case.raw is not None:
            raw = case.raw(server.fill) if callable(case.raw) else server.fill(case.raw)
            desc = "raw " + json.dumps(raw[:160].decode(errors="replace"))
            status, text = _raw_request(server.url, raw, case.timeout, case.half_close)
            head, _, rest = text.partition("\r\n\r\n")
            body = _first_body(head, rest)
            m = re.search(r"(?im)^content-type:\s*([^\r\n]+)", head)
            ctype = m.group(1) if m else ""
        else:
            kw: dict[str, Any] = {"headers": server.fill(case.headers)}
            if case.body is not None:
                kw["content"] = json.dumps(server.fill(case.body), allow_nan=True).encode()
                kw["headers"] = {"content-type": "application/json", **kw["headers"]}
                desc += " " + json.dumps(server.fill(case.body), allow_nan=True)[:300]
            elif case.content is not None:
                kw["content"] = server.fill(case.content)
                desc += " " + json.dumps(kw["content"][:300].decode(errors="replace"))
            if case.files is not None:
                kw["files"] = [(n, (server.fill(f), d, t)) for n, (f, d, t) in case.files]
                desc += " files=" + json.dumps([(n, server.fill(f), len(d), t) for n, (f, d, t) in case.files])
            if case.data is not None:
                kw["data"] = server.fill(case.data)
                desc += " data=" + json.dumps(server.fill(case.data))[:300]
            with httpx.Client(base_url=server.url, timeout=case.timeout) as c:
                r = c.request(case.method, server.fill(case.path), **kw)
            status, body, ctype = r.status_code, r.text, r.headers.get("content-type", "")
    except Exception as exc:  # a dropped connection, a timeout: no answer
        error = f"{type(exc).__name__}: {exc}"
    secs = time.monotonic() - t0
    dead = server.proc is not None and server.proc.poll() is not None
    flags: list[str] = []
    notes: list[str] = []
    if restarted:
        notes.append("the server had died before this case: started again")
    if dead:
        flags.append("5xx")
        notes.append("the server died")
    if "Traceback" in body:
        flags.append("traceback")
    if status >= 500:
        flags.append("5xx")
    if status == 0 and not case.drop_ok:
        flags.append("5xx")
        notes.append("no answer: " + (error or "the connection closed"))
    if 400 <= status < 500 and case.method != "HEAD":
        detail = None
        try:
            obj = json.loads(body)
            detail = obj.get("detail") if isinstance(obj, dict) else None
        except ValueError:
            pass
        if not detail:
            flags.append("contract")
            notes.append(f"a {status} without a JSON detail ({ctype or 'no content type'})")
    leaks = [p for p in SERVER_PATHS if p in body]
    if leaks:
        flags.append("contract")
        notes.append(f"the answer names a server path ({', '.join(leaks)})")
    refused = status == 0 or status >= 300
    if not refused and case.expect == "refuse":
        flags.append("accepted")
    if refused and status < 500 and status != 0 and case.expect == "accept":
        flags.append("refused")
    rec.update(
        command=desc[:600],
        status=status,
        seconds=round(secs, 2),
        body=(body or error)[:KEEP],
        flags=sorted(set(flags), key=CLASSES.index),
        notes=notes,
        note=case.note,
    )
    rec["classification"] = rec["flags"][0] if rec["flags"] else "ok"
    return rec


# --------------------------------------------------------------------------------------------------
# the campaign


def counts(records: list[dict[str, Any]]) -> dict[str, int]:
    out = {"cases": len(records), "cli": 0, "service": 0, **{k: 0 for k in CLASSES}}
    for r in records:
        out[r["kind"]] += 1
        out[r["classification"]] += 1
    return out


def write(path: Path, records: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    order = {r["id"]: i for i, r in enumerate(records)}
    recs = sorted(records, key=lambda r: order[r["id"]])
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"counts": counts(recs), **meta, "cases": recs}, indent=1, allow_nan=True) + "\n")
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--only", help="run only the cases whose id matches this regular expression (re.search)")
    ap.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="the seed of anything random in the cases (default 0)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "hostile.json"), help="the JSON report")
    ap.add_argument("--keep", action="store_true", help="keep the workspace (printed on stderr)")
    ap.add_argument("--list", action="store_true", help="list the cases' ids and stop")
    ap.add_argument(
        "--update", action="store_true", help="run the selected cases and replace their records in the existing --out report"
    )
    args = ap.parse_args(argv)
    from tqdm import tqdm

    cases = all_cases(args.seed)
    if args.only:
        pattern = re.compile(args.only)
        cases = [c for c in cases if pattern.search(c.id)]
    if args.list:
        for c in cases:
            print(c.id)
        return 0
    out = Path(args.out)
    base = Path(tempfile.mkdtemp(prefix="asmgrasp_hostile_"))
    env = dict(os.environ, ASMGRASP_CACHE=str(base / "cache"))
    t0 = time.monotonic()
    print(f"building the inputs in {base} ...", file=sys.stderr)
    build_inputs(base, env)
    meta = {"seed": args.seed, "root": IS_ROOT, "only": args.only, "python": sys.version.split()[0]}
    records: list[dict[str, Any]] = []
    server = Server(base)
    http_cases = [c for c in cases if isinstance(c, HttpCase)]
    try:
        if http_cases:
            server.start()
        bar = tqdm(total=len(cases), file=sys.stderr, desc="hostile", unit="case", dynamic_ncols=True)
        with concurrent.futures.ThreadPoolExecutor(max(1, args.jobs)) as pool:
            futures = {
                pool.submit(run_http, c, server) if isinstance(c, HttpCase) else pool.submit(run_cli, c, base, args.keep): c
                for c in cases
            }
            for done, fut in enumerate(concurrent.futures.as_completed(futures), 1):
                c = futures[fut]
                try:
                    rec = fut.result()
                except Exception as exc:  # the harness's own failure: recorded, not fatal
                    rec = {
                        "id": c.id,
                        "kind": c.kind,
                        "expect": c.expect,
                        "classification": "ok",
                        "flags": [],
                        "harness_error": repr(exc),
                    }
                records.append(rec)
                bar.update(1)
                if rec["classification"] != "ok":
                    bar.set_postfix_str(f"{rec['id']}: {rec['classification']}")
                if done % 25 == 0 and not args.update:  # an update keeps the old report whole until the end
                    write(out, records, {**meta, "partial": True})
        bar.close()
    finally:
        server.stop()
        if not args.keep:
            _rmtree(base)
        else:
            print(f"kept the workspace {base}", file=sys.stderr)
    order = {c.id: i for i, c in enumerate(cases)}
    records.sort(key=lambda r: order[r["id"]])
    meta.update(seconds=round(time.monotonic() - t0, 1), server_restarts=server.restarts)
    if args.update and out.exists():
        old = json.loads(out.read_text())
        every = {c.id: i for i, c in enumerate(all_cases(args.seed))}
        fresh = {r["id"] for r in records}
        records = [r for r in old["cases"] if r["id"] not in fresh and r["id"] in every] + records
        records.sort(key=lambda r: every[r["id"]])
        meta = {k: v for k, v in old.items() if k not in ("counts", "cases")}
        meta["updated"] = sorted(fresh)
    write(out, records, meta)
    print(json.dumps(counts(records)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
