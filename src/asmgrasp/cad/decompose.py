"""The decomposition choice: slices, CoACD's hulls, or (``auto``) the one with fewer pieces among
those as close to the mesh's top-down height map as the closest (see :mod:`asmgrasp.cad.mesh`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.cad.bore import BORE_TOLERANCE
from asmgrasp.cad.coacd import coacd_hulls
from asmgrasp.cad.settings import MeshSettings
from asmgrasp.errors import InputError
from asmgrasp.parts.heights import clear_bore, height_error
from asmgrasp.parts.sections import sloped_faces
from asmgrasp.parts.slicing import slice_mesh
from asmgrasp.parts.solid import Piece

#: Mean top-down height error (m) within which auto takes the decomposition with fewer pieces, and
#: below which the slices are good enough that auto does not try CoACD.
AUTO_TOLERANCE = 5e-5


def choose_decomposition(
    mesh: Any,
    boundaries: list[float],
    settings: MeshSettings,
    hole: float | None,
    frame_xyz: np.ndarray,
    report: list[str],
    cache_dir: Path | str | None,
    progress: bool,
) -> tuple[list[Piece], str, list[tuple[float, float]], dict[str, tuple[float, float]]]:
    """The chosen decomposition: its pieces, name and layers, and every tried one's height error."""
    options: dict[str, tuple[list[Piece], list[tuple[float, float]]]] = {}
    errors: dict[str, tuple[float, float]] = {}
    narrowed: dict[str, float] = {}

    def measure(way: str) -> None:
        errors[way] = height_error(mesh, options[way][0])
        if hole is not None and settings.bore is None:
            clear = clear_bore(options[way][0], frame_xyz[:2])
            if hole - clear > BORE_TOLERANCE:
                narrowed[way] = clear

    if settings.decompose in ("auto", "slice"):
        sliced, layers, _ = slice_mesh(mesh, boundaries, settings.tolerance, settings.merge_layers)
        if sliced:
            options["slice"] = (sliced, layers)
            measure("slice")
    want_coacd = settings.decompose == "coacd" or (
        settings.decompose == "auto" and ("slice" not in options or errors["slice"][0] > AUTO_TOLERANCE or "slice" in narrowed)
    )
    if want_coacd:
        try:
            hulls, note = coacd_hulls(mesh, settings.concavity, settings.coacd_budget, cache_dir, progress)
        except InputError as exc:
            if settings.decompose == "coacd" or "slice" not in options:
                raise
            report.append(f"not chosen: coacd ({exc}; the slices kept)")
        else:
            report.append(note)
            options["coacd"] = (list[Piece](hulls), [])
            measure("coacd")
    if not options:
        raise InputError("no cross-section found (is the mesh lying on a face?)")
    allowed = [k for k in options if k not in narrowed] or list(options)
    # the fewest pieces among those as close to the mesh as the closest (within AUTO_TOLERANCE): the
    # simulation's cost grows with the pieces, and a few hundredths of a millimetre change no outcome
    best = min(errors[k][0] for k in allowed)
    chosen = min((k for k in allowed if errors[k][0] <= best + AUTO_TOLERANCE), key=lambda k: (len(options[k][0]), k != "slice"))
    exact = not sloped_faces(mesh).any()
    for way, (mean, worst) in errors.items():
        why = " (2.5D: exact but for the simplification)" if way == "slice" and exact else ""
        if way in narrowed:
            why += f" (narrows the bore to {narrowed[way] * 1e3:.2f} mm)"
        report.append(
            f"{'chosen' if way == chosen else 'not chosen'}: {way}{why}, {len(options[way][0])} convex pieces, "
            f"top-down height error {mean * 1e3:.3f} mm mean, {100 * worst:.1f}% of pixels off by > 0.1 mm"
        )
    pieces, layers = options[chosen]
    return pieces, chosen, layers, errors
