"""The part: the central type of the parts stage, and its files.

A :class:`Part` is a rigid solid made of non-overlapping convex prisms (what the simulator
collides), with its watertight boundary mesh, its insertion frame and the parameters it was
generated from. All coordinates are metres in the part frame (see :mod:`asmgrasp.types`): z up,
bottom face at z = 0, the bounding-box centre (the geometric centre) on the z axis.

Files of part ``i`` of a family (``<family>_<i:05d>``):

* ``.json``: the part (schema :data:`SCHEMA_VERSION`; keys in :meth:`Part.to_json`), written last,
  so its presence marks a complete part;
* ``.stl``: the watertight mesh, binary STL, metres;
* ``.xml``: MJCF of the part as a free body made of its convex pieces.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import GeometryError, InputError
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.solid import Piece, bounds, center_of_mass, piece_from_vertices, total_volume
from asmgrasp.types import Pose

Array = NDArray[np.float64]

SCHEMA_VERSION = 1

#: Nominal density of the MJCF file, kg/m^3: PLA/ABS as the paper's 3D-printed parts. The
#: simulator draws the actual density per trial from its noise model.
NOMINAL_DENSITY = 1200.0

#: Decimal places of metre values in JSON (1 nm): files do not depend on last-bit float noise.
JSON_DECIMALS = 9


def part_name(family: str, index: int) -> str:
    return f"{family}_{index:05d}"


@dataclass(frozen=True, eq=False)
class Part:
    """A generated (or loaded) part.

    Attributes:
        family: a registered family's name (:mod:`asmgrasp.parts.registry`).
        seed, index: with the family, all that determines the part.
        params: the generator's parameters (SI units), JSON-compatible.
        pieces: non-overlapping convex pieces (prisms; CoACD hulls for some user meshes) whose union is the solid.
        mesh: watertight boundary mesh of the union.
        insertion_frame: pose of the insertion frame in the part frame.
        resamples: how many drafts the generator rejected before this one.
        config: the generator config (ranges) the part was drawn under; with family, seed and
            index, it reproduces the part.
        task: the assembly task it is for, by name, where it is not its family's default (None:
            the default, ``tasks.task_for(family)``; ``tasks.task_of(part)`` gives either). Its
            file holds it only when set, so a part that names none is the same file as before.
    """

    family: str
    seed: int
    index: int
    params: dict[str, Any]
    pieces: tuple[Piece, ...]
    mesh: TriMesh
    insertion_frame: Pose
    resamples: int = 0
    config: dict[str, Any] = field(default_factory=dict)
    task: str | None = None
    volume: float = field(init=False)
    center_of_mass: Array = field(init=False)
    bbox: tuple[Array, Array] = field(init=False)

    def __post_init__(self) -> None:
        if self.task is not None and (not isinstance(self.task, str) or not self.task.strip() or len(self.task) > 80):
            raise InputError(f"a part's task must be a task's name (a non-empty string of at most 80 characters): {self.task!r}")
        object.__setattr__(self, "volume", total_volume(self.pieces))
        object.__setattr__(self, "center_of_mass", center_of_mass(self.pieces))
        object.__setattr__(self, "bbox", bounds(self.pieces))

    @property
    def name(self) -> str:
        """``<family>_<index>`` for a generated part; a user's mesh part carries its own (``params["name"]``)."""
        return str(self.params.get("name") or part_name(self.family, self.index))

    @property
    def geometric_center(self) -> Array:
        """Centre of the axis-aligned bounding box, metres, part frame."""
        lo, hi = self.bbox
        return 0.5 * (lo + hi)

    @property
    def size(self) -> Array:
        lo, hi = self.bbox
        return hi - lo

    def to_json(self) -> dict[str, Any]:
        lo, hi = self.bbox
        task = {} if self.task is None else {"task": self.task}  # only when named: a part naming none writes the same file
        return {
            "schema_version": SCHEMA_VERSION,
            "units": "SI: metres, radians, kg/m^3",
            "frame": "part frame: z up, bottom face at z=0, bounding-box centre on the z axis",
            "family": self.family,
            **task,
            "seed": self.seed,
            "index": self.index,
            "name": self.name,
            "resamples": self.resamples,
            "config": rounded(self.config),
            "params": rounded(self.params),
            "insertion_frame": rounded(self.insertion_frame.to_json()),
            "geometric_center": rounded(self.geometric_center.tolist()),
            "bbox": {"min": rounded(lo.tolist()), "max": rounded(hi.tolist())},
            "volume": round(self.volume, 15),
            "center_of_mass": rounded(self.center_of_mass.tolist()),
            "nominal_density": NOMINAL_DENSITY,
            "mesh": f"{self.name}.stl",
            "mjcf": f"{self.name}.xml",
            "pieces": [rounded_array(p.vertices()) for p in self.pieces],
        }

    @classmethod
    def from_json(cls, data: dict[str, Any], mesh: TriMesh) -> Part:
        try:
            if data.get("schema_version") != SCHEMA_VERSION:
                raise InputError(
                    f"part schema_version {data.get('schema_version')!r} is not supported; expected {SCHEMA_VERSION}"
                )
            pieces = tuple(piece_from_vertices(np.asarray(v, dtype=np.float64)) for v in data["pieces"])
            part = cls(
                family=str(data["family"]),
                seed=int(data["seed"]),
                index=int(data["index"]),
                params=dict(data["params"]),
                pieces=pieces,
                mesh=mesh,
                insertion_frame=Pose.from_json(data["insertion_frame"]),
                resamples=int(data.get("resamples", 0)),
                config=dict(data.get("config", {})),
                task=data.get("task"),
            )
            _check_stored(data, part)
            return part
        except (KeyError, TypeError, ValueError, ArithmeticError, GeometryError) as exc:
            if isinstance(exc, InputError):
                raise
            raise InputError(f"not a valid part file: {type(exc).__name__}: {str(exc)[:200]}") from None


