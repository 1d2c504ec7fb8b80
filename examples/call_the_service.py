"""Call the planning service over HTTP: upload a mesh, ask for a plan, read the grasp.

    python examples/call_the_service.py [--url http://127.0.0.1:8000] [my_gear.stl --family gear --units mm]

Without ``--url`` it starts ``asmgrasp serve`` on a free port for the call and stops it after.
Without a mesh it uploads a sample gear (a generated part's STL). Only the standard library is
used on the client side: any HTTP client in any language does the same.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from pathlib import Path


def _post(url: str, body: bytes, content_type: str) -> dict:  # type: ignore[type-arg]
    req = urllib.request.Request(url, data=body, headers={"Content-Type": content_type}, method="POST")
    with urllib.request.urlopen(req, timeout=120) as answer:
        return json.loads(answer.read())  # type: ignore[no-any-return]


def _upload(url: str, name: str, data: bytes, units: str) -> str:
    """``POST /meshes`` (multipart form: the file and its units); the kept mesh's id."""
    boundary = uuid.uuid4().hex
    parts = [
        f'--{boundary}\r\nContent-Disposition: form-data; name="units"\r\n\r\n{units}\r\n'.encode(),
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="{name}"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n".encode()
        + data
        + b"\r\n",
        f"--{boundary}--\r\n".encode(),
    ]
    return str(_post(f"{url}/meshes", b"".join(parts), f"multipart/form-data; boundary={boundary}")["mesh_id"])


def _start_server() -> tuple[str, subprocess.Popen]:  # type: ignore[type-arg]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "asmgrasp", "serve", "--port", str(port)])
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            urllib.request.urlopen(f"{url}/health", timeout=1)
            return url, server
        except OSError:
            time.sleep(0.1)
    server.terminate()
    raise SystemExit("the service did not start within a minute")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", nargs="?", help="an .stl, .obj or .ply (default: a sample gear)")
    ap.add_argument("--family", default="gear")
    ap.add_argument("--units", default="m")
    ap.add_argument("--url", help="a running service (default: start one)")
    args = ap.parse_args()
    if args.mesh is None:
        from asmgrasp import api
        from asmgrasp.parts.part import stl_bytes

        name, data, args.family, args.units = "sample_gear.stl", stl_bytes(api.generate_part("gear").mesh, "gear"), "gear", "m"
    else:
        name, data = Path(args.mesh).name, Path(args.mesh).read_bytes()
    url, server = (args.url, None) if args.url else _start_server()
    try:
        mesh_id = _upload(url, name, data, args.units)
        request = {"mesh_id": mesh_id, "family": args.family, "units": args.units, "pose": [0.0, 0.0, 0.0]}
        plan = _post(f"{url}/plan", json.dumps(request).encode(), "application/json")
        print(f"grasp (part frame, m and rad): {[round(v, 4) for v in plan['grasp']]}")
        print(f"scores: {plan['scores']}")
        print(f"insertion target (hand frame): {[round(v, 5) for v in plan['insertion_target']['position']]} m")
    finally:
        if server is not None:
            server.terminate()
            server.wait(timeout=30)


if __name__ == "__main__":
    main()
