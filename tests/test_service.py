"""The planning service: a real server on loopback, a real HTTP client, bad input never a 500; its
store bounded by bytes (least recently used out first), no server path in a message, and timeouts
for a request that stops arriving."""

from __future__ import annotations

import os
import select
import socket
import tempfile
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tests.conftest import examples


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from asmgrasp.service.launch import start_server

    with pytest.MonkeyPatch.context() as mp:  # the server's CoACD cache: never the user's ~/.cache
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        proc, url = start_server("--max-upload-mb", "1")
    yield url
    proc.terminate()
    proc.wait(timeout=10)


#: Every mesh of the store test: the same ring, padded with comments to this many bytes of OBJ.
PADDED = 200 * 1024
#: The store test's bound: three padded meshes and two of the ring's parsed parts fit (a part up to
#: 85 kB; the ring's is about 35 kB), four meshes do not.
STORE_MB = 0.75


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A server with a small store and short timeouts."""
    from asmgrasp.service.launch import start_server

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        proc, url = start_server("--max-upload-mb", "1", "--max-store-mb", str(STORE_MB), "--request-timeout-s", "1")
    yield url
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def ring(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    mesh = trimesh.creation.annulus(r_min=3.15, r_max=25, height=10, sections=48)
    mesh.apply_translation([0, 0, 5])
    path = tmp_path_factory.mktemp("mesh") / "ring.stl"
    mesh.export(path)
    return path.read_bytes()


def test_upload_then_plan(server: str, ring: bytes) -> None:
    r = httpx.post(f"{server}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}, timeout=60)
    assert r.status_code == 200, r.text
    mesh_id = r.json()["mesh_id"]
    body = {"mesh_id": mesh_id, "family": "gear", "insertion_frame": [0, 0, 0], "pose": [0.01, 0.0, 0.3], "units": "mm"}
    r = httpx.post(f"{server}/plan", json=body, timeout=60)
    assert r.status_code == 200, r.text
    plan = r.json()
    assert len(plan["grasp"]) == 4 and len(plan["predicted_displacement"]) == 4
    assert 0 <= plan["scores"]["q_g"] <= 1 and len(plan["insertion_target"]["position"]) == 3
    one = httpx.post(
        f"{server}/plan/upload",
        files={"file": ("ring.stl", ring)},
        data={"family": "gear", "insertion_frame": "0,0,0", "pose": "0.01,0,0.3", "units": "mm"},
        timeout=60,
    )
    assert one.status_code == 200 and one.json()["grasp"] == plan["grasp"]  # the same plan either way
    assert httpx.get(f"{server}/models").json()["networks"]["gqn"]["kind"] == "gqn"
    assert "/plan" in httpx.get(f"{server}/openapi.json").json()["paths"]


def test_bad_input_gets_a_clear_4xx(server: str, ring: bytes) -> None:
    good = {"family": "gear", "insertion_frame": [0, 0, 0], "pose": [0, 0, 0], "units": "mm"}
    r = httpx.post(f"{server}/plan", json={**good, "mesh_id": "0" * 64})
    assert r.status_code == 404 and "upload it" in r.json()["detail"]
    r = httpx.post(
        f"{server}/plan",
        content=b'{"mesh_id": "' + b"a" * 64 + b'", "family": "gear", "insertion_frame": [0, 0, NaN]}',
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 422
    r = httpx.post(f"{server}/plan", json={**good, "mesh_id": "a" * 64, "family": "widget"})
    assert r.status_code == 422
    r = httpx.post(f"{server}/meshes", files={"file": ("x.stl", b"not a mesh")})
    assert r.status_code == 400 and "mesh" in r.json()["detail"]
    r = httpx.post(f"{server}/meshes", files={"file": ("../../etc/passwd", ring)})
    assert r.status_code == 400  # a path is a name, never opened: no .stl/.obj/.ply suffix
    r = httpx.post(f"{server}/meshes", files={"file": ("big.stl", b"x" * (2**20 + 10))})
    assert r.status_code == 413
    r = httpx.post(f"{server}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "m"})
    assert r.status_code == 400 and "--units mm" in r.json()["detail"]


def test_no_message_names_a_server_path(server: str, ring: bytes) -> None:
    """The loader names the temporary file it read; the service names the upload (its last path
    component) instead, or "the mesh"."""
    refused = [
        httpx.post(f"{server}/meshes", files={"file": ("../../secret/dir/ring.stl", ring)}, data={"units": "m"}),
        httpx.post(f"{server}/meshes", files={"file": ("C:\\Users\\me\\ring.stl", ring)}, data={"units": "m"}),
        httpx.post(f"{server}/meshes", files={"file": ("/home/me/x.stl", b"not a mesh")}),
        httpx.post(f"{server}/meshes", files={"file": ("../etc/passwd", ring)}),
        httpx.post(f"{server}/plan/upload", files={"file": ("a/b/ring.stl", ring)}, data={"family": "gear", "units": "m"}),
        httpx.post(f"{server}/plan/upload", files={"file": ("/srv/x.obj", b"v 0 0 0\nf 1 1 1\n")}, data={"family": "gear"}),
    ]
    for r in refused:
        assert r.status_code == 400, r.text
        detail = r.json()["detail"]
        for leak in ("/tmp", tempfile.gettempdir(), "asmgrasp_mesh_", "secret", "Users", "/home", "/srv", "etc/"):
            assert leak not in detail, detail
    assert "'ring.stl' is" in refused[0].json()["detail"] and "'ring.stl' is" in refused[1].json()["detail"]
    assert "'x.stl'" in refused[2].json()["detail"] and "'passwd'" in refused[3].json()["detail"]


def _padded(k: int, ring: bytes) -> bytes:
    """The ring as OBJ, padded with comments to :data:`PADDED` bytes; ``k`` makes its id."""
    mesh = trimesh.load_mesh(trimesh.util.wrap_as_stream(ring), file_type="stl")
    obj = f"# mesh {k}\n".encode() + trimesh.exchange.obj.export_obj(mesh).encode()
    lines, pad = [], PADDED - len(obj)
    while pad > 0:
        n = min(pad, 100)
        lines.append(b"#" * (n - 1) + b"\n")
        pad -= n
    return obj + b"".join(lines)


def test_the_store_is_bounded_by_bytes_least_recently_used_out_first(small: str, ring: bytes) -> None:
    meshes = [_padded(k, ring) for k in range(5)]
    assert all(len(m) == PADDED for m in meshes)

    def up(data: bytes) -> str:
        r = httpx.post(f"{small}/meshes", files={"file": ("ring.obj", data)}, data={"units": "mm"}, timeout=60)
        assert r.status_code == 200, r.text
        return str(r.json()["mesh_id"])

    def plan(mesh_id: str) -> httpx.Response:
        body = {"mesh_id": mesh_id, "family": "gear", "insertion_frame": [0, 0, 0], "units": "mm", "candidates": 50}
        return httpx.post(f"{small}/plan", json=body, timeout=60)

    a, b, c = (up(m) for m in meshes[:3])
    assert httpx.get(f"{small}/health").json()["meshes"] == 3
    assert plan(a).status_code == 200  # a, the oldest upload, used: b is now the least recently used
    health = httpx.get(f"{small}/health").json()
    assert (health["meshes"], health["parts"]) == (3, 1) and health["store_bytes"] <= health["max_store_bytes"]
    d = up(meshes[3])  # four do not fit: b goes
    gone = plan(b)
    assert gone.status_code == 404 and "upload it" in gone.json()["detail"] and "again" in gone.json()["detail"]
    assert plan(a).status_code == 200  # used, so kept
    up(meshes[4])  # c is the oldest now
    assert plan(c).status_code == 404 and plan(d).status_code == 200
    health = httpx.get(f"{small}/health").json()
    assert health["meshes"] == 3 and health["store_bytes"] <= health["max_store_bytes"] == int(STORE_MB * 2**20)
    assert up(meshes[1]) == b and plan(b).status_code == 200  # uploaded again, planned again
    big = httpx.post(f"{small}/meshes", files={"file": ("big.stl", b"x" * (int(STORE_MB * 2**20) + 1))})
    assert big.status_code == 413 and "store" in big.json()["detail"]


def _raw(url: str, request: bytes) -> bytes:
    """What the server sends back on a raw connection that sends ``request`` and then nothing, until
    it closes the connection (the read itself gives up after 20 s: the test fails)."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=20) as s:
        s.sendall(request)
        got = b""
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            chunk = s.recv(4096)  # socket.timeout past 20 s
            if not chunk:
                return got
            got += chunk
    raise AssertionError(f"the server kept the connection open: {got!r}")


