"""Assembly tasks after a grasp (paper section 3.1): gear onto pegs, bracket into a corner, shape into slots.

An insertion trial runs the grasp trial of :mod:`asmgrasp.sim.trial` (bit for bit the same: the
fixture stands far from the grasp area), then carries the held part to its fixture and inserts it.

The robot believes the part sits in the hand where it lay before the grasp, relative to the hand
at the grasp pose (both known: perception and the arm's encoders), moved by an *estimate* of the
displacement: zero (task-agnostic grasping), the true displacement (an oracle), or a given one
(later GDN's). It places the hand so that the believed insertion frame meets the target, with
the arm's placement error of the noise model. Carrying is a rigid move of hand and part together
(the part keeps its contacts in the hand; horizontal accelerations are not simulated); then
everything is physical: the part meets the fixture, the fingers meet the fixture's walls.

What each task does and how it succeeds is its own file's (:mod:`asmgrasp.tasks`): the simulator
holds the part's task and runs the task's attempt with its motions (carry, lower, push, release).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Cell
from asmgrasp.config import check_value
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.parts.fixtures import FIXTURE_ORIGIN, Fixture, Target
from asmgrasp.parts.part import Part
from asmgrasp.sim.noise import NoiseModel, get_noise_model
from asmgrasp.sim.trial import (
    GEOM_FIXTURE,
    GEOM_GRIPPER,
    GEOM_PART,
    GEOM_TABLE,
    GraspResult,
    GraspSimulator,
    InvalidTrial,
    SimConfig,
)
from asmgrasp.tasks import NO_GO_RADIUS, Approach, Task, get_task, masks, task_for
from asmgrasp.tasks.pegs import HOLE_DIAMETER, hole_diameter
from asmgrasp.types import Displacement, Grasp, Pose, wrap_angle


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
        check_value(own, "retreat_speed", self.retreat_speed, 0.01, 1.0)
        check_value(own, "release_min", self.release_min, 0.0, self.release)
        check_value(own, "still_speed", self.still_speed, 1e-5, 0.05)
        check_value(own, "still_spin", self.still_spin, 1e-4, 1.0)
        check_value(own, "still_checks", self.still_checks, 1, 100)


def fixture_for(part: Part) -> Fixture:
    """The fixture of ``part``'s task (:mod:`asmgrasp.tasks`)."""
    return task_for(part.family).fixture(part)


def insertion_masks(
    part: Part, result: GraspResult, pixel_size: float, radius: float = NO_GO_RADIUS
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The masks of a grasp trial's depth image (see :func:`masks`)."""
    pose = result.part_pose
    centre = pose.apply(np.asarray(part.geometric_center))[:2]
    frame = pose.apply(np.asarray(part.insertion_frame.position))[:2]
    return masks(result.depth, frame - centre, pixel_size, radius)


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
        """The task's result in words: best peg, best slot, or the bracket error."""
        return self._task().describe(self)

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
                "grasp": self.grasp.to_json(),
                "units": "SI: metres, radians",
            }
        )
        return out


def _resolve_estimate(
    estimate: str | Displacement | Callable[[GraspResult], Displacement], g: GraspResult
) -> tuple[Displacement, str]:
    """The displacement the robot corrects by and where it came from ("zero", "true", "given" or
    "model": a function of the grasp's result)."""
    if estimate == "true":
        return g.displacement, "true"
    if estimate == "zero":
        return Displacement.zero(), "zero"
    if isinstance(estimate, Displacement):
        return estimate, "given"
    assert callable(estimate)
    predicted = estimate(g)
    if not isinstance(predicted, Displacement):
        raise InputError(f"an estimate function must return a Displacement, got {type(predicted).__name__}")
    return predicted, "model"


def _check_insert_arguments(estimate: object, noise: object, cell: Cell) -> NoiseModel:
    """The noise model :meth:`InsertionSimulator.insert` runs with; an :class:`InputError` for a
    noise or an estimate it cannot use."""
    model_noise = get_noise_model(noise, cell) if isinstance(noise, str) else noise
    if not isinstance(model_noise, NoiseModel):
        raise InputError(f"noise must be a noise model or its name, got {type(noise).__name__}")
    if isinstance(estimate, str) and estimate not in ("zero", "true"):
        raise InputError(f"estimate must be 'zero', 'true' or a Displacement, got {estimate!r}")
    if not isinstance(estimate, (str, Displacement)) and not callable(estimate):
        raise InputError(f"estimate must be 'zero', 'true' or a Displacement, got {type(estimate).__name__}")
    return model_noise


