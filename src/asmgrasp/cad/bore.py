"""A gear's bore: its diameter (given or measured around the insertion frame) and the width its
convex pieces leave clear, against the paper's peg ladder (lengths in metres)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from asmgrasp.cad.settings import MeshSettings
from asmgrasp.errors import InputError
from asmgrasp.parts.heights import clear_bore
from asmgrasp.parts.sections import polygons

#: The narrowest bore (m) the paper's peg ladder fits: Peg #1 is D - 3.3 mm, and a peg at least 0.5 mm.
MIN_BORE = 0.0038
#: Peg #6's and Peg #1's diametral clearances (m): the decomposition must leave D - 3.3 mm clear
#: (else no peg fits) and should leave D - 0.3 mm.
PEG6_CLEARANCE = 0.0003
PEG1_CLEARANCE = 0.0033
#: How much narrower (m) than the mesh's bore a gear's decomposition may leave it (a third of Peg #6's clearance).
BORE_TOLERANCE = 0.0001


def measure_bore(bottom: Any, frame_xy: np.ndarray, given: float | None, explicit_frame: bool = True) -> float:
    """The bore's diameter (m): given, or that of the largest circle around the insertion frame
    inside the hole that holds it."""
    lo, hi = MIN_BORE, 0.1
    if given is not None:
        if not (math.isfinite(given) and lo <= given <= hi):
            raise InputError(f"--bore must be {lo * 1e3:g}-{hi * 1e3:g} mm (Peg #1 is D - 3.3 mm), got {given * 1e3:g} mm")
        return float(given)
    point = shapely.Point(float(frame_xy[0]), float(frame_xy[1]))
    for poly in polygons(bottom):
        for hole in poly.interiors:
            ring = shapely.Polygon(hole)
            if ring.contains(point):
                found = 2.0 * float(ring.exterior.distance(point))
                if not lo <= found <= hi:
                    raise InputError(
                        f"the gear's bore measures {found * 1e3:.2f} mm; the peg ladder needs {lo * 1e3:g}-{hi * 1e3:g} mm "
                        "(Peg #1 is D - 3.3 mm): give --bore if the insertion frame is not on the bore's axis"
                    )
                return found
    raise InputError(
        "the gear's insertion frame is not inside a bore of its bottom layer; put it on the bore's axis "
        f"({'or use --insertion-frame auto, ' if explicit_frame else ''}or give --bore)"
    )


def open_bore(pieces: Any, frame_xyz: np.ndarray, hole: float, p: Path, settings: MeshSettings, report: list[str]) -> float:
    """The diameter (m) the pieces leave clear around the insertion frame, refused when narrower
    than Peg #1 (D - 3.3 mm: no peg of the ladder would fit), noted when narrower than Peg #6 (the
    pieces then stop pegs the real bore takes: CoACD's hulls bridging a bore's facets do)."""
    kept = clear_bore(list(pieces), frame_xyz[:2])
    if kept < hole - PEG1_CLEARANCE:
        raise InputError(
            f"{str(p)!r}: the gear's collision pieces leave {kept * 1e3:.2f} mm of its {hole * 1e3:.2f} mm bore clear around "
            f"the insertion frame, narrower than Peg #1 ({(hole - PEG1_CLEARANCE) * 1e3:.2f} mm): no peg would fit; "
            "expected the bore open: check --insertion-frame and --bore, or try --decompose slice"
        )
    if kept < hole - PEG6_CLEARANCE:
        report.append(
            f"warning: the pieces leave the bore {kept * 1e3:.2f} mm clear, narrower than Peg #6 "
            f"({(hole - PEG6_CLEARANCE) * 1e3:.2f} mm): the simulation stops pegs the real bore takes"
        )
    report.append(
        f"bore {hole * 1e3:.2f} mm ({'given' if settings.bore else 'measured'}; the pieces leave {kept * 1e3:.2f} mm clear): "
        "pegs of D - 3.3 ... D - 0.3 mm"
    )
    return kept
