"""The service's state and the steps of a request (:class:`PlanningService`, what the routes share): read,
check and keep an upload, parse a part from it (in a temporary file the server names), plan (and
verify the plan in simulation), draw the page's view, simulate an insertion and make a user's
assembly; each computing step in a slot of the work queue, within its budget."""

from __future__ import annotations

import gc
import hashlib
import os
import re
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import HTTPException, UploadFile

from asmgrasp.cell import Cell, get_cell
from asmgrasp.errors import AsmgraspError, InputError
from asmgrasp.planner import verify_runs
from asmgrasp.service import budget
from asmgrasp.service.cells import cell_from_toml
from asmgrasp.service.forms import refuse_orphans
from asmgrasp.service.networks import Networks
from asmgrasp.service.plan_thread import plan_on_thread, robot_poses, tcp_of
from asmgrasp.service.queue import WorkQueue, computing_thread
from asmgrasp.service.schemas import PartRequest, PlanRequest, SimulateRequest
from asmgrasp.service.scrub import client_name, scrub
from asmgrasp.service.sims import Simulators
from asmgrasp.service.store import UPLOAD_OVERHEAD, Store, Upload, libc_trim, nbytes
from asmgrasp.service.tasks import TaskStore

if TYPE_CHECKING:  # the planner (torch) is imported where a plan is made
    from asmgrasp.planner.run import Planned
    from asmgrasp.service.locating import SceneUploads, Seen

#: Where a camera saw the part (``/plan/located``): the locator's answer, the camera's pose in the
#: robot base frame and the mesh file's offset to the part frame.
Located = tuple[Any, Any, Any]

SUFFIXES = (".stl", ".obj", ".ply")
#: The most triangles an uploaded mesh may have (``serve --max-faces``): a mesh of 300,000 imports in
#: about ten seconds of one core; one of 2 million took 81 s and 2.3 GB.
MAX_FACES = 300_000


