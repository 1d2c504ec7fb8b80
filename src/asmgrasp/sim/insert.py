"""Assembly tasks after a grasp (paper section 3.1): gear onto pegs, bracket into a corner, shape
into slots (:class:`InsertionSimulator`).

An insertion trial runs the grasp trial of :mod:`asmgrasp.sim.trial` (bit for bit the same: the
fixture stands far from the grasp area), then carries the held part to its fixture and inserts it
with the motions of :mod:`asmgrasp.sim.insert_motions`: the robot places the hand so that the
insertion frame it believes in meets the target, with the arm's placement error of the noise model.
Each attempt starts from the held state; the settings: :mod:`asmgrasp.sim.insert_config`, the
result: :mod:`asmgrasp.sim.insert_results`.

What each task does and how it succeeds is its own file's (:mod:`asmgrasp.tasks`): the simulator
holds the part's task and runs the task's attempt with its motions (carry, lower, push, release).

The simulator is made of parts it has: a grasp simulator (``grasping``, with its ``scene`` and
``hand``) and the insertion's motions on the same scene (``motions``, what the task's attempt is
given: :class:`asmgrasp.tasks.Motions`). It shows their public names as its own.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Cell
from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import Fixture, Target
from asmgrasp.parts.part import Part
from asmgrasp.sim.config import SimConfig
from asmgrasp.sim.insert_config import InsertConfig
from asmgrasp.sim.insert_motions import InsertionMotions, InvalidStep
from asmgrasp.sim.insert_results import Attempt, InsertionResult
from asmgrasp.sim.noise import NoiseModel, get_noise_model
from asmgrasp.sim.results import GraspResult
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.tasks import NO_GO_RADIUS, Approach, Search, Task, masks, task_of
from asmgrasp.types import Displacement, Grasp, Pose


def fixture_for(part: Part) -> Fixture:
    """The fixture of ``part``'s task (:mod:`asmgrasp.tasks`)."""
    return task_of(part).fixture(part)


def insertion_masks(
    part: Part, result: GraspResult, pixel_size: float, radius: float = NO_GO_RADIUS
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The masks of a grasp trial's depth image (see :func:`masks`)."""
    pose = result.part_pose
    centre = pose.apply(np.asarray(part.geometric_center))[:2]
    frame = pose.apply(np.asarray(part.insertion_frame.position))[:2]
    return masks(result.depth, frame - centre, pixel_size, radius)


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


class InsertionSimulator:
    """Grasp trials followed by the part's assembly task, on one part (see the module docstring).
    The scene holds the part's fixture; the grasp phase is the grasp trial's, bit for bit."""

    def __init__(
        self,
        part: Part,
        config: SimConfig | None = None,
        insert_config: InsertConfig | None = None,
        cell: Cell | str | None = None,
        task: Task | None = None,
        search: Search | None = None,
    ) -> None:
        self.task_def: Task = task if task is not None else task_of(part)
        if self.task_def.family != part.family:
            raise InputError(
                f"task {self.task_def.name!r} assembles {self.task_def.family}s; part {part.name!r} is a {part.family}"
            )
        fixture = self.task_def.fixture(part)
        self.grasping = grasping = GraspSimulator(part, config, fixture, cell)
        self.scene, self.hand = grasping.scene, grasping.hand
        self.motions = motions = InsertionMotions(grasping.scene, insert_config)
        if search is not None and not isinstance(search, Search):
            raise InputError(f"search must be a Search, got {type(search).__name__}")
        self.search = motions.search = search if search is not None else self.task_def.search
        self._show(grasping, motions)
        self.task = self.task_def.name
        self.hole = self.task_def.hole_diameter(part)
        origin = self.fixture_origin
        self.targets: list[tuple[Target, Pose]] = [
            (t, Pose(tuple(np.asarray(t.pose.position) + origin), t.pose.quaternion)) for t in fixture.targets
        ]
        self.kept: list[InsertionSimulator] = []  # the replicas built so far (:meth:`replicas`)

    def _show(self, grasping: GraspSimulator, motions: InsertionMotions) -> None:
        """The grasp simulator's and the motions' public names as this simulator's."""
        self.part, self.config, self.fixture, self.cell = grasping.part, grasping.config, grasping.fixture, grasping.cell
        self.gripper, self.model, self.data, self.ids = grasping.gripper, grasping.model, grasping.data, grasping.ids
        self.camera, self.compile_s = grasping.camera, grasping.compile_s
        self.step, self.step_counts, self.restore_counts = grasping.step, grasping.step_counts, grasping.restore_counts
        self.touching, self.hand_pose, self.part_pose_now = grasping.touching, grasping.hand_pose, grasping.part_pose_now
        self.world_vertices, self.snapshot = grasping.world_vertices, grasping.snapshot
        self.free_opening, self.landing = grasping.free_opening, grasping.landing
        self.run, self.table_view, self.slip_torque = grasping.run, grasping.table_view, grasping.slip_torque
        self.insert_config, self.frame, self.frame_yaw = motions.insert_config, motions.frame, motions.frame_yaw
        self.fixture_origin, self.first_contact = motions.fixture_origin, motions.first_contact
        self.believed_part_yaw, self.believed_relative_yaw = motions.believed_part_yaw, motions.believed_relative_yaw
        self.hand_yaw, self.hand_for, self.carry = motions.hand_yaw, motions.hand_for, motions.carry
        self.lower, self.push, self.release = motions.lower, motions.push, motions.release
        self.true_frame, self.part_pose = motions.true_frame, motions.part_pose

    def replica(self) -> InsertionSimulator:
        """A simulator of the same part, task, settings and cell (see :meth:`GraspSimulator.replica`)."""
        return InsertionSimulator(self.part, self.config, self.insert_config, self.cell, self.task_def, self.search)

    def replicas(self, n: int) -> list[InsertionSimulator]:
        """This simulator and ``n - 1`` replicas, built once and kept (a verification's workers)."""
        while len(self.kept) < n - 1:
            self.kept.append(self.replica())
        return [self, *self.kept[: n - 1]]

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
        self.motions.belief = belief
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
        motions = self.motions
        state = motions.save()
        run = _Attempts(snapshots={"held": motions.snapshot()})
        t1 = time.perf_counter()
        try:
            targets = list(self.task_def.targets(motions, self.targets, g, est))
            motions.path.wanted = len(targets) > 1  # a free way is replayed in the later attempts only
            for target, world in targets:
                motions.restore(state)
                a = self._attempt(target, world, g, est, noise.draw_place(rng), run.snapshots)
                run.attempts.append(a)
                if not a.success:
                    break
        except InvalidStep as exc:
            run.reason, run.valid = exc.reason, False
        finally:  # the next grasp trial runs on the model as compiled
            motions.restore_force_ranges()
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

    # --- one attempt ------------------------------------------------------------------------------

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
        motions = self.motions
        steps0, _ = self.scene.step_counts()
        motions.begin_attempt()
        noise = np.array([place["place_dx"], place["place_dy"], place["place_dz"]])
        approach = Approach(target, np.asarray(world.position), world.yaw, g, est, noise, place["place_dyaw"], snapshots)
        success, error, tilt = self.task_def.attempt(motions, approach)
        steps = self.scene.step_counts()[0] - steps0
        return Attempt(
            target.name,
            int(target.info["id"]),
            success,
            error,
            tilt,
            place,
            steps,
            motions.hit,
            motions.crashed,
            motions.searched,
            motions.search_found,
        )
