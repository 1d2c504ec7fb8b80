"""How a mesh becomes a part: :class:`MeshSettings`, their defaults and the ranges they are checked against."""

from __future__ import annotations

import math
from dataclasses import dataclass

from asmgrasp.errors import InputError
from asmgrasp.tasks import task_for

#: Metres per unit of a mesh file's coordinates.
UNITS = {"m": 1.0, "mm": 0.001}
#: The decompositions ``decompose`` may name (see :mod:`asmgrasp.cad.decompose`).
DECOMPOSE = ("auto", "slice", "coacd")
#: How far (m) the simplified cross-sections may stray from the mesh's (holes only grow).
SECTION_TOLERANCE = 5e-5
#: The most triangles a mesh may have (a finer mesh is simplified in the CAD tool first): 2 million
#: take over a minute and 2 GB to import.
MAX_FACES = 1_000_000
#: Seconds CoACD may take before it is stopped.
COACD_BUDGET = 60.0


@dataclass(frozen=True)
class MeshSettings:
    """How a mesh becomes a part (see the module docstring). Lengths in metres except
    ``insertion_frame``, which is in the file's coordinates and ``units``."""

    family: str
    insertion_frame: tuple[float, ...] | str = "auto"
    units: str = "m"
    max_layer: float = 0.002
    tolerance: float = SECTION_TOLERANCE
    bore: float | None = None
    decompose: str = "auto"
    concavity: float = 0.05
    coacd_budget: float = COACD_BUDGET
    max_faces: int = MAX_FACES
    body: str | int | None = None
    merge_layers: bool = True

    def __post_init__(self) -> None:
        from asmgrasp.parts.registry import FAMILIES

        if self.family not in FAMILIES:
            raise InputError(f"unknown family {self.family!r}; expected one of {', '.join(FAMILIES)}")
        task_for(self.family)  # a family with an assembly task
        if self.bore is not None and not task_for(self.family).part_needs.bore:
            raise InputError(f"--bore is for a part whose task has a bore (a gear); a {self.family}'s task has none")
        if self.units not in UNITS:
            raise InputError(f"--units must be mm or m, got {self.units!r}")
        if self.decompose not in DECOMPOSE:
            raise InputError(f"--decompose must be one of {', '.join(DECOMPOSE)}, got {self.decompose!r}")
        if not (isinstance(self.concavity, float | int) and 0.001 <= self.concavity <= 0.5):
            raise InputError(
                f"--concavity must be 0.001-0.5 (CoACD's threshold, relative to the part's size), got {self.concavity!r}"
            )
        if not (isinstance(self.tolerance, float | int) and 1e-7 <= self.tolerance <= 5e-4):
            raise InputError(f"--tolerance must be 0.0001-0.5 mm, got {self.tolerance * 1e3!r} mm")
        if not (isinstance(self.max_layer, float | int) and 1e-4 <= self.max_layer <= 0.05):
            raise InputError(f"max_layer must be 0.1-50 mm, got {self.max_layer * 1e3!r} mm")
        if not (isinstance(self.coacd_budget, float | int) and 0.1 <= self.coacd_budget <= 3600):
            raise InputError(f"--coacd-budget must be 0.1-3600 s, got {self.coacd_budget!r}")
        if isinstance(self.max_faces, bool) or not (isinstance(self.max_faces, int) and 4 <= self.max_faces <= 50_000_000):
            raise InputError(f"--max-faces must be an integer in [4, 50000000], got {self.max_faces!r}")
        if not isinstance(self.merge_layers, bool):
            raise InputError(f"merge_layers must be True or False, got {self.merge_layers!r}")
        body = self.body
        if not (
            body is None or body == "largest" or (isinstance(body, int) and not isinstance(body, bool) and 1 <= body <= 1000)
        ):
            raise InputError(f"--body must be largest or a body's number 1-1000 (largest first), got {body!r}")
        frame = self.insertion_frame
        if isinstance(frame, str):
            if frame != "auto":
                raise InputError(f"--insertion-frame must be auto or X,Y,Z[,YAW], got {frame!r}")
        elif len(frame) not in (3, 4) or not all(isinstance(v, float | int) and math.isfinite(v) for v in frame):
            raise InputError(f"--insertion-frame must be auto or X,Y,Z[,YAW] finite numbers, got {frame!r}")
        else:
            from asmgrasp import bounds

            limit = bounds.frame_bound(UNITS[self.units])
            bounds.check_vector(tuple(frame[:3]), (limit,) * 3, "--insertion-frame", ("X", "Y", "Z"))
            if len(frame) == 4:
                bounds.ANGLE.check(frame[3], "--insertion-frame YAW")
