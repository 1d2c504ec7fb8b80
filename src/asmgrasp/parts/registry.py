"""The registry of part families, by name: every list of families is derived from it.

A family is one record (:class:`~asmgrasp.parts.family.Family`): its generator, its datasets'
code, its slot in the networks' context, its default task and its help text. The command line's
choices and help texts (:func:`family_names_text`), the datasets' codes, the networks' context
order (:func:`context_families`, :func:`context_slot`), the models' IQNs and the reports read these
records when they are used, so a family registered later (a test's toy) is in all of them. A new
family is its generator's file with its record and a line here; its task registers itself
(:mod:`asmgrasp.tasks`).
"""

from __future__ import annotations

from collections.abc import Iterable

from asmgrasp.errors import InputError
from asmgrasp.parts.bracket import BRACKET
from asmgrasp.parts.family import Family
from asmgrasp.parts.gear import GEAR
from asmgrasp.parts.shape import SHAPE
from asmgrasp.registry import Registry

FAMILIES: Registry[Family] = Registry("family")

#: Novel parts (the evaluation's) are part ``i`` of a family under seed ``EVAL_SEED_BASE + S``;
#: datasets are made from seeds below it, so the two sets of parts are disjoint.
EVAL_SEED_BASE = 2**62


def register_family(family: Family) -> Family:
    """Add ``family`` (its name, seed stream and datasets' code once each; its context slot the
    next one, or ``reads`` naming a registered family with a slot of its own, or neither: no
    networks to plan with yet); returns it."""
    for key in ("stream", "code"):
        taken = [f.name for f in FAMILIES.values() if getattr(f, key) == getattr(family, key) and f.name != family.name]
        if taken:
            raise ValueError(f"family {family.name!r}: {key} {getattr(family, key)!r} is {taken[0]!r}'s already")
    if family.context is not None and family.reads is not None:
        raise ValueError(f"family {family.name!r}: a context slot of its own or the family whose networks it reads, not both")
    slots = len(context_families())
    if family.context is not None and family.context != slots:
        raise ValueError(f"family {family.name!r}: context slots are taken in order, the next is {slots}, got {family.context}")
    if family.reads is not None and (family.reads not in FAMILIES or FAMILIES[family.reads].context is None):
        raise ValueError(f"family {family.name!r} reads the networks of {family.reads!r}, not a family with networks of its own")
    return FAMILIES.register(family.name, family)


def unregister_family(name: str) -> None:
    """Remove a family if it is there (a test's toy)."""
    FAMILIES.unregister(name)


def get_family(name: str) -> Family:
    """The family called ``name``; InputError naming the choices otherwise."""
    return FAMILIES.lookup(name)


def family_names() -> tuple[str, ...]:
    """The registered families' names, in registration order."""
    return tuple(FAMILIES)


def family_names_text(names: Iterable[str] | None = None) -> str:
    """``names`` (default: the registered families') for a sentence: "bracket, gear or shape"."""
    listed = list(family_names() if names is None else names)
    return listed[0] if len(listed) == 1 else f"{', '.join(listed[:-1])} or {listed[-1]}"


def family_choices_text() -> str:
    """The registered families with their help texts: "bracket (a plate with walls, put into a corner), ..."."""
    return family_names_text(f"{f.name} ({f.help})" for f in FAMILIES.values())


def family_codes() -> dict[str, int]:
    """The datasets' code of each registered family, by name."""
    return {f.name: f.code for f in FAMILIES.values()}


def context_families() -> tuple[str, ...]:
    """The families with a slot of their own in the networks' one-hot context, in slot order."""
    return tuple(f.name for f in sorted((f for f in FAMILIES.values() if f.context is not None), key=lambda f: f.context or 0))


def networks_family(name: str) -> str:
    """The family whose trained networks (context slot, IQN) family ``name`` reads: itself, or its ``reads``."""
    return get_family(name).reads or name


def context_slot(name: str) -> int:
    """The slot family ``name``'s parts take in the networks' one-hot context (its own, or the one
    of the family whose networks it reads)."""
    slot = get_family(networks_family(name)).context
    if slot is None:
        raise InputError(f"family {name!r} has no networks (its record names no context slot and no family it reads as)")
    return slot


for _family in (BRACKET, GEAR, SHAPE):
    register_family(_family)
