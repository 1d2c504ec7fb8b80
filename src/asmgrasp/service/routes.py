"""The service's HTTP routes, in the order the OpenAPI schema lists them (status, meshes, plans,
the page's), and its error handlers (bad input 400 without a server path, a full queue 503, a
malformed request 422); each route a thin call into the steps of :mod:`asmgrasp.service.planning`."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from fastapi import FastAPI, File, Form, HTTPException, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from asmgrasp.errors import AsmgraspError
from asmgrasp.service import budget
from asmgrasp.service.cells import cell_list
from asmgrasp.service.planning import PlanningService
from asmgrasp.service.queue import Busy
from asmgrasp.service.schemas import FamilyName, GeneratedRequest, PartRequest, PlanBody, PlanRequest, SimulateRequest
from asmgrasp.service.scrub import scrub
from asmgrasp.service.store import Upload
from asmgrasp.tasks import families

#: The page's files (``GET /`` and ``/static``), shipped in the package.
STATIC = Path(__file__).with_name("static")
#: The routes that compute, each in a slot of the work queue (the others never wait behind it).
COMPUTING_ROUTES = ("/plan", "/plan/upload", "/plan/view", "/simulate", "/meshes", "/meshes/generated", "/tasks")


def add_routes(app: FastAPI, svc: PlanningService) -> None:
    """The error handlers, then the routes in the order the OpenAPI schema lists them, each a call into ``svc``."""
    _add_error_handlers(app, svc)
    _add_status_routes(app, svc)
    _add_mesh_routes(app, svc)
    _add_plan_routes(app, svc)
    _add_page_routes(app, svc)


def _add_error_handlers(app: FastAPI, svc: PlanningService) -> None:
    """Bad input as 400 (no server path in the message) and malformed requests as 422."""
    known_paths = svc.known_paths

    @app.exception_handler(Busy)
    def _busy(_request: Any, exc: Busy) -> JSONResponse:
        return JSONResponse(status_code=503, content={"detail": exc.message}, headers={"Retry-After": str(exc.retry_after_s)})

    @app.exception_handler(AsmgraspError)
    def _bad_input(_request: Any, exc: AsmgraspError) -> JSONResponse:
        return JSONResponse(status_code=400, content={"detail": scrub(str(exc), known_paths)})

    @app.exception_handler(RequestValidationError)
    def _malformed(_request: Any, exc: RequestValidationError) -> JSONResponse:
        # without the offending values: a NaN cannot be written back as JSON
        errors = [
            {"loc": [str(x) for x in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
            for e in exc.errors()
        ]
        return JSONResponse(status_code=422, content={"detail": errors})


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
    from asmgrasp.models.io import shipped_models_dir

    if not source:
        return ""
    root = shipped_models_dir()
    where = Path(source)
    if where == root or root in where.parents:
        return "shipped" + ("" if where == root else f" ({where.name})")
    return "the server's models directory"


def _add_mesh_routes(app: FastAPI, svc: PlanningService) -> None:
    """``POST /meshes``: read, check and keep an upload; its id."""

    @app.post("/meshes")
    def upload(file: UploadFile = File(...), units: Literal["m", "mm"] = Form("m")) -> dict[str, Any]:  # noqa: B008
        found = svc.read(file)
        svc.check(found, units)
        return {"mesh_id": svc.keep(found)}


def _add_plan_routes(app: FastAPI, svc: PlanningService) -> None:
    """``POST /plan`` (a kept mesh, by id) and ``POST /plan/upload`` (the mesh and the request's
    fields as form data, in one request)."""

    @app.post("/plan")
    def plan(req: PlanBody) -> dict[str, Any]:
        return svc.plan(svc.mesh(req.mesh_id), req)

    @app.post("/plan/upload")
    def plan_upload(
        file: UploadFile = File(...),  # noqa: B008
        family: FamilyName = Form(...),  # noqa: B008
        insertion_frame: str = Form("auto"),
        pose: str = Form("0,0,0"),
        units: Literal["m", "mm"] = Form("m"),
        candidates: int = Form(1000),
        decompose: Literal["auto", "slice", "coacd"] = Form("auto"),
        bore_mm: float | None = Form(None),
        verify: int = Form(0),
        verify_draws: int = Form(4),
        cell: str | None = Form(None),
        cell_toml: str | None = Form(None),
        allow_other_gripper: bool = Form(False),
    ) -> dict[str, Any]:
        found = svc.read(file)
        try:
            frame = None if insertion_frame.strip() == "auto" else [float(v) for v in insertion_frame.split(",")]
            where = [float(v) for v in pose.split(",")]
        except ValueError:
            raise HTTPException(
                422, "insertion_frame must be auto or comma-separated numbers, pose comma-separated numbers"
            ) from None
        try:
            req = PlanRequest(
                mesh_id=svc.keep(found),
                family=family,
                insertion_frame=frame,
                pose=tuple(where),  # validated: three numbers on the table
                units=units,
                candidates=candidates,
                decompose=decompose,
                bore_mm=bore_mm,
                verify=verify,
                verify_draws=verify_draws,
                cell=cell,
                cell_toml=cell_toml,
                allow_other_gripper=allow_other_gripper,
            )
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        return svc.plan(found, req)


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
    def make_task(
        file: UploadFile = File(...),  # noqa: B008
        mesh_id: str = Form(...),
        family: FamilyName = Form(...),  # noqa: B008
        units: Literal["m", "mm"] = Form("m"),
        insertion_frame: str = Form("auto"),
        decompose: Literal["auto", "slice", "coacd"] = Form("auto"),
        fixture_units: Literal["m", "mm"] = Form("m"),
        frame: str = Form("auto"),
        hold: bool = Form(False),
    ) -> dict[str, Any]:
        """A user's assembly: the fixture mesh uploaded here, the part a kept mesh (``mesh_id``, read as
        ``/plan`` reads it); its ``task_id`` goes into ``/plan``, ``/plan/view`` and ``/simulate``."""
        fixture = svc.read(file)
        try:
            part_frame = None if insertion_frame.strip() == "auto" else [float(v) for v in insertion_frame.split(",")]
            req = PartRequest(mesh_id=mesh_id, family=family, units=units, insertion_frame=part_frame, decompose=decompose)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        return svc.make_task(fixture, req, frame, fixture_units, hold)
