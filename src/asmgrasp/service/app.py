"""The planning service (FastAPI): upload a CAD mesh, ask for a plan.

* ``POST /meshes`` (multipart ``file``): checks the mesh (as ``plan --mesh`` does, in millimetres or
  metres per ``units``) and keeps it in memory under its SHA-256 (the id); nothing from a request
  names a file: uploads are written to a temporary file the server names, read, and removed.
* ``POST /plan`` (JSON: ``mesh_id``, ``family``, ``insertion_frame`` [x, y, z(, yaw)] in the mesh's
  units (left out: found as ``--insertion-frame auto`` finds it; the answer says which frame),
  units, ``pose`` [x, y, yaw] in m and rad, ``units``, ``candidates``, ``decompose`` auto | slice |
  coacd, a gear's ``bore_mm``; the robot cell: ``cell``, a preset, or ``cell_toml``, a TOML cell file's text,
  neither: the server's default, ``asmgrasp serve --cell``; ``allow_other_gripper``: plan with networks
  trained for another gripper, refused without it): the plan (naming its cell), the predicted
  displacement, the scores, and the compensated insertion target: the insertion frame's pose in
  the hand's frame once the part has moved as predicted (where a robot must bring the hand so that
  the frame meets its fixture).
* ``POST /plan/upload`` (multipart ``file`` and the same fields as form data): both in one request.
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
malformed request (NaN, an unknown family or preset cell, both ``cell`` and ``cell_toml``); 400 a cell
file that is not TOML or not a cell (naming the key), or networks trained for another gripper. No
message names a file on the server: where the loader names the temporary file, the message names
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

import asyncio
import gc
import hashlib
import math
import os
import re
import sys
import tempfile
import threading
import time
import types
from collections import OrderedDict
from collections.abc import Awaitable, Callable, MutableMapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from fastapi import Body, FastAPI, File, Form, HTTPException, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import AfterValidator, BaseModel, Field, ValidationInfo, WithJsonSchema, field_validator, model_validator

from asmgrasp import bounds
from asmgrasp.cell import Cell, cell_from_dict, get_cell, presets
from asmgrasp.errors import AsmgraspError, ConfigError
from asmgrasp.service import budget
from asmgrasp.service.queue import Busy, ShedWhenFull, WorkQueue, computing_thread
from asmgrasp.service.sims import Simulators
from asmgrasp.service.tasks import TaskStore
from asmgrasp.tasks import families

Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
OnTable = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.TABLE.lo, le=bounds.TABLE.hi)]
Yaw = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.ANGLE.lo, le=bounds.ANGLE.hi)]
SUFFIXES = (".stl", ".obj", ".ply")
#: The page's files (``GET /`` and ``/static``), shipped in the package.
STATIC = Path(__file__).with_name("static")
#: What the store counts for an upload beyond its bytes (the entry, its key, its name).
UPLOAD_OVERHEAD = 512
#: The largest cell file a request carries (``cell_toml``), bytes: a cell is a few hundred.
MAX_CELL_TOML = 16 * 1024

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]

if TYPE_CHECKING:
    FamilyName = str
else:
    FamilyName = Literal[families()]  # the families with an assembly task (tasks.registry): an enum in the schema


def _preset(name: str) -> str:
    """``name`` if it is a preset cell; else a 422 naming it and the presets (a Literal's message names no value)."""
    if name not in presets():
        raise ValueError(
            f"unknown cell {name!r}; expected a preset ({', '.join(presets())}), or a TOML cell file's text as cell_toml"
        )
    return name


PresetName = Annotated[str, AfterValidator(_preset), WithJsonSchema({"type": "string", "enum": presets()})]


class PartRequest(BaseModel):
    """What names a part (an upload and how to read it) and where it lies: what a plan and a
    simulation share."""

    mesh_id: str = Field(pattern=r"^[0-9a-f]{64}$")
    family: FamilyName
    units: Literal["m", "mm"] = "m"  # before the frame, which is in these units
    insertion_frame: Annotated[list[Finite], Field(min_length=3, max_length=4)] | None = None  # None: found (auto)
    pose: tuple[OnTable, OnTable, Yaw] = Field(
        default=(0.0, 0.0, 0.0), description="x, y (m) where the part lies on the table, and its yaw (rad)"
    )

    @field_validator("insertion_frame")
    @classmethod
    def _near_the_part(cls, frame: list[float] | None, info: ValidationInfo) -> list[float] | None:
        if frame is not None:  # in the mesh's units
            limit = bounds.frame_bound(1.0 if info.data.get("units", "m") == "m" else 0.001)
            bounds.check_vector(tuple(frame), (limit, limit, limit, bounds.ANGLE), "insertion_frame", ("x", "y", "z", "yaw"))
        return frame

    decompose: Literal["auto", "slice", "coacd"] = "auto"
    bore_mm: float | None = Field(default=None, ge=3.8, le=100.0, allow_inf_nan=False, strict=True)
    task_id: str | None = Field(
        default=None,
        pattern=r"^[0-9a-f]{64}$",
        description="a user's assembly (POST /tasks: their fixture mesh and this part): verification and simulation "
        "insert into it instead of the family's fixture",
    )
    cell: PresetName | None = Field(
        default=None, description="a preset robot cell (GET /cells); neither this nor cell_toml: the server's default cell"
    )
    cell_toml: str | None = Field(
        default=None,
        max_length=MAX_CELL_TOML,
        description="the text of a TOML cell file (asmgrasp cell show; at most 16 KiB), instead of a preset",
    )

    @field_validator("cell_toml")
    @classmethod
    def _small(cls, text: str | None) -> str | None:
        if text is not None and len(text.encode()) > MAX_CELL_TOML:
            raise ValueError(f"cell_toml is {len(text.encode())} bytes; a cell file is at most {MAX_CELL_TOML} (16 KiB)")
        return text

    @model_validator(mode="after")
    def _one_cell(self) -> PartRequest:
        if self.cell is not None and self.cell_toml is not None:
            raise ValueError(f"give cell (a preset) or cell_toml (a cell file's text), not both; got cell {self.cell!r} too")
        return self

    def part_key(self) -> tuple[Any, ...]:
        """The store's key of the part parsed from the mesh (with the mesh's id). No cell in it: a part
        is its mesh's, whatever the gripper (the cell is resolved per request, nothing of it is kept)."""
        frame: tuple[float, ...] | str = "auto" if self.insertion_frame is None else tuple(self.insertion_frame)
        return (self.family, frame, self.units, self.decompose, self.bore_mm)


class PlanRequest(PartRequest):
    model_config = {
        "json_schema_extra": {
            "examples": [{"mesh_id": "0" * 64, "family": "gear", "units": "mm", "pose": [0.01, 0.0, 0.3]}]  # frame: auto
        }
    }

    candidates: int = Field(default=1000, strict=True, ge=bounds.CANDIDATES.lo, le=bounds.CANDIDATES.hi)
    seed: int = Field(default=0, strict=True, ge=bounds.SEED.lo, le=bounds.SEED.hi)
    verify: int = Field(
        default=0,
        strict=True,
        ge=bounds.SERVICE_VERIFY.lo,
        le=bounds.SERVICE_VERIFY.hi,
        description="check the cascade's best VERIFY grasps in simulation (the part where it lies, under verify_draws "
        "draws of its unknown density, friction and execution error) and take the one that inserts best (0: no check)",
    )
    verify_draws: int = Field(
        default=4,
        strict=True,
        ge=bounds.SERVICE_VERIFY_DRAWS.lo,
        le=bounds.SERVICE_VERIFY_DRAWS.hi,
        description="draws per checked grasp",
    )
    allow_other_gripper: bool = Field(
        default=False,
        strict=True,
        description="plan with networks trained for another gripper geometry than the cell's (without it: a 400 "
        "naming both grippers; with it the plan's cell names the networks' cell too)",
    )


Offset = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.GRASP_OFFSET.lo, le=bounds.GRASP_OFFSET.hi)]
Moved = Annotated[float, Field(allow_inf_nan=False, strict=True, ge=bounds.DISPLACEMENT.lo, le=bounds.DISPLACEMENT.hi)]


