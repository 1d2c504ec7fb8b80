"""What a grasp trial comes to: its result (:class:`GraspResult`), the state its steps fill in
(:class:`TrialState`) and the exception that makes it invalid (:class:`InvalidTrial`).

Frames: world z up with the table top at z = 0. The part is placed at a random planar pose; a grasp
(gx, gy, gz, gtheta) is relative to the part's geometric centre in the part frame, gtheta the yaw of
the closing axis. The displacement is that of the part's geometric centre relative to the hand,
from the moment the hand reached the grasp pose to the end of the hold, in world-aligned axes
(the hand does not turn during a trial), and dtheta the change of the part's yaw relative to the
hand, wrapped to (-pi, pi]. ``tilt`` is the angle between the part's z axis at those two moments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.types import Displacement, Pose


@dataclass(frozen=True, eq=False)
class GraspResult:
    """The outcome of one trial (SI units; see the module docstring for frames)."""

    lifted: bool
    displacement: Displacement
    tilt: float
    tilt_roll_pitch: tuple[float, float]  # the part's relative rotation about world x and y, rad
    valid: bool
    reason: str
    depth: NDArray[np.float32]
    part_pose: Pose  # of the part frame on the table before the grasp (world)
    grasp_world: tuple[float, float, float, float]  # executed: hand x, y, z (grasp point) and closing-axis yaw
    seed: int
    noise_model: str
    noise: dict[str, Any]  # the model's full parameters (a custom model may reuse a name)
    draws: dict[str, float]
    steps: int
    timings: dict[str, float]
    max_penetration: float = 0.0  # deepest contact seen at the checks, m
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "lifted": self.lifted,
            "displacement": self.displacement.as_array().tolist(),
            "tilt": self.tilt,
            "tilt_roll_pitch": list(self.tilt_roll_pitch),
            "valid": self.valid,
            "reason": self.reason,
            "part_pose": self.part_pose.to_json(),
            "grasp_world": list(self.grasp_world),
            "seed": self.seed,
            "noise_model": self.noise_model,
            "noise": self.noise,
            "draws": self.draws,
            "steps": self.steps,
            "max_penetration": self.max_penetration,
            "units": "SI: metres, radians",
        }


class InvalidTrial(Exception):
    """Raised inside a trial when it becomes invalid (caught there: the result says why)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(eq=False)
class TrialState:
    """What a trial's steps have found so far: :meth:`asmgrasp.sim.trial.GraspSimulator.run` fills
    it step by step (the look, then the grasp: reached, closed, measured). A field a trial that
    became invalid did not reach keeps its default: None where the result's default depends on the
    trial (the placement, the image size), otherwise the result's. SI units; frames as in the
    module docstring."""

    pose: Pose | None = None  # the settled part frame's pose (world), from the look
    depth: NDArray[np.float32] | None = None  # the depth image of it, m
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)  # "reached", "closed", "held"
    grasp_world: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # executed: hand x, y, z (m), closing-axis yaw (rad)
    rot0: NDArray[np.float64] | None = None  # the part's rotation matrix (world) at the grasp pose
    hand_yaw0: float | None = None  # the hand's yaw at the grasp pose, rad
    displacement: Displacement = field(default_factory=Displacement.zero)  # grasp pose to end of hold, m and rad
    tilt: float = 0.0  # of the part's z axis over the same span, rad
    tilt_roll_pitch: tuple[float, float] = (0.0, 0.0)  # the part's relative rotation about world x and y, rad
    lifted: bool = False  # held by both fingers at least ``success_height`` above its rest height
