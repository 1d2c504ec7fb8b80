"""Physical checks of the grasp trial that a wrong simulation would fail."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part, write_part
from asmgrasp.parts.shape import ShapeConfig
from asmgrasp.sim.noise import NOISE_MODELS, NoiseModel, get_noise_model
from asmgrasp.sim.trial import GraspSimulator, SimConfig
from asmgrasp.types import Grasp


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
        r = GraspSimulator(part, SimConfig(pad_width=width)).run(grasp, 0, heavy)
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
    assert set(NOISE_MODELS) >= {"default", "exact"}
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
        def _settle(self) -> None:
            super()._settle()
            self.data.qvel[self.ids.part_dof] = 1e30  # MuJoCo warns and resets the state itself

    r = Diverging(_box()).run(Grasp(0.0, 0.0, 0.0, -math.pi / 2), 0, "exact")
    assert not r.valid and r.reason == "instability" and not r.lifted


def test_pure_pivot_is_tilt_not_yaw() -> None:
    """A part held far from its centre pivots about the closing axis: that is tilt, not dtheta."""
    part, heavy = _steel_bar(), _steel(0.4)
    r = GraspSimulator(part, SimConfig(pad_width=0.006)).run(Grasp(0.03, 0.0, 0.0, -math.pi / 2), 0, heavy)
    assert r.valid and r.tilt > math.radians(1.0)
    assert abs(r.displacement.dtheta) < 0.1 * r.tilt


@pytest.mark.xfail(
    strict=True,
    reason="known defect (issue 3 open): MuJoCo puts a pad's contacts at the corners of the "
    "overlap, which resists torsion ~2x more than Coulomb friction over the pad; fix: a grid of pad contacts",
)
def test_narrow_pads_let_a_far_held_heavy_part_swing() -> None:
    # Coulomb: 6 mm x 20 mm pads, 10 N each, mu 0.6 resist ~61 mN m; a 0.22 kg steel bar held
    # 33 mm from its centre weighs 71 mN m about the closing axis, so it must swing down
    part, steel = _steel_bar(), _steel(0.6)
    r = GraspSimulator(part, SimConfig(pad_width=0.006)).run(Grasp(0.033, 0.0, 0.0, -math.pi / 2), 0, steel)
    assert r.tilt > math.radians(15.0) or not r.lifted


def test_sample_grasps_cover_the_box_and_the_half_turn() -> None:
    from asmgrasp.sim.trial import sample_grasps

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
