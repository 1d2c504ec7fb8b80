"""Every registered assembly task end to end, and a fourth task added as one registered class (a toy:
put the part down on the table beside a corner) for a toy family (one record)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part, register_family, unregister_family
from asmgrasp.parts.fixtures import Fixture, Target, corners
from asmgrasp.parts.part import Part
from asmgrasp.pipeline.evaluate import EvalConfig, graded_success
from asmgrasp.pipeline.summary import summarise
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.sampling import sample_grasps
from asmgrasp.tasks import TASKS, Approach, Metric, Motions, Task, register, register_task, task_for, unregister
from asmgrasp.types import Displacement


def _first_lifting(sim: InsertionSimulator, part: Part, estimate: Any = "true", seed: int = 3) -> Any:
    """The insertion of the first of the sampler's grasps (a fixed seed) that lifts the part."""
    for k, g in enumerate(sample_grasps(part, 40, np.random.default_rng(seed))):
        r = sim.insert(g, estimate, seed + k)
        if r.inserted and (r.best or (r.error is not None and r.error < 0.01)):
            return r
    raise AssertionError(f"none of 40 grasps lifts and inserts {part.name}")


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_task_end_to_end(name: str) -> None:
    task = TASKS[name]
    assert task_for(task.family) is task
    part = generate_part(FAMILIES[task.family], 8, 0)
    sim = InsertionSimulator(part)
    assert sim.task == name and sim.fixture is not None and sim.fixture.targets
    r = _first_lifting(sim, part)
    # the outcome, as the task defines it
    best, error = task.outcome(list(r.attempts))
    assert (best, error) == (r.best, r.error)
    assert (best is None) != (error is None)  # an ordinal result or an error, never both
    assert r.outcome == task.describe(r) and r.outcome
    assert set(task.result_json(r)) <= set(r.to_json())
    # with the true displacement the part reaches its target
    m = task.measure(r)
    assert math.isfinite(m) and m >= 0
    labels = task.labels(np.array([float(r.best or 0)]), np.array([math.inf if r.error is None else r.error]))
    assert labels.shape == (1, len(task.thresholds))
    assert 0.0 < task.graded(r) <= 1.0
    # a trial that did not insert scores nothing and measures infinitely badly
    failed = dataclasses.replace(r, attempts=())
    assert not failed.inserted and task.measure(failed) == math.inf and task.graded(failed) == 0.0


# --- a fourth task: one registered class, for a toy family ------------------------------------------


class Beside(Task):
    """Put the part down on the table 4 cm out along a corner's bisector: error = how far its
    insertion frame lands from that point."""

    name = "beside"
    family = "toy"
    thresholds = (0.02, 0.01)
    metric = Metric("placement error (mm)", "placement_mm_mean", "error_mm", "placement error (mm)")
    target_word = "spot"

    def fixture(self, part: Part) -> Fixture:
        return corners()

    def targets(self, sim: Motions, targets: list[tuple[Target, Any]], g: Any, est: Displacement) -> list[tuple[Target, Any]]:
        return targets[:1]

    def attempt(self, sim: Motions, a: Approach) -> tuple[bool, float, float]:
        icfg = sim.insert_config
        spot = a.goal + 0.04 * np.array([math.cos(a.goal_yaw), math.sin(a.goal_yaw), 0.0])
        hand, psi = sim.hand_for(a.g, a.est, a.goal_yaw - sim.frame_yaw, spot + np.array([0.0, 0.0, icfg.clearance]))
        sim.carry(hand + a.noise, psi + a.noise_yaw)
        sim.lower(hand[2] - icfg.clearance - 0.001)
        sim.release()
        a.snapshots["released"] = sim.snapshot()
        frame, tilt = sim.true_frame()
        error = float(np.hypot(*(frame[:2] - spot[:2])))
        return tilt < 0.1, error, tilt

    def outcome(self, attempts: list[Any]) -> tuple[int | None, float | None]:
        return None, attempts[0].error

    def measure(self, result: Any) -> float:
        return float(result.error) * 1e3 if result.inserted else math.inf

    def labels(self, best: Any, error: Any, seated: Any = None) -> Any:
        return (np.asarray(error)[:, None] < np.asarray(self.thresholds)[None, :]).astype(np.float32)

    def describe(self, result: Any) -> str:
        return f"placed {result.error * 1e3:.1f} mm off"

    def result_json(self, result: Any) -> dict[str, Any]:
        return {"placement_error": result.error}


@pytest.fixture
def toy() -> Iterator[Task]:
    """The toy family (the shape generator under its own name and seed stream; no networks: nothing
    plans for it here) whose default task is ``beside``, registered as a task module does."""
    shape = FAMILIES["shape"]
    register_family(dataclasses.replace(shape, name="toy", stream=41, code=41, task="beside", context=None))
    try:
        register_task(Beside)
        try:
            yield TASKS["beside"]
        finally:
            unregister("beside")
    finally:
        unregister_family("toy")


def test_a_fourth_task_is_one_class_and_one_registry_line(toy: Task) -> None:
    part = dataclasses.replace(generate_part(FAMILIES["shape"], 8, 1), family="toy")
    sim = InsertionSimulator(part)
    assert sim.task == "beside" and sim.fixture is not None and sim.fixture.kind == "corners"
    r = _first_lifting(sim, part)
    assert len(r.attempts) == 1 and r.best is None and r.error is not None
    assert r.error < 0.01, f"placed {r.error * 1e3:.1f} mm off with the true displacement"
    assert r.outcome.startswith("placed ") and r.to_json()["placement_error"] == r.error
    assert graded_success("toy", r) == toy.graded(r) > 0
    # the evaluation's summary reads the toy's metric
    rows = [
        {
            "variant": v,
            "part": 0,
            "trial": 0,
            "lifted": True,
            "inserted": True,
            "err_mm": 1.0,
            "err_deg": 1.0,
            "error_mm": r.error * 1e3,
            "best": None,
            "measure": toy.measure(r),
        }
        for v in ("gqn_only", "full", "oracle", "oracle_model")
    ]
    out = summarise(EvalConfig("toy", bootstrap=10), rows)
    assert out["measure"] == "placement error (mm)"
    assert out["variants"]["full"]["placement_mm_mean"] == pytest.approx(r.error * 1e3)


def test_a_task_name_once_a_registered_family_and_a_clear_error_for_none() -> None:
    with pytest.raises(ValueError, match="registered already"):
        register(Beside.__new__(type("Twice", (Beside,), {"name": "pegs"})))
    with pytest.raises(ValueError, match="assembles 'toy's, not a registered family"):
        register(Beside())
    with pytest.raises(InputError, match="no assembly task for family 'plate'"):
        task_for("plate")
    assert [t.family for t in TASKS.values()] == ["bracket", "gear", "shape"]
