"""A plan executed in simulation with every commanded motion kept: what a controller must send.

The plan's grasp is executed as :func:`asmgrasp.api.insert` executes it (the insertion simulator,
noise ``exact``: no execution or placement error, nominal material) on the part dropped at a given
world pose; the simulator's own hand and insertion motions are wrapped (forwarded unchanged) so
that what each was told and where it left the hand are kept:

* the **pre-grasp**: the grasp pose raised along the vertical until the pads' bottom is the
  simulator's ``approach_clearance`` above the part's highest point: where its descent starts
  (before the pre-shape's shortcut), from which the straight move down to the grasp is free;
* the **grasp**: the grasp pose the hand was sent to (the simulator's reach target). Pre-shaped
  (the pads pass beside the part), the hand stands there when the fingers close; otherwise it
  descends fully open towards it and stops at the first contact (a guarded move), where it stood
  is ``reached``. The opening when the close began (the pre-shape, or the fingers brought in over
  what the pads rest on) and once closed;
* the **lift**: the hand at the end of the lift and hold; the **view** is taken there (the
  simulator's in-hand camera sits ``distance`` below the grasp point, :mod:`asmgrasp.sim.inhand`),
  with the fingers' opening then and where the robot believes the part is (moved with the hand and
  by the plan's estimate: :func:`asmgrasp.planner.observe.prior_pose`);
* for each target the task attempted, the **carry** (the hand pose that puts the believed insertion
  frame over the target: the pre-insertion), the **lower** (a guarded descent to the commanded
  height, pushing at most the insertion force), a task's **push** (a guarded horizontal move from
  where the lowering stopped) and **release** (open, then rise to the retreat pose).

Frames: world (z up, the table top at z = 0); a hand pose is its grasp point (between the pads'
centres) and its yaw, the hand's y axis the closing axis, z up (:mod:`asmgrasp.sim.engine`), as a
:class:`Pose` (``Pose.planar(x, y, yaw, z)``). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import FIXTURE_ORIGIN
from asmgrasp.parts.part import Part
from asmgrasp.types import Displacement, Grasp, Pose

#: The most a part's pose may lean from lying on its bottom face (rad) to be executed: the simulator
#: drops the part flat on the table.
MAX_TILT = math.radians(5.0)
#: How far above or below the table a part's pose may be (m) to be executed.
MAX_LIFT = 0.01


@dataclass(frozen=True)
class Move:
    """One commanded motion of an insertion: ``kind`` (carry, lower, search, push, release), the hand
    pose it goes to (world; for a release, the retreat pose the hand rises to once open; for a
    search, where the spiral left the hand, the descent going on from there) and the most the arm
    pushes on the way (N; None for a free move)."""

    kind: str
    hand: Pose
    force: float | None = None


@dataclass(frozen=True)
class TargetMoves:
    """What an attempt at one target commanded: its name and ID, the moves in order, and whether the
    simulated attempt succeeded."""

    target: str
    id: int
    moves: tuple[Move, ...]
    success: bool

    @property
    def pre_insertion(self) -> Pose:
        """The carry's hand pose: the believed insertion frame over the target."""
        return next(m.hand for m in self.moves if m.kind == "carry")

    @property
    def insertion(self) -> Pose:
        """The last guarded move's hand pose (the lowering's, or the push's after it)."""
        return [m.hand for m in self.moves if m.kind in ("lower", "push")][-1]


@dataclass(frozen=True)
class Execution:
    """A plan executed in simulation (see the module docstring): the hand poses (world) and
    openings (m, between the pads' inner faces), the attempts' moves, and the simulator's result
    (an :class:`asmgrasp.sim.insert_results.InsertionResult`)."""

    part_pose: Pose  # where the part was said to lie (world; the input)
    settled: Pose  # where it lay, dropped at its planar pose and settled, before the grasp
    approach: str  # "preshaped" (placed at the grasp, the fingers pre-opened) or "guarded" (a descent to contact)
    pre_grasp: Pose
    grasp: Pose  # the reach's target
    reached: Pose  # where the hand stood when the close began (the grasp, or a guarded descent's contact)
    lift: Pose
    pre_grasp_opening: float
    closed_opening: float
    lifted: bool
    targets: tuple[TargetMoves, ...]
    result: Any
    estimate: Displacement | None = None  # what the insertion was corrected by
    view_opening: float = math.nan  # the opening at the end of the hold: the fingers as the in-hand view sees them
    view_part: Pose | None = None  # where the robot believes the part is then (world; None: nothing lifted)
    view_camera: Any = None  # the in-hand camera as it is presented this part (:func:`asmgrasp.sim.inhand.presented`)
    fixture_origin: tuple[float, float, float] = FIXTURE_ORIGIN  # where the simulator stood the fixture's frame (world)


