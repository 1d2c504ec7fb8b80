"""A located part as the planner takes it: a symmetric part located upside down taken as its
equivalent lying on its bottom face (an asymmetric one refused with its tilt), and the networks'
height image made from the camera's measured depth image (``plan --networks-see measured``) close
to the one rendered from the pose."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from asmgrasp import api
from asmgrasp.cell import get_cell
from asmgrasp.errors import InputError
from asmgrasp.perception.height_image import measured_heights
from asmgrasp.perception.locate import mesh_model
from asmgrasp.planner.located import measured_view, on_table, table_pose_of
from asmgrasp.sim.camera_scene import DEFAULT_CAMERA, CameraScene
from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
from asmgrasp.sim.placement import look_at
from asmgrasp.types import Pose

FRAMES = get_cell("franka_hand").frames


def _mesh(part: object) -> trimesh.Trimesh:
    return trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)  # type: ignore[attr-defined]


def _flipped(mesh: trimesh.Trimesh, at: Pose, camera: Pose, flip: np.ndarray | None = None) -> np.ndarray:
    """The mesh's pose in the camera frame turned over by ``flip`` (4 x 4, mesh frame; default: a
    half turn about its x axis through its bounding box's centre)."""
    if flip is None:
        centre = np.asarray(mesh.bounding_box.centroid)
        flip = np.diag([1.0, -1.0, -1.0, 1.0])
        flip[:3, 3] = centre - flip[:3, :3] @ centre
    return camera.inverse().compose(at).matrix() @ flip


@pytest.fixture(scope="module")
def flipping_gear() -> object:
    return api.generate_part("gear", 7)  # 7-fold with a flip: upside down, the same gear on its bottom face


def test_a_symmetric_part_located_upside_down_is_taken_lying_on_its_bottom_face(flipping_gear: object) -> None:
    mesh = _mesh(flipping_gear)
    symmetry = mesh_model(mesh).symmetry
    assert symmetry.flips
    at = Pose.planar(0.02, -0.03, 0.4)
    camera = look_at(np.array([0.1, -0.1, 0.5]), np.asarray(at.position), 0.2)
    turn_over = next(e for e in symmetry.elements if e[2, 2] < 0)  # one of the gear's own flips
    upside_down = _flipped(mesh, at, camera, np.linalg.inv(turn_over))
    with pytest.raises(InputError, match=r"tilted 180\.0 deg"):
        table_pose_of(upside_down, camera, FRAMES)  # without the symmetry: refused
    where = on_table(upside_down, camera, FRAMES, symmetry=symmetry)
    assert where.equivalent is not None and where.tilt_deg > 179
    assert math.dist(where.pose.position[:2], at.position[:2]) < 0.002
    assert symmetry.equivalent(where.pose.matrix(), at.matrix())
    said = where.to_json()
    assert said["symmetry_element"] == where.equivalent and "upside down" in said["lying"]
    json.dumps(said)
    as_located = on_table(camera.inverse().compose(at).matrix(), camera, FRAMES, symmetry=symmetry)
    assert as_located.equivalent is None and as_located.to_json()["lying"] == "as located"


def test_an_asymmetric_part_upside_down_is_refused_with_its_tilt_in_one_line() -> None:
    bracket = api.generate_part("bracket", 21)
    mesh = _mesh(bracket)
    symmetry = mesh_model(mesh).symmetry
    assert symmetry.label == "none"
    at = Pose.planar(0.0, 0.01, -0.5)
    camera = look_at(np.array([0.0, 0.1, 0.5]), np.asarray(at.position), 0.0)
    with pytest.raises(InputError) as caught:
        on_table(_flipped(mesh, at, camera), camera, FRAMES, symmetry=symmetry)
    text = str(caught.value)
    assert "tilted 180.0 deg from lying on its bottom face" in text and len(text.splitlines()) == 1


