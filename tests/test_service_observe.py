"""``POST /observe`` (issue 37): ``asmgrasp observe`` on uploads. The data is made here, as
tests/test_observe_image.py makes it: a generated bracket's mesh uploaded and planned through the
service (``POST /plan/upload``), the plan executed in simulation to its view with the simulated
in-hand view (its estimate kept), and that view's depth image (the part and the fingers) written as
a real camera's files (a 16-bit PNG, BOP's ``camera.json``, the camera's pose in the base frame).
The service's answer is ``api.observe_image``'s on the same plan and image, and the simulated
view's estimate within 0.1 mm / 0.1 deg; bad inputs are a 4xx naming the field, with no server
path and no file left."""

from __future__ import annotations

import hashlib
import io
import json
import math
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from PIL import Image

#: The plan's trial seed and candidates: a grasp that lifts the bracket (a view to observe).
SEED = "1"
CANDIDATES = "500"
#: The PNG's depth unit, mm (BOP's depth_scale): 10 um a unit.
DEPTH_SCALE_MM = 0.01


@dataclass(frozen=True)
class Case:
    """A plan made through the service and its in-hand view as a real camera's files."""

    stl: bytes
    other_stl: bytes  # another bracket's mesh
    plan: dict[str, Any]
    png: bytes
    camera_json: str
    inline: str  # fx,fy,cx,cy
    camera_pose: str  # its 4 x 4 as JSON rows
    estimate: np.ndarray  # the simulated view's, the same trial
    depth: np.ndarray  # m
    part: Any  # the part as the service reads the mesh


def _stl(part: Any) -> bytes:
    data = trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False).export(file_type="stl")
    assert isinstance(data, bytes)
    return data


def _png(depth: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.round(depth * 1e3 / DEPTH_SCALE_MM).astype(np.uint16)).save(buf, format="PNG")
    return buf.getvalue()


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def _z_depth(view: Any, cell: Any) -> np.ndarray:
    """The view's depth image as a real camera gives it: z along the optical axis (m; 0: none)."""
    from asmgrasp.sim.inhand import camera_frame, ray_directions

    cam = cell.inhand
    frame = camera_frame(cam, float(view.hand[3]))
    along = (ray_directions(cam, frame) @ frame)[:, 2]
    length = view.depth.reshape(-1).astype(np.float64)
    return np.where(np.isfinite(length), length * along, 0.0).reshape(cam.pixels, cam.pixels)


def _service_part(stl: bytes, where: Path) -> Any:
    """The part as the service reads an uploaded mesh (``service.planning._part_from``'s call)."""
    from asmgrasp.cad import load_mesh_part
    from asmgrasp.service.planning import MAX_FACES

    path = where / "bracket.stl"
    path.write_bytes(stl)
    name = f"mesh_{hashlib.sha256(stl).hexdigest()[:12]}"
    part, _ = load_mesh_part(path, "bracket", "auto", "m", bore=None, decompose="auto", name=name, max_faces=MAX_FACES)
    return part


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    from asmgrasp.service.app import create_app

    with pytest.MonkeyPatch.context() as mp:  # the server's CoACD cache: never the user's ~/.cache
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        with TestClient(create_app()) as c:
            yield c


