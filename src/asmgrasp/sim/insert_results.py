"""What an insertion comes to: each attempt at a peg, a corner or a slot (:class:`Attempt`) and
the grasp followed by the attempts (:class:`InsertionResult`); SI units, world frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from asmgrasp.parts.gear import HOLE_DIAMETER  # the paper's gear hole: what a result without its own keeps
from asmgrasp.sim.results import GraspResult
from asmgrasp.tasks import Task, get_task
from asmgrasp.types import Displacement


@dataclass(frozen=True, eq=False)
class Attempt:
    """One insertion attempt: a peg, a corner or a slot."""

    target: str
    id: int
    success: bool
    error: float  # pegs: how far the gear's bottom stayed above the goal depth (<= 0: on); corner: the
    # distance from the bracket's insertion frame to the vertex; slots: the shape's height above the floor (m)
    tilt: float  # the part's tilt at the end, rad
    place: dict[str, float]  # the placement error drawn
    steps: int
    gripper_hit: bool  # the gripper touched the fixture
    crashed: bool  # the part or gripper would have started inside the fixture: the robot came down from above
    search_s: float = 0.0  # the search's time where the part stopped above its seat (simulated s; 0: none ran)
    search_found: bool = False  # the part dropped during the search

    def __post_init__(self) -> None:
        object.__setattr__(self, "success", bool(self.success))
        object.__setattr__(self, "error", float(self.error))
        object.__setattr__(self, "tilt", float(self.tilt))

    def to_json(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "id": self.id,
            "success": self.success,
            "error": self.error,
            "tilt": self.tilt,
            "place": self.place,
            "steps": self.steps,
            "gripper_hit": self.gripper_hit,
            "crashed": self.crashed,
            "search_s": self.search_s,
            "search_found": self.search_found,
        }


@dataclass(frozen=True, eq=False)
class InsertionResult:
    """A grasp, then the insertion of the part (SI units)."""

    grasp: GraspResult
    task: str
    estimate: Displacement
    estimate_source: str  # "zero", "true", "given" or "model"
    attempts: tuple[Attempt, ...]
    best: int | None  # pegs, slots: the best ID (0: none); None when nothing was inserted
    error: float | None  # corner: m; None when nothing was inserted
    valid: bool
    reason: str
    steps: int
    timings: dict[str, float]
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)
    hole: float = HOLE_DIAMETER  # pegs: the gear's hole (m) the pegs were sized for
    task_def: Task | None = None  # the task when it is not a registered one (a user's assembly)

    def _task(self) -> Task:
        return self.task_def if self.task_def is not None else get_task(self.task)

    @property
    def lifted(self) -> bool:
        return self.grasp.lifted

    @property
    def displacement(self) -> Displacement:
        return self.grasp.displacement

    @property
    def outcome(self) -> str:
        """The task's result in words: best peg, best slot, or the bracket error; ``not lifted``
        for a grasp that lifted nothing, ``invalid: why`` for a trial the physics gave up on."""
        if not self.valid:
            return f"invalid: {self.reason}"
        if not self.lifted:
            return "not lifted"
        return self._task().describe(self)

    @property
    def search_s(self) -> float:
        """The searches' time over the attempts (simulated s): the robot's cycle time they add."""
        return float(sum(a.search_s for a in self.attempts))

    @property
    def inserted(self) -> bool:
        """Whether the insertion was run (the grasp lifted and every step was valid)."""
        return bool(self.attempts) and self.valid

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "lifted": self.lifted,
            "displacement": self.displacement.as_array().tolist(),
            "task": self.task,
            "inserted": self.inserted,
        }
        out.update(self._task().result_json(self))
        out.update(
            {
                "estimate": self.estimate.as_array().tolist(),
                "estimate_source": self.estimate_source,
                "attempts": [a.to_json() for a in self.attempts],
                "valid": self.valid,
                "reason": self.reason,
                "steps": self.steps,
                "search_s": self.search_s,
                "grasp": self.grasp.to_json(),
                "units": "SI: metres, radians",
            }
        )
        return out
