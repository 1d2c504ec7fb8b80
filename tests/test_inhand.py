"""The in-hand view and its estimate (issue 28): a known in-hand offset is recovered from the view,
a view of an empty hand is refused (and the insertion falls back to the prediction), and the
camera's settings are checked."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

from asmgrasp import api
from asmgrasp.cell import cell_from_dict, default_cell, load_cell_file
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.planner.observe import ObserveConfig, Observer, displacement_of, prior_pose, register
from asmgrasp.sim.inhand import InHandCamera, render_in_hand
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.types import Displacement, Pose


@pytest.fixture(scope="module")
def held() -> tuple[InsertionSimulator, object, object]:
    """A shape held after its lift (the planned grasp, exact noise), and the trial's result."""
    part = api.generate_part("shape", seed=5, index=0)
    planned = api.plan(part, seed=0)
    sim = InsertionSimulator(part)
    g = sim.run(planned.plan.best.grasp, 0, "exact")
    assert g.lifted
    return sim, part, g


def _moved(pose: Pose, dx: float, dy: float, dyaw: float) -> Pose:
    rot = Pose.planar(0.0, 0.0, dyaw).rotation_matrix() @ pose.rotation_matrix()
    c = np.asarray(pose.position) + np.array([dx, dy, 0.0])
    from asmgrasp.planner.observe import pose_of  # the registration's own conversion

    return pose_of(rot, c)


def test_the_view_recovers_a_known_in_hand_offset(held: tuple) -> None:
    sim, part, g = held
    truth = sim.part_pose_now()
    view = render_in_hand(sim, InHandCamera(), np.random.default_rng(0))
    assert len(view.points) > 200 and view.finger_rays > 0  # the part and the fingers in the view
    start = _moved(truth, 0.002, -0.0015, np.radians(2.0))  # a prediction 2.5 mm and 2 deg off
    found = register(part, view, start, ObserveConfig())
    assert found.reason == "ok", found.reason
    assert found.pose is not None
    c = np.asarray(part.geometric_center)
    assert np.linalg.norm(found.pose.apply(c) - truth.apply(c)) < 3e-4
    assert abs(np.degrees(found.pose.yaw - truth.yaw)) < 0.5
    # the displacement it gives is the true one (the view is of the state the trial measured)
    d = displacement_of(part, g, None, found.pose)
    assert np.linalg.norm(d.as_array()[:3] - g.displacement.as_array()[:3]) < 3e-4
    # and the prior from the true displacement is the true pose
    p = prior_pose(part, g, None, g.displacement)
    assert np.linalg.norm(p.apply(c) - truth.apply(c)) < 2e-5  # within 20 um (the snapshot is the state now)


def test_the_refinement_on_the_mesh_converges_from_a_millimetre_off(held: tuple) -> None:
    """The registration's last step (point to plane on the dense mesh, truncated) alone brings a
    pose 1 mm and 1 deg off to within 0.1 mm of the truth; the part's surface is sampled once."""
    from asmgrasp.planner.observe import pose_of, refine_on_mesh, surface_model

    sim, part, _ = held
    truth = sim.part_pose_now()
    view = render_in_hand(sim, InHandCamera(), np.random.default_rng(0))
    model = surface_model(part, ObserveConfig())
    assert surface_model(part, ObserveConfig()) is model  # kept for the part's next trial
    start = np.eye(4)
    start[:3, :3] = Pose.planar(0.0, 0.0, np.radians(1.0)).rotation_matrix() @ truth.rotation_matrix()
    start[:3, 3] = np.asarray(truth.position) + np.array([0.0008, 0.0005, -0.0003])
    c = np.asarray(part.geometric_center)
    before = pose_of(start[:3, :3], start[:3, 3])
    assert np.linalg.norm(before.apply(c) - truth.apply(c)) > 9e-4
    t = refine_on_mesh(model, view.points, start, ObserveConfig().refine_steps, ObserveConfig().inlier_m)
    after = pose_of(t[:3, :3], t[:3, 3])
    assert np.linalg.norm(after.apply(c) - truth.apply(c)) < 1e-4
    assert abs(np.degrees(after.yaw - truth.yaw)) < 0.1


def test_a_view_of_an_empty_hand_is_refused_and_the_insertion_keeps_its_prediction(held: tuple) -> None:
    sim, part, g = held
    saved = sim.data.qpos.copy()
    q = sim.ids.part_qpos
    try:
        sim.data.qpos[q : q + 3] = [0.0, 0.4, 0.02]  # the part far away on the table: the hand is empty
        mujoco.mj_forward(sim.model, sim.data)
        view = render_in_hand(sim, InHandCamera(), np.random.default_rng(0))
        refused = register(part, view, sim.part_pose_now(), ObserveConfig())
        assert refused.pose is None and "points of the part in view" in refused.reason
        prediction = Displacement(0.001, -0.002, 0.0, 0.01)
        observer = Observer(sim, part, prediction, seed=3)
        assert observer(g) == prediction and observer.last is not None and observer.last.pose is None
    finally:
        sim.data.qpos[:] = saved
        mujoco.mj_forward(sim.model, sim.data)


