"""What a plan request computes on one of the service's planning threads
(:class:`asmgrasp.service.planning.PlanningService` holds the queue's slot): the plan through the
library's one door, verified on as many threads as the queue lends, and the robot's poses."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import TYPE_CHECKING, Any

from asmgrasp.cell import Cell
from asmgrasp.errors import AsmgraspError, InputError
from asmgrasp.service.schemas import PlanRequest
from asmgrasp.service.scrub import scrub
from asmgrasp.service.sims import Simulators

if TYPE_CHECKING:
    from asmgrasp.planner.run import Planned


def plan_on_thread(
    models: Any,
    part: Any,
    cell: Cell,
    req: PlanRequest,
    pose: Any,
    task: Any,
    sims: Simulators,
    key: Any,
    located: Any = None,
    lend: Callable[[int], AbstractContextManager[int]] | None = None,
) -> Planned:
    """``req``'s plan for ``part`` lying at ``pose`` in ``cell`` (or, ``located``, where a camera saw
    it: :func:`asmgrasp.api.plan_located`), through the library's one door (:func:`asmgrasp.api.plan`);
    with ``req.verify`` its best grasps checked in simulation, inserted into the family's fixture or
    the user's assembly ``task``, on a simulator kept for the part (``sims``, by ``key``) or built
    now. A slot of the queue is one core: the cascade runs on one thread, and the verification on
    one more per slot the queue lends it (``lend(most)``: :meth:`WorkQueue.spare`, those that no
    request holds or waits for; none: one thread). The budget measures its trials' CPU time."""
    from dataclasses import replace

    from asmgrasp import api

    options = replace(req.options(), verify_workers=1)

    def planned(**more: Any) -> Planned:
        fields = {"cell": cell, "seed": req.seed, "task": task, "options": options, **more}
        if located is None:
            return api.plan(part, models, pose=pose, **fields)
        found, camera_pose, offset = located
        return api.plan_located(part, found, camera_pose, models, mesh_offset=offset, **fields)

    if not req.verify:
        return planned()
    with sims.borrow(key, builder(part, cell, task)) as sim, (lend or _none_lent)(max(0, (os.cpu_count() or 1) - 1)) as extra:
        return planned(simulator=sim, options=replace(options, verify_workers=1 + extra))


@contextmanager
def _none_lent(most: int) -> Iterator[int]:
    """No slot lent (a plan outside the queue)."""
    yield 0


def tcp_of(tcp: Any) -> Any:
    """The request's flange-to-TCP transform checked (:func:`asmgrasp.planner.robot.check_tcp`): a
    400 naming ``tcp`` where it is not a rotation or puts the TCP over a metre away."""
    if tcp is None:
        return None
    from asmgrasp.planner.robot import check_tcp
    from asmgrasp.service.locating import FieldError

    try:
        return check_tcp(tcp, "tcp")
    except InputError as exc:
        raise FieldError(400, "tcp", str(exc)) from None


def robot_poses(planned: Planned, cell: Cell, tcp: Any, task: Any) -> dict[str, Any]:
    """``robot``: the plan's poses in the robot's base frame (:func:`asmgrasp.api.robot_poses`, as
    ``plan --json`` gives them); where its execution in simulation refuses, ``robot`` is null and
    ``robot_refused`` says why (the plan stands)."""
    from asmgrasp import api

    try:
        return {"robot": api.robot_poses(planned, cell=cell, tcp=tcp, task=task)}
    except AsmgraspError as exc:
        return {"robot": None, "robot_refused": scrub(str(exc))}


def builder(part: Any, cell: Cell, task: Any) -> Callable[[], Any]:
    def build() -> Any:
        from asmgrasp.sim.insert import InsertionSimulator

        return InsertionSimulator(part, cell=cell, task=task)

    return build
