"""What an assembly task is: its fixture, its motions and success test, its outcome and metric, its
IQN thresholds and labels.

A :class:`Task` is one of the paper's three (section 3.1; one file each beside this one) or a new
one: a subclass registered where it is defined (``@register_task``, :mod:`asmgrasp.tasks.registry`;
its family's record names its default task, a part may name another). Tasks sit between the parts and the
simulator: the insertion simulator holds its part's task and runs the task's :meth:`Task.attempt`
with its own motions (:class:`Motions`: carry, lower, push, release, look), the evaluation, the
reports, the datasets' statistics, the CLI and the service read names and metrics from it, and the
networks their thresholds and labels.

Units: metres and radians inside; a metric's ``measure`` (the paired comparison's error measure,
lower is better) in millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from asmgrasp.parts.fixtures import Fixture, Target
from asmgrasp.parts.gear import HOLE_DIAMETER
from asmgrasp.parts.part import Part
from asmgrasp.types import Displacement, Pose

#: The radius around the insertion frame of the no-go area (paper section 3.3.2), m.
NO_GO_RADIUS = 0.02
#: The searches an insertion may make where the part stops on the fixture's surface.
SEARCHES = ("none", "spiral")


@dataclass(frozen=True)
class Search:
    """What the robot does where the lowered part stops on the fixture above its seat: nothing
    (``none``), or what industrial controllers do when a part does not drop in, a compliant
    ``spiral`` search: pressing down with at most ``force`` (N), the hand moves along an
    Archimedean spiral about where it stopped (``pitch`` m between turns, out to ``radius`` m, at
    ``speed`` m/s along the path; the hand's sideways force limited to the insertion's push force)
    until the part drops ``drop`` m deeper (it found the opening: the descent goes on from there)
    or ``time`` s have passed (then the hand goes back to where the search began; simulated
    seconds: the robot's cycle time, counted in the trial). All the way down, the first descent
    included, the wrist is compliant as a remote-centre-compliance device is: sideways, the hand
    pushing with at most ``compliance`` N (a chamfer or the opening centres the part), and in yaw
    about the part's own mating axis, ``turn`` rad per N m (:mod:`asmgrasp.sim.wrist`: two pins'
    chamfers turn a plate onto both pins, where the arm's yaw error is beyond their fit). Where
    the fingers land on the fixture before the part is seated (a bracket in a walled jig: the part
    is let go above its seat), the descent only touches (at most ``force``) until the part is
    ``touch`` m below where the robot believes its opening's top is, so that a part landing on
    the fixture's top beside its opening is not pressed into a tilt in the fingers, and a fall as
    deep as the fingers let it is the opening found.

    Its success test is the task's own: a part the spiral moves into some other opening is judged
    where it went, so a search never turns a miss into a seat. Defaults (measured on gears in a
    world of 0.5 mm placement error, docs/assembly.md): a light press (a harder one tips the part
    in the hand), a pitch within the tightest opening's capture, so that none is stepped over, and
    a radius of four standard deviations of that error."""

    kind: str = "none"
    radius: float = 0.002  # m: four standard deviations of a 0.5 mm placement error
    pitch: float = 0.00025  # m between turns: within the tightest peg's capture (0.15 mm a side and its chamfer)
    force: float = 1.0  # N: the most the arm presses down while searching (lightly: a harder press tilts the part in the hand)
    speed: float = 0.01  # m/s along the spiral
    time: float = 4.0  # s: the search's budget
    drop: float = 0.0005  # m: a fall this deep ends the search
    compliance: float = 1.0  # N: the most the hand pushes sideways in the descents (a chamfer or the opening centres the part)
    wiggle: float = 0.0  # rad: the hand turns this far either way about the vertical as it goes (2 Hz; 0: no wiggle)
    twist: float = 0.0  # N m: the most torque the wrist holds its yaw with all the way down (0: stiff)
    turn: float = 0.2  # rad per N m: the wrist's yaw compliance about the part's own mating axis all the way down (0: stiff)
    touch: float = 0.002  # m: to this far below the opening's believed top the descent presses at most ``force`` (0: never)

    def __post_init__(self) -> None:
        from asmgrasp.errors import InputError

        if self.kind not in SEARCHES:
            raise InputError(f"the search must be one of {', '.join(SEARCHES)}, got {self.kind!r}")
        for key, lo, hi in (
            ("radius", 1e-4, 0.05),
            ("pitch", 5e-5, 0.01),
            ("force", 0.1, 500.0),
            ("speed", 1e-4, 0.5),
            ("time", 0.01, 60.0),
            ("drop", 1e-5, 0.01),
            ("compliance", 0.0, 500.0),
            ("wiggle", 0.0, 0.2),
            ("twist", 0.0, 10.0),
            ("turn", 0.0, 10.0),
            ("touch", 0.0, 0.05),
        ):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, float | int) or not math.isfinite(value) or not lo <= value <= hi:
                units = {"force": "N", "time": "s", "speed": "m/s", "compliance": "N", "wiggle": "rad"}
                units |= {"twist": "N m", "turn": "rad/(N m)"}
                unit = units.get(key, "m")
                raise InputError(f"the search's {key} must be a number in [{lo:g}, {hi:g}] {unit}, got {value!r}")
        if self.pitch > self.radius:
            raise InputError(f"the search's pitch ({self.pitch:g} m) must be at most its radius ({self.radius:g} m)")

    @property
    def on(self) -> bool:
        """Whether the robot searches at all."""
        return self.kind != "none"

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "radius": self.radius,
            "pitch": self.pitch,
            "force": self.force,
            "speed": self.speed,
            "time": self.time,
            "drop": self.drop,
            "compliance": self.compliance,
            "wiggle": self.wiggle,
            "twist": self.twist,
            "turn": self.turn,
            "touch": self.touch,
        }

    @classmethod
    def from_json(cls, data: Any, what: str = "the search") -> Search:
        """The search a JSON object describes (its keys those of :meth:`to_json`; missing: defaults)."""
        from asmgrasp.errors import InputError

        if not isinstance(data, dict):
            raise InputError(f"{what} must be an object of {', '.join(cls().to_json())}, got {data!r}")
        unknown = sorted(set(data) - set(cls().to_json()))
        if unknown:
            raise InputError(f"{what} has unknown key(s) {', '.join(map(repr, unknown))} (expected {', '.join(cls().to_json())})")
        return cls(**data)

    @classmethod
    def parse(cls, text: str) -> Search:
        """A search from the command line: ``none``, ``spiral`` or ``spiral:radius=0.004,force=3``."""
        from asmgrasp.errors import InputError

        kind, _, rest = text.strip().partition(":")
        values: dict[str, Any] = {"kind": kind}
        for item in filter(None, (s.strip() for s in rest.split(","))):
            key, eq, value = item.partition("=")
            if key in values:
                raise InputError(f"--search {text!r}: {key} is given twice")
            if not eq or key not in cls().to_json() or key == "kind":
                raise InputError(
                    f"--search {text!r}: expected none or spiral[:key=value,...] with keys "
                    "radius, pitch, force, speed, time, drop, compliance, wiggle, twist, turn, touch"
                )
            try:
                values[key] = float(value)
            except ValueError:
                raise InputError(f"--search {text!r}: {key} must be a number, got {value!r}") from None
        return cls(**values)


class Motions(Protocol):
    """What a task's attempt may do with the simulated robot and the held part (the insertion
    simulator's motions; world frame, SI)."""

    part: Part
    fixture: Fixture | None
    insert_config: Any  # asmgrasp.sim.insert_config.InsertConfig: the motions' speeds, forces and tolerances
    frame: NDArray[np.float64]  # the part's insertion frame (part frame)
    frame_yaw: float  # the insertion frame's yaw (part frame)
    fixture_origin: NDArray[np.float64]  # where the fixture stands (world)

    def believed_part_yaw(self, g: Any, est: Displacement) -> float:
        """The part's yaw the robot believes after the grasp (its initial yaw turned with the hand, plus the estimate's)."""
        ...

    def believed_relative_yaw(self, g: Any, est: Displacement) -> float:
        """The believed yaw of the part relative to the hand."""
        ...

    def hand_for(
        self, g: Any, est: Displacement, part_yaw: float, frame_goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], float]:
        """The hand pose (grasp point, yaw) that puts the believed insertion frame at ``frame_goal``."""
        ...

    def carry(self, hand: NDArray[np.float64], psi: float) -> None:
        """Move hand and part rigidly there (a crash into the fixture is simulated)."""
        ...

    def lower(self, stop_z: float, search_above: float | None = None, entrance: float | None = None) -> None:
        """A guarded descent of the hand to ``stop_z`` or until it stalls; ``search_above``: the
        hand's height with the part in its seat: where the descent stalls above it, the
        simulator's :class:`Search` (if any) looks for the opening; ``entrance``: the hand's height
        with the part at the opening's top, above which a search's descent only touches."""
        ...

    def push(self, direction: NDArray[np.float64], distance: float) -> None:
        """A guarded horizontal move of the hand."""
        ...

    def release(self) -> None:
        """Open the fingers, raise the hand, let the part settle."""
        ...

    def snapshot(self) -> dict[str, Any]:
        """The scene's state for the pictures."""
        ...

    def true_frame(self) -> tuple[NDArray[np.float64], float]:
        """The part's true insertion frame (world) and its tilt (rad)."""
        ...

    def part_pose(self) -> Pose:
        """The part's true pose (world)."""
        ...

    def hand_yaw(self, g: Any) -> float:
        """The hand's yaw at the end of the grasp's hold."""
        ...

    def first_contact(self) -> NDArray[np.float64] | None:
        """The part's true insertion frame (world) at its first touch of the fixture in this attempt."""
        ...


