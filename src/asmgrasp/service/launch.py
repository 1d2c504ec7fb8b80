"""Start ``asmgrasp serve`` on a free loopback port and wait until it answers (tests, benchmarks)."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request


def start_server(*extra: str, timeout_s: float = 60.0) -> tuple[subprocess.Popen[bytes], str]:
    """The server process and its base URL, once ``/health`` answers 200."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    cmd = [sys.executable, "-m", "asmgrasp", "serve", "--port", str(port), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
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
    err = proc.stderr.read().decode() if proc.stderr else ""
    raise RuntimeError(f"the server did not start: {err[-2000:]}")
