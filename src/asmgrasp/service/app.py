"""The planning service (FastAPI): upload a CAD mesh, ask for a plan.

* ``POST /meshes`` (multipart ``file``): checks the mesh (as ``plan --mesh`` does, in millimetres or
  metres per ``units``) and keeps it in memory under its SHA-256 (the id); nothing from a request
  names a file: uploads are written to a temporary file the server names, read, and removed.
* ``POST /plan`` (JSON: ``mesh_id``, ``family``, ``insertion_frame`` [x, y, z(, yaw)] in the mesh's
  units (left out: found as ``--insertion-frame auto`` finds it; the answer says which frame),
  units, ``pose`` [x, y, yaw] in m and rad, ``units``, ``candidates``, ``decompose`` auto | slice |
  coacd, a gear's ``bore_mm``): the plan, the predicted
  displacement, the scores, and the compensated insertion target: the insertion frame's pose in
  the hand's frame once the part has moved as predicted (where a robot must bring the hand so that
  the frame meets its fixture).
* ``POST /plan/upload`` (multipart ``file`` and the same fields as form data): both in one request.
* ``GET /health``, ``GET /models``; the OpenAPI schema at ``/openapi.json``.

Models load once, when the app is made; handlers are plain functions, which FastAPI runs in its
thread pool, and the networks run on a pool of as many threads as cores, so planning never blocks
the event loop and concurrent requests queue for the CPUs. Bad input gets a 4xx with a message: 400 a
mesh that cannot be a part, 404 an unknown mesh id, 413 an upload over the limit, 422 a malformed
request (NaN, an unknown family).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import FastAPI, File, Form, HTTPException, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from asmgrasp.errors import AsmgraspError

Finite = Annotated[float, Field(allow_inf_nan=False)]
SUFFIXES = (".stl", ".obj", ".ply")


class PlanRequest(BaseModel):
    model_config = {
        "json_schema_extra": {
            "examples": [{"mesh_id": "0" * 64, "family": "gear", "units": "mm", "pose": [0.01, 0.0, 0.3]}]  # frame: auto
        }
    }

    mesh_id: str = Field(pattern=r"^[0-9a-f]{64}$")
    family: Literal["bracket", "gear", "shape"]
    insertion_frame: Annotated[list[Finite], Field(min_length=3, max_length=4)] | None = None  # None: found (auto)
    pose: list[Finite] = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3)
    units: Literal["m", "mm"] = "m"
    candidates: int = Field(default=1000, ge=1, le=5000)
    seed: int = Field(default=0, ge=0, le=2**31)
    decompose: Literal["auto", "slice", "coacd"] = "auto"
    bore_mm: float | None = Field(default=None, ge=3.8, le=100.0, allow_inf_nan=False)


def create_app(models_dir: str | None = None, max_upload_bytes: int = 20 * 2**20, max_meshes: int = 256) -> FastAPI:
    from asmgrasp.planner.cascade import load_models

    models = load_models(models_dir)
    meshes: dict[str, tuple[bytes, str]] = {}
    parts: dict[tuple[Any, ...], Any] = {}  # parsed parts, by mesh and what makes the part
    lock = threading.Lock()
    # the networks run on a few threads of their own (as many as cores): requests queue there, not on
    # the event loop, and only those threads ever hold PyTorch's per-thread memory
    planning = ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1), thread_name_prefix="plan")
    app = FastAPI(title="asmgrasp planning service", version="1")

    @app.exception_handler(AsmgraspError)
    def _bad_input(_request: Any, exc: AsmgraspError) -> JSONResponse:
        return JSONResponse(status_code=400, content={"detail": str(exc)})

    @app.exception_handler(RequestValidationError)
    def _malformed(_request: Any, exc: RequestValidationError) -> JSONResponse:
        # without the offending values: a NaN cannot be written back as JSON
        errors = [
            {"loc": [str(x) for x in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
            for e in exc.errors()
        ]
        return JSONResponse(status_code=422, content={"detail": errors})

    def _check(data: bytes, suffix: str, units: str) -> None:
        # that it can be a part (closed, sane size) is all an upload is checked for: slicing is quick,
        # CoACD (seconds) waits for a /plan that asks for it
        _part_from(data, suffix, "shape", [0.0, 0.0, 0.0], units, decompose="slice")

    def _read(file: UploadFile) -> tuple[bytes, str]:
        suffix = Path(file.filename or "").suffix.lower()
        if suffix not in SUFFIXES:
            raise HTTPException(400, f"a mesh must be .stl, .obj or .ply, got {file.filename!r}")
        data = file.file.read(max_upload_bytes + 1)
        if len(data) > max_upload_bytes:
            raise HTTPException(413, f"upload over the limit of {max_upload_bytes} bytes")
        if not data:
            raise HTTPException(400, "the upload is empty")
        return data, suffix

    def _store(data: bytes, suffix: str) -> str:
        key = hashlib.sha256(data).hexdigest()
        with lock:
            if key not in meshes and len(meshes) >= max_meshes:
                meshes.pop(next(iter(meshes)))  # the oldest goes
            meshes[key] = (data, suffix)
        return key

    def _plan(data: bytes, suffix: str, req: PlanRequest) -> dict[str, Any]:
        from asmgrasp.planner.cascade import PlanConfig, Planner
        from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
        from asmgrasp.types import Pose

        frame: tuple[float, ...] | str = "auto" if req.insertion_frame is None else tuple(req.insertion_frame)
        key = (hashlib.sha256(data).hexdigest(), req.family, frame, req.units, req.decompose, req.bore_mm)
        with lock:
            part = parts.get(key)
        if part is None:
            part = _part_from(data, suffix, req.family, frame, req.units, req.decompose, req.bore_mm)
            with lock:
                if len(parts) >= max_meshes:
                    parts.pop(next(iter(parts)))
                parts[key] = part
        pose = Pose.planar(req.pose[0], req.pose[1], req.pose[2])
        depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(pose, pose.apply(np.asarray(part.geometric_center))[:2])
        planner = Planner(models, part, PlanConfig(candidates=req.candidates))
        plan = planning.submit(planner.plan, depth, pose, "full", np.random.default_rng(req.seed)).result()
        chosen = part.insertion_frame
        return {
            **plan.to_json(),
            "insertion_target": _insertion_target(part, plan, req.pose[2]),
            "insertion_frame": {
                "position": list(chosen.position),
                "yaw": chosen.yaw,
                "source": part.params.get("insertion_frame_source", "given"),
                "frame": "part frame (m, rad): bottom face at z = 0, bounding-box centre on the z axis",
            },
        }

    @app.get("/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", "meshes": len(meshes)}

    @app.get("/models")
    def model_info() -> dict[str, Any]:
        nets = {"gqn": models.gqn, "gdn": models.gdn, **{f"iqn_{k}": v for k, v in models.iqn.items()}}
        return {"source": models.source, "networks": {k: v.config.to_json() for k, v in nets.items()}}

    @app.post("/meshes")
    def upload(file: UploadFile = File(...), units: Literal["m", "mm"] = Form("m")) -> dict[str, Any]:  # noqa: B008
        data, suffix = _read(file)
        _check(data, suffix, units)
        return {"mesh_id": _store(data, suffix)}

    @app.post("/plan")
    def plan(req: PlanRequest) -> dict[str, Any]:
        with lock:
            found = meshes.get(req.mesh_id)
        if found is None:
            raise HTTPException(404, f"no mesh {req.mesh_id!r}: upload it to /meshes first")
        return _plan(found[0], found[1], req)

    @app.post("/plan/upload")
    def plan_upload(
        file: UploadFile = File(...),  # noqa: B008
        family: Literal["bracket", "gear", "shape"] = Form(...),
        insertion_frame: str = Form("auto"),
        pose: str = Form("0,0,0"),
        units: Literal["m", "mm"] = Form("m"),
        candidates: int = Form(1000),
        decompose: Literal["auto", "slice", "coacd"] = Form("auto"),
        bore_mm: float | None = Form(None),
    ) -> dict[str, Any]:
        data, suffix = _read(file)
        try:
            frame = None if insertion_frame.strip() == "auto" else [float(v) for v in insertion_frame.split(",")]
            where = [float(v) for v in pose.split(",")]
        except ValueError:
            raise HTTPException(
                422, "insertion_frame must be auto or comma-separated numbers, pose comma-separated numbers"
            ) from None
        try:
            req = PlanRequest(
                mesh_id=_store(data, suffix),
                family=family,
                insertion_frame=frame,
                pose=where,
                units=units,
                candidates=candidates,
                decompose=decompose,
                bore_mm=bore_mm,
            )
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        return _plan(data, suffix, req)

    return app


def _part_from(
    data: bytes,
    suffix: str,
    family: str,
    frame: tuple[float, ...] | list[float] | str,
    units: str,
    decompose: str = "auto",
    bore_mm: float | None = None,
) -> Any:
    from asmgrasp.parts.cad import load_mesh_part

    fd, name = tempfile.mkstemp(suffix=suffix, prefix="asmgrasp_mesh_")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        bore = None if bore_mm is None else bore_mm * 1e-3
        digest = hashlib.sha256(data).hexdigest()[:12]
        where = frame if isinstance(frame, str) else tuple(frame)
        part, _ = load_mesh_part(name, family, where, units, bore=bore, decompose=decompose, name=f"mesh_{digest}")
        return part
    finally:
        Path(name).unlink(missing_ok=True)


def _insertion_target(part: Any, plan: Any, part_yaw: float) -> dict[str, Any]:
    """The insertion frame in the hand's frame (origin at the grasp point, x along the closing axis,
    z up) once the part has moved by the predicted displacement: position (m) and yaw (rad)."""

    def rz(a: float, v: np.ndarray) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])

    g, d = plan.best.grasp, plan.estimate
    to_frame = rz(part_yaw, np.asarray(part.insertion_frame.position) - np.asarray(part.geometric_center))
    to_grasp = rz(part_yaw, g.as_array()[:3])
    moved = d.as_array()[:3] + rz(d.dtheta, to_frame) - to_grasp  # world-aligned, from the grasp point
    hand_yaw = part_yaw + g.gtheta
    return {
        "position": rz(-hand_yaw, moved).tolist(),
        "yaw": float(math.remainder(part_yaw + part.insertion_frame.yaw + d.dtheta - hand_yaw, 2 * math.pi)),
        "frame": "hand: origin at the grasp point, x along the closing axis, z up; m, rad",
    }