def _trickle(url: str, request: bytes) -> bytes:
    """What the server sends back on a raw connection that sends ``request`` and then a space every
    0.3 s, until it closes the connection (the test fails if it is still open after 20 s)."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=20) as s:
        s.sendall(request)
        got = b""
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            time.sleep(0.3)
            if select.select([s], [], [], 0)[0]:  # read what came before writing more
                try:
                    chunk = s.recv(4096)
                except OSError:  # reset
                    return got
                if not chunk:
                    return got
                got += chunk
                continue
            try:
                s.sendall(b" ")
            except OSError:
                return got
    raise AssertionError(f"the server kept the connection open: {got!r}")


def test_a_body_that_stops_arriving_gets_408_and_the_connection_closes(small: str) -> None:
    part = b'--b\r\nContent-Disposition: form-data; name="file"; filename="a.stl"\r\n\r\nsolid'
    for path, kind, body in (
        ("/plan", "application/json", b'{"mesh_id"'),
        ("/meshes", "multipart/form-data; boundary=b", part),
    ):
        head = f"POST {path} HTTP/1.1\r\nHost: x\r\nContent-Type: {kind}\r\nContent-Length: 1000\r\n\r\n"
        got = _raw(small, head.encode() + body)
        assert got.startswith(b"HTTP/1.1 408 "), got
        assert b"did not arrive in time" in got
    # a byte every 0.3 s (each read within the 1 s): 408 (or closed) once the whole body's 4 x 1 s are up
    got = _trickle(small, b"POST /plan HTTP/1.1\r\nHost: x\r\nContent-Length: 1000\r\n\r\n{")
    assert got == b"" or got.startswith(b"HTTP/1.1 408 "), got
    # an answer that did not read the body (404), then the body a byte at a time; headers a byte at a
    # time: closed (uvicorn alone keeps both open as long as the bytes come)
    got = _trickle(small, b"POST /nowhere HTTP/1.1\r\nHost: x\r\nContent-Length: 1000\r\n\r\n")
    assert got == b"" or got.startswith(b"HTTP/1.1 404 "), got
    assert _trickle(small, b"POST /nowhere HTTP/1.1\r\n") == b""
    # headers that stop arriving, or a connection that sends nothing: closed, unanswered
    assert _raw(small, b"POST /plan HTTP/1.1\r\nHost: x\r\n") == b""
    assert _raw(small, b"") == b""
    # and the server still answers
    assert httpx.get(f"{small}/health").status_code == 200


def test_store_unit() -> None:
    """The store in process: bytes counted, a part with its mesh, never more than the bound."""
    import numpy as np

    from asmgrasp.service.scrub import client_name, scrub
    from asmgrasp.service.store import UPLOAD_OVERHEAD, Store, Upload, nbytes

    store = Store(3 * (1000 + UPLOAD_OVERHEAD))
    for k in "abc":
        store.put_mesh(k, Upload(b"x" * 1000, ".stl", k))
    assert store.counts() == (3, 0) and store.bytes == store.max_bytes
    assert store.mesh("a") is not None  # a used: b is the oldest
    assert store.put_part("c", ("gear",), "part", 10)  # over the bound by 10: b goes
    assert store.mesh("b") is None and store.counts() == (2, 1) and store.bytes <= store.max_bytes
    assert store.part("c", ("gear",)) == "part"
    assert not store.put_part("b", ("gear",), "part", 10)  # its mesh has gone
    assert not store.put_part("a", ("gear",), "part", store.max_bytes)  # cannot fit beside its mesh
    store.put_mesh("d", Upload(b"x" * 1000, ".stl", "d"))
    store.put_mesh("e", Upload(b"x" * 1000, ".stl", "e"))  # a, then c and its part
    assert store.mesh("c") is None and store.part("c", ("gear",)) is None and store.counts() == (2, 0)
    assert store.bytes == 2 * (1000 + UPLOAD_OVERHEAD)
    base = np.zeros((1000, 3))
    assert nbytes(base[:, :2]) >= base.nbytes and nbytes([base, base[:10]]) < 2 * base.nbytes
    assert 8 <= nbytes(np.array(1.0)) < 200 and nbytes({"a": [np.zeros(10)]}) > 80
    assert client_name("../../a/b.stl") == "b.stl" and client_name("C:\\x\\y.obj") == "y.obj"
    assert client_name("") == client_name("dir/") == "the mesh"
    assert scrub("'/tmp/q.stl' is big; see /home/u/.cache/x", {"/tmp/q.stl": "r.stl"}) == "'r.stl' is big; see <path>"
    assert scrub("5e+04 mm across; 1/2 m/s; try /meshes") == "5e+04 mm across; 1/2 m/s; try /meshes"


values = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=20), st.lists(st.floats(), max_size=5))


@settings(max_examples=examples(40), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.dictionaries(st.sampled_from(["mesh_id", "family", "insertion_frame", "pose", "units", "candidates", "seed", "x"]), values)
)
def test_fuzzed_plan_requests_never_get_a_500(server: str, body: dict[str, object]) -> None:
    import json

    r = httpx.post(
        f"{server}/plan", content=json.dumps(body, allow_nan=True).encode(), headers={"content-type": "application/json"}
    )
    assert r.status_code < 500, (body, r.text)


def test_schemathesis_fuzz_of_the_whole_openapi_schema_finds_no_500(server: str, ring: bytes) -> None:
    """Every operation in /openapi.json, with requests schemathesis generates from the schema (and
    requests that break it, in its negative mode), against the real server: never a 5xx. Every other
    /plan body gets the id of a real upload, so that valid bodies reach the planner rather than
    stopping at 404."""
    import schemathesis
    from hypothesis import Phase

    upload = httpx.post(f"{server}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}, timeout=60)
    mesh_id = upload.json()["mesh_id"]
    schema = schemathesis.openapi.from_url(f"{server}/openapi.json")
    operations = [result.ok() for result in schema.get_all_operations()]
    assert {f"{op.method.upper()} {op.path}" for op in operations} >= {
        "GET /health",
        "GET /models",
        "POST /meshes",
        "POST /plan",
        "POST /plan/upload",
        "POST /plan/located",
        "POST /locate",
    }
    seen: dict[str, set[int]] = {}
    calls: dict[str, int] = {}

    def fuzz(op: Any, mode: Any) -> None:
        name = f"{op.method.upper()} {op.path}"

        @settings(max_examples=examples(20), deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate])
        @given(case=op.as_strategy(generation_mode=mode))
        def check(case: schemathesis.Case) -> None:
            calls[name] = calls.get(name, 0) + 1
            placeholder = isinstance(case.body, dict) and case.body.get("mesh_id") == "0" * 64  # the schema's example
            if name == "POST /plan" and isinstance(case.body, dict) and (calls[name] % 2 or placeholder):
                case.body["mesh_id"] = mesh_id  # every other body (and the example) names the uploaded mesh
            response = case.call(base_url=server, timeout=120)
            seen.setdefault(name, set()).add(response.status_code)
            assert response.status_code < 500, (name, mode, case.body, response.text[:500])

        check()

    unbroken: list[str] = []  # schemathesis cannot break a form of several files: its own refusals test those
    for op in operations:
        fuzz(op, schemathesis.GenerationMode.POSITIVE)
        if op.method.upper() == "POST":  # the GETs take nothing that could break the schema
            try:
                fuzz(op, schemathesis.GenerationMode.NEGATIVE)
            except ValueError as exc:
                if "Unsupported type: 'Binary'" not in str(exc):
                    raise
                unbroken.append(f"{op.method.upper()} {op.path}")
    unbreakable = {"POST /plan/upload", "POST /locate", "POST /plan/located", "POST /observe"}
    assert set(unbroken) <= unbreakable, unbroken  # broken by hand elsewhere
    assert seen.keys() == {f"{op.method.upper()} {op.path}" for op in operations}
    assert 200 in seen["GET /health"] and any(400 <= s < 500 for s in seen["POST /meshes"])
    assert 200 in seen["POST /plan"] and seen["POST /plan"] & {400, 404, 422}, seen  # planned, and refused


def _mesh_id(url: str, ring: bytes) -> str:
    r = httpx.post(f"{url}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}, timeout=60)
    assert r.status_code == 200, r.text
    return str(r.json()["mesh_id"])


def _ring_body(mesh_id: str, **more: Any) -> dict[str, Any]:
    """A plan of the ring (few candidates: the tests are about the cell, not the plan)."""
    return {"mesh_id": mesh_id, "family": "gear", "insertion_frame": [0, 0, 0], "units": "mm", "candidates": 100, **more}


def test_health_and_cells_name_the_default_cell_and_the_networks(server: str) -> None:
    from asmgrasp.cell import get_cell, presets

    franka = get_cell("franka_hand")
    health = httpx.get(f"{server}/health").json()
    assert health["cell"] == franka.summary() and health["cell"]["digest"] == franka.digest()
    models = health["models_cell"]  # the shipped networks: trained for the Franka Hand
    assert models["gripper"] == "Franka Hand" and models["gripper_digest"] == franka.gripper.digest()
    listed = httpx.get(f"{server}/cells").json()
    assert [c["name"] for c in listed["cells"]] == presets() == ["franka_hand", "franka_paper_robot", "robotiq_2f85"]
    assert listed["default"] == "franka_hand" and [c["default"] for c in listed["cells"]] == [True, False, False]
    assert all(c["preset"] and c["description"] for c in listed["cells"])
    robotiq = listed["cells"][2]
    assert robotiq["digest"] == get_cell("robotiq_2f85").digest() and robotiq["gripper"] == "Robotiq 2F-85"
    dims = robotiq["dimensions"]
    assert dims["palm_half_size"] == [0.0375, 0.0745, 0.04] and (dims["pad_width"], dims["pad_height"]) == (0.022, 0.0375)


def test_a_cell_of_another_gripper_is_refused_unless_allowed_and_drawn_and_simulated(server: str, ring: bytes) -> None:
    """The 2F-85 preset plans with its own shipped networks (the server serves the shipped ones); a
    cell whose gripper has none (a 2F-85 with wider pads) is refused unless allowed, then planned
    with the Franka Hand's."""
    from asmgrasp.cell import get_cell

    mesh_id = _mesh_id(server, ring)
    body = _ring_body(mesh_id, cell="robotiq_2f85")
    own = httpx.post(f"{server}/plan", json=body, timeout=60)
    assert own.status_code == 200, own.text
    assert own.json()["cell"]["name"] == "robotiq_2f85" and "networks" not in own.json()["cell"]  # its own networks
    wide = _ring_body(mesh_id, cell_toml=_wide_pads_text())
    refused = httpx.post(f"{server}/plan", json=wide, timeout=60)
    assert refused.status_code == 400, refused.text
    detail = refused.json()["detail"]
    assert "Franka Hand" in detail and "Robotiq 2F-85" in detail and "allow_other_gripper" in detail and "\n" not in detail
    assert "shipped_models" not in detail and "the server's models" in detail  # the models' directory not named
    allowed = httpx.post(f"{server}/plan", json={**wide, "allow_other_gripper": True, "verify": 2}, timeout=60)
    assert allowed.status_code == 200, allowed.text
    plan = allowed.json()
    assert plan["variant"] == "verified" and plan["cell"]["name"] == "wide_pads"
    assert plan["cell"]["networks"]["gripper"] == "Franka Hand"
    drawn = httpx.post(f"{server}/plan/view", json=body, timeout=60)
    assert drawn.status_code == 200, drawn.text
    gripper = drawn.json()["scene"]["gripper"]
    assert gripper["name"] == "Robotiq 2F-85" and (gripper["stroke"], gripper["pad_height"]) == (0.0425, 0.0375)
    assert all(0 <= g["half_opening"] <= 0.0425 for g in drawn.json()["scene"]["grasps"])
    default = httpx.post(f"{server}/plan/view", json={k: v for k, v in body.items() if k != "cell"}, timeout=60).json()
    assert default["cell"]["name"] == "franka_hand" and default["scene"]["gripper"]["stroke"] == 0.04  # as before
    trial = {k: v for k, v in body.items() if k != "candidates"}
    trial.update(grasp=own.json()["grasp"], estimate=own.json()["predicted_displacement"])
    simulated = httpx.post(f"{server}/simulate", json=trial, timeout=60)
    assert simulated.status_code == 200, simulated.text
    assert simulated.json()["cell"]["name"] == "robotiq_2f85" and simulated.json()["outcome"]
    assert simulated.json()["cell"]["digest"] == get_cell("robotiq_2f85").digest()
    form = {"family": "gear", "insertion_frame": "0,0,0", "units": "mm", "candidates": "100", "cell": "robotiq_2f85"}
    one = httpx.post(f"{server}/plan/upload", files={"file": ("ring.stl", ring)}, data=form, timeout=60)
    assert one.status_code == 200 and one.json()["cell"]["name"] == "robotiq_2f85"


