"""Gear onto pegs (paper section 3.1): Peg #1 (3 mm) to #6 (6 mm) in turn.

The believed hole axis is placed over the peg a clearance above its top and lowered with a guarded
move (the arm pushes down at most ``insert_force``). On *that* peg: the gear's bottom got
``slide_depth`` below the peg's top and the bore is around the peg (the bore's axis within half the
clearance plus a tolerance of the peg's): a gear lowered beside the peg is not on it. Best peg = the
highest ID such that it and every lower peg succeeded (0: none); the trial stops at the first
failure. Precision = the hole's diameter minus the best peg's.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import PEG_CLEARANCES, Fixture, peg_board
from asmgrasp.parts.gear import HOLE_DIAMETER  # precision = the hole minus the best peg's diameter
from asmgrasp.parts.part import Part
from asmgrasp.tasks.base import Approach, Metric, Motions, PartNeeds, Task
from asmgrasp.tasks.registry import register_task

UP = np.array([0.0, 0.0, 1.0])


def precision_mm(best_peg: float, hole: float = HOLE_DIAMETER) -> float:
    """The paper's precision of a (mean) best peg, mm: the hole's diameter (m; default the paper's
    6.3 mm) minus the best peg's, interpolated linearly between pegs (6.3 mm hole: best peg
    3.71 -> 1.44 mm; 0, no peg -> 6.3 mm). Pegs keep the paper's clearances around any hole
    (:data:`~asmgrasp.parts.fixtures.PEG_CLEARANCES`), so a best peg k >= 1 scores the same
    clearance for every bore; only "no peg" (the hole itself) depends on it."""
    if not 0.0 <= best_peg <= len(PEG_CLEARANCES):
        raise InputError(f"best peg must be in [0, {len(PEG_CLEARANCES)}], got {best_peg!r}")
    if not math.isfinite(hole) or not max(PEG_CLEARANCES) < hole <= 0.1:
        raise InputError(f"hole diameter must be {max(PEG_CLEARANCES) * 1e3:g}-100 mm, got {hole!r} m")
    diameters = (0.0, *(hole - c for c in PEG_CLEARANCES))
    k = min(math.floor(best_peg), len(PEG_CLEARANCES) - 1)
    d = diameters[k] + (best_peg - k) * (diameters[k + 1] - diameters[k])
    return (hole - d) * 1e3


def hole_diameter(part: Part) -> float:
    """The gear's hole the pegs are sized for (m): a user's measured or given bore, else the paper's."""
    return float(part.params.get("bore", HOLE_DIAMETER))


@register_task
class Pegs(Task):
    name = "pegs"
    family = "gear"
    thresholds = (1, 2, 3, 4, 5, 6)
    metric = Metric("best peg", "best_peg_mean", "best", "precision (mm)", top=len(PEG_CLEARANCES))
    paper_improvement = -0.375
    target_word = "peg"
    part_needs = PartNeeds("bore", bore=True)

    def fixture(self, part: Part) -> Fixture:
        bore = part.params.get("bore")  # a user's gear: the paper's clearances around its own bore
        if bore is not None:
            return peg_board(diameters=tuple(float(bore) - c for c in PEG_CLEARANCES))
        return peg_board()

    def attempt(self, sim: Motions, a: Approach) -> tuple[bool, float, float]:
        icfg = sim.insert_config
        top = float(a.target.info["top"])
        part_yaw = sim.believed_part_yaw(a.g, a.est)
        at = np.array([a.goal[0], a.goal[1], top])
        hand, psi = sim.hand_for(a.g, a.est, part_yaw, at + icfg.clearance * UP)
        sim.carry(hand + a.noise, psi + a.noise_yaw)
        a.snapshots["placed"] = sim.snapshot()
        seat = hand[2] - icfg.clearance - icfg.slide_depth
        sim.lower(seat - 0.001, search_above=seat, entrance=hand[2] - icfg.clearance)
        a.snapshots["inserted"] = sim.snapshot()
        frame, tilt = sim.true_frame()
        depth = top - frame[2]
        offset = float(np.hypot(frame[0] - a.goal[0], frame[1] - a.goal[1]))
        around = offset <= (hole_diameter(sim.part) - float(a.target.info["diameter"])) / 2 + icfg.peg_offset_tolerance
        return depth >= icfg.slide_depth and around, icfg.slide_depth - depth, tilt

    def measure(self, result: Any) -> float:
        return precision_mm(result.best, result.hole) if result.inserted else math.inf

    def result_json(self, result: Any) -> dict[str, Any]:
        return {
            "best_peg": result.best,
            "precision_mm": None if result.best is None else precision_mm(result.best, result.hole),
            "hole_mm": result.hole * 1e3,
        }

    def summary_extra(self, values: NDArray[np.float64]) -> dict[str, float]:
        return {"precision_mm": precision_mm(float(values.mean()))} if len(values) else {}