class _RecordedHand:
    """The grasp simulator's hand, forwarded; its reach's target and whether it descended are kept."""

    def __init__(self, hand: Any) -> None:
        self.inner, self.descended = hand, False
        self.target: Pose | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def reach(self, pose: Pose, x: float, y: float, z: float, axis_yaw: float) -> None:
        scene = self.inner.scene
        before = scene.steps
        self.inner.reach(pose, x, y, z, axis_yaw)
        self.target = Pose.planar(float(x), float(y), float(axis_yaw) - math.pi / 2, float(z))  # the hand's y: the closing axis
        self.descended = scene.steps - before > scene.config.chunk  # more than the settling chunk: a descent


class _RecordedMotions:
    """The insertion's motions, forwarded; each attempt's commanded moves are kept."""

    def __init__(self, motions: Any) -> None:
        object.__setattr__(self, "inner", motions)
        object.__setattr__(self, "attempts", [])

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def __setattr__(self, name: str, value: Any) -> None:  # what the simulator sets is the motions'
        setattr(self.inner, name, value)

    def _commanded(self) -> tuple[float, float, float]:
        """The hand's commanded x, y and yaw (its servos' set points)."""
        scene = self.inner.scene
        ctrl, ids = scene.data.ctrl, scene.ids
        return float(ctrl[ids.act_x]), float(ctrl[ids.act_y]), float(ctrl[ids.act_yaw])

    def begin_attempt(self) -> None:
        self.attempts.append([])
        self.inner.begin_attempt()

    def carry(self, hand: np.ndarray, psi: float) -> None:
        self.attempts[-1].append(Move("carry", Pose.planar(float(hand[0]), float(hand[1]), float(psi), float(hand[2]))))
        self.inner.carry(hand, psi)

    def lower(self, stop_z: float, search_above: float | None = None, entrance: float | None = None) -> None:
        x, y, yaw = self._commanded()
        self.attempts[-1].append(Move("lower", Pose.planar(x, y, yaw, float(stop_z)), self.inner.insert_config.insert_force))
        before = self.inner.searched
        self.inner.lower(stop_z, search_above, entrance)
        if self.inner.searched > before:  # a spiral ran: where it left the hand, then the descent on from there
            search = self.inner.search
            x, y, yaw = self._commanded()
            self.attempts[-1].append(Move("search", Pose.planar(x, y, yaw, float(self.inner.scene.hand_pose()[2])), search.force))

    def push(self, direction: np.ndarray, distance: float) -> None:
        x, y, yaw = self._commanded()
        z = float(self.inner.scene.hand_pose()[2])  # from where the lowering stopped
        end = np.array([x, y]) + np.asarray(direction, dtype=np.float64)[:2] * float(distance)
        force = self.inner.insert_config.push_force
        self.attempts[-1].append(Move("push", Pose.planar(float(end[0]), float(end[1]), yaw, z), force))
        self.inner.push(direction, distance)

    def release(self) -> None:
        h = self.inner.scene.hand_pose()
        rise = float(self.inner.insert_config.retreat)
        self.attempts[-1].append(Move("release", Pose.planar(float(h[0]), float(h[1]), float(h[3]), float(h[2]) + rise)))
        self.inner.release()


