"""The planning service: a real server on loopback, a real HTTP client, bad input never a 500."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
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
    }
    seen: dict[str, set[int]] = {}
    calls: dict[str, int] = {}

    def fuzz(op: Any, mode: Any) -> None:
        name = f"{op.method.upper()} {op.path}"

        @settings(max_examples=examples(20), deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate])
        @given(case=op.as_strategy(generation_mode=mode))
        def check(case: schemathesis.Case) -> None:
            calls[name] = calls.get(name, 0) + 1
            if name == "POST /plan" and isinstance(case.body, dict) and calls[name] % 2:
                case.body["mesh_id"] = mesh_id  # every other body names the uploaded mesh
            response = case.call(base_url=server, timeout=120)
            seen.setdefault(name, set()).add(response.status_code)
            assert response.status_code < 500, (name, mode, case.body, response.text[:500])

        check()

    for op in operations:
        fuzz(op, schemathesis.GenerationMode.POSITIVE)
        if op.method.upper() == "POST":  # the GETs take nothing that could break the schema
            fuzz(op, schemathesis.GenerationMode.NEGATIVE)
    assert seen.keys() == {f"{op.method.upper()} {op.path}" for op in operations}
    assert 200 in seen["GET /health"] and any(400 <= s < 500 for s in seen["POST /meshes"])
    assert 200 in seen["POST /plan"] and seen["POST /plan"] & {400, 404, 422}  # planned, and refused
