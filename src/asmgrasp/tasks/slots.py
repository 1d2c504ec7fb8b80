"""Shape into slots (paper section 3.1): Slot #1-4 (clearance 9, 6, 4, 3 mm) in turn.

The believed shape is placed over the pocket, lowered until it stops (at the floor, on the rim, or
with the fingers on the block) and released. In: flat on the floor of *that* pocket (its footprint
inside the pocket's outline). Best slot as best peg; precision = the best slot's clearance.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.parts.fixtures import Fixture, Target, slots
from asmgrasp.parts.part import Part
from asmgrasp.tasks.base import Approach, Metric, Motions, PartNeeds, Task
from asmgrasp.tasks.registry import register_task
from asmgrasp.types import Pose

#: Slot clearances (mm) for a shape's precision, by best slot; no slot: one step beyond the widest.
SLOT_PRECISION_MM = (12.0, 9.0, 6.0, 4.0, 3.0)
UP = np.array([0.0, 0.0, 1.0])


@register_task
class Slots(Task):
    name = "slots"
    family = "shape"
    thresholds = (1, 2, 3, 4)
    metric = Metric("best slot", "best_slot_mean", "best", "precision: the best slot's clearance (mm)", top=4)
    paper_improvement = -0.357
    target_word = "slot"
    part_needs = PartNeeds("mass", outline=True)

    def fixture(self, part: Part) -> Fixture:
        return slots(part)

    def attempt(self, sim: Motions, a: Approach) -> tuple[bool, float, float]:
        icfg = sim.insert_config
        floor = a.goal[2] - sim.frame[2]  # the part frame's origin (its bottom) on the pocket's floor
        top = floor + float(sim.fixture.params["depth"]) if sim.fixture else floor
        hand, psi = sim.hand_for(a.g, a.est, a.goal_yaw - sim.frame_yaw, a.goal + (top - floor + icfg.clearance) * UP)
        sim.carry(hand + a.noise, psi + a.noise_yaw)
        a.snapshots["placed"] = sim.snapshot()
        seat = hand[2] - (top - floor + icfg.clearance)
        sim.lower(seat - 0.001, search_above=seat, entrance=hand[2] - icfg.clearance)
        a.snapshots["inserted"] = sim.snapshot()
        sim.release()
        a.snapshots["released"] = sim.snapshot()
        pose = sim.part_pose()
        _, tilt = sim.true_frame()
        height = float(pose.position[2]) - floor
        inside = in_pocket(sim.part, a.target, pose, icfg.pocket_tolerance, sim.fixture_origin)
        return abs(height) <= icfg.seat_tolerance and tilt <= icfg.seat_tilt and inside, height, tilt

    def measure(self, result: Any) -> float:
        return SLOT_PRECISION_MM[int(result.best)] if result.inserted else math.inf


def in_pocket(part: Part, target: Target, pose: Pose, tolerance: float, fixture_origin: NDArray[np.float64]) -> bool:
    """Whether the shape's footprint at ``pose`` (world) lies inside ``target``'s pocket (its
    outline grown by ``tolerance`` for contact softness); the fixture stands at ``fixture_origin``."""
    import shapely
    from shapely import affinity

    from asmgrasp.parts.shape import footprint

    origin = np.asarray(target.info["part_origin"]) + np.asarray(fixture_origin)
    half = float(target.info["clearance"]) / 2
    fp = footprint(part)
    pocket = affinity.translate(fp.buffer(half, join_style="mitre", mitre_limit=10.0), origin[0], origin[1])
    turned = affinity.rotate(fp, pose.yaw, origin=(0, 0), use_radians=True)
    placed = affinity.translate(turned, pose.position[0], pose.position[1])
    return bool(shapely.buffer(pocket, tolerance).contains(placed))
