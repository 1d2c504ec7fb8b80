"""A part located in an uploaded depth image (``POST /locate``, and the locating of ``POST
/plan/located``): the uploads read within the service's bounds, written to a temporary directory
the server names (removed after), read by the perception readers as the command line reads its
files (:func:`asmgrasp.perception.request.read_scene`: the same formats, the same checks, the same
one-line refusals), the part located (:func:`asmgrasp.perception.request.locate_scene`), and what
the page draws: the depth image as a point cloud in the camera frame (at most
:data:`MAX_CLOUD_POINTS`) and the mesh where it was located.

Every refusal names its field: a :class:`FieldError` (400, or 413 for an upload over the limit)
answers ``{"detail": the reader's message, "field": the form's field}``, the message naming each
upload as its client called it and each command-line flag as the form's field (``--roi``:
``roi``), never a server path. Nothing is kept and nothing written but the temporary files.
"""

from __future__ import annotations

import base64
import json
import math
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import HTTPException, UploadFile

from asmgrasp.errors import InputError
from asmgrasp.service.scrub import client_name, scrub

#: The most points of the depth image's cloud an answer carries (a regular grid of its pixels).
MAX_CLOUD_POINTS = 20_000
#: The mesh formats an upload may be (the loader's).
MESH_SUFFIXES = (".stl", ".obj", ".ply")
#: The command line's flags in a reader's message, and the form's field each is.
FLAGS = {
    "--depth-scale": "depth_scale",
    "--camera-pose": "camera_pose",
    "--hand-pose": "hand_pose",
    "--depth": "depth",
    "--camera": "camera",
    "--roi": "roi",
    "--mask": "mask",
    "--topic": "topic",
    "--units": "units",
    "--tcp": "tcp",
}
#: A ROS name (a topic: ``/camera/depth/image_rect_raw``): words joined by slashes, no dots.
_ROS_NAME = re.compile(r"(?<![\w.~-])/[A-Za-z_~]\w*(?:/[A-Za-z_]\w*)*(?![\w.-])")
#: A camera typed as text: numbers and commas (fx,fy,cx,cy[,width,height]), never a file's name.
_INLINE = re.compile(r"\s*[-+0-9.eE]+(\s*,\s*[-+0-9.eE]+)+\s*")


class FieldError(HTTPException):
    """A refusal of one field of a form: ``{"detail": message, "field": field}`` (and ``more``); the
    message names no server path (:func:`said` makes a reader's so)."""

    def __init__(self, status: int, field: str, message: str, more: dict[str, Any] | None = None) -> None:
        super().__init__(status, message)
        self.field, self.more = field, dict(more or {})


@dataclass(frozen=True)
class Given:
    """An upload: its bytes, the suffix it is written under and the name its client gave it."""

    data: bytes
    suffix: str
    name: str


def upload(file: UploadFile, field: str, limit: int, suffixes: tuple[str, ...] | None = None) -> Given:
    """The bytes of the uploaded ``file`` (the form's ``field``), at most ``limit`` (413 over it);
    400 where it is empty or (``suffixes``) not of a format named there."""
    name = client_name(file.filename) if file.filename else field
    suffix = Path(name).suffix.lower()
    if suffixes is not None and suffix not in suffixes:
        raise FieldError(400, field, f"{field} must be {', '.join(suffixes[:-1])} or {suffixes[-1]}, got {name!r}")
    data = file.file.read(limit + 1)
    if len(data) > limit:
        raise FieldError(413, field, f"{field} {name!r} is over the upload limit of {limit} bytes")
    if not data:
        raise FieldError(400, field, f"{field} {name!r} is empty")
    return Given(data, suffix if re.fullmatch(r"\.[a-z0-9]{1,8}", suffix) else "", name)


@dataclass(frozen=True)
class SceneUploads:
    """A locate request's uploads and fields: the depth image, the camera (an upload or its text),
    the mesh (in ``units``), the ROI or the mask, the depth scale and the bag's topic."""

    depth: Given
    camera: Given | str | None
    mesh: Given
    units: str
    roi: str | None = None
    mask: Given | None = None
    depth_scale: float | None = None
    topic: str | None = None

    def nbytes(self) -> int:
        files = (self.depth, self.camera, self.mesh, self.mask)
        return sum(len(f.data) for f in files if isinstance(f, Given))


def scene_uploads(form: Any, mesh: Given, units: str, limit: int) -> SceneUploads:
    """The uploads of a form holding the scene's fields (:data:`asmgrasp.service.forms.SCENE_FIELDS`),
    each read within ``limit`` bytes; the camera's text checked to be numbers (never a file's name)."""
    return SceneUploads(
        depth=upload(form.depth, "depth", limit),
        camera=camera_given(form.camera, limit),
        mesh=mesh,
        units=units,
        roi=form.roi,
        mask=None if form.mask is None else upload(form.mask, "mask", limit),
        depth_scale=form.depth_scale,
        topic=form.topic,
    )


