"""Run the planning service, and start it on a free loopback port for tests and benchmarks.

:func:`add_serve_arguments` and :func:`serve` are what ``asmgrasp serve`` parses and runs;
``python -m asmgrasp.service.launch`` takes the same flags (what :func:`start_server` runs).

Timeouts: the app answers 408 to a body that stalls (``--request-timeout-s``, see
:mod:`asmgrasp.service.app`); uvicorn closes a keep-alive connection idle for ``--keep-alive-s``;
and, since uvicorn's h11 server waits forever for a request's headers (a connection that sends
nothing, or half a request line), the server runs on :func:`header_timeout_protocol`'s h11 protocol,
which closes a connection on which no request has come to be answered within ``--request-timeout-s``.
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the rest is imported where used: `asmgrasp` builds this parser for every command
    import asyncio
    import subprocess

#: Seconds uvicorn keeps an idle keep-alive connection open between requests.
KEEP_ALIVE_S = 5


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``asmgrasp serve``."""
    parser.add_argument("--host", default="127.0.0.1", help="the address to listen on (default 127.0.0.1: this machine only)")
    parser.add_argument("--port", type=int, default=8000, help="the TCP port (default 8000)")
    parser.add_argument("--models", help="a models directory (default: the shipped models)")
    parser.add_argument("--max-upload-mb", type=float, default=20.0, help="the largest upload, MiB (default 20)")
    parser.add_argument(
        "--max-store-mb",
        type=float,
        default=256.0,
        help="memory for uploads and parsed parts kept between requests, least recently used out first, MiB (default 256)",
    )
    parser.add_argument(
        "--request-timeout-s",
        type=float,
        default=30.0,
        help="how long a request body may stall before the answer is 408 (default 30; the whole body: 4x this)",
    )
    parser.add_argument(
        "--max-faces",
        type=int,
        default=300_000,
        help="refuse an uploaded mesh of more triangles (default 300000: about ten seconds to import)",
    )
    parser.add_argument(
        "--keep-alive-s",
        type=int,
        default=KEEP_ALIVE_S,
        help=f"how long an idle keep-alive connection stays open (default {KEEP_ALIVE_S})",
    )

    parser.add_argument(
        "--max-in-flight",
        type=int,
        default=None,
        help="requests computing at once (default: the number of cores); beyond them and --max-waiting: 503",
    )
    parser.add_argument(
        "--max-waiting",
        type=int,
        default=None,
        help="requests waiting for one of those (default: as many as --max-in-flight); beyond: 503 with Retry-After",
    )
    parser.add_argument(
        "--budget-s",
        type=float,
        default=None,
        help="the most one request may take, wall-clock seconds (default 120): a request estimated to cost more is "
        "refused (422), one that the load would make later is refused for now (503 with Retry-After)",
    )
    parser.add_argument(
        "--no-warm-up",
        action="store_true",
        help="start without planning one generated gear first (by default the server plans one before it answers, "
        "so that no user's first plan waits for what a first plan loads: the networks' sessions, the libraries)",
    )
    parser.add_argument(  # as asmgrasp.cli.inputs.cell_arguments (the service does not import the command line)
        "--cell",
        default=None,
        metavar="NAME|FILE",
        help="the cell a request that names none is planned and simulated for: a preset (GET /cells lists them) "
        "or a TOML cell file (default: franka_hand)",
    )


def header_timeout_protocol(timeout_s: float) -> type[Any]:
    """uvicorn's h11 protocol, closing a connection on which no request awaits an answer
    ``timeout_s`` after it opened or after the last response: one that sends nothing, half a request
    line and headers, or (after an answer that did not read it) the rest of a body a byte at a time.
    uvicorn itself only times out a connection that sends nothing at all after a response
    (``timeout_keep_alive``): it keeps the others open as long as bytes trickle in."""
    import asyncio

    import h11
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class HeaderTimeoutH11(H11Protocol):
        _header_timer: asyncio.TimerHandle | None = None

        def _arm(self) -> None:
            self._disarm()
            self._header_timer = asyncio.get_running_loop().call_later(timeout_s, self._headers_late)

        def _disarm(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _answering(self) -> bool:
            return self.conn.our_state in (h11.SEND_RESPONSE, h11.SEND_BODY)  # a request's headers are in

        def _headers_late(self) -> None:
            self._header_timer = None
            if not self._answering() and not self.transport.is_closing():
                self.transport.close()  # no request to answer: nothing to say

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

        def handle_events(self) -> None:
            super().handle_events()
            if self._answering():
                self._disarm()  # the headers are in: the body is the app's to time

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing() and not self._answering():
                self._arm()

    return HeaderTimeoutH11


def _check_host(host: str) -> None:
    """Refuse a ``--host`` this machine cannot listen on (not an address or a name it resolves)."""
    import socket

    from asmgrasp.errors import InputError

    if not host or host != host.strip() or "/" in host or any(c.isspace() for c in host):
        raise InputError(f"--host must be an address or a host name (e.g. 127.0.0.1), got {host!r}")
    try:
        socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError) as exc:
        raise InputError(f"--host {host!r} is not an address this machine resolves: {exc}") from None


