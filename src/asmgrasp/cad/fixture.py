"""A user's fixture mesh and part made into an assembly task (``asmgrasp tasks import``).

The fixture mesh is read, repaired, checked and decomposed as a part's (:func:`asmgrasp.cad.mesh.load_mesh_part`:
one solid, convex pieces by slicing or CoACD; a CAD export of loose triangles or of faces written
apart is welded there), placed with its bounding box centred and its bottom
on the table (the *fixture frame*; it stands static at the cell's fixture origin). The mating
frame is where the part's insertion frame goes when the part is seated:

* ``--frame auto``: the feature the part fits (a hole, a slot, a shaft, a pattern of pins, a pocket
  between walls: :mod:`asmgrasp.tasks.seat`) and the part's seat in it, the pose of largest
  clearance with the part's bottom on the feature's floor (or on its lowest shoulder the part
  rests on: a counterbore's step, a stepped shaft's). Of several features it fits, the tightest
  fit; several that fit it equally (to :data:`EQUAL_FIT`) in different places are refused, listed,
  for ``--feature N`` (the feature's number in :func:`feature_rows`, ``asmgrasp tasks features``)
  or ``--near X,Y`` (the feature nearest that point of the fixture file) to choose;
* ``--frame X,Y,Z[,YAW]`` in the fixture file's coordinates and units: the mating frame given (the
  part seated with its insertion frame there; its clearance measured against the nearest feature).

With a level ``--axis`` (a socket in a wall, a shaft lying flat) the socket is found along the axis
or given, and the part pushed in level: :mod:`asmgrasp.cad.side`.

Refused in one line with the numbers: a fixture with no feature, and a part that overlaps the
fixture wherever it sits (negative clearance). The task directory holds ``task.json`` (the seat,
the success test, IQN's thresholds, the report), the fixture's ``fixture.{json,stl,xml}``, a copy of
the part's files (``part.{json,stl,xml}``), and ``frames.png``, the seat drawn.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.cad.settings import UNITS
from asmgrasp.cad.side import Seated, check_level, from_the_side
from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import Fixture, write_fixture
from asmgrasp.parts.part import Part, json_bytes
from asmgrasp.tasks import seat as seats
from asmgrasp.tasks.assembly import DOWN, FORMAT, AssemblyTask, Success, check_axis, part_key, seat_target, thresholds_for


@dataclass(frozen=True)
class FixtureSettings:
    """How a fixture mesh becomes a task (lengths in the file's ``units`` where they are the file's).

    Attributes:
        frame: "auto" or (x, y, z[, yaw]) of the mating frame in the fixture file.
        depth: how far (m) the part's bottom goes below the feature's entrance to be seated (default the feature's depth).
        name: the task's name (default: the fixture file's stem).
        axis: the way the part goes in (the fixture file's axes, which the import does not turn):
            straight down (a feature found from above) or level (a socket found along it).
    """

    frame: str | tuple[float, ...] = "auto"
    units: str = "m"
    depth: float | None = None
    name: str | None = None
    success: Success = field(default_factory=Success)
    decompose: str = "auto"
    max_faces: int | None = None
    feature: int | None = None
    near: tuple[float, float] | None = None
    axis: tuple[float, float, float] = DOWN

    @property
    def level(self) -> bool:
        """Whether the part goes in from the side (a level axis)."""
        return self.axis[2] > -0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", check_axis(self.axis, "--axis"))
        if self.units not in UNITS:
            raise InputError(f"--units must be mm or m, got {self.units!r}")
        if isinstance(self.frame, str):
            if self.frame != "auto":
                raise InputError(f"--frame must be auto or X,Y,Z[,YAW], got {self.frame!r}")
        elif len(self.frame) not in (3, 4) or not all(math.isfinite(v) for v in self.frame):
            raise InputError(f"--frame must be auto or X,Y,Z[,YAW] finite numbers, got {self.frame!r}")
        if self.depth is not None and not (isinstance(self.depth, float | int) and 0.0005 <= self.depth <= 0.2):
            raise InputError(f"--depth must be 0.5-200 mm, got {self.depth!r} m")
        if self.feature is not None and (isinstance(self.feature, bool) or not isinstance(self.feature, int) or self.feature < 1):
            raise InputError(f"--feature must be a feature's number (1, 2, ...: asmgrasp tasks features), got {self.feature!r}")
        if self.near is not None and (len(self.near) != 2 or not all(math.isfinite(v) for v in self.near)):
            raise InputError(f"--near must be X,Y finite numbers, got {self.near!r}")
        if self.feature is not None and self.near is not None:
            raise InputError("--feature and --near both choose the feature: give one")
        if (self.feature is not None or self.near is not None) and not isinstance(self.frame, str):
            raise InputError("--feature and --near choose the feature of --frame auto; a given --frame needs neither")
        if self.depth is not None and not isinstance(self.frame, str):
            raise InputError("--depth is for --frame auto (how far into the feature the part sits); a given --frame's z sets it")
        if self.level:
            check_level(self.axis, self.frame, self.feature, self.near)


def task_name(path: Path, name: str | None) -> str:
    stem = name if name is not None else re.sub(r"[^A-Za-z0-9_-]+", "_", path.stem).strip("_") or "task"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", stem):
        raise InputError(f"--name must be 1-64 letters, digits, - or _, got {stem!r}")
    return stem


def _trimesh(part: Part) -> Any:
    import trimesh

    return trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)


def _check_given(s: seats.Seat, given: tuple[float, ...], part: Part, scale: float, shift: Any) -> None:
    """A given ``--frame`` that no seat can be: the part below the table, above the feature's
    entrance, away from every feature, or where no clearance can be measured; refused naming it."""
    f = s.feature
    in_file = [f"{(v - o) / scale:g}" for v, o in zip(given[:3], shift, strict=True)]
    where = f"--frame {','.join(in_file)}"
    bottom = float(s.pose[2])
    if bottom < -1e-4:
        raise InputError(f"{where} puts the part's bottom {-bottom * 1e3:.2f} mm below the table (the fixture stands on it)")
    if bottom > f.top + 1e-4:
        raise InputError(
            f"{where} puts the part's bottom {(bottom - f.top) * 1e3:.2f} mm above the entrance of the nearest feature "
            f"({f.describe()}): a seat is in a feature, not above it"
        )
    size = float(np.linalg.norm(np.ptp(np.asarray(part.mesh.vertices)[:, :2], axis=0)))
    off = math.hypot(given[0] - f.centre[0], given[1] - f.centre[1])
    if off > f.width + size:
        raise InputError(
            f"{where} is {off * 1e3:.1f} mm from the nearest mating feature ({f.describe()}): the part must sit in one"
        )
    if not math.isfinite(s.clearance):
        raise InputError(f"{where}: the part there does not meet the nearest feature ({f.describe()}), so no fit can be measured")


def _given_seat(part: Part, frame: tuple[float, ...], stack: list[seats.Layer], part_stack: list[seats.Layer]) -> seats.Seat:
    """The seat that puts the part's insertion frame at ``frame`` (fixture frame, m; yaw rad)."""
    yaw = (frame[3] if len(frame) == 4 else part.insertion_frame.yaw) - part.insertion_frame.yaw
    p = np.asarray(part.insertion_frame.position)
    c, s = math.cos(yaw), math.sin(yaw)
    x, y, z = frame[0] - (c * p[0] - s * p[1]), frame[1] - (s * p[0] + c * p[1]), frame[2] - p[2]
    found = seats.features(stack)
    if not found:
        raise InputError("the fixture has no hole, shaft, pins or pocket to measure the given frame's clearance against")
    near = min(found, key=lambda f: math.hypot(f.centre[0] - frame[0], f.centre[1] - frame[1]))
    feature = seats.Feature(near.kind, near.centre, near.yaw, near.top, z, near.region, near.width, near.round)
    pairs = seats.pairs(part_stack, stack, feature)
    gap = seats.clearance_at((x, y, yaw), pairs, feature) if pairs else math.inf
    return seats.Seat(feature, (x, y, z, yaw % (2 * math.pi)), gap, gap)


def load_fixture(p: Path, settings: FixtureSettings) -> tuple[Part, list[str], list[seats.Layer]]:
    """The fixture mesh as a part (repaired, one solid, in the fixture frame: its insertion frame the
    file's origin), what its import reported, and its layers."""
    from asmgrasp.cad.settings import MAX_FACES

    fx_part, report = load_mesh_part(
        p,
        "shape",
        insertion_frame=(0.0, 0.0, 0.0),
        units=settings.units,
        decompose=settings.decompose,
        name="fixture",
        max_faces=MAX_FACES if settings.max_faces is None else settings.max_faces,
    )
    return fx_part, list(report), seats.layers(_trimesh(fx_part))


def feature_rows(
    fixture_path: str | Path, settings: FixtureSettings, part: Part | None = None
) -> tuple[list[dict[str, Any]], list[str]]:
    """Every mating feature of the fixture mesh (``asmgrasp tasks features``), numbered as
    ``--feature`` takes them, in the fixture file's coordinates (mm): its kind, centre, axis, size,
    depth (a hole, a pocket) or height (a boss), its shoulders, and with ``part``, whether and
    with what clearance the part fits it; and the fixture's import report."""
    p = Path(fixture_path)
    fx_part, report, stack = load_fixture(p, settings)
    shift = np.asarray(fx_part.insertion_frame.position)
    found = list(enumerate(seats.features(stack), start=1))
    seated = dict(seats.seat_each(stack, seats.layers(_trimesh(part)), found, settings.depth)) if part is not None else {}
    rows = []
    for k, f in found:
        length, _ = seats.extent(f.region)
        row: dict[str, Any] = {
            "index": k,
            "kind": f.label,
            "centre_mm": [round(float(v), 4) for v in (np.asarray(f.centre) - shift[:2]) * 1e3],
            "axis_deg": None if f.round else round(math.degrees(f.yaw), 3),
            "size": seats.size_text(f),
            "width_mm": round(f.width * 1e3, 4),
            "length_mm": None if f.round or f.bosses > 1 else round(length * 1e3, 4),
            "bosses": f.bosses,
            "entrance_mm": round(float(f.top - shift[2]) * 1e3, 4),
            "floor_mm": round(float(f.floor - shift[2]) * 1e3, 4),
            ("height_mm" if f.kind == "pins" else "depth_mm"): round((f.top - f.floor) * 1e3, 4),
            "shoulders": [{"z_mm": round(float(z - shift[2]) * 1e3, 4), "width_mm": round(w * 1e3, 4)} for z, _, w in f.steps],
            "description": seats.short_text(k, f, shift),
        }
        if k in seated:
            s = seated[k]
            row["fits"] = bool(s.clearance >= 0)
            row["clearance_mm"] = round(s.clearance * 1e3, 4) if math.isfinite(s.clearance) else None
            row["rests_on"] = "shoulder" if s.feature.shoulder else "floor"
            row["rests_at_mm"] = round(float(s.pose[2] - shift[2]) * 1e3, 4)
        rows.append(row)
    return rows, report


def _part_record(part: Part, source: str) -> dict[str, Any]:
    """What a task directory records of its part: its name, mesh digest, key (:func:`part_key`) and source file."""
    return {"name": part.name, "sha256": str(part.params.get("sha256", part.name)), "key": part_key(part), "source": source}


def _from_above(p: Path, stack: list[seats.Layer], part: Part, settings: FixtureSettings, scale: float, shift: Any) -> Seated:
    """The seat in a feature found from above (the part lowered in): found, chosen or given."""
    part_stack = seats.layers(_trimesh(part))
    if isinstance(settings.frame, str):
        near = None if settings.near is None else (settings.near[0] * scale + shift[0], settings.near[1] * scale + shift[1])
        s, how = seats.choose(str(p), stack, part_stack, shift, settings.feature, near, settings.depth)
    else:
        v = tuple(float(x) for x in settings.frame)
        given = (*(np.asarray(v[:3]) * scale + shift), *v[3:])
        s = _given_seat(part, given, stack, part_stack)
        how = "given"
        _check_given(s, given, part, scale, shift)
        if s.clearance < 0:
            over = seats.overlap_depth(part_stack, stack, s)
            raise InputError(f"the part cannot sit at the given --frame: it overlaps the fixture there by {over * 1e3:.2f} mm")
    travel = s.feature.top - s.pose[2]
    return Seated(
        s.pose,
        travel,
        s.clearance,
        s.capture,
        how,
        seats.feature_json(s.feature),
        f"feature ({how}): {s.feature.describe()} (fixture frame)",
        f"seated: the part's bottom {travel * 1e3:.2f} mm below the entrance; clearance {s.clearance * 1e3:.3f} mm per side, "
        f"capture {s.capture * 1e3:.3f} mm (with the chamfers)",
    )


def import_task(
    fixture_path: str | Path, part: Part, settings: FixtureSettings, part_source: str = ""
) -> tuple[AssemblyTask, dict[str, Any], list[str]]:
    """The task of ``part`` in the fixture mesh at ``fixture_path``, its ``task.json`` object and
    the report (what was repaired, the feature, the mating frame, the clearance)."""
    p = Path(fixture_path)
    name = task_name(p, settings.name)
    # from the side, the pieces are cut across the axis (sliced_along): the top-down ones are not kept
    loading = replace(settings, decompose="slice") if settings.level and settings.decompose == "auto" else settings
    fx_part, report, stack = load_fixture(p, loading)
    scale = UNITS[settings.units]
    shift = np.asarray(fx_part.insertion_frame.position)  # the file's origin in the fixture frame
    if settings.level:
        s = from_the_side(str(p), fx_part, part, settings.axis, settings.frame, settings.depth, settings.decompose, scale, shift)
    else:
        s = _from_above(p, stack, part, settings, scale, shift)
    frame = s.place(part.insertion_frame.position)
    yaw = (s.pose[3] + part.insertion_frame.yaw) % (2 * math.pi)
    in_file = (frame - shift) / scale
    report += [
        s.found,
        f"mating frame: {', '.join(f'{v:.6g}' for v in in_file)} {settings.units} in the fixture file, yaw {yaw:.4f} rad "
        f"(fixture frame: {', '.join(f'{1e3 * v:.3f}' for v in frame)} mm)",
        s.seated,
    ]
    thresholds = thresholds_for(s.capture)
    report.append("IQN thresholds (lateral error): " + ", ".join(f"{1e3 * t:.2f}" for t in thresholds) + " mm")
    seat_json: dict[str, Any] = {
        "frame": [*(float(v) for v in frame), float(yaw)],
        "frame_in_file": [*(float(v) for v in in_file), float(yaw)],
        "part_pose": list(s.pose),
        "depth": float(s.depth),
        "clearance": float(s.clearance),
        "capture": float(s.capture),
        "how": s.how,
    }
    if settings.level:  # a seat from above records no axis: its task.json is as before axes were
        seat_json["axis"] = list(settings.axis)
    spec = {
        "format": FORMAT,
        "kind": "assembly",
        "name": name,
        "family": part.family,
        "units": "SI: metres, radians",
        "frame": "fixture frame: the fixture's bounding box centred, its bottom on the table (z = 0)",
        "part": _part_record(part, part_source),
        "fixture": {
            "source": p.name,
            "sha256": fx_part.params["sha256"],
            "units": settings.units,
            "origin_in_frame": shift.tolist(),
        },
        "feature": s.feature,
        "seat": seat_json,
        "success": settings.success.to_json(),
        "thresholds": list(thresholds),
        "report": report,
    }
    fixture = Fixture(
        "fixture",
        "assembly",
        {"task": name, "source": p.name},
        s.pieces or fx_part.pieces,
        fx_part.mesh,
        (seat_target(seat_json),),
    )
    return AssemblyTask(spec, fixture, part_key(part)), spec, report


def write_task(task: AssemblyTask, spec: dict[str, Any], part: Part, out: Path) -> Path:
    """Write the task directory: every file into a new directory beside ``out``, their digests into
    ``task.json`` (written last, with its own digest: :func:`asmgrasp.tasks.assembly.task_digest`),
    then that directory put in ``out``'s place whole, so that a failure leaves no partial task and a
    task written over another leaves none of the other's files (its part's, its ``adapted/``)."""
    import os
    import shutil

    from asmgrasp.io import write_atomic
    from asmgrasp.parts.files import write_part
    from asmgrasp.tasks.directory import file_digest, task_digest

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    new = out.parent / f".{out.name}.writing-{os.getpid()}"
    shutil.rmtree(new, ignore_errors=True)
    new.mkdir()
    try:
        write_fixture(task.fixture(part), new)
        write_part(part, new)
        draw_seat(task, part, new / "frames.png")
        written = {**spec, "files": {f.name: file_digest(f) for f in sorted(new.iterdir()) if f.is_file()}}
        written["digest"] = task_digest(written)
        write_atomic(new / "task.json", json_bytes(written))
        if out.exists():
            old = out.parent / f".{out.name}.replaced-{os.getpid()}"
            shutil.rmtree(old, ignore_errors=True)
            out.rename(old)
            new.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            new.rename(out)
    finally:
        shutil.rmtree(new, ignore_errors=True)
    return out / "task.json"


def draw_seat(task: AssemblyTask, part: Part, out: Path) -> Path:
    """The fixture and the seated part from above and in section through the mating frame, the frame drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    fx = task.fixture(part)
    s = task.spec["seat"]
    x, y, z, yaw = s["part_pose"]
    c, si = math.cos(yaw), math.sin(yaw)
    pv = np.asarray(part.mesh.vertices)
    placed = np.column_stack([x + c * pv[:, 0] - si * pv[:, 1], y + si * pv[:, 0] + c * pv[:, 1], z + pv[:, 2]])
    fv = np.asarray(fx.mesh.vertices)
    m = np.asarray(s["frame"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    axis = s.get("axis")
    k = 1 if axis is not None and abs(axis[1]) > abs(axis[0]) else 0  # the section along a side seat's axis
    for ax, (i, j), title in ((axes[0], (0, 1), "from above"), (axes[1], (k, 2), f"from the side ({'xy'[k]}-z)")):
        for verts, faces, colour in ((fv, fx.mesh.faces, "0.55"), (placed, part.mesh.faces, "tab:orange")):
            tri = verts[np.asarray(faces)]
            flat = list(1e3 * tri[:, :, [i, j]])
            ax.add_collection(matplotlib.collections.PolyCollection(flat, facecolor=colour, edgecolor="none", alpha=0.35))
        ax.plot(1e3 * m[i], 1e3 * m[j], "r+", ms=14, mew=2)
        if j == 1:
            ax.arrow(1e3 * m[0], 1e3 * m[1], 8 * math.cos(m[3]), 8 * math.sin(m[3]), color="r", width=0.3)
        ax.autoscale_view()
        ax.set_aspect("equal")
        ax.set_title(title)
        ax.set_xlabel(f"{'xy'[i]} (mm)")
        ax.set_ylabel("y (mm)" if j == 1 else "z (mm)")
    fig.suptitle(
        f"task {task.name}: {task.spec['feature']['description']}\n"
        f"mating frame (red) at {', '.join(f'{1e3 * v:.2f}' for v in m[:3])} mm, clearance {1e3 * s['clearance']:.3f} mm",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.88))
    return save_figure(fig, out)
