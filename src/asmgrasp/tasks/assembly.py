"""A user's own assembly: their part into their fixture, a task made from the two meshes.

``asmgrasp tasks import FIXTURE_MESH --part PART.json --out TASK_DIR`` (:mod:`asmgrasp.cad.fixture`)
finds the fixture's mating feature and the part's seat in it (:mod:`asmgrasp.tasks.seat`) and
writes the task directory; :func:`load_task` reads it back as an :class:`AssemblyTask`, which the
insertion simulator, the planner's verification and the evaluation run like the paper's three.

One attempt: the believed part is carried above the seat (its bottom ``clearance`` above the
feature's entrance), lowered with a guarded move (the arm pushes down at most ``insert_force``)
to the seat's depth or until it stalls, and (unless the task holds it) released and left to
settle. The *lateral error* is the horizontal distance of the part's true insertion frame from
the mating frame at its first contact with the fixture (at the end of the descent if it touched
nothing): how precisely the robot arrived, the graded measure. *Seated*: the insertion frame down
to within ``depth_tolerance`` of the mating frame's height (or deeper, where the feature goes on
below a ``--depth`` shorter than it: a gear 5 mm down a 30 mm peg), the part's axis within
``axis_tolerance`` of vertical and laterally within the clearance plus ``lateral_tolerance`` (a
part that went down beside the hole is not in it).

IQN's thresholds are the fit's capture (its clearance plus what the chamfers guide in) times
4, 2, 1 and 1/2, at least :data:`MIN_THRESHOLD`; a label is met when the lateral error is below
the threshold and, for a threshold within the capture, the part seated (a looser one grades how
near it arrived).

Units: metres and radians inside; the measure in millimetres.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import InputError
from asmgrasp.io import check_regular_file
from asmgrasp.parts.fixtures import Fixture, Target
from asmgrasp.parts.part import Part
from asmgrasp.tasks.base import Approach, Metric, Motions, Search, Task
from asmgrasp.types import Pose

#: The task directory's format: 2 lists every file's digest and its own (``tasks import`` writes
#: it); a task of format 1 (written before digests) still loads, its files unverified.
FORMAT = 2
#: The formats a task directory is read in.
FORMATS = (1, 2)
#: The least IQN threshold, m: below it no grasp is told apart by the arm's own placement error.
MIN_THRESHOLD = 0.0005
#: IQN's thresholds as multiples of the fit's capture.
THRESHOLD_STEPS = (4.0, 2.0, 1.0, 0.5)
UP = np.array([0.0, 0.0, 1.0])
#: The default mating axis (world): the part goes in downwards.
DOWN = (0.0, 0.0, -1.0)
#: Within this of level (rad), a mating axis is horizontal: the simulated hand moves along x, y
#: and z and turns about z, so it enters a seat from above or from the side, nothing between.
LEVEL = math.radians(1.0)


def check_axis(axis: Any, what: str = "the seat's axis") -> tuple[float, float, float]:
    """A mating axis (the way the part goes in, world): a unit vector straight down or level; an
    InputError, with the reason, for one the simulated hand cannot follow."""
    try:
        v = np.asarray(axis, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be three numbers (a direction), got {axis!r}") from None
    n = float(np.linalg.norm(v))
    if not math.isfinite(n) or n < 1e-9:
        raise InputError(f"{what} must be a direction (three finite numbers, not all zero), got {axis!r}")
    v = v / n
    down, level = v[2] < -math.cos(LEVEL), abs(v[2]) < math.sin(LEVEL)
    if not (down or level):
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, -float(v[2])))))
        raise InputError(
            f"{what} is {tilt:.0f} deg from straight down: the simulated hand moves along x, y and z and turns only about "
            "the vertical, so it enters a seat from above or level from the side (within 1 deg), not at an angle"
        )
    return (0.0, 0.0, -1.0) if down else (float(v[0]), float(v[1]), 0.0)


@dataclass(frozen=True)
class Success:
    """How a user's assembly succeeds (m, rad).

    Attributes:
        depth_tolerance: the insertion frame at most this above the mating frame's height.
        axis_tolerance: the part's axis within this of vertical.
        lateral_tolerance: the insertion frame within the clearance plus this of the mating axis.
        release: open the fingers and let the part settle before it is judged (else it is judged held).
        search: what the robot does where the part stops above the seat (:class:`Search`; a JSON
            object in ``task.json``).
    """

    depth_tolerance: float = 0.001
    axis_tolerance: float = math.radians(3.0)
    lateral_tolerance: float = 0.001
    release: bool = True
    search: Search = field(default_factory=Search)

    def __post_init__(self) -> None:
        for key, value, lo, hi in (
            ("depth_tolerance", self.depth_tolerance, 1e-5, 0.02),
            ("axis_tolerance", self.axis_tolerance, 1e-4, math.radians(30.0)),
            ("lateral_tolerance", self.lateral_tolerance, 0.0, 0.02),
        ):
            if isinstance(value, bool) or not isinstance(value, float | int) or not lo <= value <= hi:
                raise InputError(f"the task's {key} must be a number in [{lo:g}, {hi:g}], got {value!r}")
        if not isinstance(self.release, bool):
            raise InputError(f"the task's release must be true or false, got {self.release!r}")
        if not isinstance(self.search, Search):
            object.__setattr__(self, "search", Search.from_json(self.search, "the task's search"))

    def to_json(self) -> dict[str, Any]:
        return {
            "depth_tolerance": self.depth_tolerance,
            "axis_tolerance": self.axis_tolerance,
            "lateral_tolerance": self.lateral_tolerance,
            "release": self.release,
            "search": self.search.to_json(),
        }


def part_key(part: Part) -> list[Any]:
    """What a seat belongs to: the part's mesh (its digest) and its insertion frame (the point that
    goes to the mating frame): [digest, x, y, z, yaw] (m, rad)."""
    f = part.insertion_frame
    return [str(part.params.get("sha256", part.name)), *(float(v) for v in f.position), float(f.yaw)]


#: Within this (m, rad) two insertion frames are the same (a part file rounds to 10 nm).
SAME_FRAME = 1e-6


def same_part(a: list[Any], b: list[Any]) -> bool:
    """Whether two :func:`part_key` values name the same part and insertion frame."""
    return (
        a[0] == b[0]
        and len(a) == len(b)
        and bool(np.allclose(np.asarray(a[1:], float), np.asarray(b[1:], float), atol=SAME_FRAME))
    )


def thresholds_for(capture: float) -> tuple[float, ...]:
    """IQN's thresholds (m) of a fit whose capture is ``capture`` (m)."""
    return tuple(max(MIN_THRESHOLD, k * capture) for k in THRESHOLD_STEPS)


