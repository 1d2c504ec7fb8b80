"""The registry of part families, by name."""

from __future__ import annotations

from asmgrasp.errors import InputError
from asmgrasp.parts.bracket import BRACKET
from asmgrasp.parts.family import Family
from asmgrasp.parts.gear import GEAR
from asmgrasp.parts.shape import SHAPE

FAMILIES: dict[str, Family] = {f.name: f for f in (BRACKET, GEAR, SHAPE)}

#: Novel parts (the evaluation's) are part ``i`` of a family under seed ``EVAL_SEED_BASE + S``;
#: datasets are made from seeds below it, so the two sets of parts are disjoint.
EVAL_SEED_BASE = 2**62


def get_family(name: str) -> Family:
    """The family called ``name``; InputError naming the choices otherwise."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise InputError(f"unknown family {name!r}; expected one of {', '.join(FAMILIES)}") from None
