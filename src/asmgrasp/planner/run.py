"""One plan for one part, from where it lies to the grasp to execute: the sequence every caller runs.

The part is seen on the table (dropped and settled as trial ``seed`` places it, or lying at a given
planar pose), the cascade plans from that depth image, and with ``verify`` its best grasps are
checked in simulation (:mod:`asmgrasp.planner.verify`). The command line, the service, the public
API (:mod:`asmgrasp.api`) and both evaluations plan through :func:`plan` and :class:`Planning`
(several specs of one trial from one shared set of candidates).

Frames: the part frame has its bottom face at z = 0 and its bounding-box centre on the z axis; a
grasp is (gx, gy, gz) from the part's geometric centre in the part frame and gtheta, the closing
axis's yaw in it; poses are world poses (m, rad); the insertion target is in the hand's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from asmgrasp.cell import Cell
from asmgrasp.errors import InputError
from asmgrasp.models.io import Models
from asmgrasp.parts.part import Part
from asmgrasp.planner.cascade import Plan, Planner, SharedAnswers
from asmgrasp.planner.config import PlanConfig
from asmgrasp.planner.spec import PlanOptions, PlanSpec, get_spec
from asmgrasp.planner.verify import runners_up_for, verified_plan
from asmgrasp.sim.sampling import grasp_rows
from asmgrasp.types import Grasp, Pose, turn_z

#: The stream a plan's candidates are drawn from, beside the trial seed (the part's placement):
#: the evaluations' stream, so that a plan for a trial's seed is that trial's plan.
CANDIDATE_STREAM = 0xCA4D


@dataclass(frozen=True)
class Planned:
    """A plan and what it was planned from: the part, where it lay (world pose), the depth image
    the networks saw (m, the cell camera's), and the planner (its cell and networks)."""

    plan: Plan
    part: Part
    pose: Pose
    depth: np.ndarray
    planner: Planner
    task: Any = None  # the assembly it was planned for (with the request's search); None: the family's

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

    return GraspSimulator(part, cell=cell).table_view(seed)


class Planning:
    """One part seen once, planned by any of the registered specs from one shared set of
    candidates: drawn once from trial ``seed`` (the stream :data:`CANDIDATE_STREAM`), the networks
    run once on them for every spec that asks (:meth:`Planner.plan_spec`), a verification once per
    spec, each plan kept. :func:`plan` and both evaluations plan through it, so a spec's plan for a
    seed is the same wherever it is asked for.

    The part lies at the planar world ``pose`` or, without one, where trial ``seed`` drops it
    (``seen``: a pose and depth image already taken); the verification checks it at ``at`` (default:
    the given ``pose``; None: where trial ``seed`` drops it) on ``simulator`` (built when first
    needed, into ``task``'s assembly) under ``noise``."""

    def __init__(
        self,
        planner: Planner,
        options: PlanOptions,
        *,
        seed: int = 0,
        pose: Pose | None = None,
        seen: tuple[Pose, np.ndarray] | None = None,
        task: Any = None,
        simulator: Any = None,
        noise: Any = "default",
        at: Pose | str | None = "pose",
    ) -> None:
        self.planner, self.options, self.seed, self.task, self.noise = planner, options, seed, task, noise
        self.at = pose if isinstance(at, str) else at
        self.pose, self.depth = seen if seen is not None else look(planner.part, planner.cell, seed, pose)
        self.grasps = planner.candidates(np.random.default_rng(np.random.SeedSequence([seed, CANDIDATE_STREAM])))
        self._reachable: list[Grasp] | None = None
        self._simulator = simulator
        self._answers: dict[bool, SharedAnswers] = {}
        self._plans: dict[tuple[str, bool], Plan] = {}

    @property
    def reachable(self) -> list[Grasp]:
        """The candidates a plan executed with the in-hand view ranks (:func:`reachable`)."""
        if self._reachable is None:
            self._reachable = reachable(self.grasps, self.task, self.planner)
        return self._reachable

    @property
    def simulator(self) -> Any:
        """The insertion simulator the verification runs on (of this part, cell and task)."""
        if self._simulator is None:
            from asmgrasp.sim.insert import InsertionSimulator

            self._simulator = InsertionSimulator(self.planner.part, cell=self.planner.cell, task=self.task)
        return self._simulator

    def available(self, spec: PlanSpec) -> bool:
        """Whether this run can plan ``spec``: its ranking's networks are there, its verification is
        asked for (``options.verify`` K > 0; a ``configured`` score other than the mean), its
        in-hand view is asked for (``options.observe``), and a base of it is available."""
        options = self.options
        if spec.needs == "truth":
            return False
        if spec.ranking is not None and spec.ranking.needs_spread and not self.planner.models.gdn.config.uncertainty:
            return False
        unasked = not options.verify or (spec.verification == "configured" and options.verify_robust == "mean")
        if spec.verification is not None and unasked:
            return False
        if spec.correction == "observed" and not options.observe:
            return False
        return not spec.base or any(self.available(get_spec(b)) for b in spec.base)

    def plan(self, spec: PlanSpec | str, observed: bool | None = None) -> Plan:
        """``spec``'s plan (kept: asked again, the same plan). It plans from the :attr:`reachable`
        candidates where the hand must push the part home: its insertion corrected by the in-hand
        view (``observed``; default: the spec's correction, or the request's ``observe``) or the
        task searching where the part stops (a search cannot start with the fingers on the
        fixture). Otherwise from all: a part released from above its entrance may fall in (the
        0.5 mm peg planned without the view: 0.42 seated from all candidates, 0.15 from those)."""
        spec = spec if isinstance(spec, PlanSpec) else get_spec(spec)
        if observed is None:
            observed = spec.correction == "observed" or self.options.observe
        searching = getattr(getattr(self.task, "search", None), "kind", "none") != "none"
        return self._plan(spec, observed or searching)

    def _plan(self, spec: PlanSpec, reach: bool) -> Plan:
        """``spec``'s plan, from the reachable candidates where ``reach`` (the insertion will be
        corrected by the in-hand view: the hand must push the part home, its fingers clear of the
        fixture), else from all; each kept."""
        if (spec.name, reach) not in self._plans:
            self._plans[spec.name, reach] = self._make(spec, reach)
        return self._plans[spec.name, reach]

    def _make(self, spec: PlanSpec, reach: bool) -> Plan:
        if spec.needs == "truth":
            raise InputError(f"variant {spec.name!r} knows the trial's own draw: the evaluation's reference, not a plan")
        if spec.ranking is not None and not spec.base:
            ranked = reach and spec.ranking.pool != "first"  # the networks rank the reachable grasps; random: all
            if ranked not in self._answers:
                grasps = self.reachable if ranked else self.grasps
                self._answers[ranked] = self.planner.answers(self.depth, self.pose, grasps)
            return self.planner.plan_spec(spec, self._answers[ranked])
        base = next((b for b in spec.base if self.available(get_spec(b))), spec.base[-1])
        plan = self._plan(get_spec(base), reach)
        if spec.verification is not None:
            o = self.options
            robust = o.verify_robust if spec.verification == "configured" else spec.verification
            k, draws = o.verify, o.verify_draws
            plan = verified_plan(
                plan, self.simulator, self.seed, k, draws, self.noise, self.at, robust, o.workers(), schedule=o.verify_schedule
            )
        correction = plan.correction if spec.correction == "predicted" else spec.correction
        return replace(plan, variant=spec.name, correction=correction)


def reachable(grasps: list[Grasp], task: Any, planner: Planner) -> list[Grasp]:
    """The candidates whose fingers and palm clear the fixture of ``task`` with the part seated
    (:class:`asmgrasp.planner.reach.FingerRoom`; a user's assembly entered from above): a grasp that
    would land the fingers on the fixture cannot push the part home. Where none would clear (pads
    taller than the part's insertion: the key, the ring), those that take the part deepest before
    the fingers land (within :data:`asmgrasp.planner.reach.DEEPEST` of the deepest): the part is let
    go lower, already in the opening. All of them where the task says nothing of it (the built-in
    fixtures, a side seat)."""
    from asmgrasp.planner.reach import DEEPEST, finger_room

    room = None if task is None else finger_room(task, planner.part, planner.cell.gripper)
    if room is None or not grasps:
        return grasps
    stands = room.room(grasp_rows(grasps))  # m above the fixture with the part seated
    keep = stands >= 0.0
    if not keep.any():
        keep = stands >= stands.max() - DEEPEST
    return [g for g, k in zip(grasps, keep, strict=True) if k]


def plan(
    part: Part,
    options: PlanOptions | None = None,
    *,
    models: Models,
    cell: Cell,
    task: Any = None,
    seed: int = 0,
    pose: Pose | None = None,
    seen: tuple[Pose, np.ndarray] | None = None,
    simulator: Any = None,
) -> Planned:
    """The door every plan comes through: ``part`` planned in ``cell`` with ``models`` as
    ``options`` ask (:class:`asmgrasp.planner.spec.PlanOptions`: its spec, candidates and
    verification; default: the full cascade). The part lies at the planar world ``pose`` or, without
    one, where trial ``seed`` drops it (``seen``: a pose and depth image already taken); the
    candidates are drawn from ``seed``. A verification inserts into ``task``'s assembly (default: the
    family's fixture) on ``simulator`` (an :class:`asmgrasp.sim.insert.InsertionSimulator` of this
    part and cell, e.g. one kept between plans) or one built now. Networks for another gripper are
    refused unless ``options.allow_other_gripper``."""
    options = options or PlanOptions()
    config = PlanConfig(candidates=options.candidates, runners_up=runners_up_for(options.verify))
    planner = Planner(models, part, config, cell, options.allow_other_gripper)
    if options.search is not None:
        from asmgrasp.tasks import task_of, with_search

        task = with_search(task if task is not None else task_of(part), options.search)
        if simulator is not None and simulator.search != task.search:
            simulator = None  # a kept simulator searches as its task did: one of this request's search is built
    run = Planning(planner, options, seed=seed, pose=pose, seen=seen, task=task, simulator=simulator)
    return Planned(run.plan(options.spec()), part, run.pose, run.depth, planner, task)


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