class AssemblyTask(Task):
    """A task made from a fixture mesh (see the module docstring); one per task directory."""

    metric = Metric("lateral error (mm)", "error_mm_mean", "error_mm", "lateral error at first contact (mm)")
    target_word = "seat"

    def __init__(self, spec: dict[str, Any], fixture: Fixture, part: list[Any], directory: Path | None = None) -> None:
        # a task's name, family and thresholds are class attributes of the built-in ones; here they are the directory's
        setattr(self, "name", str(spec["name"]))  # noqa: B010
        setattr(self, "family", str(spec["family"]))  # noqa: B010
        setattr(self, "thresholds", tuple(float(v) for v in spec["thresholds"]))  # noqa: B010
        self.spec = spec
        self.success = Success(**spec["success"])
        self.search = self.success.search
        self.clearance = float(spec["seat"]["clearance"])
        self.capture = float(spec["seat"].get("capture", self.clearance))
        self._fixture = fixture
        self._part = part  # part_key() of the part the task was made for
        self.directory = directory
        self._refits: dict[str, Fixture] = {}

    def made_for(self, part: Part) -> bool:
        """Whether ``part`` is the one the task was made for (the same mesh and insertion frame)."""
        return same_part(part_key(part), self._part)

    def fixture(self, part: Part) -> Fixture:
        """The fixture with the seat of ``part``: the task's own part's as imported; another part
        (a variant of it, ``evaluate --parts-dir``) is fitted to the fixture anew."""
        if self.made_for(part) or self.directory is None:  # a task in memory (the service's) holds only its own part's seat
            return self._fixture
        key = repr(part_key(part))
        if key not in self._refits:
            self._refits[key] = refit(self, part)
        return self._refits[key]

    def seat_from_above(self, part: Part) -> tuple[Fixture, Target] | None:
        """The fixture and the seat of ``part`` where the part goes in from above (None for a seat
        entered from the side): what :mod:`asmgrasp.planner.reach` keeps the fingers clear of."""
        fixture = self.fixture(part)
        target = fixture.targets[0]
        if target.info.get("axis") is not None and np.asarray(target.info["axis"])[2] > -0.999:
            return None
        return fixture, target

    def attempt(self, sim: Motions, a: Approach) -> tuple[bool, float, float]:
        axis = np.asarray(a.target.info.get("axis", DOWN), dtype=np.float64)
        if axis[2] > -0.999:  # a socket in a wall, a shaft lying flat: the part goes in sideways
            return self._sideways(sim, a, axis)
        icfg, ok = sim.insert_config, self.success
        travel = float(a.target.info["depth"])  # from the entrance down to the seat
        above = a.goal + (travel + icfg.clearance) * UP

        def down(hand: NDArray[np.float64]) -> None:
            seat = hand[2] - travel - icfg.clearance
            sim.lower(seat - 0.001, search_above=seat, entrance=hand[2] - icfg.clearance)

        frame, tilt, at = self._carried_in(sim, a, above, down)
        lateral = float(np.hypot(at[0] - a.goal[0], at[1] - a.goal[1]))
        end = float(np.hypot(frame[0] - a.goal[0], frame[1] - a.goal[1]))
        seated = (
            float(frame[2] - a.goal[2]) <= ok.depth_tolerance  # at the seat, or deeper where the feature goes on (a shaft)
            and tilt <= ok.axis_tolerance
            and end <= max(self.clearance, 0.0) + ok.lateral_tolerance
        )
        return seated, lateral, tilt

    def _carried_in(
        self, sim: Motions, a: Approach, start: NDArray[np.float64], move: Any
    ) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
        """Carry the believed insertion frame to ``start`` (the placement error added), ``move`` it in
        (a function of the hand's position there), release it unless the task holds it, the pictures
        kept: the true insertion frame and tilt at the end, and the frame at the first contact (the
        end's where nothing touched)."""
        hand, psi = sim.hand_for(a.g, a.est, a.goal_yaw - sim.frame_yaw, start)
        sim.carry(hand + a.noise, psi + a.noise_yaw)
        a.snapshots["placed"] = sim.snapshot()
        move(hand)
        a.snapshots["inserted"] = sim.snapshot()
        if self.success.release:
            sim.release()
            a.snapshots["released"] = sim.snapshot()
        frame, tilt = sim.true_frame()
        first = sim.first_contact()
        return frame, tilt, (frame if first is None else first)

    def _sideways(self, sim: Motions, a: Approach, axis: NDArray[np.float64]) -> tuple[bool, float, float]:
        """An attempt along a horizontal mating ``axis`` (world, unit: the way the part goes in): the
        part, turned about the vertical to the seat's yaw as the hand can turn it, is carried level
        with the seat, ``travel`` plus the clearance out along the axis, and pushed in with a
        guarded move (the arm's push force); then released (or judged held). Seated: the insertion
        frame within ``depth_tolerance`` of the mating frame along the axis, within the clearance
        plus ``lateral_tolerance`` of it across, the part's axis within ``axis_tolerance`` of level
        as it lay. The lateral error: across the axis at the first contact."""
        icfg, ok = sim.insert_config, self.success
        travel = float(a.target.info["depth"])
        start = a.goal - (travel + icfg.clearance) * axis
        frame, tilt, at = self._carried_in(sim, a, start, lambda _hand: sim.push(axis[:2], travel + icfg.clearance + 0.001))

        def across(p: NDArray[np.float64]) -> float:
            d = p - a.goal
            return float(np.linalg.norm(d - float(d @ axis) * axis))

        along = float((a.goal - frame) @ axis)  # how far short of the seat it stopped
        seated = (
            along <= ok.depth_tolerance
            and tilt <= ok.axis_tolerance
            and across(frame) <= max(self.clearance, 0.0) + ok.lateral_tolerance
        )
        return seated, across(at), tilt

    def outcome(self, attempts: list[Any]) -> tuple[int | None, float | None]:
        return (1 if attempts[0].success else 0), attempts[0].error

    def measure(self, result: Any) -> float:
        return float(result.error) * 1e3 if result.inserted else math.inf

    def labels(self, best: NDArray[Any], error: NDArray[Any], seated: NDArray[Any] | None = None) -> NDArray[np.float32]:
        """(N, K) labels: lateral error < sigma_k (m), and seated where sigma_k is within the fit's
        capture (a looser threshold grades how near the part arrived, seated or not)."""
        t = np.asarray(self.thresholds, dtype=float)
        ok = np.asarray(best, dtype=float) >= 1 if seated is None else np.asarray(seated, bool)
        need = t <= self.capture + 1e-12
        near = np.asarray(error, dtype=float)[:, None] < t[None, :]
        return (near & (ok[:, None] | ~need[None, :])).astype(np.float32)

    def describe(self, result: Any) -> str:
        if result.error is None:
            return "not inserted"
        return f"{'seated' if result.best else 'not seated'}, lateral error {result.error * 1e3:.2f} mm"

    def result_json(self, result: Any) -> dict[str, Any]:
        return {
            "seated": None if result.best is None else bool(result.best),
            "lateral_error_mm": None if result.error is None else float(result.error) * 1e3,
            "clearance_mm": self.clearance * 1e3,
        }

    def summary_extra(self, values: NDArray[np.float64]) -> dict[str, float]:
        return {}


