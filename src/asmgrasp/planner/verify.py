"""Checking the cascade's best grasps in simulation before one is executed.

The cascade's networks cannot know the part's density and friction or the robot's execution error,
and for most grasps those decide how the part pivots between the pads (docs/results.md: the
displacement floor). What a planner *can* know is the distribution of those unknowns and the part
itself (its CAD model, where it lies). :func:`verify` simulates each of the cascade's ``k`` best
grasps under ``draws`` independent draws of the unknowns (the part where it lies, the same image),
takes the grasp with the best mean graded success (the fraction of the task's IQN thresholds its
insertions met: what the cascade's expected success estimates), ties broken by the lift rate, then
the mean measure, then the cascade's order, and corrects its insertion by the mean displacement of
its lifted draws. It never sees the draw that will be executed: what it knows is what a robot that
has the part's model knows. :func:`expected_outcome` is the per-grasp part, shared with the
evaluation's ``oracle_model`` (which applies it to GQN's survivors, the cascade's whole pool).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from asmgrasp.config import is_integer_in
from asmgrasp.errors import InputError
from asmgrasp.planner.spec import SCHEDULES
from asmgrasp.planner.verify_runs import grasp_all, insert_all, insert_each, metered
from asmgrasp.sim.noise import NoiseModel, get_noise_model
from asmgrasp.tasks import task_of
from asmgrasp.types import Displacement, Grasp, Pose

if TYPE_CHECKING:
    from asmgrasp.planner.cascade import Plan

#: The first redraw index of a verification's draws (the evaluation's oracle and floor use others).
VERIFY_REDRAW = 2000

#: How a verification scores a grasp's draws: ``mean`` (the mean graded success), ``quantile``
#: (its lower quartile first: a grasp that fails in one draw of four loses to one that never does),
#: ``widened`` (the mean over draws from the assumed unknowns widened: :func:`widened`),
#: ``observed`` (the mean, each draw's insertion corrected by that draw's in-hand view instead of
#: its true displacement: the grasps chosen for the view, :mod:`asmgrasp.planner.observe`).
ROBUST = ("mean", "quantile", "widened", "observed")

# How a verification spends its draws (SCHEDULES, from asmgrasp.planner.spec): ``all`` (every
# checked grasp's draws, a grasp dropped once its bounds show it cannot win: the same choice as
# simulating every draw) or ``halving`` (successive halving: one draw of every checked grasp, then
# the better half by its draws so far, ties to the cascade's order, with twice the draws, until one
# grasp is left, which is chosen: the rest of its draws are simulated as grasp trials only, since
# they make its correction (the mean displacement) and could change no choice. For K = M = 4: 6
# insertions and 2 grasp trials instead of 16 insertions, a choice that may differ; the chosen
# grasp's graded success and measure are over the draws it was inserted in (``insertions``).


def widened(noise: NoiseModel) -> NoiseModel:
    """``noise`` with its unknowns widened, for a verification that should hold in a world that
    departs from the assumed cell: the friction ranges reach down to half their least value, the
    density range from half its least to 1.5 times its most value (within the model's bounds),
    and every execution and placement error doubled."""

    def lower(r: tuple[float, float], floor: float) -> tuple[float, float]:
        return (max(floor, r[0] / 2), r[1])

    return replace(
        noise,
        name=f"{noise.name}_widened",
        friction_pad=lower(noise.friction_pad, 0.05),
        friction_table=lower(noise.friction_table, 0.05),
        density=(max(100.0, noise.density[0] / 2), min(25000.0, noise.density[1] * 1.5)),
        grasp_xy_std=min(0.02, 2 * noise.grasp_xy_std),
        grasp_z_std=min(0.02, 2 * noise.grasp_z_std),
        grasp_yaw_std=min(0.5, 2 * noise.grasp_yaw_std),
        place_xy_std=min(0.02, 2 * noise.place_xy_std),
        place_z_std=min(0.02, 2 * noise.place_z_std),
        place_yaw_std=min(0.5, 2 * noise.place_yaw_std),
    )


@dataclass(frozen=True)
class ExpectedOutcome:
    """A grasp's outcome over independent draws of the unknowns."""

    graded: float  # the mean fraction of the task's thresholds met (0 for a draw that did not insert)
    lift_rate: float
    measure: float  # the task's measure (mm, lower is better) over the inserted draws; inf: none
    displacement: Displacement  # the mean over the lifted draws (the first draw's when none lifted)
    draws: int
    low: float = 0.0  # the lower quartile of the graded success over the draws
    robust: str = "mean"  # how :meth:`key` ranks (ROBUST)
    insertions: int | None = None  # the draws inserted, where fewer than ``draws`` (halving's last grasp)

    def key(self, order: int) -> tuple[float, ...]:
        """Sort key, best first: graded success (``quantile``: its lower quartile, then its mean),
        lift rate, measure, then ``order``."""
        first = (-self.low,) if self.robust == "quantile" else ()
        return (*first, -self.graded, -self.lift_rate, self.measure, float(order))

    def to_json(self) -> dict[str, Any]:
        return {
            "graded_success": self.graded,
            "lift_rate": self.lift_rate,
            "measure": None if math.isinf(self.measure) else self.measure,
            "displacement": self.displacement.as_array().tolist(),
            "draws": self.draws,
            "insertions": self.draws if self.insertions is None else self.insertions,
            "graded_success_lower_quartile": self.low,
        }


def mean_displacement(values: list[Displacement]) -> Displacement:
    """The mean of displacements (the angle's circular mean)."""
    d = np.array([v.as_array() for v in values])
    theta = math.atan2(float(np.sin(d[:, 3]).mean()), float(np.cos(d[:, 3]).mean()))
    m = d[:, :3].mean(0)
    return Displacement(float(m[0]), float(m[1]), float(m[2]), theta)


def expected_outcome(
    sim: Any,
    grasp: Grasp,
    seed: int,
    noise: Any,
    draws: int,
    first_redraw: int,
    at: Pose | None = None,
    robust: str = "mean",
) -> ExpectedOutcome:
    """``grasp``'s insertion (with the true displacement of each draw as its estimate) under
    ``draws`` independent draws (redraws ``first_redraw`` ...) of trial ``seed``'s unknowns, the
    part where the seed places it or at the planar pose ``at``; ``robust``: see :data:`ROBUST`."""
    task, noise = _task_and_noise(sim, noise, robust)
    outs = [sim.insert(grasp, "true", seed, noise, redraw=first_redraw + j, at=at) for j in range(draws)]
    return _outcome(task, outs, draws, robust)


def _task_and_noise(sim: Any, noise: Any, robust: str) -> tuple[Any, Any]:
    if robust not in ROBUST:
        raise InputError(f"verify robust must be one of {', '.join(ROBUST)}, got {robust!r}")
    task = getattr(sim, "task_def", None) or task_of(sim.part)  # a user's assembly: its own
    if robust == "widened":
        noise = widened(get_noise_model(noise, sim.cell) if isinstance(noise, str) else noise)
    return task, noise


def _outcome(task: Any, outs: list[Any], draws: int, robust: str, held: tuple[Any, ...] = ()) -> ExpectedOutcome:
    """The expected outcome of the insertions ``outs`` (``draws`` were asked for: fewer when the
    grasp was dropped early, :func:`verify`), and of ``held``, draws simulated as grasp trials only
    (halving's last grasp): their lifts and displacements count, the graded success and the measure
    are the insertions'."""
    lifted = [o.displacement for o in (*outs, *held) if o.lifted]
    measures = [task.measure(o) for o in outs if o.inserted]
    graded = [task.graded(o) for o in outs]
    return ExpectedOutcome(
        low=float(np.quantile(graded, 0.25)),
        robust=robust,
        graded=float(np.mean(graded)),
        lift_rate=len(lifted) / (len(outs) + len(held)),
        measure=float(np.mean(measures)) if measures else math.inf,
        displacement=mean_displacement(lifted) if lifted else outs[0].displacement,
        draws=len(outs) + len(held),
        insertions=len(outs) if held else None,
    )


def score_bounds(graded: list[float], draws: int, robust: str) -> tuple[float, float]:
    """The least and the most a grasp's first ranking score (the mean graded success; ``quantile``:
    its lower quartile) can reach over ``draws`` draws, given the graded successes of the first
    ones (each draw's is in [0, 1])."""
    rest = draws - len(graded)
    stat = (lambda v: float(np.quantile(v, 0.25))) if robust == "quantile" else (lambda v: float(np.mean(v)))
    return stat([*graded, *[0.0] * rest]), stat([*graded, *[1.0] * rest])


@dataclass(frozen=True)
class Verified:
    """The verification's choice: the position of the grasp in the list it was given, the grasp,
    the displacement its insertion is corrected by, and every grasp's expected outcome (over fewer
    draws for a grasp dropped early: ``outcomes[i].draws``)."""

    choice: int
    grasp: Grasp
    estimate: Displacement
    outcomes: tuple[ExpectedOutcome, ...]
    simulated: int = 0  # insertions simulated in all
    requested: int = 0  # grasps x draws
    grasp_only: int = 0  # draws simulated as grasp trials only (halving's last grasp: its correction)


def verify(
    sim: Any,
    grasps: list[Grasp],
    seed: int,
    noise: Any = "default",
    draws: int = 4,
    first_redraw: int = VERIFY_REDRAW,
    order: list[int] | None = None,
    at: Pose | None = None,
    robust: str = "mean",
    workers: int = 1,
    prune: bool = True,
    predictions: list[Displacement] | None = None,
    schedule: str = "all",
) -> Verified:
    """The best of ``grasps`` by its expected outcome (see the module); ties go to the lowest
    ``order`` (default: the position in ``grasps``, the cascade's order).

    The grasps are simulated in ``order``, each grasp's draws ``workers`` at a time on that many
    simulators (``sim`` and its replicas) in threads (MuJoCo steps without the GIL). With
    ``prune``, a grasp is dropped as soon as its first draws show it cannot win: the most its score
    can reach with every remaining draw a full success is below the least another grasp's can with
    every remaining draw a failure. The choice and its correction are those of simulating every
    draw (a dropped grasp could not have been chosen); only the dropped grasps' outcomes are over
    fewer draws. ``predictions``: each grasp's predicted displacement, which ``robust="observed"``
    falls back to where a draw's view is refused. ``schedule``: see :data:`SCHEDULES`."""
    if not grasps:
        raise ValueError("verify needs at least one grasp")
    if schedule not in SCHEDULES:
        raise InputError(f"verify schedule must be one of {', '.join(SCHEDULES)}, got {schedule!r}")
    if not is_integer_in(workers, 1):
        raise InputError(f"verify workers must be a positive integer, got {workers!r}")
    rank = list(range(len(grasps))) if order is None else order
    task, model_noise = _task_and_noise(sim, noise, robust)
    if robust == "observed" and (predictions is None or len(predictions) != len(grasps)):
        raise InputError("verify robust 'observed' needs each grasp's prediction (the view's fallback)")
    at_once = max(draws, len(grasps)) if schedule == "halving" else draws  # halving's first round: one draw of each grasp
    sims = sim.replicas(min(workers, at_once)) if workers > 1 else [sim]
    runs: dict[int, list[Any]] = {}
    held: dict[int, tuple[Any, ...]] = {}  # draws simulated as grasp trials only (halving's last grasp)
    best_low = -math.inf
    order_checked = sorted(range(len(grasps)), key=lambda i: rank[i])

    def fallback_of(i: int) -> Displacement | None:
        return predictions[i] if robust == "observed" and predictions is not None else None

    if schedule == "halving":  # successive halving: the draws double as the grasps halve, to one
        order_checked = _halve(
            sims, grasps, order_checked, rank, runs, held, (task, seed, model_noise, draws, first_redraw, at, robust), fallback_of
        )
    for i in order_checked:
        outs = runs.get(i, [])
        fallback = fallback_of(i)
        low = score_bounds([task.graded(o) for o in outs], draws, robust)[0]
        while len(outs) < draws:
            batch = [first_redraw + j for j in range(len(outs), min(draws, len(outs) + len(sims)))]
            outs += insert_all(sims, grasps[i], seed, model_noise, batch, at, fallback)
            low, high = score_bounds([task.graded(o) for o in outs], draws, robust)
            if prune and high < best_low:
                break
        best_low = max(best_low, low)
        runs[i] = outs
    outcomes = tuple(_outcome(task, runs[i], draws, robust, held.get(i, ())) for i in range(len(grasps)))
    complete = [i for i in range(len(grasps)) if outcomes[i].draws == draws]
    best = min(complete, key=lambda i: outcomes[i].key(rank[i]))
    simulated = sum(o.draws if o.insertions is None else o.insertions for o in outcomes)
    grasp_only = sum(len(h) for h in held.values())
    return Verified(best, grasps[best], outcomes[best].displacement, outcomes, simulated, draws * len(grasps), grasp_only)


def _halve(
    sims: list[Any],
    grasps: list[Grasp],
    alive: list[int],
    rank: list[int],
    runs: dict[int, list[Any]],
    held: dict[int, tuple[Any, ...]],
    trial: tuple[Any, int, Any, int, int, Pose | None, str],
    fallback_of: Any,
) -> list[int]:
    """Successive halving (:data:`SCHEDULES`) of the grasps ``alive`` (in ``order``), filling
    ``runs`` with each grasp's insertions and ``held`` with the grasp trials of the last one's
    remaining draws (the last grasp left is chosen: those draws only make its correction, the mean
    displacement, which is their grasp trials'; an insertion after them could change nothing).
    ``trial``: the task, seed, noise, draws, first redraw, placement and ranking score. The grasps
    still to be simulated to the end (none once one is left)."""
    task, seed, noise, draws, first_redraw, at, robust = trial
    have = 0
    for i in alive:
        runs[i] = []
    while len(alive) > 1 and have < draws:
        want = min(draws, max(1, 2 * have))
        for j in range(have, want):
            outs_j = insert_each(sims, [(grasps[i], fallback_of(i)) for i in alive], seed, noise, first_redraw + j, at)
            for i, out in zip(alive, outs_j, strict=True):
                runs[i].append(out)
        have = want
        if have < draws:
            best_first = sorted(alive, key=lambda i: _outcome(task, runs[i], draws, robust).key(rank[i]))
            alive = sorted(best_first[: math.ceil(len(alive) / 2)], key=lambda i: rank[i])
    if len(alive) == 1 and runs[alive[0]] and len(runs[alive[0]]) < draws:
        (last,) = alive
        rest = [first_redraw + j for j in range(len(runs[last]), draws)]
        held[last] = tuple(grasp_all(sims, grasps[last], seed, noise, rest, at))
        return []
    return alive


def runners_up_for(k: int, least: int = 5) -> int:
    """The ``PlanConfig.runners_up`` a plan needs for :func:`verified_plan` to check its best ``k``
    (at least ``least``, the default)."""
    return max(least, k - 1)


def verified_plan(
    plan: Plan,
    sim: Any,
    seed: int,
    k: int = 8,
    draws: int = 4,
    noise: Any = "default",
    at: Pose | None = None,
    robust: str = "mean",
    workers: int = 1,
    prune: bool = True,
    schedule: str = "all",
) -> Plan:
    """The ``verified`` variant: ``plan`` (the ``full`` cascade's, with at least ``k - 1``
    runners-up for ``k`` grasps to be checked) with its best ``k`` grasps checked in ``sim`` under
    ``draws`` draws each (trial ``seed``'s placement, or the planar pose ``at`` where the part lies):
    the best by expected outcome, corrected by its draws' mean displacement; the other checked
    grasps follow it as runners-up, best first (those dropped early last). ``workers`` and
    ``prune``, ``schedule``: see :func:`verify`."""
    from asmgrasp import bounds

    for name, value, bound in (("k", k, bounds.VERIFY), ("draws", draws, bounds.VERIFY_DRAWS)):  # the ranges: bounds.py
        if not is_integer_in(value, max(1, bound.lo), bound.hi):
            raise InputError(f"verify {name} must be an integer in [{max(1, bound.lo):g}, {bound.hi:g}], got {value!r}")
    if plan.variant != "full":
        raise InputError(f"verify checks the full cascade's plan, got a {plan.variant!r} plan")
    ranked = [plan.best, *plan.runners_up][:k]
    if len(ranked) < min(k, plan.survivors):
        raise InputError(
            f"verify k = {k} needs a plan with {k - 1} runners-up (PlanConfig(runners_up=runners_up_for({k}))), "
            f"this one has {len(plan.runners_up)}"
        )
    t0 = time.perf_counter()
    predictions = [s.displacement or Displacement.zero() for s in ranked]
    with metered() as meter:  # the trials' CPU time, on whichever threads ran them (a service's cost model)
        v = verify(
            sim,
            [s.grasp for s in ranked],
            seed,
            noise,
            draws,
            at=at,
            robust=robust,
            workers=workers,
            prune=prune,
            predictions=predictions,
            schedule=schedule,
        )
    order = sorted(range(len(ranked)), key=lambda i: (v.outcomes[i].draws < draws, *v.outcomes[i].key(i)))
    timings = {**plan.timings_ms, "verify": (time.perf_counter() - t0) * 1e3, "verify_cpu": meter.cpu_s * 1e3}
    timings["total"] = plan.timings_ms.get("total", 0.0) + timings["verify"]
    checked = {
        "checked": len(ranked),
        "draws": draws,
        "robust": robust,
        "schedule": schedule,
        "cascade_rank": v.choice,
        "simulated": v.simulated,
        "grasp_only": v.grasp_only,
        "outcomes": [{"cascade_rank": i, **v.outcomes[i].to_json()} for i in order],
    }
    return replace(
        plan,
        variant="verified",
        best=ranked[v.choice],
        runners_up=tuple(ranked[i] for i in order[1:]),
        timings_ms=timings,
        corrected=v.estimate,
        verification=checked,
    )
