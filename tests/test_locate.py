"""A known part located in one rendered depth image (asmgrasp.perception.locate): where it lies
within the sensor's accuracy and trusted; refused, with the reason, where it is not in view or
the mesh is another part's; a symmetric part's error taken modulo its symmetry; the check's
numbers in the answer's JSON.

Each scene is the table, the part at a known pose and a camera about 0.45 m away looking down at
it (``CameraScene``), the depth through a sensor preset without its calibration error (so that the
error measured is the locator's: ``benchmarks/locate.py`` measures both).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh

from asmgrasp import api
from asmgrasp.perception.locate import LocateConfig, MeshModel, locate, mesh_model
from asmgrasp.sim.camera_scene import DEFAULT_CAMERA, CameraImage, CameraScene
from asmgrasp.sim.placement import look_at
from asmgrasp.sim.sensors import Calibration
from asmgrasp.types import Pose


def _part_mesh(family: str, seed: int) -> trimesh.Trimesh:
    part = api.generate_part(family, seed)
    return trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)


def _box() -> trimesh.Trimesh:
    box = trimesh.creation.box((0.05, 0.03, 0.02))
    box.apply_translation([0.0, 0.0, 0.01])  # resting on its largest face at z = 0
    return box


def _view(
    mesh: trimesh.Trimesh, at: Pose, sensor: str = "ideal", eye: tuple[float, float, float] = (0.12, -0.08, 0.42)
) -> tuple[CameraImage, np.ndarray]:
    """The depth image of ``mesh`` at ``at`` and the part's true pose in the camera frame."""
    scene = CameraScene(mesh, at)
    camera = look_at(np.asarray(eye), np.asarray(at.position), 0.4)
    image = scene.render(DEFAULT_CAMERA, camera, sensor, rng=5, calibration=Calibration())
    return image, scene.in_camera(image.true_camera_pose)


def _error(model: MeshModel, found: np.ndarray | None, truth: np.ndarray) -> tuple[float, float]:
    """The error (mm, degrees) of ``found`` against ``truth``, modulo the part's symmetry."""
    assert found is not None
    moved, angle = model.symmetry.error(found, truth)
    return moved * 1e3, math.degrees(angle)


@pytest.fixture(scope="module")
def bracket() -> trimesh.Trimesh:
    return _part_mesh("bracket", 21)


@pytest.mark.parametrize("which", ["box", "bracket"])
def test_a_part_on_the_table_is_located_within_a_millimetre_and_a_degree_by_an_ideal_camera(
    which: str, bracket: trimesh.Trimesh
) -> None:
    mesh = _box() if which == "box" else bracket
    image, truth = _view(mesh, Pose.planar(0.02, -0.01, 0.6))
    model = mesh_model(mesh)
    found = locate(image.depth, image.camera, mesh, model=model)
    assert found.trusted, found.reason
    moved, angle = _error(model, found.pose, truth)
    assert moved < 1.0 and angle < 1.0, (moved, angle)


@pytest.mark.parametrize("which", ["box", "bracket"])
def test_a_part_on_the_table_is_located_within_5_mm_and_5_degrees_through_a_realsense_d405(
    which: str, bracket: trimesh.Trimesh
) -> None:
    mesh = _box() if which == "box" else bracket
    image, truth = _view(mesh, Pose.planar(-0.01, 0.02, -1.1), sensor="realsense_d405")
    model = mesh_model(mesh)
    found = locate(image.depth, image.camera, mesh, model=model)
    assert found.trusted, found.reason
    moved, angle = _error(model, found.pose, truth)
    assert moved < 5.0 and angle < 5.0, (moved, angle)
    assert found.noise > 0.001  # the sensor's noise measured on the table (1.6 mm at this depth)


def test_a_part_that_is_not_in_the_image_is_refused_with_the_reason() -> None:
    box = _box()
    scene = CameraScene(box, Pose.planar(3.0, 0.0, 0.0))  # far out of view: the camera sees the table alone
    image = scene.render(DEFAULT_CAMERA, look_at(np.array([0.1, 0.0, 0.45]), np.zeros(3), 0.0), "ideal")
    found = locate(image.depth, image.camera, box)
    assert not found.trusted and found.pose is None
    assert "no object above the table" in found.reason


def test_another_familys_mesh_is_not_trusted_on_the_part_in_view(bracket: trimesh.Trimesh) -> None:
    image, _ = _view(bracket, Pose.planar(0.0, 0.0, 0.3))
    gear = _part_mesh("gear", 21)
    found = locate(image.depth, image.camera, gear, model=mesh_model(gear))
    assert not found.trusted
    assert found.reason and found.reason != "ok"


def test_a_symmetric_parts_error_is_taken_modulo_its_symmetry() -> None:
    box = _box()
    model = mesh_model(box)
    assert model.symmetry.label == "2-fold with 1 flip(s)"  # a box: half turns about its three axes
    image, truth = _view(box, Pose.planar(0.0, 0.01, 0.25))
    found = locate(image.depth, image.camera, box, model=model)
    assert found.trusted, found.reason
    for turn in model.symmetry.elements:  # the truth turned by any symmetry of the box is as right
        assert _error(model, found.pose, truth @ turn) == pytest.approx(_error(model, found.pose, truth), abs=1e-6)
    half = Pose.from_rotation(Pose.planar(0, 0, math.pi).rotation_matrix(), [0.0, 0.0, 0.0]).matrix()
    assert _error(model, truth @ half, truth) == pytest.approx((0.0, 0.0), abs=1e-6)  # turned about its own axis: no error