class PlanningService:
    """What the routes share: the models, the default cell, the store, the planning threads, and the
    steps of a request."""

    def __init__(
        self, models: Any, max_upload_bytes: int, max_store_bytes: int, cell: Cell, max_faces: int, queue: WorkQueue
    ) -> None:
        self.models = models
        self.networks = Networks(models)  # a request's cell's own shipped networks, where it has them
        self.queue, self.costs = queue, budget.TrialCosts()  # every computing step takes a slot of the queue
        self.sims = Simulators()  # compiled simulators kept per part between requests
        self.max_faces = max_faces
        self.cell = cell
        self.max_upload_bytes = max_upload_bytes
        self.max_store_bytes = max_store_bytes
        # what is alive now (the models, the libraries) lives as long as the process: out of the collector's
        # sight, the full collection after each parse (below) takes milliseconds rather than a tenth of a second
        gc.collect()
        gc.freeze()
        self.store = Store(max_store_bytes)
        self.tasks = TaskStore()
        self.trim = libc_trim()
        self.known_paths = {str(models.source): "the server's models"} if models.source else {}
        # the networks run on a few threads of their own (one per slot of the queue): requests queue there,
        # not on the event loop, and only those threads ever hold PyTorch's per-thread memory
        self.planning = ThreadPoolExecutor(queue.max_in_flight, thread_name_prefix="plan", initializer=computing_thread)
        verify_runs.threads(initializer=computing_thread)  # the verification's simulators: as nice as the planning

    def parse(self, upload: Upload, *args: Any, **kwargs: Any) -> Any:
        with self.queue.slot(budget.parse_s(len(upload.data)), "reading the mesh"):
            try:
                return _part_from(upload.data, upload.suffix, *args, max_faces=self.max_faces, **kwargs)
            except _Refused as exc:  # the message names the temporary file: name the upload instead
                names = {exc.path: upload.name, Path(exc.path).name: upload.name, **self.known_paths}
                raise HTTPException(400, scrub(exc.message, names)) from None
            finally:
                self.collect()

    def check(self, upload: Upload, units: str) -> None:
        # that it can be a part (closed, sane size) is all an upload is checked for: slicing is quick,
        # CoACD (seconds) waits for a /plan that asks for it
        self.parse(upload, "shape", [0.0, 0.0, 0.0], units, decompose="slice")

    def read(self, file: UploadFile) -> Upload:
        name = client_name(file.filename)
        suffix = Path(name).suffix.lower()
        if suffix not in SUFFIXES:
            raise HTTPException(400, f"a mesh must be .stl, .obj or .ply, got {name!r}")
        limit = max(0, min(self.max_upload_bytes, self.max_store_bytes - UPLOAD_OVERHEAD))
        data = file.file.read(limit + 1)
        if len(data) > self.max_upload_bytes:
            raise HTTPException(413, f"upload over the limit of {self.max_upload_bytes} bytes")
        if len(data) > limit:
            raise HTTPException(
                413,
                f"upload bigger than the server's whole mesh store ({self.max_store_bytes} bytes, asmgrasp serve"
                " --max-store-mb): it could not be kept",
            )
        if not data:
            raise HTTPException(400, "the upload is empty")
        return Upload(data, suffix, name)

    def collect(self) -> None:
        # a parse leaves cyclic garbage, the loader's trimesh meshes, holding arrays of about ten
        # times the upload's size, which only a full collection frees and which Python (the models'
        # objects long-lived) runs rarely; and what is freed, or evicted from the store, glibc keeps
        # in its heaps, fragmented among the uploads that stay: collect, and hand it back
        # (about 30 ms and 1 ms with the shipped models, beside a parse's hundreds)
        gc.collect()
        self.trim()

    def mesh(self, mesh_id: str) -> Upload:
        """The kept upload ``mesh_id``; a 404 asking for it again where it is not kept."""
        found = self.store.mesh(mesh_id)
        if found is None:
            raise HTTPException(
                404,
                f"no mesh {mesh_id!r}: upload it to /meshes (again, if it was uploaded before: the server keeps"
                f" the most recently used meshes, up to {self.store.max_bytes} bytes)",
            )
        return found

    def keep(self, upload: Upload) -> str:
        key = hashlib.sha256(upload.data).hexdigest()
        self.store.put_mesh(key, upload)
        return key

    def part(self, upload: Upload, req: PartRequest) -> Any:
        """The part ``req`` names, parsed from ``upload`` (or kept from an earlier request)."""
        key = req.part_key()
        part = self.store.part(req.mesh_id, key)
        if part is None:
            part = self.parse(upload, *key)
            self.store.put_part(req.mesh_id, key, part, nbytes(part))
        return part

    def task_of(self, req: PartRequest, part: Any) -> Any:
        """The user's assembly ``req.task_id`` names (None: the family's task); a 404 where it is not kept."""
        if req.task_id is None:
            return None
        task = self.tasks.get(req.task_id)
        if task is None:
            raise HTTPException(
                404, f"no task {req.task_id!r}: make it with POST /tasks (again: the server keeps the latest tasks)"
            )
        if task.family != part.family:
            raise HTTPException(400, f"task {req.task_id!r} assembles {task.family}s; the part is a {part.family}")
        if not task.made_for(part):  # its seat is that part's: the same mesh, read with the same insertion frame
            raise HTTPException(
                400, f"task {req.task_id!r} was made for another part or insertion frame: POST /tasks with this request's part"
            )
        return task

    def cell_of(self, req: PartRequest) -> Cell:
        """The cell ``req`` names: a preset, a TOML cell file's text, or (neither) the server's default."""
        if req.cell is not None:
            return get_cell(req.cell)
        if req.cell_toml is not None:
            return cell_from_toml(req.cell_toml)
        return self.cell

    def planned(self, upload: Upload, req: PlanRequest, located: Located | None = None) -> tuple[Planned, dict[str, Any]]:
        """The plan of ``req`` for the uploaded part, with what it was planned from (the cell first:
        a bad cell file is refused before the mesh is parsed), and its robot poses (``robot``: the
        plan executed once in simulation, :func:`asmgrasp.api.robot_poses`, with ``req.tcp``). The
        planning sequence is the library's (:func:`asmgrasp.planner.run.plan_part`; with
        ``located``, :func:`asmgrasp.api.plan_located` on where a camera saw the part), run on the
        planning thread; networks trained for another gripper are refused (400, the library's line
        naming both grippers, with the request's field for the CLI's flag) unless
        ``req.allow_other_gripper``."""
        from asmgrasp.types import Pose

        refuse_orphans(req)  # verify_draws without verify: a 422 naming it
        cell = self.cell_of(req)
        tcp = tcp_of(req.tcp)
        part = self.part(upload, req)
        key = (req.mesh_id, *req.part_key(), req.task_id)  # the trial's cost: the part's, in its fixture
        trial_s = self.costs.trial_s(key, len(part.pieces))
        robot_s = budget.robot_s(len(part.pieces), trial_s)
        cost = budget.plan_cost(req.candidates, req.verify, req.verify_draws, len(part.pieces), trial_s, robot_s)
        seconds = cost.within(self.queue.budget_s)  # over it: 422, before anything is built
        pose = Pose.planar(req.pose[0], req.pose[1], req.pose[2])
        with self.queue.slot(seconds, "the plan") as job:
            task = self.task_of(req, part)
            models = self.networks.for_cell(cell)
            self.known_paths.setdefault(str(models.source), "the server's models")
            run = (plan_on_thread, models, part, cell, req, pose, task if req.verify else None, self.sims, (*key, cell.digest()))
            lend = partial(self.queue.spare, job)
            try:
                planned, cpu_s = self.planning.submit(budget.cpu_timed, *run, located, lend).result()
            except AsmgraspError as exc:
                message = str(exc).replace("--allow-other-gripper", "allow_other_gripper: true")
                raise HTTPException(400, scrub(message, self.known_paths)) from None
            if req.verify:
                checked = planned.plan.verification or {}  # the trials simulated: a grasp that cannot win is dropped early
                trials = checked.get("simulated", int(checked.get("checked", 0)) * int(checked.get("draws", 0)))
                timings = planned.plan.timings_ms  # the trials' CPU time, on whichever threads ran them
                cascade_s = (timings.get("total", 0.0) - timings.get("verify", 0.0)) / 1e3
                trials_s = timings["verify_cpu"] / 1e3 if "verify_cpu" in timings else max(cpu_s - cascade_s, 0.0)
                self.costs.record(key, trials_s, int(trials))
            robot = self.planning.submit(robot_poses, planned, cell, tcp, task).result()
        return planned, robot

    def plan(self, upload: Upload, req: PlanRequest) -> dict[str, Any]:
        planned, robot = self.planned(upload, req)
        return {**planned.to_json(), **robot}

    def view(self, upload: Upload, req: PlanRequest) -> dict[str, Any]:
        """The plan (``plan``'s answer) with what the page draws: the scene and the picture."""
        from asmgrasp.service import view

        planned, robot = self.planned(upload, req)
        part, depth, pose, plan, cell = planned.part, planned.depth, planned.pose, planned.plan, planned.planner.cell
        t0 = time.perf_counter()
        shown, legend = view.picture(part, depth, pose, plan, cell)
        drawn = {"scene": view.scene(part, pose, plan, cell), "picture": shown, "picture_legend": legend}
        answer = {**planned.to_json(), **robot}
        answer["timings_ms"] = {**answer["timings_ms"], "view": (time.perf_counter() - t0) * 1e3}
        return {**answer, **drawn, "part": {"name": part.name, "family": part.family, "size": part.size.tolist()}}

    def locate(self, given: SceneUploads) -> Seen:
        """The part located in the uploaded scene (:mod:`asmgrasp.service.locating`), in a slot of
        the queue, on the planning thread."""
        from asmgrasp.service import locating

        cost = budget.locate_cost(given.nbytes())
        with self.queue.slot(cost.within(self.queue.budget_s), "locating the part"):
            try:
                return self.planning.submit(locating.locate, given, self.max_faces, self.known_paths).result()
            finally:
                self.collect()

    def plan_located(self, upload: Upload, req: PlanRequest, given: SceneUploads, camera_pose: Any) -> dict[str, Any]:
        """``POST /plan/located``: the part located in the scene, its pose on the table through the
        camera's pose in the robot base frame and the cell's frames (refused, naming the field,
        where it is not trusted or does not lie on its bottom face), then planned there; the plan's
        answer with ``located`` (the locator's answer and ``table_pose``)."""
        from asmgrasp.planner.located import part_offset, table_pose_of
        from asmgrasp.service.locating import FieldError, said

        cell = self.cell_of(req)
        tcp_of(req.tcp)  # refused before the locating
        seen = self.locate(given)
        found = seen.found
        told = {"located": found.to_json()}
        if not found.trusted or found.pose is None:
            why = f"the part was not located where it can be trusted in {given.depth.name!r}: {found.reason}"
            raise FieldError(400, "depth", why, told)
        offset = part_offset(seen.scene.mesh.vertices)
        try:
            at = table_pose_of(found.pose, camera_pose, cell.frames, offset, symmetry=found.symmetry)  # as plan --depth
        except InputError as exc:
            raise FieldError(400, "camera_pose", said(str(exc), self.known_paths), told) from None
        planned, robot = self.planned(upload, req, (found, camera_pose, offset))
        table = {"x": at.position[0], "y": at.position[1], "yaw": at.yaw}
        return {**planned.to_json(), **robot, "located": {**told["located"], "table_pose": table}}

    def simulate(self, upload: Upload, req: SimulateRequest) -> dict[str, Any]:
        from asmgrasp.service import view
        from asmgrasp.types import Displacement, Grasp

        cell = self.cell_of(req)
        part = self.part(upload, req)
        grasp, estimate = Grasp(*req.grasp), Displacement(*req.estimate)
        task = view.searched(self.task_of(req, part), part, req.search)
        key = (req.mesh_id, *req.part_key(), req.task_id)
        view_s = self.costs.view_s(key) if req.observe else None
        cost = budget.simulate_cost(len(part.pieces), self.costs.trial_s(key, len(part.pieces)), view_s)
        with self.queue.slot(cost.within(self.queue.budget_s), "the simulation"):
            # a search makes another simulator; without one, the plans' own (their verification borrows it)
            sims = (self.sims, (*key, cell.digest()) if req.search is None else (*key, cell.digest(), req.search))
            run = (view.simulate, part, grasp, estimate, req.pose, req.seed, cell, task, sims, req.observe)
            answer, cpu_s = self.planning.submit(budget.cpu_timed, *run).result()
        seen_s = answer.get("observed", {}).get("view_ms", 0.0) / 1e3  # the in-hand view's, not the trial's
        self.costs.record(key, max(cpu_s - seen_s, 0.0), 1)  # the build too: a trial's cost is what a trial asks
        self.costs.record_view(key, seen_s)
        return dict(answer)

    def make_task(self, fixture: Upload, req: PartRequest, how: dict[str, Any]) -> dict[str, Any]:
        """``POST /tasks``: the task of the part ``req`` names in the ``fixture`` mesh, as the form's
        ``how`` asks (``frame``, ``fixture_units``, ``hold``, ``feature``, ``near``, ``axis``: ``tasks import``'s), kept."""
        from asmgrasp.service import tasks

        part = self.part(self.mesh(req.mesh_id), req)
        key = tasks.task_id(fixture.data, req.part_key(), req.mesh_id, tuple(how[k] for k in sorted(how)))
        try:
            with self.queue.slot(budget.parse_s(len(fixture.data)), "reading the fixture"):
                task, spec = tasks.import_upload(fixture.data, fixture.suffix, part, self.max_faces, **how)
        except AsmgraspError as exc:  # the message names the temporary file: name the upload instead
            text = re.sub(r"'?/[^ ']*asmgrasp_fixture_[^ ']*'?", repr(fixture.name), str(exc))
            raise HTTPException(400, scrub(text, {**self.known_paths})) from None
        finally:
            self.collect()
        self.tasks.put(key, task)
        return tasks.answer(key, task, spec, part)


class _Refused(Exception):
    """The loader refused the mesh at ``path`` (a temporary file) with ``message``."""

    def __init__(self, message: str, path: str) -> None:
        super().__init__(message)
        self.message, self.path = message, path


def _part_from(
    data: bytes,
    suffix: str,
    family: str,
    frame: tuple[float, ...] | list[float] | str,
    units: str,
    decompose: str = "auto",
    bore_mm: float | None = None,
    *,
    max_faces: int = MAX_FACES,
) -> Any:
    from asmgrasp.cad import load_mesh_part

    fd, name = tempfile.mkstemp(suffix=suffix, prefix="asmgrasp_mesh_")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        bore = None if bore_mm is None else bore_mm * 1e-3
        digest = hashlib.sha256(data).hexdigest()[:12]
        where = frame if isinstance(frame, str) else tuple(frame)
        try:
            part, _ = load_mesh_part(
                name, family, where, units, bore=bore, decompose=decompose, name=f"mesh_{digest}", max_faces=max_faces
            )
        except AsmgraspError as exc:
            raise _Refused(str(exc), name) from None
        return part
    finally:
        Path(name).unlink(missing_ok=True)
