"""The page at ``/`` in a real browser: headless Chromium (Debian's ``chromium`` and
``chromium-driver``, which ``make browser`` installs) driven by selenium against a real server on
loopback. A mesh from disk -> Plan -> Simulate (and again with the in-hand camera: its picture, its
verdict and what it saw): every number shown is the JSON API's for the same request, the 3D view
drew something, and bad input shows the API's message beside its field. "Locate from a depth
image": a small rendered scene's depth image, camera file and mesh uploaded, the verdict and the
check's numbers shown as ``/locate`` answers them, the points and the located mesh drawn. The run
leaves a screenshot of the page in docs/page.png (the README shows it).

Skipped, naming what is missing, only where there is no browser or driver to drive."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from tests.cad_meshes import spur_gear

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
SCREENSHOT = Path(__file__).resolve().parents[1] / "docs" / "page.png"
#: Few candidates: the test is about the page, not the plan.
CANDIDATES = "200"
WAIT_S = 180  # for a plan or a trial on a busy machine; never asserted on


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from asmgrasp.service.launch import start_server

    with pytest.MonkeyPatch.context() as mp:  # the server's CoACD cache: never the user's ~/.cache
        mp.setenv("ASMGRASP_CACHE", str(tmp_path_factory.mktemp("cache")))
        proc, url = start_server()
    yield url
    proc.terminate()
    proc.wait(timeout=10)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing:
        pytest.skip(
            f"no browser for the page's test: {' and '.join(missing)} missing"
            " (make browser installs Debian's chromium and chromium-driver)"
        )
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium missing (pip install -e '.[dev]')")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    # root in a container: no sandbox; WebGL on the CPU (SwiftShader), which headless Chromium only
    # offers when asked
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1500,1300"):
        options.add_argument(flag)
    options.add_argument("--use-angle=swiftshader")
    options.add_argument("--enable-unsafe-swiftshader")
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=options)
    yield driver
    driver.quit()


@pytest.fixture(scope="module")
def gear(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return spur_gear(tmp_path_factory.mktemp("mesh") / "spur_gear.stl")  # millimetres, its bore about the origin


def _open(driver: Any, url: str) -> None:
    driver.get(f"{url}/")
    _wait(driver, {"ready"})


def _wait(driver: Any, states: set[str]) -> str:
    from selenium.webdriver.support.ui import WebDriverWait

    WebDriverWait(driver, WAIT_S).until(lambda d: d.find_element("tag name", "body").get_attribute("data-state") in states)
    return str(driver.find_element("tag name", "body").get_attribute("data-state"))


def _type(driver: Any, element_id: str, text: str) -> None:
    field = driver.find_element("id", element_id)
    field.clear()
    field.send_keys(text)


def _plan(driver: Any, mesh: Path) -> str:
    driver.find_element("id", "file").send_keys(str(mesh))
    driver.find_element("css selector", "#plan-form details summary").click()  # candidates are under "more settings"
    _type(driver, "candidates", CANDIDATES)
    driver.find_element("id", "plan").click()
    return _wait(driver, {"planned", "error"})


def _lookup(data: Any, path: str) -> Any:
    for key in path.split("."):
        data = data[int(key)] if isinstance(data, list) else data[key]
    return data


def _check_shown(driver: Any, table: str, answers: dict[str, Any]) -> int:
    """Every value in ``table`` against the answer it names (``data-source``, default ``self``): the
    value it carries equal to the answer's, its text that value as printed; how many it checked."""
    checked = 0
    for span in driver.find_elements("css selector", f"#{table} .value"):
        key = span.get_attribute("data-key")
        if key.startswith("timings_ms") or key in ("round_trip_ms", "observed.view_ms", "seconds"):
            continue  # another request's clock
        expected = _lookup(answers[span.get_attribute("data-source") or "self"], key)
        assert json.loads(span.get_attribute("data-value")) == expected, key
        text = span.text
        if expected is None:
            assert text == "\u2013", key
        elif isinstance(expected, bool):
            assert text == str(expected).lower(), key
        elif isinstance(expected, int | float):
            scale = {"mm": 1e3, "deg": 180 / math.pi}.get(span.get_attribute("data-scale") or "", 1.0)
            digits = len(text.split(".")[1]) if "." in text else 0
            assert abs(float(text) - expected * scale) <= 0.5 * 10**-digits + 1e-9, (key, text, expected)
        else:
            assert text == str(expected), key
        checked += 1
    return checked