def _cell_text(name: str = "robotiq_2f85") -> str:
    from asmgrasp.cell import PRESETS_DIR

    return (PRESETS_DIR / f"{name}.toml").read_text(encoding="utf-8")


def _wide_pads_text() -> str:
    """The 2F-85 with 24 mm pads: a gripper no shipped networks were trained for."""
    return _cell_text().replace('name = "robotiq_2f85"', 'name = "wide_pads"').replace("pad_width = 0.022", "pad_width = 0.024")


def test_a_cell_file_in_the_request_is_checked_key_by_key(server: str, ring: bytes) -> None:
    from asmgrasp.cell import get_cell

    body = _ring_body(_mesh_id(server, ring))
    text = _cell_text().replace('name = "robotiq_2f85"', 'name = "my_robotiq"')
    planned = httpx.post(f"{server}/plan", json={**body, "cell_toml": text, "allow_other_gripper": True}, timeout=60)
    assert planned.status_code == 200, planned.text
    cell = planned.json()["cell"]
    assert cell["name"] == "my_robotiq" and cell["gripper_digest"] == get_cell("robotiq_2f85").gripper.digest()
    own = httpx.post(f"{server}/plan", json={**body, "cell_toml": text}, timeout=60)  # the 2F-85's gripper: its networks
    assert own.status_code == 200 and "networks" not in own.json()["cell"], own.text
    refused = httpx.post(f"{server}/plan", json={**body, "cell_toml": _wide_pads_text()}, timeout=60)
    assert refused.status_code == 400 and "Robotiq 2F-85" in refused.json()["detail"]
    for bad, named in (
        (text.replace("hand_mass", "hand_weight"), "'hand_weight'"),
        (text.replace("grip_force = 20.0", "grip_force = -20.0"), "cell.gripper.grip_force"),
        (text.replace("grip_force = 20.0", "grip_force = nan"), "cell.gripper.grip_force must be finite"),
        (text.replace("[robot]", "[arm]"), "'arm'"),
        (text.replace("max_opening = 0.085", "max_opening = "), "not valid TOML"),
    ):
        r = httpx.post(f"{server}/plan", json={**body, "cell_toml": bad, "allow_other_gripper": True}, timeout=60)
        assert r.status_code == 400, (named, r.text)
        detail = r.json()["detail"]
        assert named in detail and detail.startswith("cell_toml") and "\n" not in detail, detail