def check_lying(pose: Pose) -> Pose:
    """The planar pose (x, y, yaw) of a part's world ``pose`` lying on its bottom face on the table;
    InputError when it leans more than :data:`MAX_TILT` or stands off the table by more than
    :data:`MAX_LIFT`."""
    tilt = math.acos(float(np.clip(pose.rotation_matrix()[2, 2], -1.0, 1.0)))
    if tilt > MAX_TILT:
        raise InputError(
            f"the part's pose leans {math.degrees(tilt):.1f} deg from lying on its bottom face; expected at most "
            f"{math.degrees(MAX_TILT):.0f} deg (the simulated execution lays it on the table)"
        )
    if abs(pose.position[2]) > MAX_LIFT:
        raise InputError(
            f"the part's pose is {1e3 * pose.position[2]:.1f} mm from the table top; expected within {1e3 * MAX_LIFT:.0f} mm "
            "(its bottom face on the table, z = 0)"
        )
    return Pose.planar(pose.position[0], pose.position[1], pose.yaw)


def _opening(snapshot: dict[str, Any], stroke: float) -> float:
    """The opening between the pads' inner faces (m) of a snapshot's finger positions."""
    left, right = snapshot["fingers"]
    return float((stroke - left) + (stroke - right))


def _hand(snapshot: dict[str, Any]) -> Pose:
    x, y, z, yaw = (float(v) for v in snapshot["hand"])
    return Pose.planar(x, y, yaw, z)


def execute(
    part: Part, grasp: Grasp, estimate: Displacement, part_pose: Pose, *, cell: Any, task: Any = None, seed: int = 0
) -> Execution:
    """Execute ``grasp`` on ``part`` lying at the world ``part_pose`` (planar: :func:`check_lying`)
    in ``cell``, the insertion corrected by ``estimate``, into ``task``'s assembly (default: the
    part's task's fixture), as :func:`asmgrasp.api.insert` does with noise ``exact``; every
    commanded motion kept (see the module docstring)."""
    from asmgrasp.sim.inhand import presented
    from asmgrasp.sim.insert import InsertionSimulator

    at = check_lying(part_pose)
    sim = InsertionSimulator(part, cell=cell, task=task)
    hand, motions = _RecordedHand(sim.grasping.hand), _RecordedMotions(sim.motions)
    cast(Any, sim.grasping).hand = hand
    cast(Any, sim).motions = motions
    result = sim.insert(grasp, estimate, seed, "exact", at=at)
    g = result.grasp
    if "reached" not in g.snapshots or hand.target is None:
        raise InputError(f"the plan's grasp could not be executed in simulation ({g.reason}): no robot poses")
    reached, closed = g.snapshots["reached"], g.snapshots.get("closed", g.snapshots["reached"])
    held = g.snapshots.get("held", closed)
    gripper = sim.gripper
    grasp_pose = hand.target
    top = float(sim.world_vertices(g.part_pose)[:, 2].max())  # the part as the look saw it, before the reach
    clear = top + gripper.pad_height / 2 + sim.config.approach_clearance
    pre = Pose.planar(grasp_pose.position[0], grasp_pose.position[1], grasp_pose.yaw, max(grasp_pose.position[2], clear))
    attempts = motions.attempts
    origin = sim.scene.fixture_origin
    targets = tuple(
        TargetMoves(a.target, a.id, tuple(moves), bool(a.success)) for a, moves in zip(result.attempts, attempts, strict=False)
    )
    return Execution(
        part_pose=part_pose,
        settled=g.part_pose,
        approach="guarded" if hand.descended else "preshaped",
        pre_grasp=pre,
        grasp=grasp_pose,
        reached=_hand(reached),
        lift=_hand(held),
        pre_grasp_opening=_opening(reached, gripper.stroke),
        closed_opening=_opening(closed, gripper.stroke),
        lifted=bool(g.lifted),
        targets=targets,
        result=result,
        estimate=estimate,
        view_opening=_opening(held, gripper.stroke),
        view_part=_believed_at_view(part, g, estimate),
        view_camera=presented(sim.cell.inhand, part),
        fixture_origin=(float(origin[0]), float(origin[1]), float(origin[2])),
    )


def _believed_at_view(part: Part, g: Any, estimate: Displacement) -> Pose | None:
    """Where the robot believes the part is at the end of the hold, the in-hand view's pose
    (:func:`asmgrasp.planner.observe.prior_pose`: where it lay, moved with the hand and by
    ``estimate``); None when nothing was lifted."""
    from asmgrasp.planner.observe import prior_pose

    if not g.lifted or "held" not in g.snapshots:
        return None
    return prior_pose(part, g, None, estimate)