def _canvas_pixels(driver: Any) -> np.ndarray:
    from PIL import Image

    url = driver.execute_script("return document.getElementById('view3d').toDataURL('image/png')")
    assert url.startswith("data:image/png;base64,")
    image = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB")
    return np.asarray(image, dtype=np.float64)


def test_a_mesh_from_disk_planned_and_simulated_shows_the_apis_numbers(server: str, browser: Any, gear: Path) -> None:
    _open(browser, server)
    assert _plan(browser, gear) == "planned", [e.text for e in browser.find_elements("css selector", ".error") if e.text]
    request = json.loads(browser.find_element("id", "request-json").get_attribute("textContent"))
    assert request["mesh_id"] == hashlib.sha256(gear.read_bytes()).hexdigest()
    assert request["candidates"] == int(CANDIDATES) and request["units"] == "mm" and "insertion_frame" not in request  # auto
    plan = httpx.post(f"{server}/plan", json=request, timeout=WAIT_S)
    assert plan.status_code == 200, plan.text
    assert _check_shown(browser, "plan-numbers", {"self": plan.json()}) >= 20

    pixels = _canvas_pixels(browser)  # the 3D view drew the scene: far from one colour
    background = np.array([0xF7, 0xF7, 0xF5], dtype=np.float64)
    assert pixels.shape[0] > 100 and pixels.std(axis=(0, 1)).max() > 20
    assert np.mean(np.abs(pixels - background).max(axis=2) > 40) > 0.05
    assert browser.execute_script("return document.getElementById('picture').naturalWidth") > 500  # the depth PNG
    view = httpx.post(f"{server}/plan/view", json=request, timeout=WAIT_S).json()
    low, high = view["picture_legend"]["depth_mm"]  # what the picture's colours span, written under it
    assert f"heights {low:g} to {high:g} mm" in browser.find_element("id", "picture-legend").text

    browser.find_element("id", "simulate").click()
    assert _wait(browser, {"simulated", "error"}) == "simulated", browser.find_element("id", "error-simulate").text
    body = {k: v for k, v in request.items() if k not in ("candidates", "verify")}
    body.update(grasp=plan.json()["grasp"], estimate=plan.json()["predicted_displacement"])
    trial = httpx.post(f"{server}/simulate", json=body, timeout=WAIT_S)
    assert trial.status_code == 200, trial.text
    assert _check_shown(browser, "sim-numbers", {"self": trial.json(), "plan": plan.json()}) >= 10
    assert not browser.find_element("id", "inhand").is_displayed()  # no in-hand view asked for: none shown

    _check_in_hand(browser, server, body, plan.json())

    browser.execute_script("window.scrollTo(0, 0)")
    height = browser.execute_script("return document.documentElement.scrollHeight")
    browser.set_window_size(1500, height + 140)  # the whole page (the window's frame takes about 140 px)
    SCREENSHOT.write_bytes(browser.get_screenshot_as_png())
    browser.set_window_size(1500, 1300)