class SimulateRequest(PartRequest):
    """A simulated insertion (``asmgrasp sim insert``) of ``grasp`` on the part, corrected by
    ``estimate``: a plan's request and what it answered (``grasp``, ``predicted_displacement``)."""

    grasp: tuple[
        Offset, Offset, Offset, Annotated[float, Field(allow_inf_nan=False, strict=True, ge=-math.pi / 2, lt=math.pi / 2)]
    ] = Field(description="gx, gy, gz (m, from the geometric centre, part frame), gtheta (rad, [-pi/2, pi/2))")
    estimate: tuple[Moved, Moved, Moved, Annotated[float, Field(allow_inf_nan=False, strict=True, gt=-math.pi, le=math.pi)]] = (
        Field(
            description="the displacement the robot corrects by: dx, dy, dz (m, world-aligned for the part at pose), dtheta (rad)"
        )
    )
    seed: int = Field(
        default=0, strict=True, ge=bounds.SEED.lo, le=bounds.SEED.hi, description="the trial's seed (placement, noise)"
    )


class GeneratedRequest(BaseModel):
    family: FamilyName
    index: int = Field(default=0, strict=True, ge=0, le=100_000)
    seed: int = Field(default=0, strict=True, ge=bounds.SEED.lo, le=bounds.SEED.hi)


