"""The insertion's settings (:class:`InsertConfig`): how the held part is lowered, pushed and
released, when it counts as still, and the tolerances of the tasks' success tests (SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from asmgrasp.config import check_value
from asmgrasp.errors import ConfigError


@dataclass(frozen=True)
class InsertConfig:
    """Insertion settings (SI)."""

    clearance: float = 0.003  # the part starts this far above what it is lowered onto, m
    descent_speed: float = 0.05  # m/s
    insert_force: float = 5.0  # N: the most the arm pushes down while lowering
    stall_speed: float = 0.002  # m/s: slower than this for ``stall_checks`` checks, a descent has stopped
    stall_checks: int = 3
    slide_depth: float = 0.005  # a gear is on a peg when its bottom is this far below the peg's top, m
    approach: float = 0.015  # a bracket's corner starts this far out along the corner's bisector, m
    push_speed: float = 0.05  # m/s
    push_force: float = 10.0  # N: the most the arm pushes sideways into a corner
    push_past: float = 0.003  # the push aims this far past the corner's vertex, m
    release: float = 0.15  # s with the fingers opening (at most, with ``until_still``)
    retreat: float = 0.03  # the hand rises this far after releasing, m
    retreat_speed: float = 0.3  # m/s (the fingers are open and off the part: 0.1 m/s until issue 26)
    settle: float = 0.2  # s after the retreat (at most, with ``until_still``)
    # With ``until_still`` the opening ends once the fingers have let go of the part (after at least
    # ``release_min``) and the settling once the part is still (slower than ``still_speed`` and
    # ``still_spin`` at ``still_checks`` checks in a row): the same judgement of where the part came
    # to rest, without simulating it lying there (benchmarks/insert_settings.py measures both).
    until_still: bool = True
    # With ``until_still``, a hand whose fingers have let go and touch nothing is raised at once
    # (its rise touches nothing; the part settles on for the time it would have taken)
    lift_off: bool = True
    # The held part's way through free space after the carry is simulated in an insertion's first
    # attempt and replayed, moved and turned, in the later ones up to where they touch something
    # (asmgrasp.sim.free_path: the same motion in the placed hand's frame)
    replay_free: bool = True
    release_min: float = 0.04  # s
    still_speed: float = 0.001  # m/s
    still_spin: float = 0.02  # rad/s
    still_checks: int = 3
    seat_tolerance: float = 0.001  # a shape within this of the pocket's floor is seated, m
    seat_tilt: float = math.radians(3.0)  # ... and tilted less than this, rad (brackets: the same, on the table)
    peg_offset_tolerance: float = 0.001  # a gear's bore axis at most half the clearance plus this from the peg's, m
    pocket_tolerance: float = 0.001  # a seated shape's footprint inside its pocket grown by this, m

    def __post_init__(self) -> None:
        own = "InsertConfig"
        check_value(own, "clearance", self.clearance, 0.0005, 0.05)
        check_value(own, "descent_speed", self.descent_speed, 0.001, 0.5)
        check_value(own, "insert_force", self.insert_force, 0.1, 500.0)  # at most the cell's robot's push: the simulator checks
        check_value(own, "slide_depth", self.slide_depth, 0.0005, 0.025)
        check_value(own, "approach", self.approach, 0.002, 0.1)
        check_value(own, "push_speed", self.push_speed, 0.001, 0.5)
        check_value(own, "push_force", self.push_force, 0.1, 500.0)  # at most the cell's robot's push: the simulator checks
        check_value(own, "push_past", self.push_past, 0.0, 0.02)
        check_value(own, "release", self.release, 0.01, 2.0)
        check_value(own, "retreat", self.retreat, 0.0, 0.2)
        check_value(own, "settle", self.settle, 0.0, 2.0)
        for key in ("lift_off", "replay_free"):
            if not isinstance(getattr(self, key), bool):
                raise ConfigError(f"InsertConfig.{key} must be true or false, got {getattr(self, key)!r}")
        check_value(own, "retreat_speed", self.retreat_speed, 0.01, 1.0)
        check_value(own, "release_min", self.release_min, 0.0, self.release)
        check_value(own, "still_speed", self.still_speed, 1e-5, 0.05)
        check_value(own, "still_spin", self.still_spin, 1e-4, 1.0)
        check_value(own, "still_checks", self.still_checks, 1, 100)