def _check_in_hand(driver: Any, url: str, body: dict[str, Any], plan: dict[str, Any]) -> None:
    """The observe box ticked and the trial run again: the in-hand picture, the verdict and the
    table of the prediction, the view's displacement and the measured one are the API's answer to
    the same request with ``"observe": true``."""
    observe = driver.find_element("id", "observe")
    assert not observe.is_selected()  # off by default
    observe.click()
    _click(driver, "simulate")
    assert _wait(driver, {"simulated", "error"}) == "simulated", driver.find_element("id", "error-simulate").text
    answer = httpx.post(f"{url}/simulate", json={**body, "observe": True}, timeout=WAIT_S)
    assert answer.status_code == 200, answer.text
    seen = answer.json()
    observed = seen["observed"]
    assert driver.find_element("id", "inhand").is_displayed()

    picture = driver.find_element("id", "inhand-picture")
    assert picture.is_displayed() and "in-hand depth image" in picture.get_attribute("alt")
    src = picture.get_attribute("src")
    assert src.startswith("data:image/png;base64,") and src == observed["picture"]  # the same trial's view
    assert driver.execute_script("return document.getElementById('inhand-picture').naturalWidth") > 0

    verdict = driver.find_element("id", "inhand-verdict")
    if observed["view"] == "ok":
        assert verdict.get_attribute("data-verdict") == "trusted" and verdict.text.startswith("Trusted"), verdict.text
    else:  # refused: why, in the API's words
        assert verdict.get_attribute("data-verdict") == "refused" and verdict.text.startswith("Refused"), verdict.text
        assert observed["view"] in verdict.text
    shown_ms = driver.find_element("css selector", "#inhand-check [data-key='observed.view_ms']")
    assert float(shown_ms.text) >= 0 and "took (ms)" in driver.find_element("id", "inhand-check").text  # another run's clock

    rows = driver.find_elements("css selector", "#inhand-numbers tbody tr")
    keys = [[s.get_attribute("data-key") for s in r.find_elements("css selector", ".value")] for r in rows]
    columns = ("estimate_in_plan_axes", "observed.displacement_in_plan_axes", "measured_displacement")
    assert keys == [[f"{c}.{i}" for c in columns] for i in range(4)]  # per axis: predicted | the view's | measured
    assert seen["estimate_in_plan_axes"] == plan["predicted_displacement"]
    assert observed["trusted"] == (observed["view"] == "ok")
    legend = driver.find_element("id", "inhand-legend")  # the picture's depth range and the camera, under it
    assert legend.is_displayed() and "depth from the camera (mm)" in legend.text
    refused = observed["view"] != "ok"
    assert _check_shown(driver, "inhand", {"self": seen}) == 12 + 2 + 4 + refused  # the check's and the legend's numbers


def test_a_generated_part_plans_without_a_file(server: str, browser: Any) -> None:
    _open(browser, server)
    browser.find_element("css selector", "input[name=source][value=generated]").click()
    browser.find_element("css selector", "#family option[value=bracket]").click()
    browser.find_element("css selector", "#plan-form details summary").click()
    _type(browser, "candidates", CANDIDATES)
    _type(browser, "verify", "2")  # its best two checked in simulation
    browser.find_element("id", "plan").click()
    assert _wait(browser, {"planned", "error"}) == "planned"
    request = json.loads(browser.find_element("id", "request-json").get_attribute("textContent"))
    assert request["family"] == "bracket" and request["units"] == "m" and request["verify"] == 2
    generated = httpx.post(f"{server}/meshes/generated", json={"family": "bracket", "index": 0, "seed": 0})
    assert generated.json()["mesh_id"] == request["mesh_id"]  # the same part's mesh, kept as an upload
    plan = httpx.post(f"{server}/plan", json=request, timeout=WAIT_S)
    assert plan.status_code == 200 and plan.json()["variant"] == "verified" and plan.json()["verification"]["checked"] == 2
    assert _check_shown(browser, "plan-numbers", {"self": plan.json()}) >= 25  # the verification's rows too


def test_bad_input_shows_the_apis_message_beside_the_field(server: str, browser: Any, gear: Path, tmp_path: Path) -> None:
    junk = tmp_path / "notes.stl"
    junk.write_bytes(b"not a mesh")
    _open(browser, server)
    assert _plan(browser, junk) == "error"
    refused = httpx.post(f"{server}/meshes", files={"file": ("notes.stl", junk.read_bytes())}, data={"units": "mm"})
    assert refused.status_code == 400
    assert browser.find_element("id", "error-file").text == refused.json()["detail"]
    assert browser.find_element("id", "plan").is_displayed()  # the form stays, not a blank page

    _open(browser, server)
    browser.find_element("id", "frame-auto").click()  # the frame's fields, one of them far off the part
    _type(browser, "frame-x", "5000")
    assert _plan(browser, gear) == "error"
    mesh_id = hashlib.sha256(gear.read_bytes()).hexdigest()
    body = {"mesh_id": mesh_id, "family": "gear", "units": "mm", "insertion_frame": [5000, 0, 0, 0], "candidates": 200}
    refused = httpx.post(f"{server}/plan/view", json=body)
    assert refused.status_code == 422
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "insertion_frame"] and "insertion_frame x" in error["msg"]
    assert browser.find_element("id", "error-insertion_frame").text == error["msg"]
    assert browser.find_element("id", "error-file").text == ""


