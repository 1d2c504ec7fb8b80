"""A matrix of bad arguments to the Python API (:mod:`asmgrasp.api`), as tests/test_damaged_inputs.py
is the command line's: each case a call, the exception it must raise and a word its one-line message
must hold (the argument's name, or what to call instead).

A wrong kind of value is a ``TypeError`` (:class:`asmgrasp.planner.arguments.ArgumentTypeError`, or
:class:`asmgrasp.planner.spec.OptionTypeError` for a plan option); a value of the right kind out of
its range a ``ValueError``; both are :class:`asmgrasp.errors.InputError`, so the command line and the
service show them in one line. A path where a loaded object is expected is refused, pointing to the
function that loads it (docs/commands.md, "The Python API")."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asmgrasp import api
from asmgrasp.errors import InputError


@pytest.fixture(scope="module")
def part() -> api.Part:
    return api.generate_part("shape", seed=3)


@pytest.fixture(scope="module")
def planned(part: api.Part) -> api.Planned:
    return api.plan(part, seed=np.int64(1), pose=np.array([0.0, 0.0, 0.5]), candidates=50)  # numpy's kinds taken


OUT = Path("/nonexistent-asmgrasp-out")

#: name -> (the call on the part, or on the plan where it starts with "planned-", the exception, a word of the message)
CASES: dict[str, tuple[Callable[[Any], Any], type[Exception], str]] = {
    "plan-none": (lambda p: api.plan(None), TypeError, "part must be a Part"),
    "plan-a-path": (lambda p: api.plan("file.json"), TypeError, "api.load_part('file.json')"),
    "plan-a-mesh": (lambda p: api.plan(Path("gear.stl")), TypeError, "load_part"),
    "plan-task-dir": (lambda p: api.plan(p, task="dir"), TypeError, "api.load_task('dir')"),
    "plan-task-number": (lambda p: api.plan(p, task=3), TypeError, "task must be None or a task"),
    "plan-models-dir": (lambda p: api.plan(p, models="dir"), TypeError, "api.load_models('dir')"),
    "plan-options-dict": (lambda p: api.plan(p, options={"verify": 1}), TypeError, "options must be None or a PlanOptions"),
    "plan-simulator": (lambda p: api.plan(p, simulator="sim"), TypeError, "simulator"),
    "plan-pose-string": (lambda p: api.plan(p, pose="0,0,0"), TypeError, "pose must be a Pose or x, y, yaw"),
    "plan-pose-two": (lambda p: api.plan(p, pose=(0.0, 0.0)), ValueError, "three numbers, got 2"),
    "plan-pose-a-string-in-it": (lambda p: api.plan(p, pose=(0.0, 0.0, "1")), TypeError, "pose"),
    "plan-pose-a-bool-in-it": (lambda p: api.plan(p, pose=(0.0, True, 0.0)), TypeError, "pose"),
    "plan-pose-a-number": (lambda p: api.plan(p, pose=0.5), TypeError, "pose"),
    "plan-pose-nan": (lambda p: api.plan(p, pose=(float("nan"), 0.0, 0.0)), ValueError, "pose X"),
    "plan-pose-off-the-table": (lambda p: api.plan(p, pose=(2.0, 0.0, 0.0)), ValueError, "pose X"),
    "plan-yaw-1e9": (lambda p: api.plan(p, pose=(0.0, 0.0, 1e9)), ValueError, "pose YAW"),
    "plan-seed-negative": (lambda p: api.plan(p, seed=-5), ValueError, "seed must be an integer in [0, 2^63 - 1]"),
    "plan-seed-string": (lambda p: api.plan(p, seed="0"), TypeError, "seed must be an integer"),
    "plan-seed-float": (lambda p: api.plan(p, seed=1.5), TypeError, "seed"),
    "plan-seed-bool": (lambda p: api.plan(p, seed=True), TypeError, "seed"),
    "plan-seed-huge": (lambda p: api.plan(p, seed=2**64), ValueError, "seed"),
    "plan-observe-string": (lambda p: api.plan(p, observe="true"), TypeError, "observe must be true or false"),
    "plan-other-gripper-string": (lambda p: api.plan(p, allow_other_gripper="false"), TypeError, "allow_other_gripper"),
    "plan-candidates-string": (lambda p: api.plan(p, candidates="100"), TypeError, "candidates"),
    "plan-verify-float": (lambda p: api.plan(p, verify=2.0), TypeError, "verify"),
    "plan-verify-negative": (lambda p: api.plan(p, verify=-1), ValueError, "verify"),
    "plan-variant-number": (lambda p: api.plan(p, variant=3), TypeError, "variant"),
    "plan-variant-unknown": (lambda p: api.plan(p, variant="turbo"), ValueError, "variant"),
    "plan-unknown-option": (lambda p: api.plan(p, turbo=True), ValueError, "unknown plan option 'turbo'"),
    "plan-draws-without-verify": (lambda p: api.plan(p, verify_draws=8), ValueError, "verify_draws needs verify"),
    "plan-robust-without-verify": (lambda p: api.plan(p, verify=0, verify_robust="quantile"), ValueError, "verify_robust needs"),
    "plan-schedule-without-verify": (lambda p: api.plan(p, verify_schedule="halving"), ValueError, "verify_schedule needs"),
    "plan-schedule-unknown": (
        lambda p: api.plan(p, verify=2, verify_schedule="thirds"),
        ValueError,
        "verify_schedule must be one of",
    ),
    "plan-workers-without-verify": (lambda p: api.plan(p, verify_workers=2), ValueError, "verify_workers needs verify"),
    "plan-cell-number": (lambda p: api.plan(p, cell=3), ValueError, "cell must be a preset name"),
    "plan-options-and-fields": (lambda p: api.plan(p, options=api.PlanOptions(), verify=1), ValueError, "not both"),
    "plan-options-directly": (lambda p: api.plan_options(verify_draws=2), ValueError, "verify_draws needs verify"),
    "located-none": (lambda p: api.plan_located(None, None, None), TypeError, "part must be a Part"),
    "located-seed-string": (lambda p: api.plan_located(p, None, None, seed="1"), TypeError, "seed"),
    "located-task-dir": (lambda p: api.plan_located(p, None, None, task="dir"), TypeError, "load_task"),
    "insert-none": (lambda p: api.insert(None), TypeError, "planned must be a Planned"),
    "insert-a-part": (lambda p: api.insert(p), TypeError, "planned must be a Planned"),
    "observe-none": (lambda p: api.observe(None), TypeError, "planned"),
    "robot-poses-none": (lambda p: api.robot_poses(None), TypeError, "planned"),
    "planned-insert-seed-negative": (lambda q: api.insert(q, seed=-1), ValueError, "seed"),
    "planned-insert-seed-string": (lambda q: api.insert(q, seed="3"), TypeError, "seed"),
    "planned-insert-task-dir": (lambda q: api.insert(q, task="dir"), TypeError, "load_task"),
    "planned-insert-estimate": (lambda q: api.insert(q, estimate="guess"), ValueError, "estimate"),
    "planned-observe-seed-float": (lambda q: api.observe(q, seed=2.5), TypeError, "seed"),
    "planned-robot-task-dir": (lambda q: api.robot_poses(q, task="dir"), TypeError, "load_task"),
    "planned-robot-part-pose-tuple": (lambda q: api.robot_poses(q, part_pose=(0, 0, 0)), TypeError, "part_pose"),
    "generate-family-none": (lambda p: api.generate_part(None), TypeError, "family must be a str"),
    "generate-family-unknown": (lambda p: api.generate_part("cog"), ValueError, "family must be one of"),
    "generate-seed-negative": (lambda p: api.generate_part("shape", seed=-1), ValueError, "seed"),
    "generate-index-string": (lambda p: api.generate_part("shape", index="0"), TypeError, "index"),
    "generate-index-negative": (lambda p: api.generate_part("shape", index=-1), ValueError, "index"),
    "load-part-none": (lambda p: api.load_part(None), TypeError, "path must be a path"),
    "load-part-number": (lambda p: api.load_part(3), TypeError, "path"),
    "load-part-family-number": (lambda p: api.load_part("x.stl", family=3), TypeError, "family"),
    "load-task-none": (lambda p: api.load_task(None), TypeError, "directory must be a path"),
    "load-models-number": (lambda p: api.load_models(3), TypeError, "path must be a path"),
    "load-models-onnx-number": (lambda p: api.load_models(onnx=3), TypeError, "onnx"),
    "load-models-task-dir": (lambda p: api.load_models(task="dir"), TypeError, "load_task"),
    "evaluate-out-none": (lambda p: api.evaluate("shape", None), TypeError, "out must be a path"),
    "evaluate-workers-negative": (lambda p: api.evaluate("shape", OUT, workers=-1), ValueError, "workers"),
    "evaluate-workers-string": (lambda p: api.evaluate("shape", OUT, workers="2"), TypeError, "workers"),
    "evaluate-progress-string": (lambda p: api.evaluate("shape", OUT, progress="yes"), TypeError, "progress"),
    "evaluate-parts-dir-number": (lambda p: api.evaluate("shape", OUT, parts_dir=3), TypeError, "parts_dir"),
    "evaluate-family-none": (lambda p: api.evaluate(None, OUT), ValueError, "family"),
    "evaluate-seed-string": (lambda p: api.evaluate("shape", OUT, seed="0"), ValueError, "seed"),
    "evaluate-draws-without-verify": (lambda p: api.evaluate("shape", OUT, verify_robust="quantile"), ValueError, "verify"),
    "evaluate-verify-draws-alone": (
        lambda p: api.evaluate("shape", OUT, verify_draws=8),
        ValueError,
        "verify_draws needs verify",
    ),
    "load-models-and-onnx": (lambda p: api.load_models("m", onnx="o"), ValueError, "not both"),
    "evaluate-oracles-string": (
        lambda p: api.evaluate("shape", OUT, oracles="false"),
        TypeError,
        "oracles must be True or False",
    ),
    "evaluate-pose-error-string": (lambda p: api.evaluate("shape", OUT, pose_error="yes"), TypeError, "pose_error"),
    "evaluate-noise-number": (lambda p: api.evaluate("shape", OUT, noise=3), TypeError, "noise must be a str"),
    "evaluate-search-number": (lambda p: api.evaluate("shape", OUT, search=1), TypeError, "search must be a str or None"),
    "evaluate-unknown-setting": (lambda p: api.evaluate("shape", OUT, turbo=True), ValueError, "unknown evaluation setting"),
    "locate-no-mesh": (lambda p: api.locate(None), ValueError, "mesh"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_argument_is_refused_in_one_line_naming_it(case: str, part: api.Part, request: pytest.FixtureRequest) -> None:
    call, kind, word = CASES[case]
    given = request.getfixturevalue("planned") if case.startswith("planned-") else part
    with pytest.raises(InputError) as caught:
        call(given)
    assert isinstance(caught.value, kind), (type(caught.value).__mro__, str(caught.value))
    message = str(caught.value)
    assert word in message and "\n" not in message, message
    assert not OUT.exists()  # nothing written


def test_numpy_kinds_and_the_documented_forms_are_taken(planned: api.Planned) -> None:
    assert abs(planned.pose.yaw - 0.5) < 1e-9  # an array pose, a numpy seed
    result = api.insert(planned, seed=np.int64(2), estimate="zero")
    assert result.outcome


def test_the_second_campaigns_api_cases_are_refused_as_type_errors() -> None:
    """What the second hostile campaign found: each a TypeError naming the argument, not an AttributeError."""
    from asmgrasp.perception.request import locate_scene
    from asmgrasp.planner.spec import register_spec

    with pytest.raises(TypeError, match="must be a PlanSpec"):
        register_spec("not a spec")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="config must be a LocateConfig"):
        locate_scene(None, "fast")  # type: ignore[arg-type]
    import numpy as np

    from asmgrasp.errors import InputError

    with pytest.raises(InputError, match="a depth array must be floats in metres, got int32"):
        api.locate(np.ones((48, 64), dtype=np.int32), "61,61,31.5,23.5", "unused.stl")
