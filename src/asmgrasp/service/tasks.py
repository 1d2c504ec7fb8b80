"""The service's users' assemblies: ``POST /tasks`` makes a task of a fixture mesh and a kept part
(``asmgrasp tasks import``'s), keeps it, and answers what the page draws (the fixture and the part
seated in it, the mating frame); ``/plan``, ``/plan/view`` and ``/simulate`` take its ``task_id``.

Tasks are kept in memory, the most recently used :data:`MAX_TASKS` (each holds its fixture's pieces).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.service.scrub import scrub

#: Tasks the service keeps (least recently used first out).
MAX_TASKS = 16


class TaskStore:
    """The kept tasks by id (thread-safe, bounded by count)."""

    def __init__(self, most: int = MAX_TASKS) -> None:
        self.most = most
        self._tasks: OrderedDict[str, Any] = OrderedDict()
        self._lock = threading.Lock()

    def put(self, key: str, task: Any) -> None:
        with self._lock:
            self._tasks[key] = task
            self._tasks.move_to_end(key)
            while len(self._tasks) > self.most:
                self._tasks.popitem(last=False)

    def get(self, key: str) -> Any | None:
        with self._lock:
            task = self._tasks.get(key)
            if task is not None:
                self._tasks.move_to_end(key)
            return task


def task_id(fixture: bytes, part_key: tuple[Any, ...], mesh_id: str, settings: tuple[Any, ...]) -> str:
    return hashlib.sha256(repr((hashlib.sha256(fixture).hexdigest(), mesh_id, part_key, settings)).encode()).hexdigest()


def import_upload(
    data: bytes,
    suffix: str,
    part: Any,
    max_faces: int,
    *,
    fixture_units: str,
    frame: str,
    hold: bool,
    feature: int | None = None,
    near: str | None = None,
    axis: str = "down",
) -> tuple[Any, dict[str, Any]]:
    """The task of ``part`` in the fixture mesh ``data``; an :class:`AsmgraspError` (with the temporary
    file's path in its message, for the caller to scrub) where it is refused."""
    from asmgrasp.cad.fixture import FixtureSettings, import_task
    from asmgrasp.errors import InputError
    from asmgrasp.tasks.assembly import Success
    from asmgrasp.tasks.side import parse_axis

    given: str | tuple[float, ...] = "auto"
    if frame.strip() != "auto":
        try:
            given = tuple(float(v) for v in frame.split(","))
        except ValueError:
            raise InputError(f"frame must be auto or X,Y,Z[,YAW] numbers, got {frame!r}") from None
        if not all(math.isfinite(v) for v in given):
            raise InputError(f"frame must be finite numbers, got {frame!r}")
    fd, name = tempfile.mkstemp(suffix=suffix, prefix="asmgrasp_fixture_")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        point = None if near is None else tuple(float(v) for v in near.split(","))
        settings = FixtureSettings(
            given,
            fixture_units,
            success=Success(release=not hold),
            name="fixture",
            max_faces=max_faces,
            feature=feature,
            near=point,  # type: ignore[arg-type]
            axis=parse_axis(axis),
        )
        task, spec, _ = import_task(name, part, settings)
    finally:
        Path(name).unlink(missing_ok=True)
    return task, spec


def _mesh_json(vertices: np.ndarray, faces: np.ndarray) -> dict[str, Any]:
    return {"vertices": np.round(vertices, 6).ravel().tolist(), "faces": np.asarray(faces, dtype=np.int64).ravel().tolist()}


def answer(key: str, task: Any, spec: dict[str, Any], part: Any) -> dict[str, Any]:
    """``POST /tasks``'s answer: the task, its report, and the fixture and the seated part (fixture frame, m) to draw."""
    fixture = task.fixture(part)
    seat = spec["seat"]
    x, y, z, yaw = seat["part_pose"]
    c, s = math.cos(yaw), math.sin(yaw)
    v = np.asarray(part.mesh.vertices, dtype=float)
    placed = np.column_stack([x + c * v[:, 0] - s * v[:, 1], y + s * v[:, 0] + c * v[:, 1], z + v[:, 2]])
    return {
        "task_id": key,
        "task": spec["name"],
        "family": spec["family"],
        "feature": spec["feature"]["description"],
        "mating_frame": {"position": seat["frame"][:3], "yaw": seat["frame"][3], "in_file": seat["frame_in_file"]},
        "clearance_mm": seat["clearance"] * 1e3,
        "capture_mm": seat["capture"] * 1e3,
        "depth_mm": seat["depth"] * 1e3,
        "axis": list(seat.get("axis", (0.0, 0.0, -1.0))),  # the way the part goes in (fixture frame)
        "thresholds_mm": [t * 1e3 for t in spec["thresholds"]],
        "report": [scrub(str(line)) for line in spec["report"]],  # no server path (the import cache's)
        "fixture_pieces": len(fixture.pieces),
        "fixture_mesh": _mesh_json(np.asarray(fixture.mesh.vertices), np.asarray(fixture.mesh.faces)),
        "seated_part_mesh": _mesh_json(placed, np.asarray(part.mesh.faces)),
        "frame": "fixture frame: its bounding box centred, its bottom on the table; m, rad",
    }