def test_the_measured_height_image_matches_the_rendered_one_for_an_ideal_camera(flipping_gear: object) -> None:
    """Over the part's pixels, the median difference is far below a millimetre; the table stays at 0."""
    for part, eye in ((flipping_gear, (0.05, -0.2, 0.5)), (api.generate_part("bracket", 21), (0.2, 0.05, 0.55))):
        at = Pose.planar(0.03, -0.02, 0.7)
        camera = look_at(np.asarray(eye), np.asarray(at.position), 0.3)
        image = CameraScene(_mesh(part), at).render(DEFAULT_CAMERA, camera, "ideal", rng=1)
        centre = at.apply(np.asarray(part.geometric_center))[:2]  # type: ignore[attr-defined]
        rendered = PlaneDepthCamera(part.pieces, DepthConfig()).render(at, centre)  # type: ignore[attr-defined]
        measured = measured_view(part, at, image.depth, image.camera, image.camera_pose, FRAMES)
        assert measured.shape == rendered.shape == (96, 96) and measured.dtype == np.float32
        on_part = rendered > 0
        assert float(np.median(np.abs(measured - rendered)[on_part])) < 0.001
        assert float(np.mean(np.abs(measured - rendered) > 0.005)) < 0.03  # only at the outline
        assert float(np.median(measured[~on_part])) < 1e-6


def test_a_holes_neighbours_fill_it_and_the_table_plane_sets_the_heights() -> None:
    """A flat table 0.5 m below a camera looking straight down, a small hole in the image and a
    table plane measured 1 cm lower than the world's: every pixel at +1 cm."""
    camera = DEFAULT_CAMERA
    depth = np.full((camera.height, camera.width), 0.5, dtype=np.float32)
    depth[200:204, 300:304] = 0.0  # a dropout
    down = look_at(np.array([0.0, 0.0, 0.5]), np.zeros(3), 0.0)
    table = np.array([0.0, 0.0, -1.0, 0.51])  # n . p + d = 0 at z = 0.51 m in the camera frame, n towards it
    heights = measured_heights(depth, camera, down, np.zeros(2), table, DepthConfig(pixels=32))
    assert np.allclose(heights, 0.01, atol=1e-6)
    with pytest.raises(InputError, match="the camera's is 640 x 480"):
        measured_heights(depth[:10], camera, down, np.zeros(2))


def test_plan_depth_networks_see_measured_is_recorded(
    flipping_gear: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from asmgrasp.cli import main
    from asmgrasp.parts.files import write_part

    at = Pose.planar(0.02, 0.01, 0.3)
    camera = look_at(np.array([0.1, 0.05, 0.5]), np.asarray(at.position), 0.2)
    image = CameraScene(_mesh(flipping_gear), at).render(DEFAULT_CAMERA, camera, "ideal", rng=2)
    np.save(tmp_path / "depth.npy", image.depth)
    c = DEFAULT_CAMERA
    part_file = str(write_part(flipping_gear, tmp_path))  # type: ignore[arg-type]
    argv = ["plan", "--part", part_file, "--candidates", "100", "--json"]
    argv += ["--depth", str(tmp_path / "depth.npy"), "--camera", f"{c.fx},{c.fy},{c.cx},{c.cy}"]
    argv += ["--camera-pose", ",".join(f"{v:.12g}" for v in camera.xyz_quat_xyzw()), "--networks-see", "measured"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["located_on_table"]["networks_see"] == "measured"
    on = data["located_on_table"]  # the locator finds this gear upside down: taken as its equivalent on its face
    assert on["lying"] == "as located" if on["symmetry_element"] is None else "upside down" in on["lying"]
    seen = data["located"]["table_pose"]
    assert math.dist((seen["x"], seen["y"]), at.position[:2]) < 0.002
    assert main(["plan", "--part", part_file, "--networks-see", "measured"]) == 2
    assert "give --depth" in capsys.readouterr().err


def test_plan_located_measured_needs_the_image() -> None:
    part = api.generate_part("bracket", 21)
    down = Pose((0.0, 0.0, 0.5), (0.0, 1.0, 0.0, 0.0))  # looking straight down at the part lying at the origin
    in_camera = down.inverse().matrix()
    with pytest.raises(InputError, match="networks_see 'measured' needs the camera's depth image"):
        api.plan_located(part, in_camera, down, networks_see="measured", candidates=10)
    with pytest.raises(InputError, match="networks_see must be one of rendered, measured"):
        api.plan_located(part, np.eye(4), Pose((0.0, 0.0, 0.5)), networks_see="both", candidates=10)
