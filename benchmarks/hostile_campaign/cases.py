"""The campaign's cases: read from the data files of ``benchmarks/hostile_cases/`` (every ``*.json``
there, in the order of their names; each ``{"about": ..., "cases": [...]}``), checked, and made into
:class:`CliCase` and :class:`HttpCase` (the value language and the named builders:
:mod:`.builders`).

A case's ``expect`` is what counts as clean: ``refuse`` (exactly one stderr line ``asmgrasp: error:
...`` and exit code 2; over HTTP a 4xx with a JSON ``detail``), ``accept`` (exit 0, a 2xx), ``either``,
or ``refuse-unless-root`` (a permission the superuser is not stopped by).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from . import bodies, meshes, scene_files, steps  # noqa: F401  (their builders register themselves)
from .builders import BUILDERS, JSON_EDITS, ON_REQUEST, STEPS, TEXT_EDITS, Resolver, names_used
from .paths import CASES, PERM

EXPECT = ("refuse", "accept", "either", "refuse-unless-root")


@dataclass
class CliCase:
    """``asmgrasp ARGS`` in a fresh workspace holding ``uses`` (copied from the base workspace) and
    what the ``setup`` steps make; ``{W}`` in an argument or an environment value is the workspace."""

    id: str
    args: list[str]
    expect: str
    uses: tuple[str, ...] = ()
    setup: list[list[Any]] | None = None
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
    concurrent: int = 1  # the request sent this many times at once (a 503 with Retry-After among them: the queue's refusal)
    timeout: float = 120.0
    note: str = ""
    kind: str = "service"


@dataclass
class ApiCase:
    """Python run in a fresh interpreter (``api_harness.py``) in a workspace holding ``uses`` and
    what the ``setup`` steps make: ``prep`` first (what the case needs: a part, a plan; its failure
    skips the case), then ``code``, the hostile call, judged by what it raised (names in scope:
    ``api``, ``np``, ``W`` the workspace, ``Path``, ``gear()``, ``peg()``, ``task()``)."""

    id: str
    code: str
    expect: str
    prep: str = ""
    uses: tuple[str, ...] = ()
    setup: list[list[Any]] | None = None
    timeout: float = 120.0
    may_change: tuple[str, ...] = ()
    note: str = ""
    kind: str = "api"


Case = CliCase | HttpCase | ApiCase
_FIELDS = {
    "cli": {f.name for f in fields(CliCase)} - {"kind"},
    "http": {f.name for f in fields(HttpCase)} - {"kind"},
    "api": {f.name for f in fields(ApiCase)} - {"kind"},
}


def case_files(folder: Path = CASES) -> list[Path]:
    return sorted(folder.glob("*.json"))


def load_raw(folder: Path = CASES) -> list[dict[str, Any]]:
    """Every case as its file writes it, in order (each with ``"file"``: the file's name)."""
    out = []
    for path in case_files(folder):
        for c in json.loads(path.read_text())["cases"]:
            out.append({**c, "file": path.name})
    return out


def _kind(c: dict[str, Any]) -> str:
    return str(c.get("id", "")).split(".", 1)[0]


def names_of(c: dict[str, Any]) -> list[tuple[str, str]]:
    """Every (table, name) the case refers to."""
    found = list(names_used({k: v for k, v in c.items() if k != "setup"}))
    for s in c.get("setup") or []:
        found.append(("step", s[0]))
        if s[0] == "edit_json":
            found.append(("json_edit", s[2]))
        if s[0] == "edit_text":
            found.append(("text_edit", s[2]))
        found += names_used(s[1:])
    return found


TABLES: dict[str, dict[str, Any]] = {
    "builder": BUILDERS,
    "on_request": ON_REQUEST,
    "step": STEPS,
    "json_edit": JSON_EDITS,
    "text_edit": TEXT_EDITS,
}


def problems(raw: list[dict[str, Any]]) -> list[str]:
    """What is wrong with the cases: an id twice, a kind, field or expectation unknown, a name no
    builder, step or edit has."""
    out, seen = [], set()
    for c in raw:
        cid, where = c.get("id"), f"{c.get('file')}: {c.get('id')}"
        if cid in seen:
            out.append(f"{where}: the id stands twice")
        seen.add(cid)
        kind = _kind(c)
        if kind not in _FIELDS:
            out.append(f"{where}: an id starts cli., http. or api.")
            continue
        unknown = set(c) - _FIELDS[kind] - {"file"}
        if unknown:
            out.append(f"{where}: unknown fields {sorted(unknown)}")
        if c.get("expect") not in EXPECT:
            out.append(f"{where}: expect is one of {', '.join(EXPECT)}")
        for table, name in names_of(c):
            if table == "tag":
                out.append(f"{where}: unknown tag {name}")
            elif name not in TABLES[table]:
                out.append(f"{where}: no {table.replace('_', ' ')} named {name!r}")
    return out


def build(raw: list[dict[str, Any]], seed: int) -> list[Case]:
    """The cases made from their files' values (``seed``: the random ones, drawn in order)."""
    resolve = Resolver(seed)
    out: list[Case] = []
    for c in raw:
        kw = {k: resolve(v) for k, v in c.items() if k != "file"}
        if kw["expect"] == "refuse-unless-root":
            kw["expect"] = PERM
        if _kind(c) in ("cli", "api"):
            for k in ("uses", "may_change"):
                if k in kw:
                    kw[k] = tuple(kw[k])
            out.append(CliCase(**kw) if _kind(c) == "cli" else ApiCase(**kw))
        else:
            if kw.get("files") is not None:
                kw["files"] = [(name, tuple(f)) for name, f in kw["files"]]
            out.append(HttpCase(**kw))
    return out


def all_cases(seed: int, folder: Path = CASES) -> list[Case]:
    """Every case, in the files' order (``seed``: anything random in them)."""
    raw = load_raw(folder)
    wrong = problems(raw)
    if wrong:
        raise SystemExit("the hostile cases are not right:\n" + "\n".join(wrong[:50]))
    return build(raw, seed)