def _generated_with_cell(driver: Any, url: str, cell: str, allow: bool) -> str:
    """A generated bracket planned with the preset ``cell`` picked (and networks of another gripper
    allowed or not): the page's state after it."""
    _open(driver, url)
    driver.find_element("css selector", "input[name=source][value=generated]").click()
    driver.find_element("css selector", "#family option[value=bracket]").click()
    driver.find_element("css selector", f"#cell option[value={cell}]").click()
    if driver.find_element("id", "allow-other-gripper").is_selected() != allow:
        driver.find_element("id", "allow-other-gripper").click()
    driver.find_element("css selector", "#plan-form details summary").click()
    _type(driver, "candidates", CANDIDATES)
    driver.find_element("id", "plan").click()
    return _wait(driver, {"planned", "error"})


def test_a_robotiq_cell_is_planned_with_its_networks_and_drawn(server: str, browser: Any, tmp_path: Path) -> None:
    """The 2F-85 preset plans with its own shipped networks, with or without another gripper's
    allowed (a cell file of a gripper without networks is refused unless allowed: tests/test_service.py)."""
    _open(browser, server)
    default = browser.find_element("id", "cell").get_attribute("value")
    assert default == "franka_hand" and "Franka Hand" in browser.find_element("id", "cell-gripper").text

    assert _generated_with_cell(browser, server, "robotiq_2f85", allow=False) == "planned"
    assert _generated_with_cell(browser, server, "robotiq_2f85", allow=True) == "planned"
    request = json.loads(browser.find_element("id", "request-json").get_attribute("textContent"))
    assert request["cell"] == "robotiq_2f85" and request["allow_other_gripper"] is True and "cell_toml" not in request
    plan = httpx.post(f"{server}/plan", json=request, timeout=WAIT_S)
    assert plan.status_code == 200 and plan.json()["cell"]["name"] == "robotiq_2f85"
    assert _check_shown(browser, "plan-numbers", {"self": plan.json()}) >= 24  # the cell's rows and the networks'
    shown = browser.find_element("id", "plan-cell").text
    assert "Robotiq 2F-85 (cell robotiq_2f85)" in shown and "pads 22 x 37.5 mm, palm 75 x 149 mm" in shown, shown
    drawn = json.loads(browser.find_element("id", "view3d").get_attribute("data-hand"))  # the chosen grasp's hand, as drawn
    assert np.allclose(drawn["pad"], [0.008, 0.022, 0.0375]) and np.allclose(drawn["palm"], [0.149, 0.075, 0.08]), drawn

    mesh_id = httpx.post(f"{server}/meshes/generated", json={"family": "bracket", "index": 0, "seed": 0}).json()["mesh_id"]
    from asmgrasp.cell import PRESETS_DIR

    wide = tmp_path / "wide_pads.toml"  # a gripper without networks of its own: refused unless allowed, beside the picker
    text = (PRESETS_DIR / "robotiq_2f85.toml").read_text(encoding="utf-8").replace("pad_width = 0.022", "pad_width = 0.024")
    wide.write_text(text.replace('name = "robotiq_2f85"', 'name = "wide_pads"'), encoding="utf-8")
    _open(browser, server)
    browser.find_element("id", "cell-file").send_keys(str(wide))
    browser.find_element("css selector", "input[name=source][value=generated]").click()
    browser.find_element("id", "plan").click()
    assert _wait(browser, {"planned", "error"}) == "error"
    body = {"mesh_id": mesh_id, "family": "bracket", "candidates": 100, "cell_toml": wide.read_text()}
    refused = httpx.post(f"{server}/plan/view", json=body, timeout=WAIT_S)
    assert refused.status_code == 400 and browser.find_element("id", "error-cell").text == refused.json()["detail"]

    bad = tmp_path / "mine.toml"  # a cell file the server refuses: its message beside the picker
    bad.write_text('name = "mine"\n[gripper]\nname = "x"\n', encoding="utf-8")
    _open(browser, server)
    browser.find_element("id", "cell-file").send_keys(str(bad))
    assert browser.find_element("id", "cell").get_attribute("value") == "file"
    browser.find_element("css selector", "input[name=source][value=generated]").click()
    browser.find_element("id", "plan").click()
    assert _wait(browser, {"planned", "error"}) == "error"
    refused = httpx.post(f"{server}/plan", json={"mesh_id": mesh_id, "family": "gear", "cell_toml": bad.read_text()})
    assert refused.status_code == 400 and browser.find_element("id", "error-cell").text == refused.json()["detail"]


