"""A service case run and judged: the live ``asmgrasp serve`` (``--max-upload-mb 1``, started again
if a case kills it), a request made with httpx or raw bytes written to its socket, classified by the
first of :data:`~.report.CLASSES` that applies (the server died, a traceback, a 5xx or no answer, a
4xx without a JSON ``detail`` or an answer naming a server path, acceptance where a refusal was
expected, or the reverse)."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from .cases import HttpCase
from .report import CLASSES, KEEP

SERVER_PATHS = ("/tmp/", "/work/", "/home/", "/root/", "site-packages", "asmgrasp_mesh_")


class Server:
    """The live ``asmgrasp serve`` (``--max-upload-mb 1``) and the ids of the meshes the cases name;
    started again (and the meshes uploaded again) if a case kills it."""

    def __init__(self, base: Path, extra: bool = False) -> None:
        self.base = base
        self.extra = extra  # the second campaign's: {PEG} (the peg part, mm) and {TASK} (its task, POST /tasks)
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
            if self.extra:
                from .scene_files import peg_fixture, peg_part

                r = c.post("/meshes", files={"file": ("peg.stl", peg_part(), "model/stl")}, data={"units": "mm"})
                r.raise_for_status()
                self.ids["{PEG}"] = r.json()["mesh_id"]
                form = {"mesh_id": self.ids["{PEG}"], "family": "shape", "units": "mm", "fixture_units": "mm"}
                r = c.post("/tasks", files={"file": ("fixture.stl", peg_fixture(), "model/stl")}, data=form)
                r.raise_for_status()
                self.ids["{TASK}"] = r.json()["task_id"]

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


def _at_once(server: Server, case: HttpCase, kw: dict[str, Any]) -> tuple[int, str, str, str]:
    """``case.concurrent`` copies of the request sent at once: the worst answer's status, body and
    content type (a 5xx or none first, then a 4xx, then a 503 with Retry-After, then a 2xx), and
    the statuses counted."""
    import collections
    import concurrent.futures

    import httpx

    def one(_: int) -> tuple[int, str, str, bool]:
        try:
            with httpx.Client(base_url=server.url, timeout=case.timeout) as c:
                r = c.request(case.method, server.fill(case.path), **kw)
            return r.status_code, r.text, r.headers.get("content-type", ""), "retry-after" in r.headers
        except Exception as exc:
            return 0, f"{type(exc).__name__}: {exc}", "", False

    with concurrent.futures.ThreadPoolExecutor(case.concurrent) as pool:
        got = list(pool.map(one, range(case.concurrent)))

    def rank(g: tuple[int, str, str, bool]) -> int:
        s, _, _, retry = g
        if s == 0 or (s >= 500 and not (s == 503 and retry)):
            return 0
        if 400 <= s < 500:
            return 1
        if s == 503:
            return 3
        return 2

    worst = min(got, key=rank)
    tally = collections.Counter(f"{s}{'+Retry-After' if s == 503 and r else ''}" for s, _, _, r in got)
    status = worst[0]
    if status == 503 and worst[3]:
        status = 429  # the queue's refusal, Retry-After given: judged as a clean 4xx
    return status, worst[1], worst[2], ", ".join(f"{n} x {k}" for k, n in sorted(tally.items()))


def run_http(case: HttpCase, server: Server) -> dict[str, Any]:
    import httpx

    restarted = server.ensure()
    rec: dict[str, Any] = {"id": case.id, "kind": "service", "expect": case.expect}
    desc = f"{case.method} {case.path}"
    t0 = time.monotonic()
    status, body, error = 0, "", ""
    ctype = ""
    notes_pre: list[str] = []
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
                given = server.fill(case.content)
                kw["content"] = given.encode() if isinstance(given, str) else given
                desc += " " + json.dumps(kw["content"][:300].decode(errors="replace"))
            if case.files is not None:
                kw["files"] = [(n, (server.fill(f), d, t)) for n, (f, d, t) in case.files]
                desc += " files=" + json.dumps([(n, server.fill(f), len(d), t) for n, (f, d, t) in case.files])
            if case.data is not None:
                kw["data"] = server.fill(case.data)
                desc += " data=" + json.dumps(server.fill(case.data))[:300]
            if case.concurrent > 1:
                status, body, ctype, busy = _at_once(server, case, kw)
                notes_pre.append(f"{case.concurrent} at once: {busy}")
            else:
                with httpx.Client(base_url=server.url, timeout=case.timeout) as c:
                    r = c.request(case.method, server.fill(case.path), **kw)
                status, body, ctype = r.status_code, r.text, r.headers.get("content-type", "")
    except Exception as exc:  # a dropped connection, a timeout: no answer
        error = f"{type(exc).__name__}: {exc}"
    secs = time.monotonic() - t0
    dead = server.proc is not None and server.proc.poll() is not None
    flags: list[str] = []
    notes: list[str] = list(notes_pre)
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
