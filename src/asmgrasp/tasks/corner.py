"""Bracket into a corner (paper section 3.1).

Of the four corners, the one needing the least turn of the hand; the believed corner of the bracket
is placed ``approach`` out along the corner's bisector above the walls, lowered to the table, pushed
in along the bisector (the arm pushes at most ``push_force``) to ``push_past`` beyond the vertex,
released. Error = distance from the bracket's true insertion frame to the corner's vertex after
release and settling; seated: flat on the table at the corner, not resting on or leaning against a
wall.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.parts.fixtures import Fixture, Target, corners
from asmgrasp.parts.part import Part
from asmgrasp.tasks.base import Approach, Metric, Motions, PartNeeds, Task
from asmgrasp.tasks.registry import register_task
from asmgrasp.types import Displacement, Pose, wrap_angle

UP = np.array([0.0, 0.0, 1.0])


@register_task
class Corner(Task):
    name = "corner"
    family = "bracket"
    thresholds = (0.01665, 0.00832, 0.00555, 0.00416)  # bracket error, m
    metric = Metric("bracket error (mm)", "error_mm_mean", "error_mm", "error (mm)")
    paper_improvement = -0.21
    target_word = "corner"
    part_needs = PartNeeds("corner")

    def fixture(self, part: Part) -> Fixture:
        return corners()

    def targets(self, sim: Motions, targets: list[tuple[Target, Pose]], g: Any, est: Displacement) -> list[tuple[Target, Pose]]:
        """The corner whose orientation best matches the part: the least turn of the hand."""
        rel_yaw = sim.believed_relative_yaw(g, est)
        psi_now = sim.hand_yaw(g)
        turns = [abs(wrap_angle(wrap_angle(w.yaw - sim.frame_yaw - rel_yaw) - psi_now)) for _, w in targets]
        return [targets[int(np.argmin(turns))]]

    def attempt(self, sim: Motions, a: Approach) -> tuple[bool, float, float]:
        icfg = sim.insert_config
        assert sim.fixture is not None
        walls = float(sim.fixture.params["wall_height"])
        out = np.array([math.cos(a.goal_yaw), math.sin(a.goal_yaw), 0.0])  # the bisector, into the open side
        hand, psi = sim.hand_for(
            a.g, a.est, a.goal_yaw - sim.frame_yaw, a.goal + icfg.approach * out + (walls + icfg.clearance) * UP
        )
        sim.carry(hand + a.noise, psi + a.noise_yaw)
        a.snapshots["placed"] = sim.snapshot()
        sim.lower(hand[2] - walls - icfg.clearance - 0.001)
        sim.push(-out[:2], icfg.approach + icfg.push_past)
        a.snapshots["inserted"] = sim.snapshot()
        sim.release()
        a.snapshots["released"] = sim.snapshot()
        frame, tilt = sim.true_frame()
        error = float(np.linalg.norm(frame - a.goal))
        seated = abs(float(frame[2] - a.goal[2])) <= icfg.seat_tolerance and tilt <= icfg.seat_tilt
        return seated, error, tilt

    def outcome(self, attempts: list[Any]) -> tuple[int | None, float | None]:
        return None, attempts[0].error

    def measure(self, result: Any) -> float:
        return float(result.error) * 1e3 if result.inserted else math.inf

    def labels(self, best: NDArray[Any], error: NDArray[Any], seated: NDArray[Any] | None = None) -> NDArray[np.float32]:
        """(N, K) labels: error < sigma_k (m) and seated flat at the corner (not resting on a wall)."""
        t = np.asarray(self.thresholds, dtype=float)
        ok = np.ones(len(error), bool) if seated is None else np.asarray(seated, bool)
        return ((np.asarray(error)[:, None] < t[None, :]) & ok[:, None]).astype(np.float32)

    def describe(self, result: Any) -> str:
        return "error -" if result.error is None else f"error {result.error * 1e3:.2f} mm"

    def result_json(self, result: Any) -> dict[str, Any]:
        return {"error": result.error}