@pytest.fixture(scope="module")
def case(client: Any, tmp_path_factory: pytest.TempPathFactory) -> Case:
    from asmgrasp import api
    from asmgrasp.cell import default_cell
    from asmgrasp.planner.observe import Observer
    from asmgrasp.planner.robot import table_pose
    from asmgrasp.sim.inhand import camera_frame, pinhole
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.types import Displacement, Grasp, Pose

    stl = _stl(api.generate_part("bracket", seed=0))
    form = {"family": "bracket", "seed": SEED, "candidates": CANDIDATES}
    r = client.post("/plan/upload", files={"file": ("bracket.stl", stl)}, data=form)
    assert r.status_code == 200, r.text
    plan = r.json()
    assert plan["robot"]["view"] is not None  # the grasp lifts: a view to observe
    part, cell = _service_part(stl, tmp_path_factory.mktemp("observe")), default_cell()
    # the plan's execution (noise exact, the part dropped where the request put it), with the simulated view
    sim = InsertionSimulator(part, cell=cell)
    seeing = Observer(sim, part, Displacement(*plan["predicted_displacement"]), seed=0)
    result = sim.insert(Grasp(*plan["grasp"]), seeing, 0, "exact", at=Pose.planar(0.0, 0.0, 0.0))
    assert seeing.view is not None and seeing.last is not None and seeing.last.reason == "ok", seeing.last
    k = pinhole(cell.inhand)
    bop = {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height, "depth_scale": DEPTH_SCALE_MM}
    in_world = Pose.from_rotation(camera_frame(cell.inhand, float(seeing.view.hand[3])), seeing.view.camera)
    depth = _z_depth(seeing.view, cell)
    return Case(
        stl=stl,
        other_stl=_stl(api.generate_part("bracket", seed=0, index=1)),
        plan=plan,
        png=_png(depth),
        camera_json=json.dumps(bop),
        inline=f"{k.fx!r},{k.fy!r},{k.cx!r},{k.cy!r}",
        camera_pose=json.dumps(table_pose(cell.frames).compose(in_world).matrix().tolist()),
        estimate=result.estimate.as_array(),
        depth=depth,
        part=part,
    )


def _observe(client: Any, case: Case, files: dict[str, Any] | None = None, **data: Any) -> Any:
    sent: dict[str, Any] = {
        "file": ("bracket.stl", case.stl),
        "plan": ("plan.json", json.dumps(case.plan)),
        "depth": ("depth.png", case.png),
        "camera": ("camera.json", case.camera_json),
    }
    sent.update(files or {})
    form = {"family": "bracket", "camera_pose": case.camera_pose, **data}
    return client.post("/observe", files={k: v for k, v in sent.items() if v is not None}, data=form)


