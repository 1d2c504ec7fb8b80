"""The planning service (FastAPI): upload a CAD mesh, ask for a plan.

* ``POST /meshes`` (multipart ``file``): checks the mesh (as ``plan --mesh`` does, in millimetres or
  metres per ``units``) and keeps it in memory under its SHA-256 (the id); nothing from a request
  names a file: uploads are written to a temporary file the server names, read, and removed.
* ``POST /plan`` (JSON: ``mesh_id``, ``family``, ``insertion_frame`` [x, y, z(, yaw)] in the mesh's
  units (left out: found as ``--insertion-frame auto`` finds it; the answer says which frame),
  units, ``pose`` [x, y, yaw] in m and rad, ``units``, ``candidates``, ``decompose`` auto | slice |
  coacd, a gear's ``bore_mm``; the robot cell: ``cell``, a preset, or ``cell_toml``, a TOML cell file's text,
  neither: the server's default, ``asmgrasp serve --cell``; a cell whose gripper has shipped networks of
  its own plans with them, the 2F-85's, when the server serves the shipped ones; ``allow_other_gripper``:
  plan with networks trained for another gripper, refused without it): the plan (naming its cell), the predicted
  displacement, the scores, and the compensated insertion target: the insertion frame's pose in
  the hand's frame once the part has moved as predicted (where a robot must bring the hand so that
  the frame meets its fixture).
* ``POST /plan/upload`` (multipart ``file`` and the same fields as form data, spelled as text:
  :mod:`asmgrasp.service.forms`): both in one request, checked as ``/plan`` checks its body.
* ``POST /locate`` (multipart: a depth image, its camera, the part's mesh, a ROI or a mask): the
  part's pose in the camera frame, the check's numbers, and the points and mesh the page draws;
  ``POST /plan/located`` (``/plan/upload``'s form with the scene and ``camera_pose``): the plan on
  where the camera saw the part, with ``located`` (:mod:`asmgrasp.service.locating`). Every plan's
  answer adds ``robot``, its poses in the robot's base frame (``tcp``: of the flange).
* ``GET /health`` (with the store's size, the default cell and the networks' cell), ``GET /models``,
  ``GET /cells`` (the presets, their grippers' dimensions, and the default); the OpenAPI schema at
  ``/openapi.json``.
* The page for people (``GET /``; its files, shipped in the package, under ``/static``: see
  :mod:`asmgrasp.service.view`) and what it asks besides: ``GET /families``; ``POST
  /meshes/generated`` (``family``, ``index``, ``seed``: a generated part's mesh kept as an upload, in
  metres); ``POST /plan/view`` (``/plan``'s body and answer, with ``scene``: the 3D view's part mesh,
  poses, grasps, gripper and frames, ``picture``: the PNG ``plan --out`` draws as a ``data:`` URL,
  and ``part``); ``POST /simulate`` (the part's fields, ``pose``, ``grasp``, ``estimate``, ``seed``:
  the insertion trial ``sim insert`` runs, its outcome and the measured displacement). A plan's
  verification, a simulation and the 3D view's gripper are the request's cell's.

Models load once, when the app is made; handlers are plain functions, which FastAPI runs in its
thread pool, and the networks run on a pool of one thread per slot of the work queue, so planning
never blocks the event loop. What computes takes a slot of a bounded work queue (:mod:`asmgrasp.service.queue`:
a few computing, a few waiting, the rest 503 with ``Retry-After``, a full queue refused before its
body is parsed) within a budget per request (:mod:`asmgrasp.service.budget`: an estimate over it is
a 422 naming it); ``/health``, ``/cells``, ``/models``, ``/families`` and the page never wait behind
it (``/health`` says how full it is). Bad input gets a 4xx with a message: 400 a
mesh that cannot be a part, 404 an unknown mesh id (never uploaded, or evicted: upload it again), 408
a request body that stops arriving, 413 an upload over the limit (or over the store's bound), 422 a
malformed request (NaN, a field it does not know, an unknown family or preset cell, both ``cell`` and
``cell_toml``); 400 a cell file that is not TOML or not a cell (naming the key), or networks trained
for another gripper. No message names a file on the server: where the loader names the temporary file, the message names
the upload as the client called it (its last path component), and any other server path reads
``<path>``.

Memory: the uploads and the parts parsed from them (by mesh, family, frame, units, decomposition and
bore) share one store bounded by bytes (``max_store_bytes``, default 256 MiB), least recently used
out first; an upload, or a plan that uses a mesh, counts as a use of the mesh (and of the part).
An upload counts its bytes; a parsed part counts what it holds, measured rather than estimated from
a count: the ``nbytes`` of every numpy array in it (its pieces' polygons and points, its mesh's
vertices and faces, ...) plus the Python objects around them (``sys.getsizeof``), walked
recursively. A mesh that goes takes its parts with it; an upload bigger than the whole store is
refused (413), and a part that cannot fit beside its mesh is planned with but not kept. What the
store lets go is not all the memory a parse costs: the loader's meshes are cyclic garbage (about ten
times the upload), which Python collects rarely, and glibc keeps freed pages in its heaps; so
``create_app`` freezes what is alive once the models are loaded (``gc.freeze``: a full collection
then takes milliseconds) and every parse ends with a full collection and ``malloc_trim``
(``benchmarks/serve_load.py --soak``).

Time: reading a request's body waits at most ``request_timeout_s`` (default 30 s) for each piece of
it and ``4 * request_timeout_s`` for the whole of it; past that the answer is 408 and the connection
closes (uvicorn's own HTTP/1.1 implementation waits for a body forever).
"""