#: ``POST /plan``'s body, with an example for the docs (and the fuzz's explicit phase).
PlanBody = Annotated[
    PlanRequest,
    Body(
        openapi_examples={
            "a gear, its frame found": {"value": {"mesh_id": "0" * 64, "family": "gear", "units": "mm", "pose": [0.01, 0.0, 0.3]}}
        }
    ),
]


class Upload:
    """A stored upload: its bytes, its suffix and the name the client gave it (sanitised)."""

    __slots__ = ("data", "name", "suffix")

    def __init__(self, data: bytes, suffix: str, name: str) -> None:
        self.data, self.suffix, self.name = data, suffix, name


class Store:
    """Uploads (by mesh id) and the parts parsed from them (by ``(mesh id, ...)``) in one store of at
    most ``max_bytes``, least recently used out first. Thread-safe. Using a part uses its mesh; a mesh
    that goes takes its parts."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.bytes = 0
        self._items: OrderedDict[tuple[Any, ...], tuple[Any, int]] = OrderedDict()  # oldest first
        self._parts: dict[str, set[tuple[Any, ...]]] = {}  # a mesh's parts' keys
        self._lock = threading.Lock()
        self.evicted = 0  # bytes evicted, all told

    def counts(self) -> tuple[int, int]:
        """How many uploads and parts it holds."""
        with self._lock:
            return len(self._parts), len(self._items) - len(self._parts)

    def mesh(self, mesh_id: str) -> Upload | None:
        with self._lock:
            found = self._items.get(("mesh", mesh_id))
            if found is None:
                return None
            self._items.move_to_end(("mesh", mesh_id))
            return found[0]

    def part(self, mesh_id: str, key: tuple[Any, ...]) -> Any:
        """The part under ``key`` (None: not here); a hit uses its mesh too."""
        with self._lock:
            found = self._items.get(("part", mesh_id, *key))
            if found is None:
                return None
            self._items.move_to_end(("mesh", mesh_id))
            self._items.move_to_end(("part", mesh_id, *key))
            return found[0]

    def put_mesh(self, mesh_id: str, upload: Upload) -> None:
        size = len(upload.data) + UPLOAD_OVERHEAD
        with self._lock:
            old = self._items.pop(("mesh", mesh_id), None)
            if old is not None:
                self.bytes -= old[1]
            else:
                self._parts[mesh_id] = set()
            self._items[("mesh", mesh_id)] = (upload, size)
            self.bytes += size
            self._evict(keep={("mesh", mesh_id)})

    def put_part(self, mesh_id: str, key: tuple[Any, ...], part: Any, size: int) -> bool:
        """Keep ``part`` (``size`` bytes) beside its mesh, unless the mesh has gone or the two do not
        fit in the store together; whether it was kept."""
        full = ("part", mesh_id, *key)
        with self._lock:
            mesh = self._items.get(("mesh", mesh_id))
            if mesh is None or full in self._items or mesh[1] + size > self.max_bytes:
                return False
            self._items.move_to_end(("mesh", mesh_id))
            self._items[full] = (part, size)
            self._parts[mesh_id].add(full)
            self.bytes += size
            self._evict(keep={("mesh", mesh_id), full})
            return True

    def _evict(self, keep: set[tuple[Any, ...]]) -> None:
        while self.bytes > self.max_bytes:
            key = next((k for k in self._items if k not in keep), None)
            if key is None:
                return
            self._drop(key)

    def _drop(self, key: tuple[Any, ...]) -> None:
        before = self.bytes
        self.bytes -= self._items.pop(key)[1]
        if key[0] == "mesh":
            for part in self._parts.pop(key[1]):
                self.bytes -= self._items.pop(part)[1]
        else:
            self._parts[key[1]].discard(key)
        self.evicted += before - self.bytes


def _libc_trim() -> Callable[[], None]:
    """glibc's ``malloc_trim(0)``, or nothing (another C library): hands the free pages inside the
    allocator's heaps (one per thread that allocated) back to the system."""
    import ctypes
    import ctypes.util

    try:
        trim = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return lambda: None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int

    def release() -> None:
        trim(0)

    return release