@dataclass(frozen=True)
class Approach:
    """One attempt's situation (world frame, SI).

    Attributes:
        target: the fixture's target; ``goal`` (3,) its position and ``goal_yaw`` its yaw.
        g: the grasp trial's result (the hand's and the part's poses before and after the lift).
        est: the displacement estimate the robot corrects by.
        noise: (3,) the arm's placement error, m; ``noise_yaw`` its yaw error, rad.
        snapshots: the pictures' states, filled by the attempt ("placed", "inserted", "released").
    """

    target: Target
    goal: NDArray[np.float64]
    goal_yaw: float
    g: Any
    est: Displacement
    noise: NDArray[np.float64]
    noise_yaw: float
    snapshots: dict[str, dict[str, Any]]


@dataclass(frozen=True)
class PartNeeds:
    """What a task needs of a user's CAD part (:mod:`asmgrasp.cad`).

    Attributes:
        frame: where ``--insertion-frame auto`` puts the insertion frame: "bore" (the axis of the
            through-hole nearest the centre, on the bottom face), "corner" (the 90 degree corner of
            the outline seen from above with the longest sides, x along its bisector) or "mass"
            (the centre of mass).
        bore: the bore's diameter is measured (the fixture is sized around it) and kept clear.
        outline: the outline seen from above is kept (the fixture's pockets follow it).
    """

    frame: str
    bore: bool = False
    outline: bool = False