def test_an_unknown_preset_or_two_cells_is_a_4xx_naming_them(server: str, ring: bytes) -> None:
    body = _ring_body(_mesh_id(server, ring))
    for path in ("/plan", "/plan/view"):
        r = httpx.post(f"{server}{path}", json={**body, "cell": "ur5_hand"})
        assert r.status_code == 422, path
        (error,) = r.json()["detail"]
        assert error["loc"] == ["body", "cell"] and "'ur5_hand'" in error["msg"] and "robotiq_2f85" in error["msg"]
    r = httpx.post(f"{server}/simulate", json={**body, "cell": "ur5_hand", "grasp": [0, 0, 0, 0], "estimate": [0, 0, 0, 0]})
    assert r.status_code == 422 and "'ur5_hand'" in r.json()["detail"][0]["msg"]
    r = httpx.post(f"{server}/plan", json={**body, "cell": "robotiq_2f85", "cell_toml": _cell_text()})
    assert r.status_code == 422 and "not both" in r.json()["detail"][0]["msg"]
    r = httpx.post(f"{server}/plan", json={**body, "cell_toml": "#" * (16 * 1024 + 1)})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "cell_toml"]
    r = httpx.post(f"{server}/plan/upload", files={"file": ("ring.stl", ring)}, data={"family": "gear", "cell": "ur5_hand"})
    assert r.status_code == 422, r.text  # the form checked as /plan's body: the same detail
    (error,) = r.json()["detail"]
    assert error["loc"] == ["body", "cell"] and "'ur5_hand'" in error["msg"] and "robotiq_2f85" in error["msg"]


def test_serve_cell_sets_the_default_cell(tmp_path_factory: pytest.TempPathFactory, ring: bytes) -> None:
    """``asmgrasp serve --cell FILE``: a request that names no cell is planned for that file's cell
    (here a 2F-85 with wider pads, a gripper without networks of its own: refused with the Franka
    networks), which /health and /cells name."""
    from asmgrasp.service.launch import start_server

    path = tmp_path_factory.mktemp("cell") / "mine.toml"
    path.write_text(_wide_pads_text().replace('name = "wide_pads"', 'name = "mine"'), encoding="utf-8")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        proc, url = start_server("--cell", str(path))
    try:
        assert httpx.get(f"{url}/health").json()["cell"]["name"] == "mine"
        listed = httpx.get(f"{url}/cells").json()
        assert listed["default"] == "mine" and [(c["name"], c["preset"], c["default"]) for c in listed["cells"]][-2:] == [
            ("robotiq_2f85", True, False),
            ("mine", False, True),
        ]
        body = _ring_body(_mesh_id(url, ring))
        refused = httpx.post(f"{url}/plan", json=body, timeout=60)
        assert refused.status_code == 400 and "Robotiq 2F-85" in refused.json()["detail"], refused.text
        assert httpx.post(f"{url}/plan", json={**body, "cell": "franka_hand"}, timeout=60).json()["cell"]["name"] == "franka_hand"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_serve_refuses_an_unknown_cell_before_loading_anything(capsys: pytest.CaptureFixture[str]) -> None:
    from asmgrasp.service.launch import main

    with pytest.raises(SystemExit) as exited:
        main(["--cell", "ur5_hand"])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert "unknown cell 'ur5_hand'" in err and "robotiq_2f85" in err