def _click(driver: Any, element_id: str) -> None:
    """Click a button where it is in view (a long page: the plan button may sit below the window)."""
    element = driver.find_element("id", element_id)
    driver.execute_script("arguments[0].scrollIntoView({block: 'center'})", element)
    element.click()


def test_a_fixture_beside_the_part_is_drawn_seated_and_the_simulation_inserts_into_it(
    server: str, browser: Any, tmp_path: Path
) -> None:
    """A key and the slot it goes into (tests/task_meshes.py): the page makes the task (POST /tasks),
    draws the key seated in its slot with the mating frame, and the simulation answers about that fixture."""
    from tests.task_meshes import ASSEMBLIES

    a = ASSEMBLIES["key_slot"](tmp_path)
    _open(browser, server)
    browser.find_element("id", "fixture-file").send_keys(str(a.fixture))
    browser.find_element("css selector", "#plan-form details summary").click()
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element("id", "decompose")).select_by_visible_text("slice")
    browser.find_element("css selector", "#family option[value=shape]").click()  # a key: a shape into its slot
    _type(browser, "candidates", CANDIDATES)
    browser.find_element("id", "file").send_keys(str(a.part))
    _click(browser, "plan")
    state = _wait(browser, {"planned", "error"})
    assert state == "planned", [e.text for e in browser.find_elements("css selector", ".error") if e.text]
    assert browser.find_element("id", "assembly").is_displayed()
    shown = json.loads(browser.find_element("id", "view-task").get_attribute("data-task"))
    assert shown["clearance_mm"] == pytest.approx(0.2, abs=0.01)
    request = json.loads(browser.find_element("id", "request-json").get_attribute("textContent"))
    assert request["task_id"] == shown["task_id"]
    assert "a slot" in browser.find_element("id", "task-summary").text
    url = browser.execute_script("return document.getElementById('view-task').toDataURL('image/png')")
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"), dtype=np.float64)
    assert pixels.std(axis=(0, 1)).max() > 20  # the fixture and the seated part were drawn
    _click(browser, "simulate")
    assert _wait(browser, {"simulated", "error"}) == "simulated", browser.find_element("id", "error-simulate").text
    labels = [r.text for r in browser.find_elements("css selector", "#sim-numbers th")]
    assert any("seated in your fixture" in t for t in labels) and any("lateral error" in t for t in labels), labels
    # a block with nothing to mate with: the API's line beside the fixture field
    import trimesh

    block = trimesh.creation.box([40.0, 40.0, 20.0])
    block.apply_translation([0, 0, 10])
    block.export(tmp_path / "block.stl")
    browser.find_element("id", "fixture-file").send_keys(str(tmp_path / "block.stl"))
    _click(browser, "plan")
    assert _wait(browser, {"planned", "error"}) == "error"
    assert "found no mating feature" in browser.find_element("id", "error-fixture").text


