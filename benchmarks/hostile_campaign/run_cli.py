"""A command-line case run and judged: ``asmgrasp ARGS`` in the case's own workspace and process group
under its timeout, classified by the first of :data:`~.report.CLASSES` that applies (a hang, a
traceback, a path of the workspace changed, a refusal not exactly one ``asmgrasp: error:`` line with
exit code 2, a Python warning, acceptance where a refusal was expected, or the reverse)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

from .cases import CliCase
from .paths import ASMGRASP
from .report import CLASSES, KEEP
from .steps import copy_path, run_setup
from .workspace import changes, rmtree, snapshot, workspace_name


def kill_group(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)


def warning_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if "Warning:" in ln and "site-packages" in ln]


def workspace(case: Any, base: Path, kind: str, command: str) -> tuple[Path, dict[str, Any], bool]:
    """A case's fresh workspace (the inputs it uses copied, its setup run) and its record; whether
    the setup failed (a setup this platform cannot make, a long name, a FIFO: recorded, skipped)."""
    ws = base / "cases" / workspace_name(case.id)
    rmtree(ws)
    ws.mkdir(parents=True)
    for u in case.uses:
        copy_path(base / u, ws / u)
    rec: dict[str, Any] = {"id": case.id, "kind": kind, "expect": case.expect}
    try:
        if case.setup is not None:
            run_setup(ws, case.setup)
    except Exception as exc:
        rec.update(classification="ok", flags=[], command=command, note=f"setup failed: {exc!r}", skipped=True)
        rmtree(ws)
        return ws, rec, True
    return ws, rec, False


def bounded(argv: list[str], ws: Path, env: dict[str, str], timeout: float) -> tuple[bytes, bytes, bool, float, int]:
    """Run ``argv`` in ``ws`` within ``timeout`` s (its process group killed after, and on a hang):
    stdout, stderr, whether it hung, the seconds, the exit status."""
    t0 = time.monotonic()
    proc = subprocess.Popen(
        argv, cwd=ws, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    hung = False
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        hung = True
        kill_group(proc.pid)
        out, err = proc.communicate()
    kill_group(proc.pid)  # what it left running (workers)
    return out, err, hung, time.monotonic() - t0, proc.returncode


def run_cli(case: CliCase, base: Path, keep: bool) -> dict[str, Any]:
    ws, rec, skipped = workspace(case, base, "cli", "")
    if skipped:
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
    out, err, hung, secs, rc = bounded(argv, ws, env, case.timeout)
    stdout, stderr = out.decode(errors="replace"), err.decode(errors="replace")
    after = snapshot(ws)
    lost = changes(before, after, case.may_change)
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
    if warning_lines(stderr):
        flags.append("contract")
        notes.append("a Python warning on stderr")
    if not hung and rc == 0 and case.expect == "refuse":
        flags.append("accepted")
    if not hung and rc != 0 and case.expect == "accept":
        flags.append("refused")
    rec.update(
        command=" ".join(quote(a) for a in argv[1:]).replace(str(ws), "$W"),
        workspace=str(ws),
        env={k: v for k, v in case.env.items()},
        exit=rc,
        seconds=round(secs, 2),
        stderr=stderr[-KEEP:].replace(str(ws), "$W"),
        stdout=stdout[-KEEP // 2 :].replace(str(ws), "$W"),
    )
    return settle(rec, flags, notes, case.note, ws, keep)


def settle(rec: dict[str, Any], flags: list[str], notes: list[str], note: str, ws: Path, keep: bool) -> dict[str, Any]:
    """A case's record finished: its flags (worst first), notes and classification (its worst flag,
    or ok); its workspace removed unless ``keep``."""
    rec.update(flags=sorted(set(flags), key=CLASSES.index), notes=notes, note=note)
    rec["classification"] = rec["flags"][0] if rec["flags"] else "ok"
    if not keep:
        rmtree(ws)
    return rec


def quote(a: str) -> str:
    return a if re.fullmatch(r"[A-Za-z0-9_./:,=+@%-]+", a) else json.dumps(a)
