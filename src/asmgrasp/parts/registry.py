"""The registry of part families, by name."""

from __future__ import annotations

from asmgrasp.parts.bracket import BRACKET
from asmgrasp.parts.family import Family
from asmgrasp.parts.gear import GEAR
from asmgrasp.parts.shape import SHAPE
from asmgrasp.registry import Registry

FAMILIES: Registry[Family] = Registry("family", {f.name: f for f in (BRACKET, GEAR, SHAPE)})

#: Novel parts (the evaluation's) are part ``i`` of a family under seed ``EVAL_SEED_BASE + S``;
#: datasets are made from seeds below it, so the two sets of parts are disjoint.
EVAL_SEED_BASE = 2**62


def get_family(name: str) -> Family:
    """The family called ``name``; InputError naming the choices otherwise."""
    return FAMILIES.lookup(name)
