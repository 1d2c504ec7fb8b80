"""A task directory verified as a dataset is (issue 39): every file's SHA-256 in ``task.json``
(written last, with its own digest over the rest of its content), checked by every verb on load,
and the seat, the fit and the thresholds checked against what a task can hold and the fixture it
stands in, so that a damaged or edited task is refused in one line naming the file or the field.
:func:`asmgrasp.tasks.assembly.load_task` runs these; ``tasks import`` (``cad.fixture.write_task``)
writes the digests."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from asmgrasp.errors import InputError


def file_digest(path: Path) -> str:
    """A file's SHA-256 (hex)."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def task_digest(spec: dict[str, Any]) -> str:
    """The SHA-256 of a ``task.json``'s content but its own ``digest`` (canonical JSON): what makes
    any later change to the file, a moved seat or a wrong part digest, seen on load."""
    import hashlib

    body = {k: v for k, v in spec.items() if k != "digest"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


#: The feature kinds a task's ``feature`` may name (:mod:`asmgrasp.tasks.feature`).
FEATURE_KINDS = ("hole", "slot", "pocket", "bosses", "shaft", "boss", "pins", "corner")


def check_files(d: Path, spec: dict[str, Any]) -> None:
    """The digests ``tasks import`` wrote (a task of format 1, written before them, has none: not
    checked; one of format 2 must have them)."""
    files = spec.get("files")
    where = str(d / "task.json")
    if spec.get("format") == 1 and files is None and "digest" not in spec:
        return
    if files is None or "digest" not in spec:
        raise InputError(
            f"{where!r} is damaged: a task of format {spec.get('format')} lists its files and its own digest, and this one "
            f"lacks {'its files' if files is None else 'its digest'}: import the task again"
        )
    if spec.get("digest") != task_digest(spec):
        raise InputError(
            f"{where!r} was changed since `asmgrasp tasks import` wrote it (its digest differs): import the task again"
        )
    if not isinstance(files, dict) or not files:
        raise InputError(f"{where!r} is damaged: its files are not a list of names and digests")
    for name, digest in files.items():
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}", name) or ".." in name:
            raise InputError(f"{where!r} lists a file {name!r} that is not a plain file name in the task directory")
        f = d / name
        if not f.is_file():
            raise InputError(f"{str(d)!r} lacks {name}, which the task lists: import the task again")
        if file_digest(f) != digest:
            raise InputError(
                f"{str(f)!r} was changed since `asmgrasp tasks import` wrote it (its SHA-256 is not the one in task.json): "
                "import the task again"
            )


def check_seat(d: Path, spec: dict[str, Any], fixture: Any) -> None:
    """The seat, the fit and the thresholds against what a task can hold and the fixture it is in."""
    where = str(d / "task.json")
    seat = spec["seat"]
    try:
        clearance = float(seat["clearance"])
        capture = float(seat.get("capture", clearance))
        thresholds = [float(t) for t in spec["thresholds"]]
        kind = spec.get("feature", {}).get("kind") if isinstance(spec.get("feature"), dict) else None
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{where!r} is damaged: {type(exc).__name__} {exc}") from None
    if not (0.0 <= clearance <= 0.02 and math.isfinite(clearance)):
        raise InputError(f"{where!r}: the seat's clearance must be 0-20 mm a side, got {clearance * 1e3:g} mm")
    if not (clearance <= capture <= 0.05):
        raise InputError(
            f"{where!r}: the seat's capture must be the clearance ({clearance * 1e3:g} mm) to 50 mm, got {capture * 1e3:g} mm"
        )
    if not all(0.0 < t <= 0.1 and math.isfinite(t) for t in thresholds) or thresholds != sorted(thresholds, reverse=True):
        raise InputError(f"{where!r}: the thresholds must be decreasing lengths in (0, 100] mm, got {thresholds}")
    if kind is not None and kind not in FEATURE_KINDS:
        raise InputError(f"{where!r}: the feature's kind must be one of {', '.join(FEATURE_KINDS)}, got {kind!r}")
    lo, hi = fixture.mesh.vertices.min(0), fixture.mesh.vertices.max(0)
    x, y, z = (float(v) for v in seat["frame"][:3])
    margin = 0.01
    if not (lo[0] - margin <= x <= hi[0] + margin and lo[1] - margin <= y <= hi[1] + margin and -1e-4 <= z <= hi[2] + margin):
        raise InputError(
            f"{where!r}: the seat at ({x * 1e3:.1f}, {y * 1e3:.1f}, {z * 1e3:.1f}) mm is not at the fixture, which spans "
            f"({lo[0] * 1e3:.1f}..{hi[0] * 1e3:.1f}, {lo[1] * 1e3:.1f}..{hi[1] * 1e3:.1f}, 0..{hi[2] * 1e3:.1f}) mm"
        )
