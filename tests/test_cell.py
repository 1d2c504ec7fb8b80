"""The robot cell: presets, checks, the default's values, and what every stage records of it."""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
import pytest

from asmgrasp.cell import Cell, cell_from_dict, default_cell, get_cell, load_cell_file, presets, show
from asmgrasp.cli import main
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.models.io import load_models, shipped_models_dir
from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.planner.cascade import Planner
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.noise import get_noise_model
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp


def test_the_presets_load_and_cite_their_sources() -> None:
    assert set(presets()) >= {"franka_hand", "robotiq_2f85", "franka_paper_robot"}
    for name in presets():
        cell = get_cell(name)
        assert cell.name == name and cell.gripper.fingers == 2
        text = (Path(__file__).parents[1] / "src" / "asmgrasp" / "cells" / f"{name}.toml").read_text()
        assert "Sources:" in text or "datasheet" in text.lower() or "CoRL" in text


def test_the_default_cell_holds_the_constants_the_simulator_had() -> None:
    """The values the simulator's module constants had before cells (issue 23): results with the
    default cell are those of before (the fingerprint test checks the outputs)."""
    g, r = default_cell().gripper, default_cell().robot
    assert (g.stroke, g.finger_thickness, g.pad_width, g.pad_height, g.finger_length, g.finger_recess) == (
        0.040,
        0.008,
        0.020,
        0.020,
        0.060,
        0.002,
    )
    assert g.palm_half_size == (0.025, 0.105, 0.030) and g.grip_force == 10.0 and g.closing_speed == 0.1
    assert g.hand_mass == 0.73 and g.palm_bottom == 0.060 - 0.010 and (r.push_xy, r.push_z) == (40.0, 40.0)
    noise = get_noise_model("default")
    assert noise.density == (1000.0, 7850.0) and noise.friction_pad == (0.6, 1.0) and noise.friction_table == (0.3, 0.6)
    assert noise.grasp_yaw_std == math.radians(1.0) and noise.place_yaw_std == math.radians(0.05)
    assert g.patch_span == 0.1  # the paper's patch: the 80 mm opening, both fingers and a margin


def test_the_patch_span_follows_the_opening() -> None:
    assert get_cell("robotiq_2f85").gripper.patch_span == 0.105
    wide = default_cell().with_values(gripper={"max_opening": 0.14, "palm_half_size": [0.025, 0.1, 0.03]})
    assert wide.gripper.patch_span == 0.16


def test_a_cell_round_trips_through_toml_and_its_digest_is_its_values(tmp_path: Path) -> None:
    for name in presets():
        cell = get_cell(name)
        f = tmp_path / f"{name}.toml"
        f.write_text(cell.to_toml())
        again = load_cell_file(f)
        assert again == cell and again.digest() == cell.digest()
    heavier = default_cell().with_values(material={"density": [2700.0, 2700.0]})  # aluminium, known
    assert heavier.digest() != default_cell().digest()
    assert heavier.gripper.digest() == default_cell().gripper.digest()  # the same gripper geometry
    assert get_cell("robotiq_2f85").gripper.digest() != default_cell().gripper.digest()


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        ("gripper", "grip_force", -10.0, "cell.gripper.grip_force = -10.0 is out of range"),
        ("gripper", "max_opening", 0.01, "cell.gripper.max_opening = 0.01 m is smaller than the pads"),
        ("gripper", "hand_mass", float("nan"), "cell.gripper.hand_mass must be finite"),
        ("gripper", "fingers", 3, "cell.gripper.fingers must be 2"),
        ("gripper", "grip_torque", 1.0, "cell.gripper has no key 'grip_torque'"),
        ("gripper", "palm_half_size", [0.025, 0.03, 0.03], "cell.gripper.palm_half_size.y = 0.03 is smaller than"),
        ("gripper", "pad_friction", [1.0, 0.6], "cell.gripper.pad_friction = [1.0, 0.6] is out of range"),
        ("robot", "grasp_xy_std", -0.001, "cell.robot.grasp_xy_std = -0.001 is out of range"),
        ("robot", "push_z", "hard", "cell.robot.push_z must be a number"),
        ("perception", "pose_error", "kalman", "cell.perception.pose_error must be one of exact, gaussian, uniform"),
        ("perception", "pose_xy", 0.002, "cell.perception.pose_xy and pose_yaw must be 0 with pose_error 'exact'"),
        ("material", "density", [500.0, 30000.0], "cell.material.density = [500.0, 30000.0] is out of range"),
        ("material", "contact_solref", 0.001, "cell.material.contact_solref = 0.001 is out of range"),
    ],
)
def test_a_bad_value_is_refused_in_one_line_naming_the_key(section: str, key: str, value: object, message: str) -> None:
    data = default_cell().to_json()
    data[section][key] = value
    with pytest.raises(ConfigError) as err:
        cell_from_dict(data)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_missing_and_unknown_sections_are_named() -> None:
    data = default_cell().to_json()
    del data["robot"]
    with pytest.raises(ConfigError, match=r"cell.robot is missing"):
        cell_from_dict(data)
    with pytest.raises(ConfigError, match=r"cell has no key 'camera'"):
        cell_from_dict({**default_cell().to_json(), "camera": {}})
    del data["gripper"]["pad_width"]
    data["robot"] = default_cell().to_json()["robot"]
    with pytest.raises(ConfigError, match=r"cell.gripper.pad_width is missing"):
        cell_from_dict(data)


