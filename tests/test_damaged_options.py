"""Options that would do nothing, refused: an option given without the one it shapes
(``--verify-draws`` without ``--verify``; ``--oracle-draws`` with ``--no-oracles``), ``evaluate --task``
given what it does not take, and the same for the service's bodies and forms (a verification's field
without ``verify``, a field no route knows). Each case on the command line exits 2 with one line naming
the option and writes nothing; over HTTP it is a 422 naming the field. The service's ``task_id`` is
checked on every plan, verified or not (a 404 for one never made, a 400 for a task made for another
insertion frame)."""

from __future__ import annotations

import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import trimesh

from asmgrasp.cli import main


@pytest.fixture(scope="module")
def w(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A shape's part file and a task directory of a key in its slot (sliced: quick)."""
    from tests.task_meshes import ASSEMBLIES

    root = tmp_path_factory.mktemp("options")
    a = ASSEMBLIES["key_slot"](root)
    args = ["parts", "import", str(a.part), "--family", "shape", "--units", "mm", "--decompose", "slice"]
    assert main([*args, "--out", str(root / "parts")]) == 0
    part = next((root / "parts").glob("*.json"))
    part.rename(root / "part.json")
    (root / "parts" / part.with_suffix(".stl").name).rename(root / part.with_suffix(".stl").name)
    args = ["tasks", "import", str(a.fixture), "--units", "mm", "--part", str(root / "part.json"), "--decompose", "slice"]
    assert main([*args, "--out", str(root / "task")]) == 0
    return root


#: ``tasks import`` of the workspace's slot and key (the options follow).
IMPORT = "tasks import {w}/key_slot_fixture.stl --units mm --part {w}/part.json --decompose slice"
#: The command (``{w}``: the workspace, ``{out}``: an output that must not appear) and a word of its refusal.
REFUSED = {
    "plan-draws-without-verify": ("plan --part {w}/part.json --verify-draws 8", "--verify-draws needs --verify K > 0"),
    "plan-draws-at-default-without-verify": ("plan --part {w}/part.json --verify-draws 4", "--verify-draws needs --verify"),
    "plan-draws-with-verify-0": ("plan --part {w}/part.json --verify 0 --verify-draws 2", "--verify-draws needs --verify"),
    "plan-robust-without-verify": ("plan --part {w}/part.json --verify-robust quantile", "--verify-robust needs --verify"),
    "plan-workers-without-verify": ("plan --part {w}/part.json --verify-workers 2", "--verify-workers needs --verify"),
    "plan-robust-bogus": ("plan --part {w}/part.json --verify 2 --verify-robust bogus", "--verify-robust must be one of"),
    "evaluate-draws-without-verify": ("evaluate --family shape --verify-draws 8 --out {out}", "--verify-draws needs --verify"),
    "evaluate-parts-with-parts-dir": (
        "evaluate --family shape --parts 3 --parts-dir {w} --out {out}",
        "--parts does nothing with --parts-dir",
    ),
    "plan-models-and-onnx": ("plan --part {w}/part.json --models {w} --onnx {w}", "not both"),
    "evaluate-robust-mean-without-verify": (
        "evaluate --family shape --verify-robust mean --out {out}",
        "--verify-robust needs --verify",
    ),
    "evaluate-oracle-draws-without-oracles": (
        "evaluate --family shape --no-oracles --oracle-draws 8 --out {out}",
        "--oracle-draws needs the oracles",
    ),
    "evaluate-oracle-pool-without-oracles": (
        "evaluate --family shape --no-oracles --oracle-pool survivors --out {out}",
        "--oracle-pool needs the oracles",
    ),
    "task-robust-bogus": (
        "evaluate --task {w}/task --verify 2 --verify-robust bogus --out {out}",
        "--verify-robust must be one of",
    ),
    "task-robust": ("evaluate --task {w}/task --verify 2 --verify-robust quantile --out {out}", "does not take --verify-robust"),
    "task-cell": ("evaluate --task {w}/task --cell robotiq_2f85 --out {out}", "evaluate --task does not take --cell"),
    "task-pose-error": ("evaluate --task {w}/task --pose-error --out {out}", "does not take --pose-error"),
    "task-no-oracles": ("evaluate --task {w}/task --no-oracles --out {out}", "does not take --oracles"),
    "task-oracle-draws": ("evaluate --task {w}/task --oracle-draws 2 --out {out}", "does not take --oracle-draws"),
    "task-parts": ("evaluate --task {w}/task --parts 3 --out {out}", "does not take --parts"),
    "task-floor-draws": ("evaluate --task {w}/task --floor-draws 2 --out {out}", "does not take --floor-draws"),
    "task-other-gripper": ("evaluate --task {w}/task --allow-other-gripper --out {out}", "does not take --allow-other-gripper"),
    "task-several": (
        "evaluate --task {w}/task --cell franka_hand --parts 2 --out {out}",
        "does not take --cell, --parts: leave them out",
    ),
    "task-draws-without-verify": ("evaluate --task {w}/task --verify-draws 2 --out {out}", "--verify-draws needs --verify"),
    # tasks import --axis (a seat entered from the side): tests/test_side_socket.py has the wall's own
    "import-axis-unknown": (f"{IMPORT} --axis up --out {{out}}", "--axis must be +x, -x, +y, -y, down or three numbers"),
    "import-axis-angled": (f"{IMPORT} --axis 1,0,-1 --out {{out}}", "45 deg from straight down"),
    "import-axis-feature": (f"{IMPORT} --axis +x --feature 1 --out {{out}}", "--feature and --near choose a feature found"),
    "import-axis-near": (f"{IMPORT} --axis +y --near 0,0 --out {{out}}", "a seat entered along --axis +y is found along it"),
    "import-axis-yaw": (f"{IMPORT} --axis +x --frame 0,0,20,0 --out {{out}}", "--frame's YAW is set by --axis +x"),
    "import-axis-off-fixture": (f"{IMPORT} --axis +x --frame 500,0,20 --out {{out}}", "meets no fixture"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_an_option_that_would_do_nothing_is_refused_in_one_line(
    case: str, w: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    command, word = REFUSED[case]
    out = tmp_path / "out"
    capsys.readouterr()
    code = main(command.format(w=w, out=out).split())
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == 2 and len(lines) == 1, (code, captured.err)
    assert word in lines[0] and "Traceback" not in captured.err, lines[0]
    assert captured.out == "" and not out.exists()  # nothing done, nothing written


def test_the_parents_given_the_options_are_taken(w: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """What the refusals spare: the defaults untyped, and a child with its parent on (checked, not run)."""
    from asmgrasp.cli import build_parser
    from asmgrasp.cli.base import typed
    from asmgrasp.planner.spec import PlanOptions, orphans

    args = build_parser().parse_args(["plan", "--part", "p.json", "--verify", "2", "--verify-draws", "3", "--observe"])
    assert typed(vars(args)) == ["verify", "verify_draws", "observe"]
    assert orphans(PlanOptions(verify=2, verify_draws=3), typed(vars(args))) == []
    assert typed(vars(build_parser().parse_args(["evaluate", "--family", "gear", "--out", "o", "--no-oracles"]))) == [
        "family",
        "oracles",
    ]
    assert main(["plan", "--part", str(w / "part.json"), "--candidates", "50"]) == 0


# --- the service ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def client(w: Path) -> Iterator[Any]:
    from fastapi.testclient import TestClient

    from asmgrasp.service.app import create_app

    with TestClient(create_app()) as c:
        yield c


@pytest.fixture(scope="module")
def ring() -> bytes:
    mesh = trimesh.creation.annulus(r_min=3.15, r_max=25, height=10, sections=48)
    mesh.apply_translation([0, 0, 5])
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


@pytest.fixture(scope="module")
def body(client: Any, ring: bytes) -> dict[str, Any]:
    r = client.post("/meshes", files={"file": ("ring.stl", ring)}, data={"units": "mm"})
    assert r.status_code == 200, r.text
    return {"mesh_id": r.json()["mesh_id"], "family": "gear", "insertion_frame": [0, 0, 0], "units": "mm", "candidates": 50}


def _field_refused(r: Any, field: str, word: str) -> None:
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert any(e["loc"][-1] == field and word in e["msg"] for e in detail), detail


@pytest.mark.parametrize("path", ["/plan", "/plan/view"])
@pytest.mark.parametrize("field", ["verify_draws", "verify_robust"])
def test_a_verification_field_without_verify_is_a_422_naming_it(client: Any, body: dict[str, Any], path: str, field: str) -> None:
    value = {"verify_draws": 2, "verify_robust": "quantile"}[field]
    _field_refused(client.post(path, json={**body, field: value}), field, "needs verify K > 0")
    _field_refused(client.post(path, json={**body, field: value, "verify": 0}), field, "needs verify")


def test_the_upload_forms_refuse_an_orphan_and_an_unknown_field(client: Any, ring: bytes) -> None:
    form = {"family": "gear", "units": "mm", "insertion_frame": "0,0,0", "candidates": "50"}
    r = client.post("/plan/upload", files={"file": ("ring.stl", ring)}, data={**form, "verify_draws": "2"})
    _field_refused(r, "verify_draws", "needs verify")
    r = client.post("/plan/upload", files={"file": ("ring.stl", ring)}, data={**form, "turbo": "1"})
    _field_refused(r, "turbo", "unknown field 'turbo'")


@pytest.mark.parametrize("route", ["/meshes", "/tasks"])
def test_a_form_field_no_route_knows_is_a_422_naming_it(client: Any, body: dict[str, Any], ring: bytes, route: str) -> None:
    data = {"units": "mm", "turbo": "1"} if route == "/meshes" else {"mesh_id": body["mesh_id"], "family": "gear", "turbo": "1"}
    _field_refused(client.post(route, files={"file": ("ring.stl", ring)}, data=data), "turbo", "unknown field 'turbo'")


def test_a_plan_without_verify_checks_its_task_id(client: Any, w: Path) -> None:
    """A task never made is a 404 and a task made for another insertion frame a 400, verified or not."""
    from tests.task_meshes import ASSEMBLIES

    a = ASSEMBLIES["key_slot"](w)
    r = client.post("/meshes", files={"file": ("key.stl", a.part.read_bytes())}, data={"units": "mm"})
    part = {"mesh_id": r.json()["mesh_id"], "family": "shape", "units": "mm", "decompose": "slice"}
    r = client.post("/tasks", files={"file": ("slot.stl", a.fixture.read_bytes())}, data={**part, "fixture_units": "mm"})
    assert r.status_code == 200, r.text
    task_id = r.json()["task_id"]
    for path in ("/plan", "/plan/view"):
        r = client.post(path, json={**part, "candidates": 50, "task_id": "f" * 64})
        assert r.status_code == 404 and "POST /tasks" in r.json()["detail"], r.text
        r = client.post(path, json={**part, "candidates": 50, "task_id": task_id, "insertion_frame": [1.0, 0.0, 0.0]})
        assert r.status_code == 400 and "made for another part or insertion frame" in r.json()["detail"], r.text
    assert client.post("/plan", json={**part, "candidates": 50, "task_id": task_id}).status_code == 200


# --- the planner's own grasps are not user input ---------------------------------------------------


def test_an_evaluation_of_a_users_tall_part_draws_its_examples_of_that_part(tmp_path: Path) -> None:
    """A 12 x 8 x 50 mm box standing on its end, evaluated from --parts-dir: the examples are drawn
    on that part (they were drawn on a generated one, whose bottom the box's grasps lie below: the
    run ended with a refusal meant for a user's grasp, exit 2, after its trials)."""
    box = trimesh.creation.box([12.0, 8.0, 50.0])
    box.apply_translation([0, 0, 25.0])
    box.export(tmp_path / "box.stl")
    assert (
        main(["parts", "import", str(tmp_path / "box.stl"), "--family", "shape", "--units", "mm", "--out", str(tmp_path / "p")])
        == 0
    )
    args = ["evaluate", "--family", "shape", "--parts-dir", str(tmp_path / "p"), "--trials", "4", "--candidates", "200"]
    assert main([*args, "--no-oracles", "--workers", "1", "--no-progress", "--out", str(tmp_path / "out")]) == 0
    report = (tmp_path / "out" / "report.md").read_text()
    assert "1 part file(s) of" in report and "left out" not in report
    assert len(list((tmp_path / "out").glob("example_*.png"))) >= 1


def test_an_example_the_simulator_refuses_is_left_out_and_said(tmp_path: Path) -> None:
    from asmgrasp.pipeline.report import gallery

    config = {"family": "shape", "seed": 0, "noise": "default", "cell": None, "world": None, "search": None}
    row = {"variant": "full", "inserted": True, "lifted": True, "err_mm": 1.0, "measure": 1.0, "near_frame": False}
    row.update(part=0, trial=0, seed=0, grasp=[0.0, 0.0, -0.2, 0.0], estimate=[0.0, 0.0, 0.0, 0.0])  # below the part
    drawn, left_out = gallery(tmp_path, {"config": config}, [row])
    assert drawn == [] and len(left_out) == 2, left_out  # the good grasp and the misprediction: the same row
    assert all("not drawn" in why and "below the part's bottom" in why for why in left_out)
    assert not list(tmp_path.glob("*.png"))


# --- small ones: a cell file's byte-order mark and its integers, a typed yaw beyond two turns ------


def test_a_cell_file_behind_a_byte_order_mark_reads_and_a_count_is_an_integer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from asmgrasp.cell import get_cell

    text = get_cell("robotiq_2f85").to_toml()
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + text.encode())  # as Windows' Notepad saves it
    assert get_cell(str(tmp_path / "bom.toml")).digest() == get_cell("robotiq_2f85").digest()
    assert "fingers = 2\n" in text
    for key, bad in (("fingers = 2\n", "fingers = 2.0\n"), ("pixels = 96\n", "pixels = 96.5\n")):
        if key not in text:
            continue
        (tmp_path / "bad.toml").write_text(text.replace(key, bad))
        capsys.readouterr()
        assert main(["cell", "show", str(tmp_path / "bad.toml")]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and bad.split(" =")[0] in lines[0] and "bad.toml" in lines[0], lines


def test_a_tasks_frame_yaw_beyond_two_turns_is_a_422(client: Any, body: dict[str, Any], ring: bytes) -> None:
    data = {"mesh_id": body["mesh_id"], "family": "gear", "units": "mm", "frame": "0,0,0,1e9"}
    _field_refused(client.post("/tasks", files={"file": ("ring.stl", ring)}, data=data), "frame", "frame yaw must be a number")
    data["frame"] = "0,0"
    _field_refused(client.post("/tasks", files={"file": ("ring.stl", ring)}, data=data), "frame", "3 or 4 finite numbers")


def test_the_services_cell_text_behind_a_byte_order_mark_reads_as_the_file_does() -> None:
    from asmgrasp.cell import get_cell
    from asmgrasp.service.cells import cell_from_toml

    text = (Path(__file__).resolve().parents[1] / "src" / "asmgrasp" / "cells" / "franka_hand.toml").read_text()
    assert cell_from_toml("\ufeff" + text).digest() == get_cell("franka_hand").digest()


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["plan", "--part", "{part}", "--search", "spiral:radius=0.001,radius=0.002"], "radius is given twice"),
        (["plan", "--part", "{part}", "--verify", "2", "--verify-robust", "observed"], "give observe (--observe) too"),
        (
            ["sim", "show", "--part", "{part}", "--task", "{w}", "--grasp", "0,0,0.01,0", "--seed", "0", "--out", "{w}/s.png"],
            "--task goes with --estimate",
        ),
    ],
)
def test_what_the_second_campaign_found_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], word: str
) -> None:
    """The second hostile campaign's silent acceptances: each now one line, exit 2, nothing written."""
    from asmgrasp.cli import main
    from asmgrasp.parts import generate_part
    from asmgrasp.parts.files import write_part
    from asmgrasp.parts.registry import FAMILIES

    part = write_part(generate_part(FAMILIES["shape"], 0, 0), tmp_path)
    code = main([a.format(part=part, w=tmp_path) for a in args])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and word in err[0], err
    assert not (tmp_path / "s.png").exists()
