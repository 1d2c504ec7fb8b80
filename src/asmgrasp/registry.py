"""Named things of one kind (part families, assembly tasks, noise models), in registration order.

A registry is a dict by name (what a lookup, a listing or ``in`` needs) that refuses a second entry
of one name and answers an unknown name in one line naming the choices, the same way for every
kind. Cells are files (presets and TOML files: :func:`asmgrasp.cell.get_cell`), not a registry.
:class:`LiveNames` is a list of names derived from a registry and read afresh at each use.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar, overload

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


class LiveNames(Sequence[str]):
    """The names ``names()`` gives (a list derived from a registry), read afresh at each use: a
    module's constant that an entry registered after the module was imported (a test's toy) is in.
    It compares equal to the tuple of the same names."""

    def __init__(self, names: Callable[[], tuple[str, ...]]) -> None:
        self.names = names

    @overload
    def __getitem__(self, i: int) -> str: ...

    @overload
    def __getitem__(self, i: slice) -> tuple[str, ...]: ...

    def __getitem__(self, i: int | slice) -> str | tuple[str, ...]:
        return self.names()[i]

    def __len__(self) -> int:
        return len(self.names())

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        return name in self.names()

    def __eq__(self, other: object) -> bool:
        return self.names() == (tuple(other) if isinstance(other, LiveNames) else other)

    __hash__ = None  # type: ignore[assignment]  # equal to a tuple, and changing: not a key

    def __repr__(self) -> str:
        return f"LiveNames({self.names()!r})"