def nbytes(obj: Any) -> int:
    """Memory an object holds, walked recursively: numpy arrays by ``nbytes`` (a view by its base's),
    everything else by ``sys.getsizeof`` (shared objects once; classes, modules and functions not at
    all)."""
    seen: set[int] = set()
    total = 0
    stack = [obj]
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, type | types.ModuleType | types.FunctionType | types.MethodType):
            continue
        seen.add(id(o))
        if isinstance(o, np.ndarray):
            total += sys.getsizeof(o) - (o.nbytes if o.flags.owndata else 0)  # the header
            root = o
            while isinstance(root.base, np.ndarray):  # a view holds its whole base
                root = root.base
            if root is o or id(root) not in seen:
                seen.add(id(root))
                total += root.nbytes
            continue
        total += sys.getsizeof(o)
        if isinstance(o, str | bytes | bytearray | int | float | complex | bool) or o is None:
            continue
        if isinstance(o, dict):
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, list | tuple | set | frozenset):
            stack.extend(o)
        else:
            if isinstance(getattr(o, "__dict__", None), dict):
                stack.append(o.__dict__)
            for cls in type(o).__mro__:
                for slot in getattr(cls, "__slots__", ()):
                    if isinstance(slot, str) and hasattr(o, slot):
                        stack.append(getattr(o, slot))
    return total


def client_name(filename: str | None) -> str:
    """The upload's name as the client sent it, for messages: its last path component, printable
    characters only, at most 100; "the mesh" where that leaves nothing."""
    base = re.split(r"[/\\]", filename or "")[-1]
    base = "".join(ch for ch in base if ch.isprintable()).strip()[:100]
    return base or "the mesh"


# an absolute path of two or more components (POSIX or Windows), not inside a word
_PATH = re.compile(r"(?<![\w.~-])(?:[A-Za-z]:)?(?:[/\\][^\s'\"/\\,;:()\[\]]+){2,}[/\\]?")


def scrub(message: str, replace: dict[str, str] | None = None) -> str:
    """``message`` without server paths: each key of ``replace`` (a path) becomes its value, then
    any other absolute path ``<path>``."""
    for path, name in sorted((replace or {}).items(), key=lambda kv: -len(kv[0])):
        if path:
            message = message.replace(path, name)
    return _PATH.sub("<path>", message)


async def _answer_and_close(send: Send, status: int, detail: str) -> None:
    """A JSON answer ``{"detail": ...}`` with ``connection: close`` (the server then closes the
    connection), sent by a middleware before the app has answered."""
    import json

    body = json.dumps({"detail": detail}, separators=(",", ":")).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), (b"connection", b"close")]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body, "more_body": False})