def test_the_checks_numbers_are_in_the_answers_json(bracket: trimesh.Trimesh) -> None:
    image, _ = _view(bracket, Pose.planar(0.01, 0.0, 2.0))
    found = locate(image.depth, image.camera, bracket, model=mesh_model(bracket))
    data = json.loads(json.dumps(found.to_json()))
    assert data["trusted"] is True and data["reason"] == "ok"
    assert len(data["pose"]) == 4 and all(len(row) == 4 for row in data["pose"])
    check = data["check"]
    assert set(check) >= {"points", "inliers", "rms_mm", "free_space", "spread_mm", "runner_up", "noise_mm", "continued"}
    assert check["points"] >= 100 and check["inliers"] > 0.9 and check["free_space"] < 0.06
    assert data["symmetry"]["kind"] == "none" and data["hypothesis"].startswith("resting")
    assert data["seconds"] > 0


def _prism(sides: int, phase: float) -> trimesh.Trimesh:
    """A regular ``sides``-gon prism (40 mm across, 10 mm high) turned ``phase`` about its axis,
    resting at z = 0: round second moments about its axis, so its principal axes across it are any."""
    prism = trimesh.creation.cylinder(radius=0.02, height=0.01, sections=sides)
    prism.apply_transform(trimesh.transformations.rotation_matrix(phase, [0.0, 0.0, 1.0]))
    prism.apply_translation([0.0, 0.0, 0.005])
    return prism


@pytest.mark.parametrize("phase", [0.0, 0.3, 1.0])
def test_a_prisms_half_turns_across_its_axis_are_found_whatever_its_principal_axes_across_it(phase: float) -> None:
    model = mesh_model(_prism(6, phase))
    assert model.symmetry.label == "6-fold with 1 flip(s)"
    assert len(model.symmetry.elements) == 12
    flipped = np.eye(4)
    flipped[:3, :3] = np.diag([1.0, -1.0, -1.0])  # upside down, a half turn about x (a corner's line before the turn)
    flipped[:3, 3] = [0.0, 0.0, 0.01]
    turn = trimesh.transformations.rotation_matrix(phase, [0.0, 0.0, 1.0])
    upside_down = turn @ flipped @ np.linalg.inv(turn)  # a half turn about one of its mirror lines
    # the mirror line is found by a search, to a tenth of a degree or so: mm, degrees
    assert _error(model, upside_down, np.eye(4)) == pytest.approx((0.0, 0.0), abs=0.2)


def _bumped_prism() -> trimesh.Trimesh:
    """A hexagonal prism with a 10 x 6 x 4 mm bump on its top face off the axis: no symmetry, but a turn of
    60 degrees about its axis (or a flip) moves only the bump."""
    bump = trimesh.creation.box((0.01, 0.006, 0.004))
    bump.apply_translation([0.009, 0.0, 0.012])
    return trimesh.util.concatenate([_prism(6, 0.0), bump])


def _turned(pose: np.ndarray, axis: list[float], degrees: float, centre: np.ndarray) -> np.ndarray:
    """``pose`` with the part turned about ``axis`` (its own frame) through ``centre`` (its own frame)."""
    return pose @ trimesh.transformations.rotation_matrix(math.radians(degrees), axis, centre)


def test_rivals_that_turn_the_part_about_one_near_round_axis_leave_that_turn_free_and_no_other() -> None:
    from asmgrasp.perception.check import free_turn, near_turn

    assert not LocateConfig().free_turns  # off by default: it trusted two more wrong poses in 270 scenes

    model = mesh_model(_bumped_prism())
    assert model.symmetry.label == "none"
    centre = model.symmetry.centre
    pose = Pose.planar(0.01, 0.02, 0.4).matrix()
    pose[2, 3] = 0.45
    about_axis = [_turned(pose, [0.0, 0.0, 1.0], a, centre) for a in (60.0, 180.0)]
    axis = free_turn(pose, about_axis, model)
    assert axis is not None and abs(float(axis[2])) > math.cos(math.radians(5))  # the principal axis: the bump tilts it
    flip = _turned(pose, [1.0, 0.0, 0.0], 180.0, centre)
    assert near_turn(pose, flip, model) is not None  # a flip keeps it too, about another axis ...
    assert free_turn(pose, [*about_axis, flip], model) is None  # ... so two turns are open: ambiguous
    shifted = pose.copy()
    shifted[:3, 3] += [0.01, 0.0, 0.0]
    assert near_turn(pose, shifted, model) is None  # a shift is no turn
    assert near_turn(pose, _turned(pose, [0.0, 0.0, 1.0], 2.0, centre), model) is None  # too small a turn for an axis
    assert free_turn(pose, [], model) is None
    half = model.symmetry.about(axis)  # judged up to the turn: its axis and centre
    moved, angle = half.error(about_axis[1], pose)  # within twice the principal axis's tilt by the bump (2.6 degrees)
    assert moved == pytest.approx(0.0, abs=1e-6) and math.degrees(angle) < 6.0
    assert math.degrees(half.error(flip, pose)[1]) > 170.0  # a flip is still an error: the axis upside down
