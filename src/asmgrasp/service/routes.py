"""The service's HTTP routes and its error handlers (bad input 400 without a server path, a full
queue 503, a malformed request 422); each route a thin call into the steps of
:mod:`asmgrasp.service.planning`.

Routes come in registered sets (:class:`RouteSet`, :func:`register_routes`), one function each that
defines its routes on the app, in the order the OpenAPI schema lists them (status, meshes, plans,
the page's); :func:`asmgrasp.service.app.create_app` adds every registered set, and the paths a set
names as ``computing`` are those the work queue refuses at once while it is full. A new route is
one set (docs/layout.md, "How to add a service route"); nothing else names it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from fastapi import FastAPI, Form, HTTPException
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from asmgrasp.errors import AsmgraspError
from asmgrasp.registry import Registry
from asmgrasp.service import budget
from asmgrasp.service.cells import cell_list
from asmgrasp.service.forms import LocatedPlanForm, LocateForm, MeshForm, ObserveForm, PlanForm, TaskForm
from asmgrasp.service.locating import FieldError
from asmgrasp.service.planning import PlanningService
from asmgrasp.service.queue import Busy
from asmgrasp.service.schemas import GeneratedRequest, PartRequest, PlanBody, SimulateRequest
from asmgrasp.service.scrub import scrub
from asmgrasp.service.store import Upload
from asmgrasp.tasks import families

#: The page's files (``GET /`` and ``/static``), shipped in the package.
STATIC = Path(__file__).with_name("static")

#: What a route set is: a function that defines its routes on the app, each a call into the service.
AddRoutes = Callable[[FastAPI, PlanningService], None]


@dataclass(frozen=True)
class RouteSet:
    """Routes of one concern: ``add`` defines them on the app; ``computing``: the paths among them
    that take a slot of the work queue (a ``POST`` to one is refused with 503 at once, before its
    body is read, while the queue is full: :class:`asmgrasp.service.queue.ShedWhenFull`)."""

    name: str
    add: AddRoutes
    computing: tuple[str, ...] = ()


#: Every registered route set, in the order the app adds them (and the OpenAPI schema lists them).
ROUTES: Registry[RouteSet] = Registry("route set")


def register_routes(name: str, computing: tuple[str, ...] = ()) -> Callable[[AddRoutes], AddRoutes]:
    """A decorator: registers the function as the route set ``name`` (``computing``: its paths that
    take a slot of the work queue); returns the function. The app made after it has its routes."""

    def register(add: AddRoutes) -> AddRoutes:
        ROUTES.register(name, RouteSet(name, add, tuple(computing)))
        return add

    return register


def unregister_routes(name: str) -> None:
    """Remove a route set if it is there (a test's toy); an app made before keeps its routes."""
    ROUTES.unregister(name)


def computing_paths() -> tuple[str, ...]:
    """The paths of every registered set that take a slot of the work queue."""
    return tuple(path for routes in ROUTES.values() for path in routes.computing)


def add_routes(app: FastAPI, svc: PlanningService) -> None:
    """The error handlers, then every registered route set in order, each a call into ``svc``."""
    _add_error_handlers(app, svc)
    for routes in ROUTES.values():
        routes.add(app, svc)


def _add_error_handlers(app: FastAPI, svc: PlanningService) -> None:
    """Bad input as 400 (no server path in the message) and malformed requests as 422."""
    known_paths = svc.known_paths

    @app.exception_handler(Busy)
    def _busy(_request: Any, exc: Busy) -> JSONResponse:
        return JSONResponse(status_code=503, content={"detail": exc.message}, headers={"Retry-After": str(exc.retry_after_s)})

    @app.exception_handler(FieldError)
    def _bad_field(_request: Any, exc: FieldError) -> JSONResponse:
        # its message names no server path already (service/locating.py's said), and a bag's topics are kept
        return JSONResponse(status_code=exc.status_code, content={"detail": exc.detail, "field": exc.field, **exc.more})

    @app.exception_handler(AsmgraspError)
    def _bad_input(_request: Any, exc: AsmgraspError) -> JSONResponse:
        return JSONResponse(status_code=400, content={"detail": scrub(str(exc), known_paths)})

    @app.exception_handler(RequestValidationError)
    def _malformed(_request: Any, exc: RequestValidationError) -> JSONResponse:
        # without the offending values: a NaN cannot be written back as JSON
        errors = [
            {"loc": [str(x) for x in e.get("loc", ())], "msg": _message(e), "type": str(e.get("type", ""))} for e in exc.errors()
        ]
        return JSONResponse(status_code=422, content={"detail": errors})


def _message(error: Any) -> str:
    """A 422's message; a field the request does not know named as such (pydantic says "Extra inputs are not permitted")."""
    loc = [str(x) for x in error.get("loc", ())]
    if error.get("type") == "extra_forbidden" and len(loc) > 1:
        return f"unknown field {loc[-1]!r}: this request has no such field (the schema at /openapi.json lists its fields)"
    return str(error.get("msg", ""))


@register_routes("status")
def _add_status_routes(app: FastAPI, svc: PlanningService) -> None:
    """``GET /health`` (with the store's size, the default cell and the networks'), ``GET /models``
    and ``GET /cells``."""
    store, models = svc.store, svc.models

    # async: on the event loop, never behind the queue or the thread pool (the same for /cells, /models, /families)
    @app.get("/health")
    async def health() -> dict[str, Any]:
        meshes, parts = store.counts()
        return {
            "status": "ok",
            "meshes": meshes,
            "parts": parts,
            "store_bytes": store.bytes,
            "max_store_bytes": store.max_bytes,
            "evicted_bytes": store.evicted,
            "cell": svc.cell.summary(),
            "models_cell": models.cell.summary(),
            "queue": svc.queue.status(),
            "simulators": svc.sims.counts(),
        }

    @app.get("/cells")
    async def cells() -> dict[str, Any]:
        return cell_list(svc.cell)

    @app.get("/models")
    async def model_info() -> dict[str, Any]:
        nets = {"gqn": models.gqn, "gdn": models.gdn, **{f"iqn_{k}": v for k, v in models.iqn.items()}}
        return {"source": _models_name(models.source), "networks": {k: v.config.to_json() for k, v in nets.items()}}


def _models_name(source: str) -> str:
    """What ``/models`` says of where the networks came from: never the server's path."""
    from asmgrasp.models.io import is_shipped, shipped_models_dir

    if not source:
        return ""
    if is_shipped(source):
        return "shipped" + ("" if Path(source) == shipped_models_dir() else f" ({Path(source).name})")
    return "the server's models directory"


@register_routes("meshes", computing=("/meshes",))
def _add_mesh_routes(app: FastAPI, svc: PlanningService) -> None:
    """``POST /meshes``: read, check and keep an upload; its id."""

    @app.post("/meshes")
    def upload(form: Annotated[MeshForm, Form(media_type="multipart/form-data")]) -> dict[str, Any]:
        found = svc.read(form.file)
        svc.check(found, form.units)
        return {"mesh_id": svc.keep(found)}


@register_routes("plans", computing=("/plan", "/plan/upload", "/plan/located"))
def _add_plan_routes(app: FastAPI, svc: PlanningService) -> None:
    """``POST /plan`` (a kept mesh, by id), ``POST /plan/upload`` (the mesh and the request's
    fields as form data, in one request: :class:`asmgrasp.service.forms.PlanForm`) and ``POST
    /plan/located`` (the same, the part where a camera's depth image shows it:
    :class:`asmgrasp.service.forms.LocatedPlanForm`)."""

    @app.post("/plan")
    def plan(req: PlanBody) -> dict[str, Any]:
        return svc.plan(svc.mesh(req.mesh_id), req)

    @app.post("/plan/upload")
    def plan_upload(form: Annotated[PlanForm, Form(media_type="multipart/form-data")]) -> dict[str, Any]:
        found = svc.read(form.file)
        return svc.plan(found, form.request(svc.keep(found)))  # the form's fields checked once, as /plan's

    @app.post("/plan/located")
    def plan_located(form: Annotated[LocatedPlanForm, Form(media_type="multipart/form-data")]) -> dict[str, Any]:
        from asmgrasp.service import locating

        found = svc.read(form.file)
        req = form.request(svc.keep(found))
        camera_pose = locating.camera_pose(form.camera_pose)
        mesh = locating.Given(found.data, found.suffix, found.name)
        given = locating.scene_uploads(form, mesh, req.units, svc.max_upload_bytes)
        return svc.plan_located(found, req, given, camera_pose)


@register_routes("locate", computing=("/locate",))
def _add_locate_routes(app: FastAPI, svc: PlanningService) -> None:
    """``POST /locate``: a known part's pose in an uploaded depth image, and what the page draws of it."""

    @app.post("/locate")
    def locate(form: Annotated[LocateForm, Form(media_type="multipart/form-data")]) -> dict[str, Any]:
        from asmgrasp.service import locating

        limit = svc.max_upload_bytes
        mesh = locating.upload(form.mesh, "mesh", limit, locating.MESH_SUFFIXES)
        seen = svc.locate(locating.scene_uploads(form, mesh, form.units, limit))
        return locating.answer(seen)


@register_routes("observe", computing=("/observe",))
def _add_observe_routes(app: FastAPI, svc: PlanningService) -> None:
    """``POST /observe``: the in-hand view from an uploaded depth image of the held part, and the
    plan's insertion corrected by it (``asmgrasp observe``'s answer: :mod:`asmgrasp.service.observing`)."""

    @app.post("/observe")
    def observe(form: Annotated[ObserveForm, Form(media_type="multipart/form-data")]) -> dict[str, Any]:
        from asmgrasp.service import observing

        return observing.observe(svc, form)


@register_routes("page", computing=("/meshes/generated", "/plan/view", "/simulate", "/tasks"))
def _add_page_routes(app: FastAPI, svc: PlanningService) -> None:
    """The page (``GET /`` and its files under ``/static``: not in the schema) and what it asks
    besides: ``GET /families``, ``POST /meshes/generated`` (a generated part's mesh, kept as an
    upload), ``POST /plan/view`` (a plan with its scene and picture) and ``POST /simulate``."""
    from fastapi.responses import FileResponse
    from fastapi.staticfiles import StaticFiles

    @app.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/families")
    async def family_names() -> dict[str, Any]:
        from asmgrasp.parts import FAMILIES as GENERATED

        return {"families": list(families()), "generated": [f for f in families() if f in GENERATED]}

    @app.post("/meshes/generated")
    def generated(req: GeneratedRequest) -> dict[str, Any]:
        from asmgrasp.service import view

        with svc.queue.slot(budget.GENERATE_S, "the generated part"):
            data, name, frame = view.generated_mesh(req.family, req.index, req.seed)
        mesh_id = svc.keep(Upload(data, ".stl", f"{name}.stl"))  # valid by construction: not checked again
        return {"mesh_id": mesh_id, "name": name, "units": "m", "insertion_frame": frame}

    @app.post("/plan/view")
    def plan_view(req: PlanBody) -> dict[str, Any]:
        return svc.view(svc.mesh(req.mesh_id), req)

    @app.post("/simulate")
    def simulate(req: SimulateRequest) -> dict[str, Any]:
        return svc.simulate(svc.mesh(req.mesh_id), req)

    @app.post("/tasks")
    def make_task(form: Annotated[TaskForm, Form(media_type="multipart/form-data")]) -> dict[str, Any]:
        """A user's assembly: the fixture mesh uploaded here, the part a kept mesh (``mesh_id``, read as
        ``/plan`` reads it); its ``task_id`` goes into ``/plan``, ``/plan/view`` and ``/simulate``."""
        fixture = svc.read(form.file)
        frame = form.insertion_frame
        try:
            part_frame = None if frame.strip() == "auto" else [float(v) for v in frame.split(",")]
            req = PartRequest(
                mesh_id=form.mesh_id, family=form.family, units=form.units, insertion_frame=part_frame, decompose=form.decompose
            )
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        how = {k: getattr(form, k) for k in ("frame", "fixture_units", "hold", "feature", "near", "axis")}
        return svc.make_task(fixture, req, how)