class BodyTimeout:
    """ASGI middleware: each read of a request's body waits at most ``timeout_s`` and the whole body
    at most ``4 * timeout_s``; past that it answers 408 (``connection: close``, so the server closes
    the connection) and tells the app the client went away. Reads after the body is complete (an
    app waiting for a disconnect) are left alone."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]], timeout_s: float) -> None:
        self.app, self.timeout_s = app, timeout_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 4 * self.timeout_s
        state = {"body_done": False, "timed_out": False, "started": False}

        async def timed_receive() -> Message:
            if state["timed_out"]:
                return {"type": "http.disconnect"}
            if state["body_done"]:
                return await receive()
            try:
                message = await asyncio.wait_for(receive(), max(0.0, min(self.timeout_s, deadline - loop.time())))
            except TimeoutError:
                state["timed_out"] = True
                if not state["started"]:
                    state["started"] = True
                    await _answer_and_close(send, 408, "the request body did not arrive in time")
                return {"type": "http.disconnect"}
            if message.get("type") != "http.request" or not message.get("more_body", False):
                state["body_done"] = True
            return message

        async def tracked_send(message: Message) -> None:
            if state["timed_out"]:
                return  # the 408 has gone: what the app answers to the "disconnect" goes nowhere
            if message.get("type") == "http.response.start":
                state["started"] = True
            await send(message)

        try:
            await self.app(scope, timed_receive, tracked_send)
        except Exception:
            if not state["timed_out"]:
                raise  # an app's failure after a timeout is its reaction to the disconnect


#: The most triangles an uploaded mesh may have (``serve --max-faces``): a mesh of 300,000 imports in
#: about ten seconds of one core; one of 2 million took 81 s and 2.3 GB.
MAX_FACES = 300_000
#: The routes that compute, each in a slot of the work queue (the others never wait behind it).
COMPUTING_ROUTES = ("/plan", "/plan/upload", "/plan/view", "/simulate", "/meshes", "/meshes/generated", "/tasks")
#: The budget of one request, wall-clock seconds (``serve --budget-s``): the largest request the
#: fields allow, a verified plan of 16 x 16 on 20,000 candidates, of a generated part fits (about
#: 52 s estimated for the load test's gear blank of 31 pieces: asmgrasp.service.budget).
DEFAULT_BUDGET_S = 120.0
#: The largest JSON (or other non-multipart) request body, bytes: a plan's request with a 16 KiB cell file is 20 KiB.
MAX_JSON_BYTES = 1 * 2**20
#: What a multipart upload may carry beyond the file itself (its boundaries and form fields), bytes.
MULTIPART_SLACK = 64 * 2**10


class BodyLimit:
    """ASGI middleware: a request body over its limit is answered 413 before the app reads it
    whole: at once when its ``content-length`` says so, else as soon as what has arrived passes the
    limit (``connection: close``; the app is told the client went away). JSON bodies may be
    ``json_bytes``, multipart uploads ``upload_bytes`` plus :data:`MULTIPART_SLACK`."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]], json_bytes: int, upload_bytes: int) -> None:
        self.app, self.json_bytes, self.upload_bytes = app, json_bytes, upload_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        multipart = headers.get(b"content-type", b"").lower().startswith(b"multipart/")
        limit = self.upload_bytes + MULTIPART_SLACK if multipart else self.json_bytes
        what = "an upload" if multipart else "a JSON body"
        state = {"seen": 0, "refused": False, "started": False}

        async def refuse() -> None:
            state["refused"] = True
            if state["started"]:
                return
            state["started"] = True
            await _answer_and_close(send, 413, f"{what} is limited to {limit} bytes; this request is larger")

        length = headers.get(b"content-length")
        if length is not None and length.strip().isdigit() and int(length) > limit:
            await refuse()
            return

        async def counted_receive() -> Message:
            if state["refused"]:
                return {"type": "http.disconnect"}
            message = await receive()
            if message.get("type") == "http.request":
                state["seen"] += len(message.get("body", b""))
                if state["seen"] > limit:
                    await refuse()
                    return {"type": "http.disconnect"}
            return message

        async def tracked_send(message: Message) -> None:
            if state["refused"]:
                return
            if message.get("type") == "http.response.start":
                state["started"] = True
            await send(message)

        try:
            await self.app(scope, counted_receive, tracked_send)
        except Exception:
            if not state["refused"]:
                raise


