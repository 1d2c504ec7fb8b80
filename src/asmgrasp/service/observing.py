"""The in-hand view from an uploaded depth image (``POST /observe``): ``asmgrasp observe`` on
uploads. The plan's JSON (what ``POST /plan`` answered, or ``plan --json`` printed), the part's
mesh with the fields the plan read it with, the in-hand camera's depth image and camera (read as
``/locate`` reads them: :func:`asmgrasp.service.locating.upload`, the same readers, the same
one-line refusals naming the field), the camera's pose and the hand's; the answer is
``observe --json``'s (:meth:`asmgrasp.planner.observe_image.ImageObservation.to_json`).

The part is read from the uploaded mesh, never from the plan's ``inputs`` (a client's plan names
files on its own machine: the server opens none of them); the plan is checked to be that part's
(its ``insertion_frame``, and its ``inputs.digest`` where it records one) and that cell's (its
``cell.digest``). The uploads are written to a temporary directory the server names, removed after;
nothing else is written. The work (the image's points, the registration, the insertion executed
again in simulation) takes a slot of the work queue, within the budget (:func:`observe_cost`).
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.errors import InputError
from asmgrasp.service import budget
from asmgrasp.service.locating import FieldError, Given, camera_given, camera_pose, refused, said, upload

#: Reading a real image's points, keeping the part's and registering its mesh (s of one core):
#: 0.3-0.5 s measured (docs/inhand.md, "From a real in-hand camera"), rounded up.
OBSERVE_S = 0.6
#: The most a plan's JSON may be (bytes): ``plan --json`` writes tens of kB (its file reader's bound).
MAX_PLAN_BYTES = 16 * 1024 * 1024
#: How near the plan's insertion frame must be to the part's for the plan to be that part's (m, rad).
SAME_FRAME = 1e-6


@dataclass(frozen=True)
class ObserveUploads:
    """An observe request's uploads and fields: the plan's JSON, the depth image, the camera (an
    upload or its text), the camera's and the hand's poses (base frame), the depth scale and the
    bag's topic."""

    plan: Given
    depth: Given
    camera: Given | str | None
    camera_pose: Any
    hand_pose: Any
    depth_scale: float | None = None
    topic: str | None = None

    def nbytes(self) -> int:
        return sum(len(f.data) for f in (self.plan, self.depth, self.camera) if isinstance(f, Given))


def observe_uploads(form: Any, limit: int) -> ObserveUploads:
    """The uploads of :class:`asmgrasp.service.forms.ObserveForm`, each within ``limit`` bytes, and
    its poses checked (a 400 naming ``camera_pose`` or ``hand_pose``)."""
    if isinstance(form.plan, str):
        if not form.plan.strip():
            raise FieldError(400, "plan", "plan is empty; expected the JSON a plan answered (POST /plan, plan --json)")
        data = form.plan.encode()
        if len(data) > min(limit, MAX_PLAN_BYTES):
            raise FieldError(413, "plan", f"plan is over the upload limit of {min(limit, MAX_PLAN_BYTES)} bytes")
        plan = Given(data, ".json", "plan")
    else:
        plan = upload(form.plan, "plan", min(limit, MAX_PLAN_BYTES))
    return ObserveUploads(
        plan=plan,
        depth=upload(form.depth, "depth", limit),
        camera=camera_given(form.camera, limit),
        camera_pose=camera_pose(form.camera_pose),
        hand_pose=None if form.hand_pose is None else camera_pose(form.hand_pose, "hand_pose"),
        depth_scale=form.depth_scale,
        topic=form.topic,
    )


def _not_finite(word: str) -> None:
    raise ValueError(word)


def read_plan(given: Given) -> dict[str, Any]:
    """The plan's JSON object (the last line of ``plan --json``'s output, or the whole text, as
    :func:`asmgrasp.planner.plan_record.read_plan_file` reads a file); a 400 naming ``plan`` where
    it is not JSON, holds NaN or infinity, or is not an object."""
    expected = "expected the JSON a plan answered (POST /plan) or asmgrasp plan --json printed"
    try:
        lines = [line for line in given.data.decode("utf-8").splitlines() if line.strip()]
        last = len(lines) > 1 and lines[-1].lstrip().startswith("{")
        data = json.loads(lines[-1] if last else "\n".join(lines), parse_constant=_not_finite)
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise FieldError(400, "plan", f"plan {given.name!r} is not JSON of finite numbers; {expected}") from None
    if not isinstance(data, dict):
        raise FieldError(400, "plan", f"plan {given.name!r} holds a {type(data).__name__}; {expected}")
    return data