def camera_given(camera: UploadFile | str | None, limit: int) -> Given | str | None:
    """A form's ``camera``: its upload (within ``limit`` bytes), its text checked to be numbers
    (``fx,fy,cx,cy``: never a file's name on the server), or None."""
    if isinstance(camera, str):
        if not _INLINE.fullmatch(camera):
            text = f"camera {camera[:80]!r} is neither a camera file (upload it) nor fx,fy,cx,cy in pixels (numbers)"
            raise FieldError(400, "camera", said(text, {}))
        return camera
    return None if camera is None else upload(camera, "camera", limit)


def camera_pose(text: str, field: str = "camera_pose") -> Any:
    """A pose in the robot base frame as a form's ``field`` spells it (the camera's; ``/observe``'s
    hand's): ``x,y,z,qx,qy,qz,qw`` (m, a unit quaternion) or its 4 x 4 matrix as JSON rows (or
    ``{"matrix": rows}``), checked a rotation."""
    from asmgrasp.planner.robot import pose_from_values

    t = text.strip()
    try:
        values = json.loads(t) if t.startswith(("[", "{")) else [float(v) for v in t.split(",")]
    except (ValueError, RecursionError):
        raise FieldError(
            400,
            field,
            f"{field} must be x,y,z,qx,qy,qz,qw (m, a unit quaternion) or a 4 x 4 matrix as JSON rows, got {t[:80]!r}",
        ) from None
    if isinstance(values, dict):
        values = values.get("matrix", values)
    try:
        return pose_from_values(values, field)
    except InputError as exc:
        raise FieldError(400, field, str(exc)) from None


@dataclass(frozen=True, eq=False)
class Seen:
    """What a locate request found: the scene read (:class:`asmgrasp.perception.request.Scene`),
    the mesh made ready, the answer (:class:`asmgrasp.perception.model.Located`), the sources in
    the client's names, and the time of each step (ms)."""

    scene: Any
    model: Any
    found: Any
    sources: dict[str, str]
    timings_ms: dict[str, float]


def locate(given: SceneUploads, max_faces: int, known: dict[str, str]) -> Seen:
    """``given`` read and located (in a temporary directory the server names, removed after); a
    :class:`FieldError` naming the field where a reader refuses it (``known``: the server's paths
    and what a message calls them)."""
    from asmgrasp.perception.locate import mesh_model
    from asmgrasp.perception.request import locate_scene, read_scene

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="asmgrasp_locate_") as tmp:
        where = Path(tmp)
        paths = {
            field: _written(where, field, f)
            for field, f in (("depth", given.depth), ("camera", given.camera), ("mesh", given.mesh), ("mask", given.mask))
            if isinstance(f, Given)
        }
        names = {str(p): f.name for p, f in ((paths[k], getattr(given, k)) for k in paths)} | {tmp: "the upload"} | known
        camera = str(paths["camera"]) if "camera" in paths else given.camera if isinstance(given.camera, str) else None
        mask = str(paths["mask"]) if "mask" in paths else None
        try:
            mesh = _mesh(paths["mesh"], given.units, max_faces)
            scene = read_scene(str(paths["depth"]), camera, mesh, "m", given.roi, mask, given.depth_scale, given.topic)
            read = time.perf_counter()
            model = mesh_model(mesh)
            found = locate_scene(scene, model=model)
        except InputError as exc:
            raise refused(str(exc), {k: str(p) for k, p in paths.items()}, names, given) from None
    done = time.perf_counter()
    sources = {k: said(v, names) for k, v in scene.sources.items()}
    return Seen(scene, model, found, sources, {"read": (read - t0) * 1e3, "locate": (done - read) * 1e3})


def _written(where: Path, field: str, given: Given) -> Path:
    path = where / f"{field}{given.suffix}"
    path.write_bytes(given.data)
    return path


def _mesh(path: Path, units: str, max_faces: int) -> Any:
    """The mesh as :func:`asmgrasp.perception.request.read_mesh_file` reads it, within the server's
    face bound: metres, in the file's own axes."""
    from asmgrasp.cad.load import check_size, read_mesh, read_mesh_bytes
    from asmgrasp.perception.request import MESH_UNITS

    if units not in MESH_UNITS:
        raise InputError(f"--units must be one of {', '.join(MESH_UNITS)}, got {units!r}")
    mesh = read_mesh(read_mesh_bytes(path), path, max_faces)
    mesh.apply_scale(MESH_UNITS[units])
    check_size(mesh, path, units)
    return mesh


