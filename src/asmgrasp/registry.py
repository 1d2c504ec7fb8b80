"""Named things of one kind (part families, assembly tasks, noise models), in registration order.

A registry is a dict by name (what a lookup, a listing or ``in`` needs) that refuses a second entry
of one name and answers an unknown name in one line naming the choices, the same way for every
kind. Cells are files (presets and TOML files: :func:`asmgrasp.cell.get_cell`), not a registry.
"""

from __future__ import annotations

from typing import TypeVar

from asmgrasp.errors import InputError

T = TypeVar("T")


class Registry(dict[str, T]):
    """``kind``'s entries by name (``kind``: what an entry is called in a message, e.g. "family")."""

    def __init__(self, kind: str, entries: dict[str, T] | None = None) -> None:
        super().__init__()
        self.kind = kind
        for name, entry in (entries or {}).items():
            self.register(name, entry)

    def register(self, name: str, entry: T) -> T:
        """Add ``entry`` as ``name`` (a name is registered once); returns it."""
        if name in self:
            raise ValueError(f"a {self.kind} named {name!r} is registered already")
        self[name] = entry
        return entry

    def unregister(self, name: str) -> None:
        """Remove ``name`` if it is there (a test's toy entry)."""
        self.pop(name, None)

    def lookup(self, name: str, also: tuple[str, ...] = ()) -> T:
        """The entry ``name``; an InputError naming the choices (``also``: names the caller answers
        itself, listed first) otherwise."""
        try:
            return self[name]
        except (KeyError, TypeError):  # TypeError: an unhashable name from a parsed file
            choices = ", ".join((*also, *self))
            raise InputError(f"unknown {self.kind} {name!r}; expected one of {choices}") from None
