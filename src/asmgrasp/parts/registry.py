"""The registry of part families, by name."""

from __future__ import annotations

from asmgrasp.errors import InputError
from asmgrasp.parts.bracket import BRACKET
from asmgrasp.parts.family import Family
from asmgrasp.parts.gear import GEAR
from asmgrasp.parts.shape import SHAPE

FAMILIES: dict[str, Family] = {f.name: f for f in (BRACKET, GEAR, SHAPE)}


def get_family(name: str) -> Family:
    """The family called ``name``; InputError naming the choices otherwise."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise InputError(f"unknown family {name!r}; expected one of {', '.join(FAMILIES)}") from None