def seat_target(seat_json: dict[str, Any]) -> Target:
    """The fixture's one target: the mating frame (where the part's insertion frame goes)."""
    m = seat_json["frame"]
    info: dict[str, Any] = {"id": 1, "depth": float(seat_json["depth"]), "clearance": float(seat_json["clearance"])}
    if seat_json.get("axis") is not None:  # a side socket: the way the part goes in (world), checked
        info["axis"] = check_axis(seat_json["axis"])
    return Target("seat", Pose.planar(float(m[0]), float(m[1]), float(m[3]), float(m[2])), info)


def _read_json(path: Path, what: str) -> dict[str, Any]:
    check_regular_file(path, what)
    try:
        data = json.loads(path.read_bytes())
    except (ValueError, RecursionError) as exc:
        raise InputError(f"{str(path)!r} is not a readable {what}: {str(exc).splitlines()[0][:120]}") from None
    if not isinstance(data, dict):
        raise InputError(f"{str(path)!r} is not a {what} (expected a JSON object)")
    return data


def load_task(directory: str | Path) -> AssemblyTask:
    """The task in ``directory`` (written by ``asmgrasp tasks import``), checked."""
    from asmgrasp.parts.fixtures import fixture_from_json
    from asmgrasp.parts.part import read_stl
    from asmgrasp.parts.registry import FAMILIES

    d = Path(directory)
    if not d.is_dir():
        raise InputError(f"--task {str(d)!r} is not a directory (expected one written by `asmgrasp tasks import`)")
    spec = _read_json(d / "task.json", "task file")
    if spec.get("format") not in FORMATS or spec.get("kind") != "assembly":
        raise InputError(f"{str(d / 'task.json')!r} is not an asmgrasp task of format {' or '.join(map(str, FORMATS))}")
    try:
        seat = spec["seat"]
        frame = [float(v) for v in seat["frame"]]
        checks = [len(frame) == 4, float(seat["depth"]) >= 0, len(spec["thresholds"]) >= 1, isinstance(spec["name"], str)]
        checks += [all(math.isfinite(v) for v in frame), spec["family"] in FAMILIES]
        sha = [str(spec["part"]["key"][0]), *(float(v) for v in spec["part"]["key"][1:])]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise InputError(f"{str(d / 'task.json')!r} is damaged: {type(exc).__name__} {exc}") from None
    if not all(checks):
        raise InputError(f"{str(d / 'task.json')!r} is damaged: its seat, family, name or thresholds are not what a task holds")
    from asmgrasp.tasks.directory import check_files, check_seat

    check_files(d, spec)
    fixture = fixture_from_json(_read_json(d / "fixture.json", "fixture file"), (seat_target(seat),), read_stl(d / "fixture.stl"))
    check_seat(d, spec, fixture)
    return AssemblyTask(spec, fixture, sha, d)