class _Service:
    """What the routes share: the models, the default cell, the store, the planning threads, and the
    steps of a request."""

    def __init__(
        self, models: Any, max_upload_bytes: int, max_store_bytes: int, cell: Cell, max_faces: int, queue: WorkQueue
    ) -> None:
        self.models = models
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
        self.trim = _libc_trim()
        self.known_paths = {str(models.source): "the server's models"} if models.source else {}
        # the networks run on a few threads of their own (one per slot of the queue): requests queue there,
        # not on the event loop, and only those threads ever hold PyTorch's per-thread memory
        self.planning = ThreadPoolExecutor(queue.max_in_flight, thread_name_prefix="plan", initializer=computing_thread)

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

    def planner(self, part: Any, req: PlanRequest, cell: Cell) -> Any:
        """The cascade for ``part`` in ``cell``. Networks trained for another gripper are refused (400,
        the library's line naming both grippers, with the request's field for the CLI's flag) unless
        ``req.allow_other_gripper``."""
        from asmgrasp.planner.cascade import PlanConfig, Planner
        from asmgrasp.planner.verify import runners_up_for

        config = PlanConfig(candidates=req.candidates, runners_up=runners_up_for(req.verify))
        try:
            return Planner(self.models, part, config, cell, req.allow_other_gripper)
        except AsmgraspError as exc:
            message = str(exc).replace("--allow-other-gripper", "allow_other_gripper: true")
            raise HTTPException(400, scrub(message, self.known_paths)) from None

    def planned(self, upload: Upload, req: PlanRequest) -> tuple[Any, np.ndarray, Any, Any, Cell]:
        """The part, its depth image, its pose, the plan and the cell it is for (the cell first: a bad
        cell file is refused before the mesh is parsed)."""
        from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
        from asmgrasp.types import Pose

        cell = self.cell_of(req)
        part = self.part(upload, req)
        key = (req.mesh_id, *req.part_key(), req.task_id)  # the trial's cost: the part's, in its fixture
        trial_s = self.costs.trial_s(key, len(part.pieces))
        cost = budget.plan_cost(req.candidates, req.verify, req.verify_draws, len(part.pieces), trial_s)
        seconds = cost.within(self.queue.budget_s)  # over it: 422, before anything is built
        pose = Pose.planar(req.pose[0], req.pose[1], req.pose[2])
        with self.queue.slot(seconds, "the plan"):
            planner = self.planner(part, req, cell)
            task = self.task_of(req, part) if req.verify else None
            centre = pose.apply(np.asarray(part.geometric_center))[:2]
            depth = PlaneDepthCamera(part.pieces, DepthConfig()).render(pose, centre)
            plan = self.planning.submit(planner.plan, depth, pose, "full", np.random.default_rng(req.seed)).result()
            if req.verify:
                run = (_verified, part, plan, req, pose, cell, task, self.sims, (*key, cell.digest()))
                plan, cpu_s = self.planning.submit(budget.cpu_timed, *run).result()
                checked = plan.verification or {}  # the trials simulated: a grasp that cannot win is dropped early
                trials = checked.get("simulated", int(checked.get("checked", 0)) * int(checked.get("draws", 0)))
                self.costs.observe(key, cpu_s, int(trials))
        return part, depth, pose, plan, cell

    def plan(self, upload: Upload, req: PlanRequest) -> dict[str, Any]:
        part, _, _, plan, _ = self.planned(upload, req)
        return _answer(part, plan, req)

    def view(self, upload: Upload, req: PlanRequest) -> dict[str, Any]:
        """The plan (``plan``'s answer) with what the page draws: the scene and the picture."""
        from asmgrasp.service import view

        part, depth, pose, plan, cell = self.planned(upload, req)
        t0 = time.perf_counter()
        shown, legend = view.picture(part, depth, pose, plan, cell)
        drawn = {"scene": view.scene(part, pose, plan, cell), "picture": shown, "picture_legend": legend}
        answer = _answer(part, plan, req)
        answer["timings_ms"] = {**answer["timings_ms"], "view": (time.perf_counter() - t0) * 1e3}
        return {**answer, **drawn, "part": {"name": part.name, "family": part.family, "size": part.size.tolist()}}

    def simulate(self, upload: Upload, req: SimulateRequest) -> dict[str, Any]:
        from asmgrasp.service import view
        from asmgrasp.types import Displacement, Grasp

        cell = self.cell_of(req)
        part = self.part(upload, req)
        grasp, estimate = Grasp(*req.grasp), Displacement(*req.estimate)
        task = self.task_of(req, part)
        key = (req.mesh_id, *req.part_key(), req.task_id)
        cost = budget.simulate_cost(len(part.pieces), self.costs.trial_s(key, len(part.pieces)))
        with self.queue.slot(cost.within(self.queue.budget_s), "the simulation"):
            sims = (self.sims, (*key, cell.digest()))
            run = (view.simulate, part, grasp, estimate, req.pose, req.seed, cell, task, sims)
            answer, cpu_s = self.planning.submit(budget.cpu_timed, *run).result()
        self.costs.observe(key, cpu_s, 1)  # the build too: a trial's cost is what a trial asks
        return dict(answer)

    def make_task(self, fixture: Upload, req: PartRequest, frame: str, fixture_units: str, hold: bool) -> dict[str, Any]:
        """``POST /tasks``: the task of the part ``req`` names in the ``fixture`` mesh, kept; what the page draws."""
        from asmgrasp.service import tasks

        part = self.part(self.mesh(req.mesh_id), req)
        key = tasks.task_id(fixture.data, req.part_key(), req.mesh_id, (frame, fixture_units, hold))
        try:
            with self.queue.slot(budget.parse_s(len(fixture.data)), "reading the fixture"):
                task, spec = tasks.import_upload(fixture.data, fixture.suffix, part, fixture_units, frame, hold, self.max_faces)
        except AsmgraspError as exc:  # the message names the temporary file: name the upload instead
            names = {**self.known_paths}
            text = re.sub(r"'?/[^ ']*asmgrasp_fixture_[^ ']*'?", repr(fixture.name), str(exc))
            raise HTTPException(400, scrub(text, names)) from None
        finally:
            self.collect()
        self.tasks.put(key, task)
        return tasks.answer(key, task, spec, part)