def said(message: str, names: dict[str, str]) -> str:
    """``message`` in the client's words: its uploads by their names (``names``: the server's paths
    and what to call them), any other server path ``<path>`` but a bag's topic names (``/camera/depth``
    after the word "topic": the client's, not the server's), the flags as the form's fields."""
    text = scrub_known(message, names)
    kept: dict[str, str] = {}

    def keep(m: re.Match[str]) -> str:
        kept[f"\x00{len(kept)}\x00"] = m.group(0)
        return f"\x00{len(kept) - 1}\x00"

    at = text.find("topic")
    if at >= 0:
        text = text[:at] + _ROS_NAME.sub(keep, text[at:])
    text = scrub(text)
    for token, name in kept.items():
        text = text.replace(token, name)
    return re.sub(r"--[a-z][a-z-]*", lambda m: FLAGS.get(m.group(0), m.group(0)), text)


def scrub_known(message: str, names: dict[str, str]) -> str:
    for path, name in sorted(names.items(), key=lambda kv: -len(kv[0])):
        message = message.replace(path, name)
    return message


def refused(message: str, paths: dict[str, str], names: dict[str, str], given: Any) -> FieldError:
    """A reader's refusal as a 400 naming the field it is about: the depth scale or the topic where
    the request gave one and the message speaks of it, else the upload it names (the depth image
    first: a size that differs from the camera's is the image's), else the words it uses."""
    field = _field_of(message, paths, given)
    return FieldError(400, field, said(message, names))


def _field_of(message: str, paths: dict[str, str], given: Any) -> str:
    low = message.lower()
    if getattr(given, "depth_scale", None) is not None and "depth scale" in low:
        return "depth_scale"
    if getattr(given, "topic", None) is not None and "topic" in low:
        return "topic"
    for field in ("depth", "mask", "camera", "mesh"):
        if field in paths and paths[field] in message:
            return field
    for word, field in (
        ("--units", "units"),
        ("roi", "roi"),
        ("mask", "mask"),
        ("camera", "camera"),
        ("mesh", "mesh"),
        ("topic", "topic"),
    ):
        if word in low:
            return field
    return "depth"


def _b64(array: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(array, dtype=dtype).tobytes()).decode("ascii")


def cloud(depth: np.ndarray, camera: Any, region: np.ndarray | None, limit: int = MAX_CLOUD_POINTS) -> dict[str, Any]:
    """The depth image's measured pixels as points in the camera frame (m), every ``step``-th row
    and column (the smallest step leaving at most ``limit``), with whether each is in the region."""
    valid = depth > 0
    step = max(1, math.ceil(math.sqrt(int(valid.sum()) / limit)))
    grid = np.zeros_like(valid)
    grid[::step, ::step] = valid[::step, ::step]
    v, u = np.nonzero(grid)
    if len(v) > limit:  # a step of 1 on a small image cannot leave more; kept for any other
        keep = np.linspace(0, len(v) - 1, limit).astype(np.intp)
        v, u = v[keep], u[keep]
    points = camera.rays(u, v) * depth[v, u][:, None].astype(np.float64)
    z = depth[valid]
    return {
        "points": _b64(points, "<f4"),
        "count": len(v),
        "step": step,
        "in_region": None if region is None else _b64(region[v, u], "u1"),
        "depth_m": [float(z.min()), float(z.max())],
        "encoding": "base64 little-endian float32 x, y, z (camera frame, m); in_region: one byte a point (1: in the ROI or mask)",
    }


def placed_mesh(mesh: Any, pose: np.ndarray | None) -> dict[str, Any] | None:
    """The mesh's vertices where the locator put them (the pose applied: camera frame, m) and its
    faces; None where nothing was located."""
    if pose is None:
        return None
    vertices = np.asarray(mesh.vertices, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]
    faces = np.asarray(mesh.faces)
    return {
        "vertices": _b64(vertices, "<f4"),
        "faces": _b64(faces, "<u4"),
        "counts": [len(vertices), len(faces)],
        "encoding": "base64 little-endian: vertices float32 x, y, z (camera frame, m: the located pose applied); "
        "faces uint32 triples",
    }


def answer(seen: Seen) -> dict[str, Any]:
    """``POST /locate``'s answer: the locator's (``Located.to_json()``) and what the page draws."""
    scene, cam = seen.scene, seen.scene.camera
    t0 = time.perf_counter()
    drawn = {
        "cloud": cloud(scene.depth, cam, scene.region),
        "mesh": placed_mesh(scene.mesh, seen.found.pose),
        "image": {
            "width": cam.width,
            "height": cam.height,
            "camera": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "distortion": list(cam.distortion)},
            "region": "none" if scene.region is None else "roi or mask",
            "sources": seen.sources,
        },
    }
    drawing = (time.perf_counter() - t0) * 1e3
    return {**seen.found.to_json(), **drawn, "timings_ms": {**seen.timings_ms, "drawing": drawing}}