def _scene_files(where: Path) -> dict[str, Path]:
    """A small rendered scene as a user's files: a generated bracket lying on the table, seen by an
    ideal depth camera (640 x 480, about 55 degrees across) 0.55 m above it (a float32 .npy in
    metres), BOP's camera.json of that camera, and the bracket's mesh (STL, mm)."""
    import trimesh

    from asmgrasp import api
    from asmgrasp.sim.camera_scene import DEFAULT_CAMERA as camera
    from asmgrasp.sim.camera_scene import CameraScene
    from asmgrasp.sim.placement import look_at
    from asmgrasp.types import Pose

    part = api.generate_part("bracket", 21)
    mesh = trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)
    at = Pose.planar(0.03, -0.02, 0.7)
    pose = look_at(np.array([0.15, -0.1, 0.55]), np.asarray(at.position) + np.array([0.0, 0.0, 0.01]), 0.3)
    image = CameraScene(mesh, at).render(camera, pose, "ideal", rng=3)
    np.save(where / "depth.npy", np.asarray(image.depth, dtype=np.float32))
    k = [camera.fx, 0, camera.cx, 0, camera.fy, camera.cy, 0, 0, 1]
    (where / "camera.json").write_text(json.dumps({"cam_K": k, "width": camera.width, "height": camera.height}))
    mesh.apply_scale(1000.0)
    mesh.export(where / "bracket.stl")
    return {"depth": where / "depth.npy", "camera": where / "camera.json", "mesh": where / "bracket.stl"}


def _locate(driver: Any, files: dict[str, Path]) -> str:
    """The panel's form filled with ``files`` (mm) and Locate pressed: the panel's state after."""
    from selenium.webdriver.support.ui import Select, WebDriverWait

    inputs = {"depth": "locate-depth", "camera": "locate-camera-file", "mesh": "locate-mesh"}
    for field, path in files.items():
        driver.find_element("id", inputs[field]).send_keys(str(path))
    Select(driver.find_element("id", "locate-units")).select_by_value("mm")
    _click(driver, "locate")
    panel = driver.find_element("id", "locate-panel")
    WebDriverWait(driver, WAIT_S).until(lambda d: panel.get_attribute("data-state") in ("located", "error"))
    return str(panel.get_attribute("data-state"))


def test_a_depth_image_uploaded_is_located_and_drawn_with_its_verdict(server: str, browser: Any, tmp_path: Path) -> None:
    files = _scene_files(tmp_path)
    _open(browser, server)
    assert _locate(browser, files) == "located", browser.find_element("id", "error-locate").text
    verdict = browser.find_element("id", "locate-verdict")
    assert verdict.get_attribute("data-verdict") == "trusted" and verdict.text.startswith("Trusted"), verdict.text
    shown = json.loads(browser.find_element("id", "locate-json").get_attribute("textContent"))
    assert _check_shown(browser, "locate-numbers", {"self": shown}) == 18  # the answer's numbers, as printed (not times)
    sent = {k: (p.name, p.read_bytes()) for k, p in files.items()}
    answer = httpx.post(f"{server}/locate", files=sent, data={"units": "mm"}, timeout=WAIT_S)
    assert answer.status_code == 200, answer.text
    api = answer.json()  # the same request by a client: the same verdict and check
    assert api["trusted"] and np.allclose(api["pose"], shown["pose"], atol=1e-6)
    assert api["check"] == pytest.approx(shown["check"], abs=1e-3) and api["cloud"]["count"] == shown["cloud"]["count"]
    drawn = json.loads(browser.find_element("id", "view-locate").get_attribute("data-drawn"))
    assert drawn == {"points": api["cloud"]["count"], "mesh": api["mesh"]["counts"]}
    url = browser.execute_script("return document.getElementById('view-locate').toDataURL('image/png')")
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))).convert("RGB"), dtype=np.float64)
    green = (pixels[..., 1] > pixels[..., 0] + 40) & (pixels[..., 1] > pixels[..., 2] + 40)
    assert pixels.std(axis=(0, 1)).max() > 20 and green.mean() > 0.002  # the points, and the located part over them

    (tmp_path / "mesh.stl").write_bytes(b"not a mesh")  # a refusal: the API's message beside its field
    _open(browser, server)
    assert _locate(browser, {**files, "mesh": tmp_path / "mesh.stl"}) == "error"
    refused = httpx.post(f"{server}/locate", files={**sent, "mesh": ("mesh.stl", b"not a mesh")}, data={"units": "mm"})
    assert refused.status_code == 400 and refused.json()["field"] == "mesh"
    assert browser.find_element("id", "error-locate-mesh").text == refused.json()["detail"]