def cell_from_toml(text: str) -> Cell:
    """The cell of a request's ``cell_toml``, or a 400 in one line: where the TOML breaks, or the key
    that is unknown, missing or bad (``cell_from_dict``'s message)."""
    import tomllib

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise HTTPException(400, f"cell_toml is not valid TOML: {exc}") from None
    except RecursionError:
        raise HTTPException(400, "cell_toml is nested too deeply; a cell file is four flat tables") from None
    try:
        return cell_from_dict(data)
    except ConfigError as exc:
        raise HTTPException(400, f"cell_toml: {exc}") from None


def cell_list(default: Cell) -> dict[str, Any]:
    """``GET /cells``: each preset's summary, description and gripper's dimensions (what the 3D view
    draws), and which is the server's default (listed too where it came from a file, not a preset)."""
    from asmgrasp.service.view import gripper_dimensions

    def entry(cell: Cell, preset: bool) -> dict[str, Any]:
        summary = cell.summary()
        dims = gripper_dimensions(cell.gripper)
        is_default = summary["digest"] == default.digest()
        return {**summary, "description": cell.description, "dimensions": dims, "preset": preset, "default": is_default}

    listed = [entry(get_cell(name), True) for name in presets()]
    if not any(e["default"] for e in listed):
        listed.append(entry(default, False))  # a file's cell: a request gets it by naming no cell
    return {"cells": listed, "default": default.name}


def _verified(part: Any, plan: Any, req: PlanRequest, pose: Any, cell: Cell, task: Any, sims: Simulators, key: Any) -> Any:
    """The plan with its best ``req.verify`` grasps checked in simulation in ``cell``, the part at
    ``pose``, inserted into its family's fixture or the user's assembly ``task``, on a simulator
    kept for the part (``sims``, by ``key``) or built now. One thread: a slot of the queue is one
    core, and its CPU time is what the budget measures."""
    from asmgrasp.planner.verify import verified_plan

    with sims.borrow(key, _build(part, cell, task)) as sim:
        return verified_plan(plan, sim, req.seed, req.verify, req.verify_draws, at=pose)