def task_part(directory: str | Path) -> Part:
    """The part a task directory was made for (its copy of the part file)."""
    from asmgrasp.parts.files import load_part

    spec = _read_json(Path(directory) / "task.json", "task file")
    name = spec.get("part", {}).get("name") if isinstance(spec.get("part"), dict) else None
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}", name):
        raise InputError(f"{str(Path(directory) / 'task.json')!r} does not name its part")
    return load_part(Path(directory) / f"{name}.json")


def refit(task: AssemblyTask, part: Part) -> Fixture:
    """The task's fixture with the seat of another part (fitted to the fixture's mesh)."""
    import trimesh

    from asmgrasp.tasks import seat as seats

    assert task.directory is not None
    if task.spec["seat"].get("axis") is not None and float(task.spec["seat"]["axis"][2]) > -0.999:
        raise InputError(
            f"task {task.name!r} is entered from the side: only the part it was imported for fits it (part "
            f"{part.name!r} is another; import a task for it with `asmgrasp tasks import --axis`)"
        )
    mesh = trimesh.load(task.directory / "fixture.stl", force="mesh")
    stack = seats.layers(mesh)
    feature = seats.feature_from_json(task.spec["feature"], stack)
    s = seats.seat(seats.layers(trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)), stack, feature)
    if s.clearance < 0:
        raise InputError(
            f"part {part.name!r} does not fit task {task.name!r}: it overlaps the fixture (clearance {s.clearance * 1e3:.2f} mm)"
        )
    frame = s.place(part.insertion_frame.position)
    seat_json = dict(task.spec["seat"], frame=[*frame.tolist(), s.pose[3] + part.insertion_frame.yaw], clearance=s.clearance)
    return replace(task._fixture, targets=(seat_target(seat_json),))
