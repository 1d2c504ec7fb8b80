"""The campaign's workspace: the good inputs built once (every case copies what it uses from them),
and what a case may not do to its own copy (a path changed, retyped or gone)."""

from __future__ import annotations

import concurrent.futures
import contextlib
import hashlib
import os
import re
import shutil
import stat
from pathlib import Path
from typing import Any

from .meshes import ring_mesh
from .paths import ASMGRASP, NO_PROGRESS
from .steps import run_tool


def build_inputs(base: Path, env: dict[str, str]) -> None:
    """The good inputs every case copies from: gears/, shapes/, ring.stl, ds/ (grasps), dsi/
    (insertions), models/ (the shipped models), onnx/ (their export)."""
    from asmgrasp.models.io import shipped_models_dir

    base.mkdir(parents=True, exist_ok=True)
    ring_mesh().export(base / "ring.stl")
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
        for f in [pool.submit(run_tool, j, base, env) for j in jobs]:
            f.result()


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


def workspace_name(case_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", case_id)


def rmtree(p: Path) -> None:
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
