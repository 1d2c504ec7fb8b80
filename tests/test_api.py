"""The public API (asmgrasp.api): the same plans as the command line, an insertion target that is
where the simulated hand holds the part's insertion frame, bad input refused in one line, and the
examples (examples/*.py) run as a newcomer runs them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from asmgrasp import api
from asmgrasp.errors import InputError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_the_api_plans_what_the_command_line_plans(tmp_path: Path) -> None:
    from asmgrasp.parts.files import write_part

    path = write_part(api.generate_part("gear", seed=0, index=1), tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "plan", "--part", str(path), "--seed", "2", "--family", "gear", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    cli = json.loads(proc.stdout)
    planned = api.plan(api.load_part(path, "gear"), seed=2)
    assert planned.plan.best.grasp.as_array().tolist() == cli["grasp"]
    assert planned.plan.estimate.as_array().tolist() == cli["predicted_displacement"]
    assert planned.insertion_target == cli["insertion_target"]
    assert cli["insertion_frame"]["position"] == list(planned.part.insertion_frame.position)


@pytest.mark.parametrize(("family", "seed"), [("gear", 3), ("bracket", 1)])
def test_the_insertion_target_is_where_the_simulated_hand_holds_the_insertion_frame(family: str, seed: int) -> None:
    """With the true displacement and the height the hand really grasped at (it stops on the table
    clearance or the part's top where the planned point lies lower), the target in the hand's frame
    is the simulated insertion frame's, within 0.2 mm and 0.1 mrad."""
    from asmgrasp.planner.run import insertion_target
    from asmgrasp.types import turn_z

    part = api.generate_part(family, seed=0)
    planned = api.plan(part, seed=seed)
    result = api.insert(planned, seed=seed, noise="exact")
    g = result.grasp
    assert g.lifted, "the test needs a lifted grasp"
    held, axis_yaw = g.snapshots["held"], g.grasp_world[3]
    hand = np.asarray(held["hand"])
    frame = held["part"].apply(np.asarray(part.insertion_frame.position))
    seen = turn_z(-axis_yaw) @ (frame - hand[:3])  # the hand's frame: x along the closing axis
    centre = g.part_pose.apply(np.asarray(part.geometric_center))
    best = planned.plan.best
    executed = replace(best, grasp=replace(best.grasp, gz=g.grasp_world[2] - centre[2]))
    target = insertion_target(part, replace(planned.plan, best=executed, corrected=g.displacement), g.part_pose.yaw)
    assert np.abs(np.asarray(target["position"]) - seen).max() < 2e-4
    yaw_seen = held["part"].yaw + part.insertion_frame.yaw - (hand[3] + math.pi / 2)  # the hand's y: the closing axis
    assert abs(math.remainder(target["yaw"] - yaw_seen, 2 * math.pi)) < 1e-4
    # and the planned target moves with the estimate: zero displacement, another target
    zero = insertion_target(part, replace(planned.plan, corrected=api.Displacement.zero()), planned.pose.yaw)
    assert zero["position"] != planned.insertion_target["position"]


def test_bad_input_to_the_api_is_refused_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"family must be one of bracket, gear, shape, got 'cog'"):
        api.generate_part("cog")
    mesh = tmp_path / "part.stl"
    mesh.write_bytes(b"solid nothing\nendsolid nothing\n")
    with pytest.raises(InputError, match=r"a mesh needs its family"):
        api.load_part(mesh)
    part = api.generate_part("shape")
    with pytest.raises(InputError, match=r"verify.*65"):
        api.plan(part, verify=65)
    with pytest.raises(InputError, match=r"pose must be a Pose or x, y, yaw"):
        api.plan(part, pose=(0.0, 0.0))
    with pytest.raises(InputError, match=r"verify checks the full cascade's plan"):
        api.plan(part, verify=2, variant="gqn_only")


@pytest.mark.parametrize("script", ["plan_my_mesh.py", "evaluate_my_parts.py", "call_the_service.py"])
def test_the_examples_run(script: str, tmp_path: Path) -> None:
    args = {"plan_my_mesh.py": ["--verify", "1"], "evaluate_my_parts.py": ["--out", str(tmp_path / "eval")]}.get(script, [])
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    expected = {
        "plan_my_mesh.py": ["grasp:", "insertion target (hand frame)", "simulated:"],
        "evaluate_my_parts.py": ["paired trials per variant", "full:", "oracle:"],
        "call_the_service.py": ["grasp (part frame", "insertion target (hand frame)"],
    }[script]
    for text in expected:
        assert text in proc.stdout, (text, proc.stdout)
    if script == "evaluate_my_parts.py":
        assert (tmp_path / "eval" / "report.md").is_file()
