"""Physical checks of the grasp trial that a wrong simulation would fail."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asmgrasp.cell import Cell, default_cell
from asmgrasp.errors import AsmgraspError, InputError
from asmgrasp.parts import FAMILIES, generate_part, write_part
from asmgrasp.parts.shape import ShapeConfig
from asmgrasp.sim.config import SimConfig
from asmgrasp.sim.noise import NOISE_MODELS, NOISE_NAMES, NoiseModel, get_noise_model
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp, Pose


def _pads(width: float) -> Cell:
    """The default cell with pads ``width`` wide (m)."""
    return default_cell().with_values(gripper={"pad_width": width})


def _box(index: int = 0) -> object:
    """A single cuboid, like a wall standing on the table."""
    return generate_part(FAMILIES["shape"], 5, index, ShapeConfig(cuboids=(1, 1)))


def _steel_bar() -> object:
    """A 70 x 20 x 20 mm bar (0.22 kg in steel)."""
    cfg = ShapeConfig(cuboids=(1, 1), length=(0.07, 0.07), width=(0.02, 0.02), height=(0.02, 0.02))
    return generate_part(FAMILIES["shape"], 0, 0, cfg)


def _steel(friction_pad: float) -> NoiseModel:
    return NoiseModel.fixed("steel", density=7800.0, friction_pad=friction_pad, friction_table=0.5)


def test_centred_grasp_across_a_wall_lifts_without_displacement() -> None:
    part = _box()
    sim = GraspSimulator(part)
    for seed in range(3):
        # closing axis along the part's y (its width, 20-30 mm), centred
        r = sim.run(Grasp(0.0, 0.0, 0.0, -math.pi / 2), seed, "exact")
        assert r.valid and r.lifted, r.reason
        assert np.linalg.norm(r.displacement.as_array()[:3]) < 0.001
        assert abs(r.displacement.dtheta) < math.radians(0.5)


def test_grasps_in_empty_space_never_lift() -> None:
    part = _box(1)
    sim = GraspSimulator(part)
    half = part.size / 2
    for k, (gx, gy) in enumerate([(half[0] + 0.05, 0), (-half[0] - 0.05, 0), (0, half[1] + 0.05), (0.1, 0.1)]):
        r = sim.run(Grasp(gx, gy, 0.0, 0.3 * k - 0.5), k, "default")
        assert r.valid and not r.lifted
        # the fingers closed on nothing: all the way, and the part did not move
        assert min(r.snapshots["closed"]["fingers"]) > 0.039
        assert np.linalg.norm(r.displacement.as_array()[:3]) < 1e-4


@pytest.mark.parametrize("offset", [0.004, 0.008])
def test_off_centre_grasp_pushes_the_part_by_the_offset(offset: float) -> None:
    part = _box(2)
    r = GraspSimulator(part).run(Grasp(0.0, offset, 0.0, -math.pi / 2), 4, "exact")
    assert r.valid and r.lifted
    moved = float(np.linalg.norm(r.displacement.as_array()[:2]))
    assert moved == pytest.approx(offset, abs=0.0008)


def test_wide_pads_hold_a_part_far_from_its_centre_of_mass_better() -> None:
    # a long steel cuboid held 20 mm from its centre pivots about the closing axis; 20 mm pads
    # resist that better than 6 mm pads
    part, heavy = _steel_bar(), _steel(0.6)
    grasp = Grasp(0.02, 0.0, 0.0, -math.pi / 2)
    tilts = {}
    for width in (0.006, 0.02):
        r = GraspSimulator(part, cell=_pads(width)).run(grasp, 0, heavy)
        assert r.valid
        tilts[width] = r.tilt
    assert tilts[0.02] < 0.6 * tilts[0.006], tilts
    assert tilts[0.006] > math.radians(1.0)


def test_depth_image_of_a_box_matches_its_height() -> None:
    part = _box(3)
    sim = GraspSimulator(part)
    r = sim.run(Grasp(0.0, 0.0, 0.0, 0.0), 0, "exact")
    n = r.depth.shape[0]
    centre = r.depth[n // 2 - 1 : n // 2 + 1, n // 2 - 1 : n // 2 + 1]
    assert np.abs(centre - part.size[2]).max() < 0.0005
    assert np.abs(r.depth[:3, :3]).max() < 1e-6  # the table, far from the part
    # the lit area matches the box's footprint within a pixel all round
    pix = sim.config.depth.pixel_size
    area = float((r.depth > part.size[2] / 2).sum()) * pix * pix
    w, h = part.size[:2]
    assert (w - 2 * pix) * (h - 2 * pix) <= area <= (w + 2 * pix) * (h + 2 * pix)


def test_same_seed_same_result_bit_for_bit() -> None:
    part = generate_part(FAMILIES["bracket"], 0, 4)
    grasp = Grasp(0.005, -0.01, 0.004, 0.7)
    a = GraspSimulator(part).run(grasp, 17)
    sim = GraspSimulator(part)
    sim.run(Grasp(0.0, 0.0, 0.0, 0.0), 3)  # a different trial first: reset must be complete
    b = sim.run(grasp, 17)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())
    assert a.depth.tobytes() == b.depth.tobytes()
    c = sim.run(grasp, 18)
    assert c.draws != a.draws


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_random_grasps_are_valid_and_some_lift(family: str) -> None:
    part = generate_part(FAMILIES[family], 9, 1)
    sim = GraspSimulator(part)
    rng = np.random.default_rng(0)
    lo, hi = part.bbox
    results = []
    for k in range(12):
        g = rng.uniform(lo, hi) - part.geometric_center
        results.append(sim.run(Grasp(*g, float(rng.uniform(-math.pi / 2, math.pi / 2))), k))
    assert all(r.valid for r in results), [r.reason for r in results]
    assert any(r.lifted for r in results) and not all(r.lifted for r in results)
    for r in results:
        assert np.all(np.isfinite(r.displacement.as_array())) and -math.pi < r.displacement.dtheta <= math.pi


def test_noise_models_are_named_and_checked() -> None:
    assert set(NOISE_NAMES) >= {"default", "exact"} and "exact" in NOISE_MODELS
    with pytest.raises(InputError, match="unknown noise model 'loud'"):
        get_noise_model("loud")
    with pytest.raises(InputError, match="seed must be a non-negative integer"):
        GraspSimulator(_box()).run(Grasp(0, 0, 0, 0), -1)


def test_cli_grasp_json_and_errors(tmp_path: Path) -> None:
    path = write_part(_box(), tmp_path)
    run = lambda *a: subprocess.run([sys.executable, "-m", "asmgrasp", "sim", "grasp", *a], capture_output=True, text=True)  # noqa: E731
    proc = run("--part", str(path), "--grasp", "0,0,0,-1.5707963", "--seed", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert {"lifted", "displacement", "tilt", "valid", "reason"} <= set(data) and len(data["displacement"]) == 4
    assert data["lifted"] is True
    for bad, message in (("0,0,nan,0", "--grasp must be 4 finite numbers"), ("1,2,3", "--grasp must be 4 finite numbers")):
        proc = run("--part", str(path), "--grasp", bad, "--seed", "3")
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    (tmp_path / "x.json").write_text("[]")
    proc = run("--part", str(tmp_path / "x.json"), "--grasp", "0,0,0,0", "--seed", "3")
    assert proc.returncode == 2 and "is not a part file" in proc.stderr


def test_a_failing_trial_is_returned_invalid_not_raised() -> None:
    part = _box(4)
    r = GraspSimulator(part, SimConfig(max_penetration=1e-7)).run(Grasp(0.0, 0.0, 0.0, -math.pi / 2), 0, "exact")
    assert not r.valid and r.reason == "penetration" and not r.lifted
    assert r.to_json()["reason"] == "penetration"


def test_show_draws_a_trial(tmp_path: Path) -> None:
    from asmgrasp.cli import main

    path = write_part(_box(), tmp_path)
    out = tmp_path / "trial.png"
    assert main(["sim", "show", "--part", str(path), "--grasp", "0,0,0,-1.57", "--seed", "1", "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 20_000


def test_far_grasp_is_refused() -> None:
    with pytest.raises(InputError, match=r"from the part's geometric centre; expected at most 0\.5 m"):
        GraspSimulator(_box()).run(Grasp(0.0, 0.0, 2e10, 0.0), 0)
    with pytest.raises(InputError, match="noise must be a noise model or its name"):
        GraspSimulator(_box()).run(Grasp(0.0, 0.0, 0.0, 0.0), 0, 3)  # type: ignore[arg-type]


def test_a_diverging_simulation_is_invalid_not_silently_reset() -> None:
    class Diverging(GraspSimulator):
        def settle(self) -> None:
            super().settle()
            self.data.qvel[self.ids.part_dof] = 1e30  # MuJoCo warns and resets the state itself

    r = Diverging(_box()).run(Grasp(0.0, 0.0, 0.0, -math.pi / 2), 0, "exact")
    assert not r.valid and r.reason == "instability" and not r.lifted


def test_pure_pivot_is_tilt_not_yaw() -> None:
    """A part held far from its centre pivots about the closing axis: that is tilt, not dtheta."""
    part, heavy = _steel_bar(), _steel(0.4)
    r = GraspSimulator(part, cell=_pads(0.006)).run(Grasp(0.03, 0.0, 0.0, -math.pi / 2), 0, heavy)
    assert r.valid and r.tilt > math.radians(1.0)
    assert abs(r.displacement.dtheta) < 0.1 * r.tilt


def _mean_distance(a: float, b: float, n: int = 400) -> float:
    """Mean distance from the centre of an a x b rectangle (uniform pressure's torsion arm)."""
    x = ((np.arange(n) + 0.5) / n - 0.5) * a
    y = ((np.arange(n) + 0.5) / n - 0.5) * b
    return float(np.hypot(*np.meshgrid(x, y)).mean())


@pytest.mark.parametrize("width", [0.006, 0.02])
def test_pads_resist_torsion_between_coulomb_and_twice_it(width: float) -> None:
    """The slip torque of a part held at its centre against a torque about the closing axis.
    Coulomb with uniform pressure over the 20 mm tall contact: 2 pads x mu N x mean distance.
    MuJoCo puts a face contact's points at the corners of the overlap, which resists up to
    corner distance / mean distance (1.8-1.9x) more: a known limit of point contacts, pinned here
    from both sides so that a change either way shows."""
    part = _steel_bar()  # 20 mm tall: the contact patch is the pad's width x 20 mm
    light = NoiseModel.fixed("light", density=1000.0, friction_pad=0.6, friction_table=0.5)
    tau = GraspSimulator(part, cell=_pads(width)).slip_torque(Grasp(0.0, 0.0, 0.0, -math.pi / 2), 0, light)
    coulomb = 2 * 0.6 * 10.0 * _mean_distance(width, 0.02)
    assert tau is not None
    assert coulomb < tau < 2.0 * coulomb, (tau, coulomb)


@pytest.mark.xfail(strict=True, reason="MuJoCo's corner contacts resist torsion ~1.8x Coulomb with uniform pressure")
def test_pads_resist_torsion_as_coulomb_with_uniform_pressure() -> None:
    part = _steel_bar()
    light = NoiseModel.fixed("light", density=1000.0, friction_pad=0.6, friction_table=0.5)
    tau = GraspSimulator(part, cell=_pads(0.02)).slip_torque(Grasp(0.0, 0.0, 0.0, -math.pi / 2), 0, light)
    assert tau is not None and tau < 1.25 * 2 * 0.6 * 10.0 * _mean_distance(0.02, 0.02)


def test_preshape_opening_is_the_width_under_the_pads_plus_a_margin() -> None:
    part = _box()
    sim = GraspSimulator(part)
    pose = Pose.planar(0.0, 0.0, 0.0)
    c, half, margin = np.asarray(part.geometric_center), part.size / 2, sim.config.preshape_margin
    across = math.pi / 2  # closing axis along the part's y
    assert sim.free_opening(pose, c[0], c[1], 0.0, across) == pytest.approx(half[1] + margin, abs=1e-9)
    # 5 mm off-centre along the closing axis: the far side is 5 mm farther
    assert sim.free_opening(pose, c[0], c[1] + 0.005, 0.0, across) == pytest.approx(half[1] + 0.005 + margin, abs=1e-9)
    # beside the part (outside the pads' sweep) or above it: nothing in the way
    assert sim.free_opening(pose, c[0] + half[0] + 0.012, c[1], 0.0, across) == pytest.approx(margin)
    assert sim.free_opening(pose, c[0], c[1], part.bbox[1][2] + 0.001, across) == pytest.approx(margin)
    # turned by 90 degrees (its x along the world's y) and grasped along the world's y: along its x
    turned = Pose.planar(0.0, 0.0, math.pi / 2)
    cx, cy = turned.apply(c)[:2]
    assert sim.free_opening(turned, cx, cy, 0.0, math.pi / 2) == pytest.approx(half[0] + margin, abs=1e-9)
    assert sim.free_opening(turned, cx, cy, 0.0, 0.0) == pytest.approx(half[1] + margin, abs=1e-9)


def test_preshape_changes_no_outcome() -> None:
    """The pre-shaped hand reaches the grasp pose in free space; the outcome is the same as
    descending fully open (a centred grasp, and an off-centre one that pushes the part)."""
    part = _box(2)
    for grasp in (Grasp(0.0, 0.0, 0.0, -math.pi / 2), Grasp(0.0, 0.006, 0.0, -math.pi / 2)):
        a = GraspSimulator(part).run(grasp, 4, "exact")
        b = GraspSimulator(part, SimConfig(preshape=False)).run(grasp, 4, "exact")
        assert a.lifted and b.lifted
        assert np.abs(a.displacement.as_array() - b.displacement.as_array()).max() < 3e-4
        assert a.steps < b.steps


def test_pads_land_on_a_part_wider_than_the_hand() -> None:
    cfg = ShapeConfig(cuboids=(1, 1), length=(0.1, 0.1), width=(0.03, 0.03), height=(0.02, 0.02))
    part = generate_part(FAMILIES["shape"], 0, 0, cfg)
    sim = GraspSimulator(part)
    pose = Pose.planar(0.0, 0.0, 0.0)
    c = np.asarray(part.geometric_center)
    top = float(part.bbox[1][2])
    assert sim.landing(pose, c[0], c[1], 0.0) == pytest.approx(top)  # closing along the 100 mm length
    assert sim.landing(pose, c[0], c[1], math.pi / 2) < 0.0  # across the 30 mm width: beside it (only the palm is above it)
    r = sim.run(Grasp(0.0, 0.0, 0.0, 0.0), 0, "exact")
    assert r.valid and not r.lifted
    pad_bottom = r.snapshots["reached"]["hand"][2] - default_cell().gripper.pad_height / 2
    assert top - 0.002 < pad_bottom < top + 0.001  # resting on the top (sunk at most 2 mm)


def test_a_dropped_part_ends_the_lift_early() -> None:
    part = _steel_bar()
    grasp = Grasp(0.0, 0.0, 0.0, -math.pi / 2)
    held = GraspSimulator(part).run(grasp, 0, _steel(0.8))
    slippery = NoiseModel.fixed("slippery", density=7800.0, friction_pad=0.06, friction_table=0.5)
    dropped = GraspSimulator(part).run(grasp, 0, slippery)
    assert held.lifted and not dropped.lifted and dropped.valid
    assert dropped.steps < held.steps


def test_sample_grasps_cover_the_box_and_the_half_turn() -> None:
    from asmgrasp.sim.sampling import sample_grasps

    part = _box()
    grasps = sample_grasps(part, 2000, np.random.default_rng(0))
    g = np.array([x.as_array() for x in grasps])
    half = part.size / 2
    assert np.all(np.abs(g[:, :3]) <= half + 1e-12)
    assert np.all(g[:, :3].max(axis=0) > 0.9 * half) and np.all(g[:, :3].min(axis=0) < -0.9 * half)
    assert g[:, 3].min() >= -math.pi / 2 and g[:, 3].max() < math.pi / 2
    assert abs(g[:, 3].mean()) < 0.1  # uniform, not antipodal
    again = sample_grasps(part, 5, np.random.default_rng(0))
    assert [x.as_array().tolist() for x in again] == g[:5].tolist()


@pytest.mark.parametrize(
    ("key", "value"), [("still_checks", 0), ("drop_checks", 1.5), ("lift_speed", 5.0), ("preshape_margin", 0.0)]
)
def test_sim_config_refuses_bad_values(key: str, value: float) -> None:
    with pytest.raises(AsmgraspError, match=key):
        SimConfig(**{key: value})


def _ray_image(sim: GraspSimulator, pose: Pose, centre: np.ndarray) -> np.ndarray:
    """MuJoCo's ray-cast image of the part placed at ``pose`` (an independent renderer)."""
    import mujoco

    from asmgrasp.sim.depth import DepthCamera

    q = sim.ids.part_qpos
    sim.data.qpos[q : q + 3] = pose.position
    sim.data.qpos[q + 3 : q + 7] = pose.quaternion
    mujoco.mj_forward(sim.model, sim.data)
    return DepthCamera(sim.model, sim.config.depth).render(sim.data, centre)


@pytest.mark.parametrize("family", ["bracket", "gear", "shape"])
@pytest.mark.parametrize("tilt", [0.0, 0.3])
def test_plane_depth_matches_mujoco_rays(family: str, tilt: float) -> None:
    """The exact orthographic image against MuJoCo's rays from 50 m (which see a surface up to
    0.12 mm off its orthographic place): equal but for pixels on an edge; flat and tilted."""
    from asmgrasp.sim.depth import PlaneDepthCamera

    part = generate_part(FAMILIES[family], 21, 1)
    sim = GraspSimulator(part)
    axis = np.array([0.6, 0.8, 0.0])
    quat = (math.cos(tilt / 2), *(math.sin(tilt / 2) * axis), 0.0)[:4]
    pose = Pose((0.004, -0.003, 0.02 if tilt else 0.0), tuple(float(v) for v in quat))
    centre = pose.apply(np.asarray(part.geometric_center))[:2]
    planes = PlaneDepthCamera(part.pieces, sim.config.depth).render(pose, centre)
    rays = _ray_image(sim, pose, centre)
    diff = np.abs(planes - rays)
    seen = (planes > 0) | (rays > 0)
    assert seen.sum() > 100
    assert (diff > 0.0005).sum() <= 0.03 * seen.sum(), (int((diff > 0.0005).sum()), int(seen.sum()))
    assert np.median(diff[seen]) < 1e-5


@pytest.mark.parametrize("family", ["bracket", "gear", "shape"])
def test_random_grasps_never_push_deep_into_the_part(family: str) -> None:
    """The pre-shape places the hand and moves the fingers without simulating the way there: if it
    ever misjudged the free space, pads would start inside the part (a deep contact and a flung
    part). Over random grasps, contacts stay shallow."""
    from asmgrasp.sim.sampling import sample_grasps

    part = generate_part(FAMILIES[family], 77, 0)
    sim = GraspSimulator(part)
    for k, grasp in enumerate(sample_grasps(part, 40, np.random.default_rng(5))):
        r = sim.run(grasp, k, "exact")
        assert r.valid and r.max_penetration < 0.0015, (k, grasp, r.max_penetration, r.reason)


def test_free_opening_counts_a_piece_up_to_where_the_pads_stand() -> None:
    cfg = ShapeConfig(cuboids=(1, 1), length=(0.1, 0.1), width=(0.03, 0.03), height=(0.02, 0.02))
    part = generate_part(FAMILIES["shape"], 0, 0, cfg)
    sim = GraspSimulator(part)
    pose = Pose.planar(0.0, 0.0, 0.0)
    c, margin = np.asarray(part.geometric_center), sim.config.preshape_margin
    # along the 100 mm length from 30 mm off-centre: it reaches 80 mm one way, 20 mm the other
    x = c[0] + 0.03
    assert sim.free_opening(pose, x, c[1], 0.0, 0.0) == pytest.approx(0.08 + margin, abs=1e-9)
    assert sim.free_opening(pose, x, c[1], 0.0, 0.0, within=0.04) == pytest.approx(0.04 + margin, abs=1e-9)
    assert sim.free_opening(pose, x, c[1], 0.0, 0.0, within=0.01) == pytest.approx(0.01 + margin, abs=1e-9)


def test_a_redraw_keeps_the_pose_and_image_and_draws_the_unknowns_afresh() -> None:
    """``redraw``: the same situation (pose, depth image) under another draw of what the robot
    cannot know (density, friction, execution error), reproducibly; no redraw is the trial itself."""
    sim = GraspSimulator(generate_part(FAMILIES["gear"], 5, 0))
    g = Grasp(0.0, 0.0, 0.0, 0.4)
    base = sim.run(g, 21)
    again = sim.run(g, 21, redraw=None)
    r1, r2, r1b = sim.run(g, 21, redraw=1), sim.run(g, 21, redraw=2), sim.run(g, 21, redraw=1)
    assert base.draws == again.draws and base.displacement == again.displacement
    for r in (r1, r2):  # the same settled pose (the drop is 0.2 mm: other masses settle alike to 1e-12 m)
        assert np.allclose(r.part_pose.position, base.part_pose.position, atol=1e-9)
        assert np.allclose(r.part_pose.quaternion, base.part_pose.quaternion, atol=1e-9)
        assert np.allclose(r.depth, base.depth, atol=1e-6)
    assert r1.draws != base.draws and r1.draws != r2.draws and r1.draws == r1b.draws
    assert r1.displacement == r1b.displacement
    with pytest.raises(InputError, match="redraw"):
        sim.run(g, 21, redraw=-1)


def test_the_fingers_travel_through_free_space_is_not_simulated_and_changes_no_outcome() -> None:
    """Before a close, fingers with nothing between them and the part are moved in to
    ``FREE_CLOSE_MARGIN`` short of it (``SimConfig.skip_free_close``): a centred grasp, an
    off-centre one that pushes the part and one beside it that closes on nothing end as they do
    when the fingers close all the way, in fewer steps. Pads that landed on the part skip nothing."""
    part = _box(2)
    half = part.size / 2
    for grasp in (Grasp(0.0, 0.0, 0.0, -math.pi / 2), Grasp(0.0, 0.006, 0.0, -math.pi / 2), Grasp(half[0] + 0.03, 0.0, 0.0, 0.0)):
        skipping = GraspSimulator(part)
        a = skipping.run(grasp, 4, "exact")
        b = GraspSimulator(part, SimConfig(skip_free_close=False)).run(grasp, 4, "exact")
        assert skipping.hand.skipped == 1
        assert a.lifted == b.lifted == (abs(grasp.gx) < half[0])
        moved = slice(0, 4) if a.lifted else [0, 1, 3]  # unlifted, dz is the idle hand's sag, not the part's
        assert np.abs(a.displacement.as_array()[moved] - b.displacement.as_array()[moved]).max() < 3e-4
        assert a.steps < b.steps
    wide = generate_part(
        FAMILIES["shape"], 0, 0, ShapeConfig(cuboids=(1, 1), length=(0.1, 0.1), width=(0.03, 0.03), height=(0.02, 0.02))
    )
    landed = GraspSimulator(wide)
    landed.run(Grasp(0.0, 0.0, 0.0, 0.0), 0, "exact")  # the pads rest on its top: they touch it
    assert landed.hand.skipped == 0
    with pytest.raises(AsmgraspError, match="skip_free_close"):
        SimConfig(skip_free_close=1)  # type: ignore[arg-type]