def _build(part: Any, cell: Cell, task: Any) -> Callable[[], Any]:
    def build() -> Any:
        from asmgrasp.sim.insert import InsertionSimulator

        return InsertionSimulator(part, cell=cell, task=task)

    return build


def _answer(part: Any, plan: Any, req: PlanRequest) -> dict[str, Any]:
    """``POST /plan``'s answer: the plan, the compensated insertion target and the insertion frame."""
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


def create_app(
    models_dir: str | None = None,
    max_upload_bytes: int = 20 * 2**20,
    max_store_bytes: int = 256 * 2**20,
    request_timeout_s: float = 30.0,
    cell: Cell | str | None = None,
    max_faces: int = MAX_FACES,
    queue: WorkQueue | None = None,
) -> FastAPI:
    """The service. ``max_upload_bytes``: the largest upload (413 over it); ``max_store_bytes``: the
    bound of the uploads and parsed parts kept between requests (least recently used out first; an
    upload bigger than it: 413); ``request_timeout_s``: how long a request body may stall (408);
    ``cell``: the cell of a request that names none (a preset, a TOML file, or None: franka_hand);
    ``max_faces``: an uploaded mesh of more triangles is refused (400, with the count); ``queue``: the
    work queue and the budget (default: as many computing as cores, as many waiting, 120 s; it is
    ``app.state.queue``)."""
    from asmgrasp.models.io import load_models

    if max_store_bytes <= 0 or max_upload_bytes <= 0 or not request_timeout_s > 0:
        raise ValueError("max_upload_bytes, max_store_bytes and request_timeout_s must be positive")
    default = get_cell(cell)  # before the models load: a bad cell is refused at once
    queue = queue or WorkQueue(os.cpu_count() or 1, os.cpu_count() or 1, DEFAULT_BUDGET_S)
    svc = _Service(load_models(models_dir, default), max_upload_bytes, max_store_bytes, default, max_faces, queue)
    app = FastAPI(title="asmgrasp planning service", version="1")
    app.state.queue = queue
    app.add_middleware(ShedWhenFull, queue=queue, paths=COMPUTING_ROUTES)  # innermost: inside the body's bounds
    app.add_middleware(BodyTimeout, timeout_s=request_timeout_s)
    app.add_middleware(BodyLimit, json_bytes=MAX_JSON_BYTES, upload_bytes=max_upload_bytes)  # outermost: checked first
    _add_error_handlers(app, svc)
    # the routes in the order the OpenAPI schema lists them
    _add_status_routes(app, svc)
    _add_mesh_routes(app, svc)
    _add_plan_routes(app, svc)
    _add_page_routes(app, svc)
    return app


def _add_error_handlers(app: FastAPI, svc: _Service) -> None:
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


def _add_status_routes(app: FastAPI, svc: _Service) -> None:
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


def _add_mesh_routes(app: FastAPI, svc: _Service) -> None:
    """``POST /meshes``: read, check and keep an upload; its id."""

    @app.post("/meshes")
    def upload(file: UploadFile = File(...), units: Literal["m", "mm"] = Form("m")) -> dict[str, Any]:  # noqa: B008
        found = svc.read(file)
        svc.check(found, units)
        return {"mesh_id": svc.keep(found)}


def _add_plan_routes(app: FastAPI, svc: _Service) -> None:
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
                pose=tuple(where),  # type: ignore[arg-type]  # validated: three numbers on the table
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


def _add_page_routes(app: FastAPI, svc: _Service) -> None:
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


def _insertion_target(part: Any, plan: Any, part_yaw: float) -> dict[str, Any]:
    """The insertion frame in the hand's frame (origin at the grasp point, x along the closing axis,
    z up) once the part has moved by the predicted displacement: position (m) and yaw (rad)."""
    from asmgrasp.service.view import turn_z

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