def _apart(a: Any, b: Any) -> tuple[float, float]:
    """The distance of two displacements' translations (mm) and of their turns (deg)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return float(np.linalg.norm(d[:3]) * 1e3), abs(math.degrees(math.remainder(float(d[3]), 2 * math.pi)))


def _no_temporary_files_left() -> None:
    assert not list(Path(tempfile.gettempdir()).glob("asmgrasp_observe_*"))  # nothing written that stays


def test_an_uploaded_in_hand_image_corrects_the_insertion_as_the_api_does(client: Any, case: Case, tmp_path: Path) -> None:
    """The plan the service answered, posted back with the in-hand image: the answer is
    ``observe --json``'s, the same as ``api.observe_image``'s on the same plan and files, and its
    displacement the simulated view's; a plan's ``inputs`` (paths on the client's machine) are
    never opened, its digest is checked."""
    from asmgrasp import api
    from asmgrasp.planner.plan_record import part_digest
    from asmgrasp.service.planning import MAX_FACES
    from asmgrasp.types import Pose

    r = _observe(client, case)
    assert r.status_code == 200, r.text
    seen = r.json()
    assert seen["view"] == "ok" and seen["trusted"], seen["view"]
    mm, deg = _apart(seen["displacement"]["observed"], case.estimate)
    assert mm < 0.1 and deg < 0.1, (mm, deg)  # the simulated view's estimate, the same trial
    assert (
        seen["displacement"]["predicted"] == case.plan["predicted_displacement"]
        and seen["displacement"]["corrected_by"] == "view"
    )
    assert seen["insertion"]["predicted"]["insertion"] == case.plan["robot"]["poses"]["insertion"]
    assert seen["hand_pose"] == case.plan["robot"]["view"]["pose"] and seen["frame"] == case.plan["robot"]["frame"]

    # the API on the same plan (its inputs naming the test's copy of the mesh, read as the service reads it) and files
    (tmp_path / "bracket.stl").write_bytes(case.stl)
    (tmp_path / "depth.png").write_bytes(case.png)
    (tmp_path / "camera.json").write_text(case.camera_json)
    options = {"insertion_frame": "auto", "units": "m", "decompose": "auto", "max_faces": MAX_FACES}
    options["name"] = f"mesh_{hashlib.sha256(case.stl).hexdigest()[:12]}"
    inputs = {
        "mesh": str(tmp_path / "bracket.stl"),
        "family": "bracket",
        "mesh_options": options,
        "digest": part_digest(case.part),
    }
    camera_pose = Pose.from_matrix(json.loads(case.camera_pose))
    expected = api.observe_image({**case.plan, "inputs": inputs}, tmp_path / "depth.png", tmp_path / "camera.json", camera_pose)
    want = expected.to_json()
    assert np.abs(np.asarray(seen["displacement"]["observed"]) - np.asarray(want["displacement"]["observed"])).max() < 1e-9
    for which in ("corrected", "predicted"):
        for key in ("pre_insertion", "insertion"):
            a, b = np.asarray(seen["insertion"][which][key]["matrix"]), np.asarray(want["insertion"][which][key]["matrix"])
            assert np.abs(a - b).max() < 1e-6, (which, key)  # the re-execution's simulation, within its rounding
    assert seen.keys() == want.keys()  # observe --json's answer
    for key in ("view", "trusted", "points", "hand_pose", "frame", "of", "units"):
        assert seen[key] == want[key], key
    assert seen["rms_mm"] == pytest.approx(want["rms_mm"], abs=1e-9) and seen["inliers"] == pytest.approx(want["inliers"])

    # the plan as a text field, the camera typed inline (the PNG's scale given), the plan's inputs naming a file
    # elsewhere: never opened (the part is the upload's), its digest checked
    elsewhere = json.dumps({**case.plan, "inputs": {**inputs, "mesh": "/nonexistent/asmgrasp_secret.stl"}})
    scale = repr(DEPTH_SCALE_MM * 1e-3)
    text = _observe(client, case, {"plan": None, "camera": None}, plan=elsewhere, camera=case.inline, depth_scale=scale)
    assert text.status_code == 200, text.text
    mm, deg = _apart(text.json()["displacement"]["observed"], seen["displacement"]["observed"])
    assert mm < 1e-3 and deg < 1e-3, (mm, deg)  # the intrinsics typed to 17 digits
    _no_temporary_files_left()


def test_the_schema_lists_observe_and_its_fields(client: Any) -> None:
    from asmgrasp.service.routes import computing_paths

    schema = client.get("/openapi.json").json()
    assert "/observe" in schema["paths"] and "/observe" in computing_paths()  # a slot of the work queue
    form = schema["components"]["schemas"]["ObserveForm"]
    assert form["required"] == ["file", "plan", "depth", "camera_pose", "family"] and form["additionalProperties"] is False
    fields = set(form["properties"])
    assert {"plan", "depth", "camera", "camera_pose", "hand_pose", "depth_scale", "topic", "family", "units"} <= fields
    assert not {"pose", "candidates", "roi", "mask"} & set(form["properties"])


def test_bad_inputs_get_one_clear_4xx_naming_the_field(client: Any, case: Case) -> None:
    """Each refusal one line naming its field (the reader's message, the upload by its client's
    name, no server path), and nothing left written."""
    small = np.zeros((90, 96))
    small[30:60, 30:60] = 0.15
    other_cell = {**case.plan, "cell": {**case.plan["cell"], "digest": "0" * 16}}
    digest = {**case.plan, "inputs": {"digest": "0" * 16}}
    cases: list[tuple[str, dict[str, Any], dict[str, str], int, str, str]] = [
        ("a depth of another size", {"depth": ("small.png", _png(small))}, {}, 400, "depth",
         "is 96x90 pixels (width x height) but its camera's image is 96x96"),
        ("an all-NaN depth", {"depth": ("nan.npy", _npy(np.full_like(case.depth, np.nan, dtype=np.float32)))}, {}, 400,
         "depth", "has no measurement"),
        ("an image without the part", {"depth": ("far.npy", _npy(np.full_like(case.depth, 2.0, dtype=np.float32)))}, {},
         400, "depth", "no point of the depth image is the part's"),
        ("a camera pose not a rotation", {}, {"camera_pose": json.dumps((2 * np.eye(4)).tolist())}, 400, "camera_pose",
         "camera_pose"),
        ("a camera pose not a pose", {}, {"camera_pose": "0,0,one"}, 400, "camera_pose", "camera_pose must be x,y,z"),
        ("a hand pose not a rotation", {}, {"hand_pose": "0,0,0.5,0,0,0,2"}, 400, "hand_pose",
         "hand_pose's quaternion qx,qy,qz,qw is not a rotation"),
        ("a camera that names a file", {"camera": None}, {"camera": "/etc/passwd"}, 400, "camera", "neither a camera file"),
        ("a plan that is not JSON", {"plan": ("plan.json", "not json")}, {}, 400, "plan", "'plan.json' is not JSON"),
        ("a plan with NaN", {"plan": ("plan.json", '{"grasp": NaN}')}, {}, 400, "plan", "finite numbers"),
        ("not a plan", {"plan": ("plan.json", '{"hello": 1}')}, {}, 400, "plan", "not a plan: expected"),
        ("a plan of another part", {"file": ("other.stl", case.other_stl)}, {}, 400, "plan", "made for another part"),
        ("a plan recording another part", {"plan": ("plan.json", json.dumps(digest))}, {}, 400, "plan",
         "made for another part"),
        ("a plan of another cell", {"plan": ("plan.json", json.dumps(other_cell))}, {}, 400, "cell", "made in the cell"),
        ("an empty plan", {"plan": None}, {"plan": " "}, 400, "plan", "plan is empty"),
        ("no plan", {"plan": None}, {}, 422, "plan", "Field required"),
        ("no depth", {"depth": None}, {}, 422, "depth", "Field required"),
        ("a field it does not know", {}, {"roi": "1,1,5,5"}, 422, "roi", "unknown field 'roi'"),
        ("a NaN depth scale", {}, {"depth_scale": "nan"}, 422, "depth_scale", "finite number"),
    ]  # fmt: skip
    for name, files, data, status, field, said in cases:
        r = _observe(client, case, files, **data)
        assert r.status_code == status, (name, r.text)
        detail = r.json()["detail"]
        if status == 422:
            assert [e["loc"] for e in detail] == [["body", field]] and said in detail[0]["msg"], (name, detail)
            continue
        assert r.json()["field"] == field and said in detail, (name, detail)
        assert "\n" not in detail and "/tmp" not in detail and "asmgrasp_observe" not in detail, (name, detail)
    _no_temporary_files_left()


def test_uploads_are_bounded_and_observing_takes_a_slot_of_the_queue(
    case: Case, tmp_path_factory: pytest.TempPathFactory
) -> None:
    """A server of 1 MiB uploads and one slot, none waiting: a file over the bound a 413 naming
    its field, and an /observe while the slot is held a 503 at once."""
    from fastapi.testclient import TestClient

    from asmgrasp.service.app import create_app
    from asmgrasp.service.queue import WorkQueue

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        app = create_app(max_upload_bytes=2**20, queue=WorkQueue(1, 0, 30.0))
    with TestClient(app) as small:
        r = _observe(small, case, {"depth": ("depth.npy", bytes(2**20 + 100))})
        assert r.status_code == 413 and r.json()["field"] == "depth" and "over the upload limit of 1048576 bytes" in r.text
        r = _observe(small, case, {"plan": ("plan.json", b" " * (2**20 + 100))})
        assert r.status_code == 413 and r.json()["field"] == "plan", r.text
        with app.state.queue.slot(5.0, "a blocked worker"):
            assert _observe(small, case).status_code == 503
        assert small.get("/health").json()["queue"]["in_flight"] == 0