from __future__ import annotations

import hashlib
import os

from fastapi import FastAPI

from asmgrasp.cell import Cell, get_cell
from asmgrasp.service.middleware import MAX_JSON_BYTES, BodyLimit, BodyTimeout
from asmgrasp.service.planning import MAX_FACES, PlanningService
from asmgrasp.service.queue import ShedWhenFull, WorkQueue
from asmgrasp.service.routes import add_routes, computing_paths

#: The budget of one request, wall-clock seconds (``serve --budget-s``): the largest request the
#: fields allow, a verified plan of 16 x 16 on 20,000 candidates, of a generated part fits (about
#: 52 s estimated for the load test's gear blank of 31 pieces: asmgrasp.service.budget).
DEFAULT_BUDGET_S = 120.0


def create_app(
    models_dir: str | None = None,
    max_upload_bytes: int = 20 * 2**20,
    max_store_bytes: int = 256 * 2**20,
    request_timeout_s: float = 30.0,
    cell: Cell | str | None = None,
    max_faces: int = MAX_FACES,
    queue: WorkQueue | None = None,
    warm_up: bool = False,
) -> FastAPI:
    """The service. ``max_upload_bytes``: the largest upload (413 over it); ``max_store_bytes``: the
    bound of the uploads and parsed parts kept between requests (least recently used out first; an
    upload bigger than it: 413); ``request_timeout_s``: how long a request body may stall (408);
    ``cell``: the cell of a request that names none (a preset, a TOML file, or None: franka_hand);
    ``max_faces``: an uploaded mesh of more triangles is refused (400, with the count); ``queue``: the
    work queue and the budget (default: as many computing as cores, as many waiting, 120 s; it is
    ``app.state.queue``); ``warm_up``: plan one generated gear before returning (:func:`warm`; ``asmgrasp
    serve`` does, unless ``--no-warm-up``)."""
    from asmgrasp.models.io import load_models

    if max_store_bytes <= 0 or max_upload_bytes <= 0 or not request_timeout_s > 0:
        raise ValueError("max_upload_bytes, max_store_bytes and request_timeout_s must be positive")
    default = get_cell(cell)  # before the models load: a bad cell is refused at once
    queue = queue or WorkQueue(os.cpu_count() or 1, os.cpu_count() or 1, DEFAULT_BUDGET_S)
    models = load_models(models_dir, default)
    from asmgrasp.models.runtime import prepare

    prepare([models.gqn, models.gdn, *models.iqn.values()])  # the networks' sessions now, not on the first plan
    svc = PlanningService(models, max_upload_bytes, max_store_bytes, default, max_faces, queue)
    if warm_up:
        warm(svc)
    app = FastAPI(title="asmgrasp planning service", version="1")
    app.state.queue = queue
    app.add_middleware(ShedWhenFull, queue=queue, paths=computing_paths())  # innermost: inside the body's bounds
    app.add_middleware(BodyTimeout, timeout_s=request_timeout_s)
    app.add_middleware(BodyLimit, json_bytes=MAX_JSON_BYTES, upload_bytes=max_upload_bytes)  # outermost: checked first
    add_routes(app, svc)
    return app


def warm(svc: PlanningService) -> None:
    """One plan as the page asks it (``/meshes/generated`` then ``/plan/view``) of a generated gear,
    in process and kept out of the store: what a first plan loads and builds once (the libraries, the
    networks' first inference, the renderer, the simulator's first model) is paid here, at the
    server's start, not by its first user."""
    from asmgrasp.service import view
    from asmgrasp.service.schemas import PlanRequest
    from asmgrasp.service.store import Upload

    data, name, frame = view.generated_mesh("gear", 0, 0)
    upload = Upload(data, ".stl", f"{name}.stl")
    req = PlanRequest(  # in the server's default cell, whichever gripper's networks it holds: only the loading counts
        mesh_id=hashlib.sha256(data).hexdigest(), family="gear", units="m", insertion_frame=frame, allow_other_gripper=True
    )
    svc.view(upload, req)
    svc.store.clear()
