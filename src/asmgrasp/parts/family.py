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
    """A registered part family: its generator, and every fact the other stages know it by (the
    registry, :mod:`asmgrasp.parts.registry`, derives each list of families from these records).

    Attributes:
        name: the family's name on the command line and in files.
        stream: a fixed integer mixed into the seed, so families draw independent streams
            (bracket 1, gear 2, shape 3; it makes the parts: never change one).
        config_type: the family's config dataclass (defaults: the paper's ranges).
        draft: (rng, config) -> Draft; raises ValidationError for a draft to discard.
        check: (part, config) -> None; the family's own constraints, raising ValidationError.
        code: its integer in the datasets' ``family`` field (bracket 0, gear 1, shape 2; a format
            of every dataset: never reuse one).
        task: the name of its default assembly task (``tasks.task_for(name)``); a family may have
            several tasks, and a part names another with :attr:`Part.task`.
        help: the family in a few words, for help texts.
        context: its slot in the trained networks' one-hot family context (bracket 0, gear 1,
            shape 2: the shipped networks' order, a format of their weights; the slots are taken in
            order). None for a family with no networks of its own: it names ``reads``, or has
            none to plan with yet (it is generated, simulated and collected all the same).
        reads: the family whose trained networks a family without its own reads, as if its parts
            were that family's: that family's context slot, and its IQN (trained for that family's
            default task's thresholds). Honest only where its parts are that family's kind of part
            to the networks (drawn by that family's generator, e.g. under their own ``stream``) and
            its default task has the same thresholds, meaning the same thing (the task registry
            refuses other thresholds); networks trained for it replace the borrowing.
    """

    name: str
    stream: int
    config_type: type
    draft: Callable[[np.random.Generator, Any], Draft]
    check: Callable[[Part, Any], None]
    code: int
    task: str
    help: str
    context: int | None = None
    reads: str | None = None


def part_rng(family: Family, seed: int, index: int, attempt: int) -> np.random.Generator:
    """The random stream of one draft: a function of (family, seed, index, attempt) only."""
    return np.random.default_rng(np.random.SeedSequence([family.stream, seed, index, attempt]))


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