def test_a_cell_file_is_refused_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "my_cell.toml"
    bad.write_text(default_cell().to_toml().replace("grip_force = 10.0", "grip_force = -1.0"))
    with pytest.raises(InputError, match=r"cell file '.*my_cell.toml': cell.gripper.grip_force = -1.0 is out of range"):
        load_cell_file(bad)
    with pytest.raises(InputError, match=r"unknown cell 'ur10'; expected a preset \(franka_hand"):
        get_cell("ur10")
    with pytest.raises(InputError, match=r"is neither a preset .* nor a file"):
        get_cell(str(tmp_path / "absent.toml"))


def test_the_simulator_builds_the_cells_gripper() -> None:
    part = generate_part(FAMILIES["gear"], 3, 0)
    for name in ("franka_hand", "robotiq_2f85"):
        cell = get_cell(name)
        sim = GraspSimulator(part, cell=cell)
        m, g = sim.model, cell.gripper
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "finger_left")
        assert m.jnt_range[joint, 1] == pytest.approx(g.stroke)
        pad = sim.ids.finger_geoms[0]
        assert np.allclose(m.geom_size[pad], [g.pad_width / 2, g.finger_thickness / 2, g.pad_height / 2])
        assert m.actuator_ctrlrange[sim.ids.act_grip, 1] == g.grip_force
        r = sim.run(Grasp(0.0, 0.0, 0.0, 0.3), 1)
        assert r.valid and r.lifted  # a centred grasp across a gear lifts it with either gripper
        assert tuple(r.noise["friction_pad"]) == g.pad_friction


def test_another_grippers_networks_are_refused_naming_both() -> None:
    part = generate_part(FAMILIES["gear"], 3, 0)
    models = load_models()
    assert models.cell.gripper.name == "Franka Hand"
    with pytest.raises(InputError) as err:
        Planner(models, part, cell="robotiq_2f85")
    text = str(err.value)
    assert "Franka Hand" in text and "Robotiq 2F-85" in text and "--allow-other-gripper" in text
    planner = Planner(models, part, cell="robotiq_2f85", other_gripper=True)
    pose, depth = GraspSimulator(part, cell="robotiq_2f85").table_view(1)
    plan = planner.plan(depth, pose, rng=np.random.default_rng(0))
    assert plan.cell is not None and plan.cell["name"] == "robotiq_2f85" and plan.cell["networks"]["name"] == "franka_hand"


def test_a_verification_in_another_cell_simulates_its_gripper() -> None:
    part = generate_part(FAMILIES["gear"], 3, 0)
    sims = {name: InsertionSimulator(part, cell=name) for name in ("franka_hand", "robotiq_2f85")}
    grasp = Grasp(0.0, 0.0, 0.0, 0.3)
    held = {name: sim.insert(grasp, "true", 2) for name, sim in sims.items()}
    assert all(r.lifted for r in held.values())
    opening = {name: r.grasp.snapshots["reached"]["fingers"] for name, r in held.items()}
    assert opening["franka_hand"] != opening["robotiq_2f85"]  # another hand, another pre-shape