def test_hostile_bodies_meshes_and_values_get_a_4xx_never_a_500(server: str, ring: bytes) -> None:
    """A JSON body over the bound (by its length, and without one, as it arrives), a mesh whose
    faces index vertices it lacks, values a lax parser would coerce, a grasp under the table, and
    /models: 4xx answers that name the value, and no server path."""
    from asmgrasp.service.middleware import MAX_JSON_BYTES

    big = b'{"mesh_id": "' + b"a" * (MAX_JSON_BYTES + 10) + b'", "family": "gear"}'
    r = httpx.post(f"{server}/plan", content=big, headers={"content-type": "application/json"}, timeout=60)
    assert r.status_code == 413 and f"limited to {MAX_JSON_BYTES} bytes" in r.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no content-length: refused once what arrived passes the bound
        yield b'{"mesh_id": "'
        for _ in range(MAX_JSON_BYTES // 65536 + 2):
            yield b"a" * 65536

    r = httpx.post(f"{server}/plan", content=chunks(), headers={"content-type": "application/json"}, timeout=60)
    assert r.status_code == 413
    assert httpx.get(f"{server}/health").status_code == 200  # and the server is still there
    ply = (
        b"ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\n"
        b"property list uchar int vertex_indices\nend_header\n0 0 0\n20 0 0\n0 20 0\n0 0 20\n3 0 1 999\n3 0 -5 2\n"
    )
    for route, data in (("/meshes", {"units": "mm"}), ("/plan/upload", {"family": "gear", "units": "mm"})):
        r = httpx.post(f"{server}{route}", files={"file": ("bad.ply", ply)}, data=data, timeout=60)
        assert r.status_code == 400, (route, r.text)
        assert "'bad.ply'" in r.json()["detail"] and "refer to vertices it does not have" in r.json()["detail"]
    mesh_id = httpx.post(f"{server}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}, timeout=60).json()[
        "mesh_id"
    ]
    good = {"mesh_id": mesh_id, "family": "gear", "units": "mm"}
    for field, value in (("candidates", True), ("candidates", "50"), ("seed", 1.5), ("allow_other_gripper", "yes")):
        r = httpx.post(f"{server}/plan", json={**good, field: value}, timeout=60)
        assert r.status_code == 422 and field in str(r.json()["detail"]), (field, value, r.text)
    r = httpx.post(f"{server}/plan", json={**good, "insertion_frame": [0, 0, 0, 1e30]}, timeout=60)
    assert r.status_code == 422 and "yaw" in r.text
    r = httpx.post(f"{server}/plan", json={**good, "insertion_frame": [500, 0, 0]}, timeout=60)  # 500 mm: off any part
    assert r.status_code == 422 and "insertion_frame x" in r.text
    trial = {**good, "grasp": [0, 0, -0.3, 0], "estimate": [0, 0, 0, 0]}
    r = httpx.post(f"{server}/simulate", json=trial, timeout=60)
    assert r.status_code == 400 and "inside the table" in r.json()["detail"]
    info = httpx.get(f"{server}/models").json()
    assert info["source"] == "shipped" and "/" not in info["source"]


def test_a_users_fixture_becomes_a_task_that_plan_and_simulate_insert_into(
    server: str, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """POST /tasks: a key into its slot; the plan verified in that fixture and
    the simulated insertion answer about it (seated, the lateral error); bad fixtures are a 4xx."""
    from tests.task_meshes import ASSEMBLIES

    a = ASSEMBLIES["key_slot"](tmp_path_factory.mktemp("key_slot"))
    r = httpx.post(f"{server}/meshes", files={"file": ("key.stl", a.part.read_bytes())}, data={"units": "mm"}, timeout=60)
    mesh_id = r.json()["mesh_id"]
    part = {"mesh_id": mesh_id, "family": "shape", "units": "mm", "decompose": "slice"}
    form = {**part, "fixture_units": "mm"}
    r = httpx.post(f"{server}/tasks", files={"file": ("slot.stl", a.fixture.read_bytes())}, data=form, timeout=120)
    assert r.status_code == 200, r.text
    task = r.json()
    assert task["clearance_mm"] == pytest.approx(0.2, abs=0.01) and "a slot" in task["feature"]
    assert np.allclose(task["mating_frame"]["in_file"][:2], a.seated[:2], atol=0.2)  # the key's seat in its slot
    assert len(task["fixture_mesh"]["faces"]) % 3 == 0 and len(task["seated_part_mesh"]["vertices"]) % 3 == 0
    plan = httpx.post(f"{server}/plan", json={**part, "task_id": task["task_id"], "verify": 2, "verify_draws": 2}, timeout=120)
    assert plan.status_code == 200, plan.text
    assert plan.json()["verification"]["checked"] == 2
    trial = {**part, "task_id": task["task_id"], "grasp": plan.json()["grasp"], "estimate": plan.json()["predicted_displacement"]}
    sim = httpx.post(f"{server}/simulate", json=trial, timeout=120)
    assert sim.status_code == 200, sim.text
    assert sim.json()["task"] == "fixture" and isinstance(sim.json()["seated"], bool) and "lateral error" in sim.json()["outcome"]
    seen = httpx.post(
        f"{server}/simulate", json={**trial, "observe": True}, timeout=120
    )  # the in-hand view in the user's fixture
    assert seen.status_code == 200, seen.text
    assert seen.json()["task"] == "fixture" and seen.json()["observed"]["view"] == "ok", seen.json().get("observed")
    searched = httpx.post(f"{server}/simulate", json={**trial, "search": "spiral"}, timeout=120)  # issue 38's search
    assert searched.status_code == 200 and searched.json()["search_s"] >= 0.0, searched.text
    r = httpx.post(f"{server}/simulate", json={**trial, "search": "spiral:force=-1"}, timeout=60)
    assert r.status_code == 422 and "force" in r.text, r.text
    # a fixture that is a plain block has nothing to mate with; a task id not kept is a 404; a part of another family a 400
    block = trimesh.creation.box([40.0, 40.0, 20.0])
    block.apply_translation([0, 0, 10])
    path = tmp_path_factory.mktemp("block") / "block.stl"
    block.export(path)
    r = httpx.post(f"{server}/tasks", files={"file": ("block.stl", path.read_bytes())}, data=form, timeout=60)
    assert r.status_code == 400 and "found no mating feature in 'block.stl'" in r.json()["detail"], r.text
    assert "/tmp" not in r.json()["detail"]
    r = httpx.post(f"{server}/simulate", json={**trial, "task_id": "f" * 64}, timeout=60)
    assert r.status_code == 404 and "POST /tasks" in r.json()["detail"]
    r = httpx.post(f"{server}/simulate", json={**trial, "insertion_frame": [1.0, 0.0, 0.0]}, timeout=60)  # another seat
    assert r.status_code == 400 and "made for another part or insertion frame" in r.json()["detail"], r.text
    r = httpx.post(f"{server}/simulate", json={**trial, "family": "bracket"}, timeout=60)
    assert r.status_code == 400 and "assembles shapes" in r.json()["detail"], r.text


def test_a_fixture_of_several_features_takes_the_one_chosen(server: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    """POST /tasks: a base with three shafts fits the gear on each alike: refused naming them (400),
    seated on the one ``feature`` or ``near`` chooses, as ``tasks import`` does."""
    from tests.task_meshes import NEW_ASSEMBLIES, SHAFTS_X

    a = NEW_ASSEMBLIES["three_shafts"](tmp_path_factory.mktemp("three_shafts"))
    r = httpx.post(f"{server}/meshes", files={"file": ("gear.stl", a.part.read_bytes())}, data={"units": "mm"}, timeout=60)
    part = {"mesh_id": r.json()["mesh_id"], "family": "gear", "units": "mm", "decompose": "slice", "fixture_units": "mm"}
    files = {"file": ("base.stl", a.fixture.read_bytes())}
    r = httpx.post(f"{server}/tasks", files=files, data=part, timeout=120)
    assert r.status_code == 400 and "fits 3 features" in r.json()["detail"], r.text
    for chosen in ({"near": f"{SHAFTS_X[2]},0"}, {"feature": "2"}):
        r = httpx.post(f"{server}/tasks", files=files, data={**part, **chosen}, timeout=120)
        assert r.status_code == 200, r.text
        x = r.json()["mating_frame"]["in_file"][0]
        assert x == pytest.approx(SHAFTS_X[2] if "near" in chosen else SHAFTS_X[1], abs=0.05), (chosen, x)
    r = httpx.post(f"{server}/tasks", files=files, data={**part, "near": "1,2,3"}, timeout=60)
    assert r.status_code == 422 and "near" in r.text


def test_a_plan_verifies_by_successive_halving_where_asked(server: str, ring: bytes) -> None:
    """``verify_schedule``: halving checks K grasps in fewer insertions and says so; without
    ``verify`` it is refused beside the field (422), as an unknown schedule is."""
    mesh_id = _mesh_id(server, ring)
    lent = httpx.get(f"{server}/health").json()["queue"]["lent"]
    r = httpx.post(f"{server}/plan", json=_ring_body(mesh_id, verify=3, verify_draws=2, verify_schedule="halving"), timeout=120)
    assert r.status_code == 200, r.text
    checked = r.json()["verification"]
    assert checked["schedule"] == "halving" and checked["simulated"] <= 3 + 2 * 1
    queue = httpx.get(f"{server}/health").json()["queue"]
    if queue["max_in_flight"] > 1 and (os.cpu_count() or 1) > 1:  # an idle server's free slots verify beside it
        assert queue["lent"] > lent and queue["in_flight"] == 0, queue
    assert r.json()["timings_ms"]["verify_cpu"] > 0  # the trials' CPU time, on every thread that ran them
    for more in ({"verify_schedule": "halving"}, {"verify": 2, "verify_schedule": "thirds"}):
        r = httpx.post(f"{server}/plan", json=_ring_body(mesh_id, **more), timeout=60)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "verify_schedule"], r.text


def test_a_socket_in_a_wall_is_a_task_with_its_axis(server: str, tmp_path_factory: pytest.TempPathFactory) -> None:
    """POST /tasks with ``axis``, as ``tasks import --axis``: the bar's socket in the wall found
    along +x with its clearance; an axis that is not one refused (422) naming it."""
    import trimesh
    from tests.test_side_socket import BAR, DEPTH, GAP, SIDE, wall_stl

    root = tmp_path_factory.mktemp("side")
    trimesh.creation.box([BAR, SIDE, SIDE]).export(root / "bar.stl")
    r = httpx.post(
        f"{server}/meshes", files={"file": ("bar.stl", (root / "bar.stl").read_bytes())}, data={"units": "mm"}, timeout=60
    )
    part = {
        "mesh_id": r.json()["mesh_id"],
        "family": "shape",
        "units": "mm",
        "insertion_frame": f"{BAR / 2:g},0,0",
        "decompose": "slice",
        "fixture_units": "mm",
    }
    files = {"file": ("wall.stl", wall_stl(root / "wall.stl").read_bytes())}
    r = httpx.post(f"{server}/tasks", files=files, data={**part, "axis": "+x"}, timeout=120)
    assert r.status_code == 200, r.text
    got = r.json()
    assert got["axis"] == [1.0, 0.0, 0.0] and abs(got["clearance_mm"] - GAP) < 0.02 and abs(got["depth_mm"] - DEPTH) < 0.05
    r = httpx.post(f"{server}/tasks", files=files, data={**part, "axis": "sideways"}, timeout=60)
    assert r.status_code == 422 and "axis must be" in r.text and "sideways" in r.text, r.text


class _Clock:
    """A test's clock: seconds that move only when told."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_full_queue_refuses_at_once_with_retry_after() -> None:
    """One computing, none waiting: a second request is refused (Busy: 503) without waiting, its
    Retry-After the first one's predicted remaining time; once it is done the queue takes work again."""
    from asmgrasp.service.queue import Busy, WorkQueue

    clock = _Clock()
    queue = WorkQueue(1, 0, 30.0, clock=clock)
    with queue.slot(5.0, "the first plan"):
        clock.now = 2.0  # 3 s of the first left
        with pytest.raises(Busy) as refused, queue.slot(0.1, "the plan"):
            pass
        assert refused.value.retry_after_s == 3
        assert refused.value.message == (
            "the server is busy (1 computing and 0 waiting: all it holds, asmgrasp serve --max-in-flight and"
            " --max-waiting); retry after 3 s"
        )
        assert queue.status()["in_flight"] == 1 and queue.status()["refused"] == 1
    with queue.slot(0.1, "the plan"):
        assert queue.status()["in_flight"] == 1
    assert queue.status() | {"slowdown": None} == {
        "in_flight": 0,
        "waiting": 0,
        "heavy": 0,
        "max_in_flight": 1,
        "max_waiting": 0,
        "budget_s": 30.0,
        "slowdown": None,
        "served": 2,
        "refused": 1,
        "lent": 0,
    }


def test_a_request_borrows_the_slots_nobody_holds_or_waits_for_and_gives_them_back() -> None:
    """``WorkQueue.spare``: of three slots, a computing request is lent the two free ones (held:
    a newcomer is predicted to wait as long as the lender), none while every slot is held; they
    come back at the block's end, and the lender's wall time leaves ``slowdown`` alone."""
    import threading

    from asmgrasp.service.queue import WorkQueue

    now = [0.0]
    queue = WorkQueue(3, 2, 30.0, clock=lambda: now[0])
    with queue.slot(4.0, "the plan") as job:
        with queue.spare(job, 5) as extra:
            assert extra == 2 and queue.status()["in_flight"] == 3
            free, _ = queue._schedule(now[0])
            assert min(free) == pytest.approx(4.0)  # every slot busy about as long as the lender
        assert queue.status()["in_flight"] == 1 and queue.status()["lent"] == 2
        now[0] += 40.0  # ten times its estimate: a lender's wall time is not one core's
    assert queue.status()["slowdown"] == 1.0
    gate, ran = threading.Event(), threading.Event()
    with queue.slot(1.0, "the plan") as job:
        with queue.slot(1.0, "a second plan"):

            def third() -> None:
                with queue.slot(1.0, "a third plan"):
                    ran.set()
                    gate.wait(5)

            t = threading.Thread(target=third)
            t.start()
            assert ran.wait(5)
            with queue.spare(job, 5) as extra:
                assert extra == 0  # all three computing
        gate.set()
        t.join(5)
    assert queue.status()["lent"] == 2


def test_a_request_the_load_would_make_late_is_refused_and_one_that_fits_waits_its_turn() -> None:
    """One computing (8 s of work), one place to wait, a budget of 10 s: a request of 3 s would end
    at 11 s (refused, Retry-After 1); one of 2 s waits and runs once the first is done; a third finds
    the waiting place taken."""
    import threading

    from asmgrasp.service.queue import Busy, WorkQueue

    queue = WorkQueue(1, 1, 10.0, clock=_Clock())
    ran = threading.Event()

    def waiter() -> None:
        with queue.slot(2.0, "the second plan"):
            ran.set()

    with queue.slot(8.0, "the first plan"):
        with pytest.raises(Busy) as late, queue.slot(3.0, "the plan"):
            pass
        assert late.value.retry_after_s == 1 and "would be answered in about 11.0 s, past its budget of 10 s" in str(late.value)
        second = threading.Thread(target=waiter)
        second.start()
        while queue.status()["waiting"] < 1:  # until the second waits (no time asserted)
            threading.Event().wait(0.01)
        with pytest.raises(Busy) as full, queue.slot(0.1, "the plan"):
            pass
        assert full.value.retry_after_s == 8 and "1 computing and 1 waiting" in str(full.value)
        assert not ran.is_set()
    second.join()
    assert ran.is_set() and queue.status()["served"] == 2


def test_long_requests_leave_a_slot_for_short_ones() -> None:
    """Two slots, a budget of 80 s (heavy: over 10 s): one heavy request computing, a second is
    refused (Retry-After: when the first ends) while a short one still gets the other slot."""
    from asmgrasp.service.queue import Busy, WorkQueue

    queue = WorkQueue(2, 2, 80.0, clock=_Clock())
    with queue.slot(20.0, "the first verification"):
        with pytest.raises(Busy) as refused, queue.slot(20.0, "the verification"):
            pass
        assert refused.value.retry_after_s == 20
        assert refused.value.message == (
            "the server is busy (1 computing and 0 waiting): 1 requests of more than 10 s are computing or waiting,"
            " the most it takes at once (a slot stays for shorter ones); the verification would take about 20.0 s;"
            " retry after 20 s"
        )
        with queue.slot(1.0, "the plan"):
            assert queue.status()["in_flight"] == 2 and queue.status()["heavy"] == 1


def test_the_queue_refuses_bad_sizes_naming_them() -> None:
    from asmgrasp.errors import InputError
    from asmgrasp.service.queue import WorkQueue

    with pytest.raises(InputError, match=r"^max_in_flight must be an integer in \[1, 256\] requests, got 0$"):
        WorkQueue(0, 1, 10.0)
    with pytest.raises(InputError, match=r"^budget_s must be a number in \[0.1, 3600\] s, got -1.0$"):
        WorkQueue(1, 1, -1.0)


def test_a_cost_over_the_budget_names_the_estimate_and_what_fits() -> None:
    from asmgrasp.service import budget

    cost = budget.plan_cost(20000, 16, 16, 10, 0.25)
    assert cost.field == "verify" and cost.seconds == pytest.approx(
        budget.REQUEST_BASE_S + budget.networks_s(20000) + budget.build_s(10) + 256 * 0.25
    )
    with pytest.raises(budget.OverBudget) as over:
        cost.within(30.0)
    assert over.value.status_code == 422
    (error,) = over.value.detail
    assert error["loc"] == ["body", "verify"] and error["type"] == "over_budget"
    trials = int((30.0 - budget.REQUEST_BASE_S - budget.networks_s(20000) - budget.build_s(10)) / 0.25)
    assert error["msg"] == (
        "verify 16 x verify_draws 16 = 256 insertion trials of this part (about 0.25 s each: 10 pieces) and 20000"
        f" candidates (about {budget.networks_s(20000):.1f} s) come to about {cost.seconds:.1f} s of computing; the"
        " server's budget is 30 s a"
        f" request (asmgrasp serve --budget-s): at most {trials} trials (verify x verify_draws) with 20000 candidates"
    )
    assert budget.plan_cost(1000, 0, 4, 10, 0.25).within(30.0) < 1.0
    with pytest.raises(budget.OverBudget) as plain:
        budget.plan_cost(20000, 0, 4, 10, 0.25).within(1.0)
    assert plain.value.detail[0]["loc"] == ["body", "candidates"]
    assert plain.value.detail[0]["msg"].endswith(f"at most {budget.most_candidates(1.0 - budget.REQUEST_BASE_S)} candidates")


def test_a_simulation_with_the_in_hand_view_counts_the_view() -> None:
    """``/simulate`` with ``observe`` costs the view and its registration too: the prior until the
    part's own view was measured, then that; a grasp that lifted nothing measured no view."""
    from asmgrasp.service import budget

    costs, key = budget.TrialCosts(), ("mesh", "gear")
    plain = budget.simulate_cost(10, 0.1)
    seen = budget.simulate_cost(10, 0.1, costs.view_s(key))
    assert seen.seconds == pytest.approx(plain.seconds + budget.VIEW_S) and "in-hand view" in seen.parts
    assert "in-hand view" not in plain.parts and seen.field == "observe"
    costs.record_view(key, 0.0)  # nothing lifted: no view to measure
    assert costs.view_s(key) == budget.VIEW_S
    costs.record_view(key, 0.04)
    assert costs.view_s(key) == 0.04 and budget.simulate_cost(10, 0.1, costs.view_s(key)).field == "grasp"
    with pytest.raises(budget.OverBudget) as over:
        seen.within(0.3)
    assert over.value.detail[0]["loc"] == ["body", "observe"] and "in-hand view" in over.value.detail[0]["msg"]


class _Tiny:
    """The app served in this process (uvicorn on a thread, a real HTTP client), with its queue."""

    def __init__(self, url: str, queue: Any) -> None:
        self.url, self.queue = url, queue

    def get(self, path: str) -> httpx.Response:
        return httpx.get(f"{self.url}{path}", timeout=120)

    def post(self, path: str, **kwargs: Any) -> httpx.Response:
        return httpx.post(f"{self.url}{path}", timeout=120, **kwargs)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_Tiny]:
    """A server with a queue of one slot, no waiting and a budget of 5 s, in this process: a test
    holds the queue's slot (``app.state.queue``) as a blocked worker would."""
    import threading

    import uvicorn

    from asmgrasp.service.app import create_app
    from asmgrasp.service.queue import WorkQueue

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        app = create_app(queue=WorkQueue(1, 0, 5.0))
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
        thread = threading.Thread(target=server.run, daemon=True)
        thread.start()
        while not server.started and thread.is_alive():
            time.sleep(0.05)
        yield _Tiny(f"http://127.0.0.1:{port}", app.state.queue)
        server.should_exit = True
        thread.join(timeout=30)


def test_a_full_queue_answers_503_with_retry_after_while_health_and_the_page_answer(tiny: _Tiny, ring: bytes) -> None:
    r = tiny.post("/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"})
    assert r.status_code == 200, r.text
    body = _ring_body(r.json()["mesh_id"])
    with tiny.queue.slot(4.0, "a blocked worker"):
        busy = tiny.post("/plan", json=body)
        assert busy.status_code == 503 and busy.headers["retry-after"].isdigit() and int(busy.headers["retry-after"]) >= 1
        assert busy.json()["detail"].startswith("the server is busy (1 computing and 0 waiting")
        assert tiny.post("/plan/view", json=body).status_code == 503
        assert tiny.post("/meshes/generated", json={"family": "gear"}).status_code == 503
        health = tiny.get("/health")
        assert health.status_code == 200 and health.json()["queue"]["in_flight"] == 1
        for cheap in ("/cells", "/models", "/families", "/", "/static/app.js"):
            assert tiny.get(cheap).status_code == 200, cheap
    assert tiny.post("/plan", json=body).status_code == 200