def plan_of(plan: dict[str, Any], part: Any, cell: Any, task: Any, task_id: str | None, known: dict[str, str]) -> Any:
    """``plan`` read back (:func:`asmgrasp.planner.plan_record.plan_record`) for the uploaded
    ``part`` in ``cell`` and ``task``, never reloading what its ``inputs`` name; a 400 naming the
    field where the plan is not one, or was made for another part (``plan``), another cell
    (``cell``) or a user's assembly this request does not name (``task_id``)."""
    from asmgrasp.planner.plan_record import part_digest, plan_record

    recorded = plan.get("inputs")
    inputs: dict[str, Any] = recorded if isinstance(recorded, dict) else {}
    made_in = plan.get("cell")
    if isinstance(made_in, dict) and made_in.get("digest") not in (None, cell.digest()):
        raise FieldError(
            400,
            "cell",
            f"the plan was made in the cell {str(made_in.get('name'))[:80]!r}, not this request's {cell.name!r} (their "
            "digests differ): give the plan's cell as cell (a preset) or cell_toml",
        )
    if inputs.get("task") and task_id is None:
        raise FieldError(400, "task_id", "the plan was made for a user's assembly: give its task_id (POST /tasks)")
    if inputs.get("digest") is not None and inputs["digest"] != part_digest(part):
        raise FieldError(
            400, "plan", "the plan was made for another part: the part it records (its digest) is not the uploaded mesh's"
        )
    _same_frame(plan.get("insertion_frame"), part)
    if plan.get("robot") is None and isinstance(plan.get("robot_refused"), str):
        why = said(plan["robot_refused"][:300], known)
        raise FieldError(400, "plan", f"the plan has no robot poses to observe (its execution was refused: {why})")
    kept = {k: v for k, v in plan.items() if k != "inputs"}  # what it names on the client's machine is not opened here
    try:
        return plan_record(kept, part=part, cell=cell, task=task)
    except InputError as exc:
        raise FieldError(400, "plan", said(str(exc), known)) from None


def _same_frame(frame: Any, part: Any) -> None:
    """The plan's ``insertion_frame`` is the part's (a plan of another part, or of this mesh read
    with another insertion frame, is refused naming ``plan``)."""
    if not isinstance(frame, dict):
        return
    try:
        position = np.asarray(frame["position"], dtype=np.float64)
        yaw = float(frame["yaw"])
    except (KeyError, TypeError, ValueError):
        raise FieldError(400, "plan", "the plan's insertion_frame is malformed: expected its position and yaw") from None
    chosen = part.insertion_frame
    moved = float(np.max(np.abs(position - np.asarray(chosen.position)))) if position.shape == (3,) else math.inf
    turned = abs(math.remainder(yaw - chosen.yaw, 2 * math.pi))
    if not (moved <= SAME_FRAME and turned <= SAME_FRAME):
        raise FieldError(
            400,
            "plan",
            "the plan was made for another part or insertion frame: its insertion_frame is not the uploaded mesh's as "
            "this request reads it (family, units, insertion_frame)",
        )


def observe_cost(nbytes: int, pieces: int, trial_s: float) -> budget.Cost:
    """``/observe``'s cost: its uploads of ``nbytes`` read, the part registered in the image
    (:data:`OBSERVE_S`) and the insertion executed again in simulation (a build and one trial)."""
    again = budget.robot_s(pieces, trial_s)
    return budget.Cost(
        budget.parse_s(nbytes) + OBSERVE_S + again,
        "depth",
        f"reading {nbytes / 2**20:.1f} MiB of uploads, registering the held part (about {OBSERVE_S:g} s) and executing "
        f"the insertion again in simulation (about {again:.2f} s)",
        lambda _budget: "observe it on the command line (asmgrasp observe)",
    )


def observed(record: Any, given: ObserveUploads, known: dict[str, str]) -> Any:
    """The in-hand view of ``record``'s plan from ``given``'s image (in a temporary directory the
    server names, removed after): an :class:`asmgrasp.planner.observe_image.ImageObservation`; a
    :class:`FieldError` naming the field where a reader refuses it, or ``depth`` where no point of
    the image is the part's."""
    from asmgrasp.planner.observe_image import observe_record, read_image

    with tempfile.TemporaryDirectory(prefix="asmgrasp_observe_") as tmp:
        where = Path(tmp)
        files = {k: f for k, f in (("depth", given.depth), ("camera", given.camera)) if isinstance(f, Given)}
        paths = {k: where / f"{k}{f.suffix}" for k, f in files.items()}
        for k, path in paths.items():
            path.write_bytes(files[k].data)
        names = {str(p): files[k].name for k, p in paths.items()} | {tmp: "the upload"} | known
        camera = str(paths["camera"]) if "camera" in paths else given.camera if isinstance(given.camera, str) else None
        try:
            image, cam, _ = read_image(str(paths["depth"]), camera, given.depth_scale, given.topic)
        except InputError as exc:
            raise refused(str(exc), {k: str(p) for k, p in paths.items()}, names, given) from None
    try:
        return observe_record(record, image, cam, given.camera_pose, given.hand_pose)
    except InputError as exc:  # no point of the image is the part's
        raise FieldError(400, "depth", said(str(exc), known)) from None


def observe(svc: Any, form: Any) -> dict[str, Any]:
    """``POST /observe`` (:class:`asmgrasp.service.planning.PlanningService` ``svc``,
    :class:`asmgrasp.service.forms.ObserveForm` ``form``): the uploads read and the poses checked
    first, then the part read from its mesh (kept as ``/plan/upload`` keeps it), the plan checked
    to be its, and the view in a slot of the queue on the planning thread; ``observe --json``'s answer."""
    given = observe_uploads(form, svc.max_upload_bytes)
    plan = read_plan(given.plan)
    found = svc.read(form.file)
    req = form.request(svc.keep(found))  # the part's fields checked as /plan checks them
    cell = svc.cell_of(req)
    part = svc.part(found, req)
    record = plan_of(plan, part, cell, svc.task_of(req, part), req.task_id, svc.known_paths)
    key = (req.mesh_id, *req.part_key(), req.task_id)
    cost = observe_cost(given.nbytes(), len(part.pieces), svc.costs.trial_s(key, len(part.pieces)))
    with svc.queue.slot(cost.within(svc.queue.budget_s), "the in-hand view"):
        try:
            seen = svc.planning.submit(observed, record, given, svc.known_paths).result()
        finally:
            svc.collect()
    return dict(seen.to_json())