def test_the_view_registers_only_what_the_camera_could_see(tmp_path: Path) -> None:
    """A 30 mm peg held 8 mm above its centre: its lower end is out of the in-hand image. Registered
    with every facing point of the mesh, GICP drew that end onto the lowest seen points (mm along the
    axis); with only the points in the camera's field of view and clear of the fingers, the view
    reads the peg within 0.3 mm."""
    from tests.task_meshes import ASSEMBLIES

    from asmgrasp.cad.mesh import load_mesh_part
    from asmgrasp.perception.hand import hidden_by, in_frustum
    from asmgrasp.planner.observe import ViewPoints
    from asmgrasp.sim.inhand import Boxes
    from asmgrasp.types import Grasp

    a = ASSEMBLIES["peg_0.1"](tmp_path)
    part, _ = load_mesh_part(a.part, a.family, units="mm", name="peg")
    sim = InsertionSimulator(part)
    g = sim.run(Grasp(0.0, 0.0, 0.008, 0.3), 0, "exact")
    assert g.lifted
    observer = Observer(sim, part, g.displacement, 1)
    seen = observer(g)
    assert observer.last is not None and observer.last.reason == "ok"
    assert float(np.linalg.norm(seen.as_array()[:3] - g.displacement.as_array()[:3])) < 3e-4
    view, hand = observer.view, observer.hand
    assert view is not None and hand is not None
    points = ViewPoints(view.points + hand.shift, view.camera + hand.shift)
    blind = register(part, points, prior_pose(part, g, None, g.displacement), ObserveConfig())  # no sight given
    assert blind.pose is not None
    wrong = displacement_of(part, g, None, blind.pose)
    assert abs(wrong.dz - g.displacement.dz) > 1e-3  # the old way: the hidden end pulled mm along the axis
    # the two tests themselves: a point behind a box, and one outside the image
    box = Boxes(np.zeros((1, 3)), np.eye(3)[None], np.full((1, 3), 0.01))
    camera = np.array([0.0, 0.0, 0.1])
    behind, beside = np.array([[0.0, 0.0, -0.05]]), np.array([[0.03, 0.0, -0.05]])
    assert hidden_by(behind, camera, box)[0] and not hidden_by(beside, camera, box)[0]
    down = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # looking down the -z axis
    assert in_frustum(behind, camera, down, 0.1)[0] and not in_frustum(beside, camera, down, 0.1)[0]


def test_the_in_hand_camera_refuses_settings_it_cannot_be(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"cell.inhand.pixels must be an integer in \[8, 512\], got 4"):
        InHandCamera(pixels=4)
    with pytest.raises(ConfigError, match=r"cell\.inhand\.tilt_deg"):
        InHandCamera(tilt_deg=85.0)
    text = default_cell().to_toml() + "\n[inhand]\nfov_deg = 200.0\n"  # a cell file's camera: refused by name
    (tmp_path / "wide.toml").write_text(text)
    with pytest.raises(InputError, match=r"wide.toml.*cell\.inhand\.fov_deg"):
        load_cell_file(tmp_path / "wide.toml")
    (tmp_path / "typo.toml").write_text(default_cell().to_toml() + "\n[inhand]\ntilt = 30.0\n")
    with pytest.raises(InputError, match=r"cell\.inhand has no key 'tilt'; expected one of distance, pixels"):
        load_cell_file(tmp_path / "typo.toml")


def test_the_in_hand_camera_is_the_cells(held: tuple, tmp_path: Path) -> None:
    """The camera is a section of the cell: a file without ``[inhand]`` (or with the default values)
    has the default camera and the cell's old digest; another camera is another cell, read back from
    its TOML, and the observer sees through it."""
    cell = default_cell()
    assert cell.inhand == InHandCamera() and "inhand" not in cell.to_json()
    bare = cell_from_dict({k: v for k, v in cell.to_json().items()})
    assert bare == cell and bare.digest() == cell.digest()
    below = cell.with_values(inhand={"tilt_deg": 0.0, "pixels": 64})
    assert below.digest() != cell.digest() and below.to_json()["inhand"]["tilt_deg"] == 0.0
    (tmp_path / "below.toml").write_text(below.to_toml())
    again = load_cell_file(tmp_path / "below.toml")
    assert again == below and again.inhand.pixels == 64 and again.digest() == below.digest()
    sim, part, g = held
    own = dataclasses.replace(sim.cell, inhand=InHandCamera(pixels=32))
    saved, sim.cell = sim.cell, own
    try:
        observer = Observer(sim, part, Displacement(0.0, 0.0, 0.0, 0.0), seed=1)
        observer(g)
        assert observer.view is not None and observer.view.depth.shape == (32, 32)
    finally:
        sim.cell = saved


def test_plan_observe_reports_the_view_beside_the_prediction(tmp_path: Path) -> None:
    """``plan --observe --json``: the plan, then its simulated execution corrected by the view."""
    import json
    import subprocess
    import sys

    from asmgrasp.parts.files import write_part

    path = write_part(api.generate_part("shape", seed=9, index=0), tmp_path)
    cmd = [sys.executable, "-m", "asmgrasp", "plan", "--part", str(path), "--family", "shape", "--seed", "2"]
    cmd += ["--observe", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    seen = json.loads(proc.stdout)["observed"]
    assert seen["lifted"] and seen["view"] == "ok", seen
    error = np.subtract(seen["displacement"][:3], seen["true_displacement"][:3])
    assert np.linalg.norm(error) < 1e-3  # the view's estimate: within a millimetre of the truth