def test_a_plan_over_the_budget_gets_a_422_naming_it_beside_its_field(tiny: _Tiny, ring: bytes) -> None:
    mesh_id = tiny.post("/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}).json()["mesh_id"]
    r = tiny.post("/plan", json=_ring_body(mesh_id, candidates=20000, verify=16, verify_draws=16))
    assert r.status_code == 422, r.text
    (error,) = r.json()["detail"]
    assert error["loc"] == ["body", "verify"] and error["type"] == "over_budget"
    assert error["msg"].startswith("verify 16 x verify_draws 16 = 256 insertion trials of this part")
    assert "the server's budget is 5 s a request (asmgrasp serve --budget-s): at most" in error["msg"]
    assert tiny.post("/plan/view", json=_ring_body(mesh_id, candidates=20000, verify=16, verify_draws=16)).status_code == 422
    assert tiny.get("/health").json()["queue"]["in_flight"] == 0  # refused before it took a slot


def test_serve_refuses_bad_queue_sizes_naming_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    from asmgrasp.service.launch import main

    for flags, said in (
        (["--max-in-flight", "0"], "--max-in-flight must be an integer in [1, 256] requests, got 0"),
        (["--max-waiting", "-1"], "--max-waiting must be an integer in [0, 4096] requests, got -1"),
        (["--budget-s", "0"], "--budget-s must be a number in [0.1, 3600] s, got 0.0"),
    ):
        with pytest.raises(SystemExit) as exited:
            main(flags)
        assert exited.value.code == 2 and said in capsys.readouterr().err


def test_the_service_keeps_a_parts_simulator_between_requests_and_answers_as_a_fresh_one(server: str, ring: bytes) -> None:
    mesh_id = httpx.post(f"{server}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}, timeout=60).json()[
        "mesh_id"
    ]
    trial = {"mesh_id": mesh_id, "family": "gear", "units": "mm", "grasp": [0.02, 0, 0, 0.3], "estimate": [0, 0, 0, 0], "seed": 3}
    first = httpx.post(f"{server}/simulate", json=trial, timeout=120)  # built here (or kept from another test's)
    kept = httpx.get(f"{server}/health").json()["simulators"]
    again = httpx.post(f"{server}/simulate", json=trial, timeout=120)
    assert first.status_code == again.status_code == 200, first.text
    a, b = ({k: v for k, v in r.json().items() if k != "timings_ms"} for r in (first, again))
    assert a == b  # a kept simulator gives the trial a fresh one gives
    part = {k: v for k, v in trial.items() if k not in ("grasp", "estimate")}  # a plan's body has no grasp (422)
    plan = httpx.post(f"{server}/plan", json={**part, "verify": 2, "verify_draws": 2, "candidates": 200}, timeout=120)
    assert plan.status_code == 200 and plan.json()["verification"]["checked"] == 2
    after = httpx.get(f"{server}/health").json()["simulators"]
    assert after["lent"] - kept["lent"] == 2 and after["built"] == kept["built"] >= 1  # both borrowed the kept one


def test_simulate_with_observe_answers_the_in_hand_view_beside_the_estimate(server: str, ring: bytes) -> None:
    """``/simulate`` with ``observe``: the insertion corrected by the in-hand view; the answer adds
    the view's verdict, the displacement it gave (in the plan's axes) and the view's picture."""
    import base64

    mesh_id = httpx.post(f"{server}/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"}, timeout=60).json()[
        "mesh_id"
    ]
    plan = httpx.post(f"{server}/plan", json={"mesh_id": mesh_id, "family": "gear", "units": "mm"}, timeout=120).json()
    trial = {"mesh_id": mesh_id, "family": "gear", "units": "mm", "grasp": plan["grasp"], "seed": 2}
    trial["estimate"] = plan["predicted_displacement"]
    plain = httpx.post(f"{server}/simulate", json=trial, timeout=120)
    seen = httpx.post(f"{server}/simulate", json={**trial, "observe": True}, timeout=120)
    assert plain.status_code == seen.status_code == 200, seen.text
    assert "observed" not in plain.json()
    observed = seen.json()["observed"]
    assert observed["view"] == "ok" and observed["trusted"] is True, observed["view"]  # it lifts the ring; trusted
    assert len(observed["displacement_in_plan_axes"]) == 4
    assert base64.b64decode(observed["picture"].split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    legend = observed["picture_legend"]  # the depth it spans: the part near the grasp point, the hand behind it
    near = legend["distance_mm"]  # the cell's 150 mm, nearer for a part as small as this ring ([inhand] fit)
    assert 30.0 <= near < 150.0 and legend["pixels"] == 96, legend
    assert 0.5 * near < legend["near_mm"] < near < legend["far_mm"] < near + 250.0, legend
    view_said, measured = observed["displacement_in_plan_axes"][:3], seen.json()["measured_displacement"][:3]
    assert max(abs(a - b) for a, b in zip(view_said, measured, strict=True)) < 1e-3  # the view's estimate: near the truth
    r = httpx.post(f"{server}/simulate", json={**trial, "observe": "yes"}, timeout=60)
    assert r.status_code == 422 and "observe" in r.text
    off = {**trial, "grasp": [0.08, 0.0, 0.0, 0.0], "observe": True}  # beside the ring: nothing lifted, nothing to see
    missed = httpx.post(f"{server}/simulate", json=off, timeout=120).json()
    assert missed["outcome"] == "not lifted" and missed["observed"]["view"] == "not lifted", missed["observed"]
    assert missed["observed"]["trusted"] is False and "picture" not in missed["observed"]


def test_every_body_refuses_a_field_it_does_not_know_naming_it(server: str, ring: bytes) -> None:
    """``/plan``, ``/plan/view``, ``/simulate``, ``/meshes/generated`` and the upload form: an unknown
    field is a 422 naming it (it was silently ignored: a misspelt ``candiates`` planned 1,000)."""
    body = _ring_body(_mesh_id(server, ring))
    trial = {**{k: v for k, v in body.items() if k != "candidates"}, "grasp": [0, 0, 0, 0], "estimate": [0, 0, 0, 0]}
    for path, sent in (
        ("/plan", {**body, "candiates": 50}),
        ("/plan/view", {**body, "candiates": 50}),
        ("/simulate", {**trial, "candiates": 50}),
        ("/meshes/generated", {"family": "gear", "candiates": 50}),
    ):
        r = httpx.post(f"{server}{path}", json=sent, timeout=60)
        assert r.status_code == 422, (path, r.text)
        (error,) = r.json()["detail"]
        assert error["loc"] == ["body", "candiates"] and "unknown field 'candiates'" in error["msg"], (path, error)
    form = {"family": "gear", "units": "mm", "insertion_frame": "0,0,0", "candiates": "50"}
    r = httpx.post(f"{server}/plan/upload", files={"file": ("ring.stl", ring)}, data=form, timeout=60)
    assert r.status_code == 422, r.text
    (error,) = r.json()["detail"]
    assert error["loc"] == ["body", "candiates"] and "unknown field 'candiates'" in error["msg"]


def test_the_upload_form_is_the_plan_request_spelled_as_text(server: str, ring: bytes) -> None:
    """The form's fields are ``PlanRequest``'s (so PlanOptions'), with its defaults, checked by it:
    a variant, its seed and a switch spelled as text plan what ``/plan``'s JSON plans, and its
    refusals are ``/plan``'s, beside the same field."""
    from asmgrasp.service.forms import PlanForm
    from asmgrasp.service.schemas import SERVICE_OPTIONS, PlanRequest

    assert set(PlanForm.model_fields) == {"file"} | set(PlanRequest.model_fields) - {"mesh_id"}
    assert set(SERVICE_OPTIONS) <= set(PlanForm.model_fields)
    schema = httpx.get(f"{server}/openapi.json").json()["components"]["schemas"]
    form = schema["PlanForm"]
    assert form["required"] == ["file", "family"] and form["additionalProperties"] is False
    assert form["properties"]["candidates"]["default"] == 1000 and form["properties"]["pose"]["default"] == "0,0,0"
    assert form["properties"]["variant"]["enum"] == schema["PlanRequest"]["properties"]["variant"]["enum"]
    mesh_id = _mesh_id(server, ring)
    asked = {"variant": "gqn_only", "seed": 7, "candidates": 100}
    planned = httpx.post(f"{server}/plan", json={**_ring_body(mesh_id), **asked}, timeout=60)
    assert planned.status_code == 200, planned.text
    text = {"family": "gear", "units": "mm", "insertion_frame": "0,0,0", **{k: str(v) for k, v in asked.items()}}
    one = httpx.post(f"{server}/plan/upload", files={"file": ("ring.stl", ring)}, data=text, timeout=60)
    assert one.status_code == 200, one.text
    assert one.json()["variant"] == "gqn_only" and one.json()["grasp"] == planned.json()["grasp"]
    for field, value in (("verify", "2"), ("seed", "1.5"), ("pose", "0,zero,0"), ("bore_mm", "1")):
        sent = {**text, field: value}  # verify 2 of gqn_only: PlanOptions' own check, as /plan's
        r = httpx.post(f"{server}/plan/upload", files={"file": ("ring.stl", ring)}, data=sent, timeout=60)
        j = httpx.post(f"{server}/plan", json={**_ring_body(mesh_id), **asked, field: _json_value(value)}, timeout=60)
        assert r.status_code == j.status_code == 422, (field, r.text, j.text)
        assert [e["loc"] for e in r.json()["detail"]] == [e["loc"] for e in j.json()["detail"]], (field, r.text, j.text)


def _json_value(text: str) -> object:
    """A form's text as the JSON value a client of ``/plan`` would send."""
    if "," in text:
        return [_json_value(t) for t in text.split(",")]
    try:
        return float(text) if "." in text else int(text)
    except ValueError:
        return text


@pytest.fixture
def toy_family() -> Iterator[str]:
    """A family registered after the service's modules were imported (the shape generator under its
    own name, stream and code, reading the shapes' networks) with its own task."""
    import dataclasses

    from asmgrasp.parts import FAMILIES, register_family, unregister_family
    from asmgrasp.tasks import register_task, unregister
    from asmgrasp.tasks.slots import Slots

    class Studs(Slots):
        name = "studs"
        family = "stud"
        target_word = "slot"

    register_family(
        dataclasses.replace(
            FAMILIES["shape"], name="stud", stream=79, code=79, task="studs", help="toy studs", context=None, reads="shape"
        )
    )
    try:
        register_task(Studs)
        try:
            yield "stud"
        finally:
            unregister("studs")
    finally:
        unregister_family("stud")


def test_a_family_registered_after_import_is_the_services_too(toy_family: str, ring: bytes) -> None:
    from fastapi.testclient import TestClient

    from asmgrasp.service.app import create_app

    with TestClient(create_app()) as client:
        schema = client.get("/openapi.json").json()["components"]["schemas"]
        for model in ("PlanRequest", "SimulateRequest", "GeneratedRequest", "PlanForm"):
            assert toy_family in schema[model]["properties"]["family"]["enum"], model
        assert toy_family in client.get("/families").json()["families"]
        made = client.post("/meshes/generated", json={"family": toy_family, "index": 0, "seed": 0})
        assert made.status_code == 200, made.text
        body = {"mesh_id": made.json()["mesh_id"], "family": toy_family, "candidates": 100}
        planned = client.post("/plan", json=body)
        assert planned.status_code == 200, planned.text
        one = client.post("/plan/upload", files={"file": ("ring.stl", ring)}, data={"family": toy_family, "units": "mm"})
        assert one.status_code == 200, one.text  # the form takes it too
        refused = client.post("/plan", json={**body, "family": "widget"})
        assert refused.status_code == 422 and toy_family in refused.json()["detail"][0]["msg"]


def test_the_warm_up_plans_before_the_first_user_and_keeps_nothing(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """``create_app(warm_up=True)`` (``asmgrasp serve``'s default) plans a generated gear as the page
    would, then holds no mesh or part of it; the first user's plan is answered as any other."""
    from fastapi.testclient import TestClient

    from asmgrasp.service import app as app_module

    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))
    seen: list[Any] = []
    original = app_module.warm
    monkeypatch.setattr(app_module, "warm", lambda svc: (seen.append(svc), original(svc)))
    with TestClient(app_module.create_app(warm_up=True)) as c:
        assert len(seen) == 1
        health = c.get("/health").json()
        assert (health["meshes"], health["parts"], health["store_bytes"], health["evicted_bytes"]) == (0, 0, 0, 0)
        made = c.post("/meshes/generated", json={"family": "gear", "index": 0, "seed": 0}).json()
        body = {"mesh_id": made["mesh_id"], "family": "gear", "units": "m", "insertion_frame": made["insertion_frame"]}
        r = c.post("/plan/view", json=body)
        assert r.status_code == 200 and r.json()["part"]["family"] == "gear"
    assert (tmp_path / "cache").is_dir()  # the warm-up's part was decomposed into the server's cache, not the user's
