"""One plan for one part, from where it lies to the grasp to execute: the sequence every caller runs.

The part is seen on the table (dropped and settled as trial ``seed`` places it, or lying at a given
planar pose), the cascade plans from that depth image, and with ``verify`` its best grasps are
checked in simulation (:mod:`asmgrasp.planner.verify`). The command line, the service, the public
API (:mod:`asmgrasp.api`) and the evaluation's single plans all come through :func:`plan_part`.

Frames: the part frame has its bottom face at z = 0 and its bounding-box centre on the z axis; a
grasp is (gx, gy, gz) from the part's geometric centre in the part frame and gtheta, the closing
axis's yaw in it; poses are world poses (m, rad); the insertion target is in the hand's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from asmgrasp.cell import Cell
from asmgrasp.models.io import Models
from asmgrasp.parts.part import Part
from asmgrasp.planner.cascade import Plan, Planner
from asmgrasp.planner.config import PlanConfig
from asmgrasp.planner.verify import runners_up_for, verified_plan
from asmgrasp.types import Pose, turn_z

#: The stream a plan's candidates are drawn from, beside the trial seed (the part's placement).
CANDIDATE_STREAM = 7


@dataclass(frozen=True)
class Planned:
    """A plan and what it was planned from: the part, where it lay (world pose), the depth image
    the networks saw (m, the cell camera's), and the planner (its cell and networks)."""

    plan: Plan
    part: Part
    pose: Pose
    depth: np.ndarray
    planner: Planner

    @property
    def insertion_target(self) -> dict[str, Any]:
        """Where the hand must bring the insertion frame: see :func:`insertion_target`."""
        return insertion_target(self.part, self.plan, self.pose.yaw)

    def to_json(self) -> dict[str, Any]:
        """The plan's JSON with the compensated insertion target and the part's insertion frame."""
        chosen = self.part.insertion_frame
        return {
            **self.plan.to_json(),
            "insertion_target": self.insertion_target,
            "insertion_frame": {
                "position": list(chosen.position),
                "yaw": chosen.yaw,
                "source": self.part.params.get("insertion_frame_source", "given"),
                "frame": "part frame (m, rad): bottom face at z = 0, bounding-box centre on the z axis",
            },
        }


def look(part: Part, cell: Cell, seed: int = 0, pose: Pose | None = None) -> tuple[Pose, np.ndarray]:
    """Where ``part`` lies and the depth image of it: at the planar ``pose`` (rendered from its
    pieces), or else dropped and settled on the table as trial ``seed`` places it (simulated)."""
    if pose is not None:
        from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera

        centre = pose.apply(np.asarray(part.geometric_center))[:2]
        return pose, PlaneDepthCamera(part.pieces, DepthConfig()).render(pose, centre)
    from asmgrasp.sim.trial import GraspSimulator

    return GraspSimulator(part, cell=cell).observe(seed)


def plan_part(
    models: Models,
    part: Part,
    cell: Cell,
    *,
    seed: int = 0,
    pose: Pose | None = None,
    variant: str = "full",
    candidates: int = PlanConfig.candidates,
    verify: int = 0,
    verify_draws: int = 4,
    verify_robust: str = "mean",
    verify_workers: int = 1,
    task: Any = None,
    other_gripper: bool = False,
    simulator: Any = None,
    seen: tuple[Pose, np.ndarray] | None = None,
) -> Planned:
    """Plan a grasp for ``part`` in ``cell`` with ``models``' cascade (``variant``, of
    :data:`asmgrasp.planner.cascade.PLANNED`). The part lies at the planar world ``pose`` or, without
    one, where trial ``seed`` drops it (``seen``: a pose and depth image already taken); the
    ``candidates`` are drawn from ``seed``. With ``verify`` K > 0, the full cascade's best K grasps
    are checked in simulation under ``verify_draws`` draws each of what the planner cannot know
    (density, friction, execution error; ``verify_robust``: how the draws score a grasp), on
    ``verify_workers`` threads, inserted into ``task``'s assembly (default: the family's fixture),
    on ``simulator`` (an :class:`asmgrasp.sim.insert.InsertionSimulator` of this part and cell,
    e.g. one kept between plans) or one built now. Networks for another gripper are refused unless
    ``other_gripper``."""
    config = PlanConfig(candidates=candidates, runners_up=runners_up_for(verify))
    planner = Planner(models, part, config, cell, other_gripper)
    placed = pose
    pose, depth = seen if seen is not None else look(part, cell, seed, pose)
    rng = np.random.default_rng(np.random.SeedSequence([seed, CANDIDATE_STREAM]))
    plan = planner.plan(depth, pose, variant, rng)
    if verify:
        if simulator is None:
            from asmgrasp.sim.insert import InsertionSimulator

            simulator = InsertionSimulator(part, cell=cell, task=task)
        plan = verified_plan(plan, simulator, seed, verify, verify_draws, at=placed, robust=verify_robust, workers=verify_workers)
    return Planned(plan, part, pose, depth, planner)


def insertion_target(part: Part, plan: Plan, part_yaw: float) -> dict[str, Any]:
    """The insertion frame in the hand's frame (origin at the grasp point, x along the closing axis,
    z up) once the part has moved in the hand by the plan's estimate: position (m) and yaw (rad), for
    a part lying at yaw ``part_yaw`` (rad) when grasped. A robot brings this point and yaw of its
    hand's frame onto the fixture's seat: the insertion compensated for the displacement."""
    g, d = plan.best.grasp, plan.estimate
    to_frame = turn_z(part_yaw) @ (np.asarray(part.insertion_frame.position) - np.asarray(part.geometric_center))
    to_grasp = turn_z(part_yaw) @ g.as_array()[:3]
    moved = d.as_array()[:3] + turn_z(d.dtheta) @ to_frame - to_grasp  # world-aligned, from the grasp point
    hand_yaw = part_yaw + g.gtheta
    return {
        "position": (turn_z(-hand_yaw) @ moved).tolist(),
        "yaw": float(math.remainder(part_yaw + part.insertion_frame.yaw + d.dtheta - hand_yaw, 2 * math.pi)),
        "frame": "hand: origin at the grasp point, x along the closing axis, z up; m, rad",
    }