#: Densities (kg/m^3) a part file may state: foams to tungsten.
DENSITY_RANGE = (10.0, 25_000.0)


def _check_stored(data: dict[str, Any], part: Part) -> None:
    """The numbers a part file states about itself must agree with its pieces (a hand-edited or
    damaged file is refused, not simulated)."""
    if not np.isfinite(part.volume) or part.volume <= 0:
        raise InputError(f"its pieces' volume {part.volume!r} m^3 is not a positive number (a piece's coordinates overflow)")
    volume = data.get("volume", part.volume)
    if not isinstance(volume, int | float) or not np.isfinite(volume) or volume <= 0:
        raise InputError(f"its volume {volume!r} must be a positive number of m^3")
    if abs(volume - part.volume) > 1e-6 * part.volume + 1e-15:
        raise InputError(f"its volume {volume!r} m^3 does not match its pieces' {part.volume:.9g} m^3")
    density = data.get("nominal_density", NOMINAL_DENSITY)
    lo, hi = DENSITY_RANGE
    if not isinstance(density, int | float) or not np.isfinite(density) or not lo <= density <= hi:
        raise InputError(f"its nominal_density {density!r} must be in [{lo:g}, {hi:g}] kg/m^3")
    box_lo, box_hi = part.bbox
    box = data.get("bbox", {"min": box_lo.tolist(), "max": box_hi.tolist()})
    stated: list[tuple[str, Any, NDArray[np.float64]]] = [
        ("geometric_center", data.get("geometric_center", part.geometric_center.tolist()), np.asarray(part.geometric_center)),
        ("bbox min", box.get("min") if isinstance(box, dict) else None, np.asarray(box_lo)),
        ("bbox max", box.get("max") if isinstance(box, dict) else None, np.asarray(box_hi)),
        ("center_of_mass", data.get("center_of_mass", part.center_of_mass.tolist()), np.asarray(part.center_of_mass)),
    ]
    for key, value, want in stated:
        try:
            got = np.asarray(value, dtype=np.float64)
            agrees = got.shape == want.shape and bool(np.allclose(got, want, rtol=0.0, atol=1e-6))
        except (TypeError, ValueError, OverflowError):
            agrees = False
        if not agrees:
            raise InputError(f"its {key} {str(value)[:80]} does not match its pieces' {np.round(want, 6).tolist()} (m)")
    frame = np.asarray(part.insertion_frame.position)
    if not np.all(np.isfinite(frame)) or np.abs(frame).max() > 1.0:
        raise InputError(f"its insertion frame {frame.tolist()!r} must be finite and within 1 m of the part")


def rounded_array(values: NDArray[np.float64]) -> Any:
    """Nested lists of ``values`` rounded like :func:`rounded` (vectorized; no "-0.0")."""
    return (np.round(values, JSON_DECIMALS) + 0.0).tolist()


def rounded(value: Any) -> Any:
    """``value`` (a number, or lists and dicts of them) as a part's JSON holds it: floats rounded to
    :data:`JSON_DECIMALS` places (no "-0.0"), NumPy scalars as Python numbers."""
    if isinstance(value, float):
        r = round(value, JSON_DECIMALS)
        return 0.0 if r == 0.0 else r  # no "-0.0"
    if isinstance(value, (list, tuple)):
        return [rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: rounded(v) for k, v in value.items()}
    if isinstance(value, np.floating):
        return rounded(float(value))
    if isinstance(value, np.integer):
        return int(value)
    return value


# --- files -------------------------------------------------------------------------------------


def stl_bytes(mesh: TriMesh, name: str) -> bytes:
    """Binary STL (float32, metres) with a fixed header, so equal meshes give equal bytes."""
    header = f"asmgrasp {name} (metres)".encode("ascii")[:80].ljust(80, b" ")
    v = mesh.vertices[mesh.faces].astype(np.float32)
    normals = mesh.face_normals().astype(np.float32)
    rec = np.zeros(len(mesh.faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"] = normals
    rec["v"] = v
    return header + struct.pack("<I", len(mesh.faces)) + rec.tobytes()


def read_stl(path: Path) -> TriMesh:
    """Read a binary STL written by :func:`stl_bytes`, merging exactly equal vertices."""
    from asmgrasp.io import check_regular_file

    data = check_regular_file(path, "part mesh").read_bytes()
    if len(data) < 84:
        raise InputError(f"{path}: not a binary STL (only {len(data)} bytes)")
    (count,) = struct.unpack("<I", data[80:84])
    if len(data) != 84 + 50 * count:
        raise InputError(f"{path}: binary STL says {count} triangles but has {len(data)} bytes")
    rec = np.frombuffer(data[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    tri = rec["v"].reshape(-1, 3).astype(np.float64)
    verts, inverse = np.unique(tri, axis=0, return_inverse=True)
    return TriMesh(verts, inverse.reshape(-1, 3).astype(np.int64))


def json_bytes(data: dict[str, Any]) -> bytes:
    # One line: pretty-printing the piece lists costs more than the geometry.
    return (json.dumps(data, allow_nan=False) + "\n").encode("utf-8")