@dataclass(eq=False)
class _Attempts:
    """What an insertion's attempts came to (:meth:`InsertionSimulator._attempts`)."""

    attempts: list[Attempt] = field(default_factory=list)  # in the order run
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)  # "held", then the task's pictures
    reason: str = "ok"  # an invalid step's reason ("instability", "penetration")
    valid: bool = True  # no step became invalid


class _Stop(Exception):
    """An insertion step became invalid (instability or a deep contact)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class InsertionSimulator(GraspSimulator):
    """Grasp trials followed by the part's assembly task, on one part (see the module docstring).
    The scene holds the part's fixture; the grasp phase is the grasp trial's, bit for bit."""

    def __init__(
        self,
        part: Part,
        config: SimConfig | None = None,
        insert_config: InsertConfig | None = None,
        cell: Cell | str | None = None,
        task: Task | None = None,
    ) -> None:
        self.task_def: Task = task if task is not None else task_for(part.family)
        if self.task_def.family != part.family:
            raise InputError(
                f"task {self.task_def.name!r} assembles {self.task_def.family}s; part {part.name!r} is a {part.family}"
            )
        fixture = self.task_def.fixture(part)
        super().__init__(part, config, fixture, cell)
        self.task = self.task_def.name
        self.hole = hole_diameter(part)
        self.insert_config = icfg = insert_config or InsertConfig()
        robot = self.cell.robot
        for key, value, most in (
            ("insert_force", icfg.insert_force, robot.push_z),
            ("push_force", icfg.push_force, robot.push_xy),
        ):
            if value > most:
                raise ConfigError(
                    f"InsertConfig.{key} = {value} is out of range: expected at most the {robot.name}'s push, {most} N"
                )
        origin = np.asarray(FIXTURE_ORIGIN)
        self.targets: list[tuple[Target, Pose]] = [
            (t, Pose(tuple(np.asarray(t.pose.position) + origin), t.pose.quaternion)) for t in fixture.targets
        ]
        self.frame = np.asarray(part.insertion_frame.position)
        self.frame_yaw = part.insertion_frame.yaw
        self.fixture_origin = origin
        self._z_range = self.model.actuator_forcerange[self.ids.act_z].copy()
        self._fixture_top = float(max(p.z1 for p in self.fixture.pieces)) + FIXTURE_ORIGIN[2] if self.fixture else 0.0
        self._hit = False
        self._crashed = False
        self._contact: NDArray[np.float64] | None = None  # the insertion frame at the part's first touch of the fixture
        self._belief: Pose | None = None
        self._xy_range = self.model.actuator_forcerange[[self.ids.act_x, self.ids.act_y]].copy()

    def replica(self) -> InsertionSimulator:
        """A simulator of the same part, task, settings and cell (see :meth:`GraspSimulator.replica`)."""
        return InsertionSimulator(self.part, self.config, self.insert_config, self.cell, self.task_def)

    # --- the trial --------------------------------------------------------------------------------

    def insert(
        self,
        grasp: Grasp,
        estimate: str | Displacement | Callable[[GraspResult], Displacement],
        seed: int,
        noise: NoiseModel | str = "default",
        belief: Pose | None = None,
        redraw: int | None = None,
        at: Pose | None = None,
    ) -> InsertionResult:
        """Grasp, carry, insert. ``belief``: where the robot thinks the part lay before the grasp
        (a pose estimator's answer; default the truth). ``estimate``: "zero", "true", a :class:`Displacement`, or a
        function of the grasp's result (its depth image, grasp, ...) that returns one (a model's
        prediction, made after the grasp and before the insertion). The pictures keep the last
        attempt (for pegs and slots the one that decided the best ID). Never raises for physics: an
        unstable or too deep contact makes the result invalid. ``redraw``: the same pose under a
        fresh draw of the noise; ``at``: the part placed at this planar pose (:meth:`GraspSimulator.run`)."""
        model_noise = _check_insert_arguments(estimate, noise, self.cell)
        t0 = time.perf_counter()
        self._belief = belief
        g = self.run(grasp, seed, model_noise, redraw, at)
        timings = {"grasp": time.perf_counter() - t0}
        est, source = _resolve_estimate(estimate, g)
        if not g.valid or not g.lifted:
            return self._not_inserted(g, est, source, timings)
        rng = np.random.default_rng(np.random.SeedSequence([0x1A5, seed] if redraw is None else [0x1A5, seed, redraw]))
        run = self._attempts(g, est, model_noise, rng, timings)
        return self._inserted(g, est, source, run, timings)

    def _not_inserted(self, g: GraspResult, est: Displacement, source: str, timings: dict[str, float]) -> InsertionResult:
        """The result of a grasp that was invalid or did not lift: nothing inserted, no pictures."""
        return InsertionResult(
            g,
            self.task,
            est,
            source,
            attempts=(),
            best=None,
            error=None,
            valid=g.valid,
            reason=g.reason if not g.valid else "not lifted",
            steps=g.steps,
            timings=timings,
            hole=self.hole,
            task_def=self._own_task(),
        )

    def _attempts(
        self, g: GraspResult, est: Displacement, noise: NoiseModel, rng: np.random.Generator, timings: dict[str, float]
    ) -> _Attempts:
        """The task's attempts, each from the held state with its own placement error drawn from
        ``rng``, up to the first that fails or an invalid step; their time is ``timings["insert"]``."""
        state = self._save()
        run = _Attempts(snapshots={"held": self.snapshot()})
        t1 = time.perf_counter()
        try:
            for target, world in self.task_def.targets(self, self.targets, g, est):
                self._restore(state)
                a = self._attempt(target, world, g, est, noise.draw_place(rng), run.snapshots)
                run.attempts.append(a)
                if not a.success:
                    break
        except _Stop as exc:
            run.reason, run.valid = exc.reason, False
        finally:  # the next grasp trial runs on the model as compiled
            self._restore_force_ranges()
        timings["insert"] = time.perf_counter() - t1
        return run

    def _inserted(
        self, g: GraspResult, est: Displacement, source: str, run: _Attempts, timings: dict[str, float]
    ) -> InsertionResult:
        """The result of the attempts: the task's outcome when every step was valid."""
        best, error = self.task_def.outcome(run.attempts) if run.valid else (None, None)
        return InsertionResult(
            g,
            self.task,
            est,
            source,
            attempts=tuple(run.attempts),
            best=best,
            error=error,
            valid=run.valid,
            reason=run.reason,
            steps=g.steps + sum(a.steps for a in run.attempts),
            timings=timings,
            snapshots={**g.snapshots, **run.snapshots},
            hole=self.hole,
            task_def=self._own_task(),
        )

    def _own_task(self) -> Task | None:
        """The task when it is not the registered one of its name (a user's assembly), for the result."""
        from asmgrasp.tasks import TASKS

        return None if TASKS.get(self.task) is self.task_def else self.task_def

    # --- state ------------------------------------------------------------------------------------

    def _save(self) -> tuple[NDArray[np.float64], int, float]:
        """The simulation's state and the trial's counters (:meth:`GraspSimulator.step_counts`)."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        steps, penetration = self.step_counts()
        return state, steps, penetration

    def _restore(self, saved: tuple[NDArray[np.float64], int, float]) -> None:
        state, steps, penetration = saved
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._restore_force_ranges()
        mujoco.mj_forward(self.model, self.data)
        self.restore_counts(steps, penetration)

    def _restore_force_ranges(self) -> None:
        """The arm's force limits as compiled (lower and push change them)."""
        self.model.actuator_forcerange[self.ids.act_z] = self._z_range
        self.model.actuator_forcerange[[self.ids.act_x, self.ids.act_y]] = self._xy_range

    def _advance(self, n: int) -> None:
        try:
            self.step(n)
        except InvalidTrial as exc:  # instability or a deep contact
            raise _Stop(exc.reason) from None
        if self.touching(GEOM_GRIPPER, GEOM_FIXTURE):
            self._hit = True
        if self._contact is None and self.touching(GEOM_PART, GEOM_FIXTURE):
            self._contact = self.true_frame()[0]

    def first_contact(self) -> NDArray[np.float64] | None:
        """The part's true insertion frame (world) when it first touched the fixture in this attempt (None: it did not)."""
        return self._contact

    # --- where the robot believes the part is ----------------------------------------------------

    def _believed(self, g: GraspResult, est: Displacement) -> tuple[NDArray[np.float64], float]:
        """The part's believed geometric centre relative to the hand, in the hand's frame at the
        end of the hold, and its yaw relative to the hand: the initial pose relative to the hand at
        the grasp pose, moved by the estimate (in world-aligned axes, as displacements are)."""
        reached, held = g.snapshots["reached"]["hand"], g.snapshots["held"]["hand"]
        initial = self._belief or g.part_pose
        centre0 = initial.apply(np.asarray(self.part.geometric_center))
        rel = centre0 - np.asarray(reached[:3]) + est.as_array()[:3]
        psi = float(held[3])
        c, s = math.cos(-psi), math.sin(-psi)
        in_hand = np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
        yaw = initial.yaw + (float(held[3]) - float(reached[3])) + est.dtheta
        return in_hand, wrap_angle(yaw - psi)

    def believed_part_yaw(self, g: GraspResult, est: Displacement) -> float:
        """The part's yaw the robot believes after the grasp: its initial yaw turned with the hand, plus the estimate's."""
        reached, held = g.snapshots["reached"]["hand"], g.snapshots["held"]["hand"]
        return (self._belief or g.part_pose).yaw + float(held[3]) - float(reached[3]) + est.dtheta

    def believed_relative_yaw(self, g: GraspResult, est: Displacement) -> float:
        """The believed yaw of the part relative to the hand at the end of the hold."""
        return self._believed(g, est)[1]

    def hand_yaw(self, g: GraspResult) -> float:
        """The hand's yaw at the end of the grasp's hold."""
        return float(g.snapshots["held"]["hand"][3])

    def hand_for(
        self, g: GraspResult, est: Displacement, part_yaw: float, frame_goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], float]:
        """The hand pose (grasp point, yaw) that puts the believed insertion frame at
        ``frame_goal`` (world) with the part at yaw ``part_yaw``."""
        in_hand, rel_yaw = self._believed(g, est)
        offset = self.frame - np.asarray(self.part.geometric_center)  # insertion frame from the centre
        c, s = math.cos(part_yaw), math.sin(part_yaw)
        centre = frame_goal - np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], offset[2]])
        psi = wrap_angle(part_yaw - rel_yaw)
        c, s = math.cos(psi), math.sin(psi)
        hand = centre - np.array([c * in_hand[0] - s * in_hand[1], s * in_hand[0] + c * in_hand[1], in_hand[2]])
        return hand, psi

    # --- moving ---------------------------------------------------------------------------------

    def carry(self, hand: NDArray[np.float64], psi: float) -> None:
        """Move hand and held part rigidly to the hand pose (grasp point ``hand``, yaw ``psi``). If
        the part or the gripper would be inside the fixture or the table there (the belief was that
        wrong), they are put down above the fixture instead and lowered: the crash is simulated."""
        self._place(hand, psi)
        if self.touching(GEOM_PART | GEOM_GRIPPER, GEOM_FIXTURE | GEOM_TABLE):
            self._crashed = True
            lowest = float(self.world_vertices(self.part_pose_now())[:, 2].min())
            lowest = min(lowest, hand[2] - self.gripper.pad_height / 2)
            up = self._fixture_top + self.insert_config.clearance - lowest
            self._place(hand + np.array([0.0, 0.0, up]), psi)
            self.lower(hand[2])
        self._advance(self.config.chunk)

    def _place(self, hand: NDArray[np.float64], psi: float) -> None:
        d, ids = self.data, self.ids
        h = ids.hand_qpos
        now = self.hand_pose()
        turn = wrap_angle(psi - float(now[3]))
        c, s = math.cos(turn), math.sin(turn)
        q = ids.part_qpos
        rel = d.qpos[q : q + 3] - now[:3]
        d.qpos[q : q + 3] = hand + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, np.array([math.cos(turn / 2), 0.0, 0.0, math.sin(turn / 2)]), d.qpos[q + 3 : q + 7].copy())
        d.qpos[q + 3 : q + 7] = quat
        d.qpos[h : h + 4] = [hand[0], hand[1], hand[2] - 0.5, float(now[3]) + turn]
        d.qvel[:] = 0.0
        d.ctrl[ids.act_x], d.ctrl[ids.act_y], d.ctrl[ids.act_yaw] = hand[0], hand[1], float(now[3]) + turn
        d.ctrl[ids.act_z] = 0.0
        mujoco.mj_forward(self.model, d)

    def lower(self, stop_z: float) -> None:
        """Lower the hand at the descent speed, pushing down at most the insertion force, until
        the grasp point reaches ``stop_z`` or the descent stalls."""
        cfg, icfg, d, ids = self.config, self.insert_config, self.data, self.ids
        self.model.actuator_forcerange[ids.act_z] = [-icfg.insert_force, self.cell.robot.push_z]  # lift any part, push gently
        d.ctrl[ids.act_z] = -icfg.descent_speed
        slow = 0
        limit = int(1.5 * (self.hand_pose()[2] - stop_z) / (icfg.descent_speed * cfg.timestep * cfg.chunk)) + 20
        for _ in range(max(limit, 20)):
            self._advance(cfg.chunk)
            if self.hand_pose()[2] <= stop_z:
                break
            slow = slow + 1 if abs(d.qvel[ids.hand_dof + 2]) < icfg.stall_speed else 0
            if slow >= icfg.stall_checks:
                break
        d.ctrl[ids.act_z] = 0.0
        self._advance(cfg.chunk)

    def push(self, direction: NDArray[np.float64], distance: float) -> None:
        """Move the hand ``distance`` along the horizontal ``direction`` at the push speed, pushing at
        most the push force (a guarded move), then hold a moment."""
        cfg, icfg, d, ids = self.config, self.insert_config, self.data, self.ids
        self.model.actuator_forcerange[[ids.act_x, ids.act_y]] = [[-icfg.push_force, icfg.push_force]] * 2
        start = np.array([d.ctrl[ids.act_x], d.ctrl[ids.act_y]])
        chunks = max(1, round(distance / (icfg.push_speed * cfg.timestep * cfg.chunk)))
        for k in range(1, chunks + 1):
            goal = start + direction * distance * k / chunks
            d.ctrl[ids.act_x], d.ctrl[ids.act_y] = goal
            self._advance(cfg.chunk)
        self._advance(round(0.05 / cfg.timestep))

    def release(self) -> None:
        """Open the fingers, raise the hand, let the part settle."""
        cfg, icfg, d, ids = self.config, self.insert_config, self.data, self.ids
        self.model.actuator_forcerange[ids.act_z] = self._z_range
        d.ctrl[ids.act_grip] = -self.gripper.grip_force
        if icfg.until_still:
            self._advance_until(lambda: not self.touching(GEOM_GRIPPER, GEOM_PART), icfg.release, icfg.release_min)
        else:
            self._advance(round(icfg.release / cfg.timestep))
        if icfg.retreat > 0:
            d.ctrl[ids.act_z] = icfg.retreat_speed
            self._advance(round(icfg.retreat / icfg.retreat_speed / cfg.timestep))
            d.ctrl[ids.act_z] = 0.0
        if icfg.until_still:
            self._advance_until(self._part_still, icfg.settle)
        else:
            self._advance(round(icfg.settle / cfg.timestep))

    def _advance_until(self, done: Callable[[], bool], most: float, least: float = 0.0) -> None:
        """Advance at most ``most`` s, ending early once ``done()`` held at ``still_checks`` checks
        in a row after at least ``least`` s."""
        cfg, icfg = self.config, self.insert_config
        dt = cfg.timestep * cfg.chunk
        chunks, first = round(most / dt), round(least / dt)
        row = 0
        for k in range(chunks):
            self._advance(cfg.chunk)
            row = row + 1 if k + 1 >= first and done() else 0
            if row >= icfg.still_checks:
                return

    def _part_still(self) -> bool:
        dof, icfg = self.ids.part_dof, self.insert_config
        v = self.data.qvel[dof : dof + 6]
        return float(np.linalg.norm(v[:3])) < icfg.still_speed and float(np.linalg.norm(v[3:])) < icfg.still_spin

    # --- one attempt ------------------------------------------------------------------------------

    def true_frame(self) -> tuple[NDArray[np.float64], float]:
        """The part's true insertion frame position (world) and the part's tilt."""
        pose = self.part_pose()
        tilt = math.acos(float(np.clip(pose.rotation_matrix()[2, 2], -1.0, 1.0)))
        return pose.apply(self.frame), tilt

    def part_pose(self) -> Pose:
        """The part's true pose (world)."""
        return self.part_pose_now()

    def _attempt(
        self,
        target: Target,
        world: Pose,
        g: GraspResult,
        est: Displacement,
        place: dict[str, float],
        snapshots: dict[str, dict[str, Any]],
    ) -> Attempt:
        """One attempt at ``target`` (its pose ``world``): carry the part there as the estimate
        says, with the placement error ``place``, and run the task's motions and success test."""
        steps0, _ = self.step_counts()
        self._hit = self._crashed = False
        self._contact = None
        noise = np.array([place["place_dx"], place["place_dy"], place["place_dz"]])
        approach = Approach(target, np.asarray(world.position), world.yaw, g, est, noise, place["place_dyaw"], snapshots)
        success, error, tilt = self.task_def.attempt(self, approach)
        steps = self.step_counts()[0] - steps0
        return Attempt(target.name, int(target.info["id"]), success, error, tilt, place, steps, self._hit, self._crashed)
