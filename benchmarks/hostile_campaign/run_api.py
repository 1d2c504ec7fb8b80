"""An API case run and judged: its Python (:class:`.cases.ApiCase`) in a fresh interpreter, in the
case's own workspace and process group under its timeout, classified by the first of
:data:`~.report.CLASSES` that applies: a hang; a ``traceback`` (the interpreter died, or an
exception escaped that is not the API's refusal: not an ``AsmgraspError``, ``TypeError``,
``ValueError`` or ``OSError``, e.g. an ``AttributeError``); a path of the workspace changed
(``destructive``); ``contract`` (a refusal raised inside a library, not asmgrasp's own code, i.e.
in numpy's words; a message empty or of several lines; a Python warning on stderr); acceptance
where a refusal was expected, or the reverse."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .cases import ApiCase
from .paths import PYTHON
from .report import KEEP
from .run_cli import bounded, settle, warning_lines, workspace
from .workspace import changes, rmtree, snapshot, workspace_name

HARNESS = str(Path(__file__).with_name("api_harness.py"))
#: What may raise a clean refusal from the API (AsmgraspError's subclasses are ValueErrors or named here).
CLEAN = ("input_error", "value_or_type", "os_error")


def run_api(case: ApiCase, base: Path, keep: bool) -> dict[str, Any]:
    ws, rec, skipped = workspace(case, base, "api", case.code)
    if skipped:
        return rec
    spec = base / "cases" / (workspace_name(case.id) + ".case.json")
    result = base / "cases" / (workspace_name(case.id) + ".result.json")
    spec.write_text(json.dumps({k: v for k, v in asdict(case).items() if k in ("prep", "code")}))
    result.unlink(missing_ok=True)
    before = snapshot(ws)
    env = dict(os.environ, ASMGRASP_CACHE=str(base / "cache"), PYTHONUNBUFFERED="1")
    _, err, hung, secs, rc = bounded([PYTHON, HARNESS, str(spec), str(result)], ws, env, case.timeout)
    stderr = err.decode(errors="replace")
    lost = changes(before, snapshot(ws), case.may_change)
    got: dict[str, Any] = {}
    if result.exists():
        try:
            got = json.loads(result.read_text())
        except ValueError:
            got = {}
    flags: list[str] = []
    notes: list[str] = []
    if "prep_failed" in got:
        rec.update(classification="ok", flags=[], command=case.code, note=f"prep failed: {got['prep_failed']}", skipped=True)
        if not keep:
            rmtree(ws)
        return rec
    if hung:
        flags.append("hang")
        notes.append(f"killed after {case.timeout:.0f} s")
    elif not got:
        flags.append("traceback")
        notes.append(f"the interpreter ended without an answer (exit {rc})")
    raised = got.get("raised")
    message = str(got.get("message", ""))
    if raised:
        if not any(got.get(k) for k in CLEAN):
            flags.append("traceback")
            notes.append(f"{raised} escaped: {message[:300]}")
        else:
            last = str(got.get("last_frame", ""))
            if "site-packages" in last and "asmgrasp" not in last:
                flags.append("contract")
                notes.append(f"{raised} raised inside a library ({last.split('site-packages/')[-1]}): {message[:200]}")
            lines = [ln for ln in message.splitlines() if ln.strip()]
            if len(lines) != 1:
                flags.append("contract")
                notes.append(f"a message of {len(lines)} line(s)")
    if lost:
        flags.append("destructive")
        notes += lost[:10]
    if warning_lines(stderr):
        flags.append("contract")
        notes.append("a Python warning on stderr")
    if not hung and got and not raised and case.expect == "refuse":
        flags.append("accepted")
    if not hung and raised and case.expect == "accept":
        flags.append("refused")
    rec.update(
        command=(case.prep + "\n" if case.prep else "") + case.code,
        workspace=str(ws),
        raised=raised,
        message=message[:KEEP],
        result=got.get("result"),
        seconds=round(secs, 2),
        stderr=stderr[-KEEP:].replace(str(ws), "$W"),
        trace=str(got.get("trace", ""))[-KEEP:].replace(str(ws), "$W"),
    )
    if not keep:
        spec.unlink(missing_ok=True)
        result.unlink(missing_ok=True)
    return settle(rec, flags, notes, case.note, ws, keep)