@dataclass(frozen=True)
class Metric:
    """A task's result as the evaluation reports it.

    Attributes:
        label: in words ("best peg").
        key: the summary's key of its mean over inserted trials (``best_peg_mean``; its interval
            ``<key>_ci``, its spread with ``mean`` replaced by ``std``).
        field: the per-trial value behind it in the evaluation's rows (``best`` or ``error_mm``).
        measure: what the paired comparison measures, lower is better, mm ("precision (mm)").
        top: the largest value of an ordinal result (6 pegs, 4 slots); 0 for a continuous one.
    """

    label: str
    key: str
    field: str
    measure: str
    top: int = 0


class Task:
    """An assembly task (see the module docstring). Subclasses set the class attributes and
    implement :meth:`fixture` and :meth:`attempt`; an ordinal task (targets in turn, the best ID
    reached) needs nothing else, a task with one chosen target overrides :meth:`targets` and
    :meth:`outcome`."""

    name: ClassVar[str]  # the task's name ("pegs")
    family: ClassVar[str]  # the part family it assembles ("gear"; a family may have several tasks)
    thresholds: ClassVar[tuple[float, ...]]  # IQN's (paper section 3.4): best ID >= k, or error < sigma (m)
    metric: ClassVar[Metric]
    paper_improvement: ClassVar[float] = math.nan  # the paper's full cascade vs GQN-only (section 4.1)
    target_word: ClassVar[str] = "target"  # one attempt's target in words ("peg")
    part_needs: ClassVar[PartNeeds] = PartNeeds("mass")  # what it needs of a user's CAD part
    search: Search = Search()  # what the robot does where the part stops above its seat (the task's default)

    def fixture(self, part: Part) -> Fixture:
        """The fixture the part is assembled into."""
        raise NotImplementedError

    def attempt(self, sim: Motions, a: Approach) -> tuple[bool, float, float]:
        """One attempt (:class:`Approach`: the target, the grasp, the estimate, the placement
        error) with the simulator's motions: (success, error, tilt)."""
        raise NotImplementedError

    def hole_diameter(self, part: Part) -> float:
        """The part's hole (m) that a result keeps for the task's metric (the pegs' precision is the
        hole minus the best peg): the part's bore where it has one (a user's, measured or given),
        else the paper's gear hole. A task whose targets are sized around another hole overrides
        this."""
        return float(part.params.get("bore", HOLE_DIAMETER))

    def targets(self, sim: Motions, targets: list[tuple[Target, Pose]], g: Any, est: Displacement) -> list[tuple[Target, Pose]]:
        """The targets to attempt, in order (an ordinal task: all of them; a trial stops at the first failure)."""
        return targets

    def outcome(self, attempts: list[Any]) -> tuple[int | None, float | None]:
        """(best ID, error m) of a valid trial's attempts: the highest ID such that it and every
        lower one succeeded (0: none), no error; a one-target task overrides this."""
        best = 0
        for a in attempts:
            if not a.success:
                break
            best = a.id
        return best, None

    def measure(self, result: Any) -> float:
        """The paired comparison's error measure of an insertion result, mm, lower is better (inf:
        not inserted)."""
        raise NotImplementedError

    def labels(self, best: NDArray[Any], error: NDArray[Any], seated: NDArray[Any] | None = None) -> NDArray[np.float32]:
        """(N, K) IQN labels epsilon <= sigma_k: best >= k (the paper's sigma = -1 ... -K on
        epsilon = -best; ``<`` would make the last stage impossible)."""
        t = np.asarray(self.thresholds, dtype=float)
        return (np.asarray(best)[:, None] >= t[None, :]).astype(np.float32)

    def graded(self, result: Any) -> float:
        """The fraction of the thresholds an insertion met (0 when it did not insert): what the
        cascade's expected task success estimates."""
        if not result.inserted:
            return 0.0
        seated = np.array([bool(result.attempts[0].success)])
        best = np.array([float(result.best or 0)])
        error = np.array([math.inf if result.error is None else float(result.error)])
        return float(self.labels(best, error, seated).mean())

    def describe(self, result: Any) -> str:
        """The result in words: ``best peg 4``, ``error 1.20 mm``."""
        return f"best {self.target_word} {result.best}"

    def result_json(self, result: Any) -> dict[str, Any]:
        """The task's own keys of a result's JSON."""
        return {f"best_{self.target_word}": result.best}

    def summary_extra(self, values: NDArray[np.float64]) -> dict[str, float]:
        """Keys the evaluation adds beside the metric's mean over inserted trials."""
        return {}


def masks(
    depth: NDArray[np.floating[Any]], frame_xy: NDArray[np.floating[Any]], pixel_size: float, radius: float = NO_GO_RADIUS
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The contact and no-go masks (paper section 3.3.2, Fig. 5) of a part-centric depth image:
    part pixels at least ``radius`` from the insertion frame seen from above, and those nearer.
    ``frame_xy``: the insertion frame relative to the image centre (world x, y; m), as datasets
    store it; the masks are always derived, never stored."""
    n = depth.shape[0]
    coords = (np.arange(n) - (n - 1) / 2) * pixel_size
    xs, ys = np.meshgrid(coords, -coords)  # row 0 at +y, as the image
    seen = depth > 1e-4
    near = np.hypot(xs - float(frame_xy[0]), ys - float(frame_xy[1])) < radius
    return seen & ~near, seen & near