def test_the_outputs_name_their_cell(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    digest = default_cell().digest()
    assert (
        main(["parts", "generate", "--family", "gear", "--count", "1", "--seed", "3", "--out", str(tmp_path / "p"), "--quiet"])
        == 0
    )
    part = next((tmp_path / "p").glob("*.json"))
    capsys.readouterr()
    assert main(["plan", "--part", str(part), "--family", "gear", "--candidates", "60", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["cell"]["digest"] == digest and plan["cell"]["gripper"] == "Franka Hand"
    args = ["collect", "grasps", "--generate", "gear:1", "--trials-per-part", "2", "--seed", "0", "--workers", "1"]
    assert main([*args, "--no-progress", "--cell", "robotiq_2f85", "--out", str(tmp_path / "ds")]) == 0
    from asmgrasp.data.store import Dataset

    spec = Dataset(tmp_path / "ds").spec
    assert spec["cell"]["digest"] == get_cell("robotiq_2f85").digest() and spec["cell"]["patch_span"] == 0.105
    assert spec["noise_model"]["friction_pad"] == [0.7, 1.1]
    code = main(
        ["train", "gqn", "--data", str(tmp_path / "ds"), "--out", str(tmp_path / "m"), "--epochs", "1", "--cell", "franka_hand"]
    )
    assert code == 2 and "is not the cell" in capsys.readouterr().err
    # the 2F-85 preset plans with the networks shipped for it (shipped_models/robotiq_2f85), unverified, saying nothing
    robotiq = ["plan", "--part", str(part), "--candidates", "40", "--json", "--cell", "robotiq_2f85"]
    assert main(robotiq) == 0
    said = capsys.readouterr()
    plan = json.loads(said.out)
    assert plan["cell"]["name"] == "robotiq_2f85" and "networks" not in plan["cell"]  # the networks are the cell's own
    assert "verification" not in plan and "no shipped networks" not in said.err
    # a cell whose gripper has no shipped networks (the 2F-85 with wider pads) plans with the Franka's,
    # verified in its cell, and says so in one line
    text = (resources.files("asmgrasp") / "cells" / "robotiq_2f85.toml").read_text()
    wide = tmp_path / "wide_pads.toml"
    wide.write_text(text.replace('name = "robotiq_2f85"', 'name = "wide_pads"').replace("pad_width = 0.022", "pad_width = 0.024"))
    other = ["plan", "--part", str(part), "--candidates", "40", "--json", "--cell", str(wide)]
    assert main(other) == 0
    said = capsys.readouterr()
    plan = json.loads(said.out)
    assert plan["cell"]["networks"]["name"] == "franka_hand"
    assert plan["verification"]["checked"] == 4 and "no shipped networks for the Robotiq 2F-85" in said.err
    assert len(said.err.strip().splitlines()) == 1 and "--verify 4" in said.err
    assert main([*other, "--verify", "0"]) == 0  # --verify 0 typed: as asked, unverified, still said
    said = capsys.readouterr()
    assert "verification" not in json.loads(said.out) and "--verify" not in said.err
    assert main([*robotiq, "--models", str(shipped_models_dir())]) == 2  # another gripper's networks named: refused as before
    assert "--allow-other-gripper" in capsys.readouterr().err


def test_cell_show_prints_every_value_with_its_unit(capsys: pytest.CaptureFixture[str]) -> None:
    text = show(get_cell("robotiq_2f85"))
    for piece in ("max_opening", "0.085", "N per pad", "kg/m^3", "rad", "patch spans 105 mm", get_cell("robotiq_2f85").digest()):
        assert piece in text
    assert main(["cell", "show", "robotiq_2f85", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["digest"] == get_cell("robotiq_2f85").digest() and data["values"]["gripper"]["pad_height"] == 0.0375
    assert main(["cell", "list"]) == 0
    listed = capsys.readouterr().out
    assert all(name in listed for name in presets())
    assert isinstance(get_cell(get_cell("franka_hand")), Cell)


def test_a_robust_verification_widens_the_unknowns_or_ranks_by_the_lower_quartile() -> None:
    from asmgrasp.planner.verify import ExpectedOutcome, widened
    from asmgrasp.types import Displacement

    base = get_noise_model("default")
    wide = widened(base)
    assert wide.friction_pad == (0.3, 1.0) and wide.friction_table == (0.15, 0.6)
    assert wide.density == (500.0, 11775.0) and wide.grasp_xy_std == 2 * base.grasp_xy_std
    assert wide.place_yaw_std == 2 * base.place_yaw_std
    steady = ExpectedOutcome(0.7, 1.0, 2.0, Displacement.zero(), 4, low=0.7, robust="quantile")
    lucky = ExpectedOutcome(0.8, 0.75, 1.0, Displacement.zero(), 4, low=0.0, robust="quantile")
    assert min((steady, lucky), key=lambda o: o.key(0)) is steady  # never failing beats a better mean
    assert min((replace_robust(steady), replace_robust(lucky)), key=lambda o: o.key(0)).graded == 0.8


def replace_robust(o: object) -> object:
    from dataclasses import replace

    return replace(o, robust="mean")  # type: ignore[type-var]


def test_an_evaluation_names_its_cells_and_refuses_bad_ones() -> None:
    from asmgrasp.errors import SettingError
    from asmgrasp.pipeline.config import EvalConfig
    from asmgrasp.pipeline.evaluate import eval_cells, world_perception

    cfg = EvalConfig("gear", world="robotiq_2f85", allow_other_gripper=True)
    cell, world = eval_cells(cfg)
    assert cell.name == "franka_hand" and world.name == "robotiq_2f85"
    assert world_perception(EvalConfig("gear", pose_error=True), cell).pose_error == "uniform"
    with pytest.raises(SettingError, match=r"EvalConfig.world is not a cell: unknown cell 'mars'"):
        EvalConfig("gear", world="mars")
    with pytest.raises(SettingError, match=r"EvalConfig.verify_robust 'quantile' needs --verify K > 0"):
        EvalConfig("gear", verify_robust="quantile")


def test_evaluate_plans_for_one_cell_and_executes_in_another(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    world = default_cell().with_values(gripper={"grip_force": 5.0}, robot={"grasp_xy_std": 0.002})
    (tmp_path / "weak.toml").write_text(world.to_toml())
    args = ["evaluate", "--family", "gear", "--parts", "1", "--trials", "2", "--seed", "7", "--candidates", "40"]
    args += ["--oracle-candidates", "2", "--verify", "2", "--verify-draws", "1", "--workers", "1", "--no-progress"]
    assert main([*args, "--world", str(tmp_path / "weak.toml"), "--out", str(tmp_path / "ev")]) == 0
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert m["cell"]["assumed"]["digest"] == default_cell().digest() and m["cell"]["world"]["digest"] == world.digest()
    assert {"full", "verified", "oracle_model"} <= set(m["variants"])
    rows = [json.loads(line) for line in (tmp_path / "ev" / "trials.jsonl").read_text().splitlines()]
    assert {r["variant"] for r in rows} >= {"gqn_only", "full", "verified"}


def test_the_shipped_networks_are_found_by_the_grippers_digest() -> None:
    from asmgrasp.models.io import shipped_models_dir

    root = shipped_models_dir()
    assert shipped_models_dir(default_cell()) == root and load_models(cell=default_cell()).cell.gripper.name == "Franka Hand"
    robotiq = get_cell("robotiq_2f85")
    found = shipped_models_dir(robotiq)
    if found != root:  # networks shipped for the 2F-85: they are its gripper's, and the planner takes them
        models = load_models(cell=robotiq)
        assert models.cell.gripper.digest() == robotiq.gripper.digest() and models.patch_span == 0.105
        Planner(models, generate_part(FAMILIES["gear"], 3, 0), cell=robotiq)
    else:
        assert load_models(cell=robotiq).cell.gripper.name == "Franka Hand"
