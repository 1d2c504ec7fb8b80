"""Sleeves: a bore's pieces run up through every stack of layers it passes (issue 40).

A convex piece borders one side of a hole, so a bore of n sides costs n pieces around it in every
stack it goes through: a gear with a hub, whose rim and hub are two stacks (their shadows differ),
paid its bore twice. Where consecutive stacks share a hole (the same polygon: a bore rounded by
:func:`asmgrasp.parts.slicing.round_holes` the same in each), a sleeve of few sides around it, inside
every one of those stacks' outlines, is cut out of them: its cells (one per side of the bore) run
up through all of them, and each stack keeps only the sleeve's few sides as its hole. The
pieces still tile the solid: the sleeve's cells take the stacks' cross-sections inside it, the
stacks those outside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.sections import polygons

#: The most sides a sleeve may have: more cost as many pieces in each stack as they save.
MOST_SIDES = 6


@dataclass(frozen=True)
class Sleeve:
    """A sleeve: the stacks it runs through (indices, consecutive), the hole it holds and its
    outline (both (n, 2) rings, m)."""

    stacks: tuple[int, ...]
    hole: np.ndarray
    outline: np.ndarray


def sleeves(shadows: list[Any], tolerance: float) -> list[Sleeve]:
    """The sleeves of consecutive stacks' ``shadows`` (bottom to top) that share a hole: each as
    few-sided as fits, at least ``tolerance`` (m) inside every one of those outlines and clear of
    their other holes."""
    holes = [[np.asarray(h.coords)[:-1] for p in polygons(s) for h in p.interiors] for s in shadows]
    out: list[Sleeve] = []
    taken: set[tuple[int, int]] = set()
    for start, found in enumerate(holes):
        for j, hole in enumerate(found):
            if (start, j) in taken:
                continue
            run = [start]
            while run[-1] + 1 < len(holes):
                match = [i for i, h in enumerate(holes[run[-1] + 1]) if _same(hole, h)]
                if not match:
                    break
                run.append(run[-1] + 1)
                taken.add((run[-1], match[0]))
            if len(run) < 2:
                continue
            outline = _outline(hole, [shadows[k] for k in run], tolerance)
            if outline is None:
                continue
            clear = shapely.Polygon(outline).buffer(tolerance)
            if any(set(run) & set(o.stacks) and clear.intersects(shapely.Polygon(o.outline)) for o in out):
                continue  # two bores close together: the sleeves would overlap, the second keeps its ring
            out.append(Sleeve(tuple(run), hole, outline))
    return out


def with_sleeve(shadow: Any, sleeve: Sleeve) -> Any:
    """``shadow`` with the sleeve's outline as its hole in place of the sleeve's hole."""
    out = []
    for poly in polygons(shadow):
        rings = [np.asarray(h.coords)[:-1] for h in poly.interiors]
        out.append(shapely.Polygon(poly.exterior, [sleeve.outline if _same(r, sleeve.hole) else r for r in rings]))
    return shapely.union_all(out)


def region(sleeve: Sleeve) -> Any:
    """The sleeve itself: its outline with its hole."""
    return shapely.Polygon(sleeve.outline, [sleeve.hole])


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two rings are the same polygon (the same corners, from any start, either way round)."""
    if a.shape != b.shape:
        return False
    apart = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return bool(np.all(apart.min(axis=1) <= 1e-9) and np.all(apart.min(axis=0) <= 1e-9))


def _outline(hole: np.ndarray, shadows: list[Any], tolerance: float) -> np.ndarray | None:
    """The regular polygon of the fewest sides (3 to :data:`MOST_SIDES`) about the hole's centre,
    just outside its corners, that lies ``tolerance`` inside each shadow's outline around the hole
    and clear of its other holes; None where none does."""
    centre = hole.mean(axis=0)
    reach = float(np.linalg.norm(hole - centre, axis=1).max()) + tolerance
    filled = []
    for shadow in shadows:
        around = [p for p in polygons(shadow) if any(_same(np.asarray(h.coords)[:-1], hole) for h in p.interiors)]
        if len(around) != 1:
            return None
        poly = around[0]
        others = [h for h in poly.interiors if not _same(np.asarray(h.coords)[:-1], hole)]
        filled.append(shapely.Polygon(poly.exterior, others).buffer(-tolerance))
    for sides in range(3, MOST_SIDES + 1):
        ring = g2.regular_polygon(sides, reach / math.cos(math.pi / sides), math.pi / sides, centre)
        candidate = shapely.Polygon(ring)
        if all(f.contains(candidate) for f in filled):
            return ring
    return None
