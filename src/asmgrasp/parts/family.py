"""What a part family provides, and the generation loop shared by all families.

A family turns a random generator and its config into a :class:`Draft` (pieces, design, insertion
frame, parameters). :func:`generate_part` validates each draft and resamples until one passes, so
nothing invalid is ever returned; the number of rejected drafts is kept on the part.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from asmgrasp.errors import GeometryError, ValidationError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.boundary import union_mesh
from asmgrasp.parts.part import Part
from asmgrasp.parts.solid import Prism
from asmgrasp.parts.validate import Slab, check_solid
from asmgrasp.types import Pose

#: Drafts tried per part before giving up (a config whose constraints can rarely be met).
MAX_ATTEMPTS = 200


@dataclass(frozen=True, eq=False)
class Draft:
    """A candidate part, in the part frame, before validation."""

    params: dict[str, Any]
    pieces: list[Prism]
    design: list[Slab]
    insertion_frame: Pose


@dataclass(frozen=True)
class Family:
    """A registered part family.

    Attributes:
        name: the family's name on the command line and in files.
        code: a fixed integer mixed into the seed, so families draw independent streams.
        config_type: the family's config dataclass (defaults: the paper's ranges).
        draft: (rng, config) -> Draft; raises ValidationError for a draft to discard.
        check: (part, config) -> None; the family's own constraints, raising ValidationError.
    """

    name: str
    code: int
    config_type: type
    draft: Callable[[np.random.Generator, Any], Draft]
    check: Callable[[Part, Any], None]


def part_rng(family: Family, seed: int, index: int, attempt: int) -> np.random.Generator:
    """The random stream of one draft: a function of (family, seed, index, attempt) only."""
    return np.random.default_rng(np.random.SeedSequence([family.code, seed, index, attempt]))


def generate_part(family: Family, seed: int, index: int, config: Any | None = None) -> Part:
    """Generate part ``index`` of ``family`` under ``seed``, resampling invalid drafts."""
    cfg = config if config is not None else family.config_type()
    last = "no attempt made"
    for attempt in range(MAX_ATTEMPTS):
        try:
            draft = family.draft(part_rng(family, seed, index, attempt), cfg)
            part = Part(
                family=family.name,
                seed=seed,
                index=index,
                params=draft.params,
                pieces=tuple(draft.pieces),
                mesh=union_mesh(draft.pieces),
                insertion_frame=draft.insertion_frame,
                resamples=attempt,
                config=dataclasses.asdict(cfg),
            )
            check_solid(draft.pieces, part.mesh, draft.design)
            family.check(part, cfg)
            return part
        except (ValidationError, GeometryError) as exc:
            last = str(exc)
    raise GeometryError(f"{family.name} {index} (seed {seed}): no valid draft in {MAX_ATTEMPTS} attempts; last: {last}")


def recentre_offset(points: np.ndarray) -> np.ndarray:
    """The x-y shift (quantized) that puts the bounding-box centre of ``points`` at the origin."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return g2.quantize(-0.5 * (lo + hi))