def serve(args: argparse.Namespace) -> None:
    """Run the service (uvicorn, blocking) with the flags of :func:`add_serve_arguments`."""
    import os

    import uvicorn

    from asmgrasp import bounds
    from asmgrasp.cell import get_cell
    from asmgrasp.errors import InputError
    from asmgrasp.service.app import DEFAULT_BUDGET_S, create_app
    from asmgrasp.service.queue import WorkQueue

    if not 0 < args.port < 65536:
        raise InputError(f"--port must be in 1-65535, got {args.port}")
    for flag, value in (
        ("--max-upload-mb", args.max_upload_mb),
        ("--max-store-mb", args.max_store_mb),
        ("--request-timeout-s", args.request_timeout_s),
        ("--keep-alive-s", args.keep_alive_s),
    ):
        if not 0 < value < float("inf"):
            raise InputError(f"{flag} must be positive, got {value}")
    _check_host(args.host)
    if not 4 <= args.max_faces <= 50_000_000:
        raise InputError(f"--max-faces must be in [4, 50000000] triangles, got {args.max_faces}")
    for flag, value, bound in (
        ("--max-in-flight", args.max_in_flight, bounds.SERVICE_IN_FLIGHT),
        ("--max-waiting", args.max_waiting, bounds.SERVICE_WAITING),
        ("--budget-s", args.budget_s, bounds.SERVICE_BUDGET),
    ):
        if value is not None:
            bound.check(value, flag)
    cell = get_cell(args.cell)  # a bad --cell: refused before the models load
    # the event loop (which answers /health and refuses a flood) waits for the GIL behind the threads
    # that compute: hand it over every millisecond rather than every 5 (benchmarks/serve_load.py --flood)
    sys.setswitchinterval(0.001)
    in_flight = (os.cpu_count() or 1) if args.max_in_flight is None else args.max_in_flight
    waiting = in_flight if args.max_waiting is None else args.max_waiting
    queue = WorkQueue(in_flight, waiting, DEFAULT_BUDGET_S if args.budget_s is None else args.budget_s)  # checks them
    app = create_app(
        args.models,
        max_upload_bytes=int(args.max_upload_mb * 2**20),
        max_store_bytes=int(args.max_store_mb * 2**20),
        request_timeout_s=args.request_timeout_s,
        cell=cell,
        max_faces=args.max_faces,
        queue=queue,
        warm_up=not args.no_warm_up,
    )
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        log_level="warning",
        timeout_keep_alive=args.keep_alive_s,
        http=header_timeout_protocol(args.request_timeout_s),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="the planning service (HTTP; OpenAPI at /openapi.json)")
    add_serve_arguments(parser)
    args = parser.parse_args(argv)
    from asmgrasp.errors import InputError

    try:
        serve(args)
    except InputError as exc:
        parser.error(str(exc))


def start_server(*extra: str, timeout_s: float = 60.0) -> tuple[subprocess.Popen[bytes], str]:
    """The server process (``extra``: flags of ``asmgrasp serve``) and its base URL, once
    ``/health`` answers 200."""
    import socket
    import subprocess
    import tempfile
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    cmd = [sys.executable, "-m", "asmgrasp.service.launch", "--port", str(port), *extra]
    with tempfile.TemporaryFile() as log:  # not a pipe: a server that logs much would block on a full one
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=log)
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=1) as r:
                    if r.status == 200:
                        return proc, url
            except OSError:
                if proc.poll() is not None:
                    break
                time.sleep(0.1)
        proc.kill()
        proc.wait(timeout=10)
        log.seek(0)
        err = log.read().decode(errors="replace")
    raise RuntimeError(f"the server did not start: {err[-2000:]}")


if __name__ == "__main__":
    main()
