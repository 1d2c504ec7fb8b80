"""The service's compiled simulators, kept per part between requests.

Building an :class:`asmgrasp.sim.insert.InsertionSimulator` compiles the part, the gripper and the
fixture into a MuJoCo model (about 0.1 s for a generated gear, more for a CAD part of hundreds of
pieces); a verified plan of the same part asks for the same model again. :class:`Simulators`
lends a kept simulator to one request at a time (two requests at once for one part get two) and
keeps at most ``capacity`` of them, the least recently returned dropped first.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterator
from contextlib import contextmanager
from typing import Any

#: Simulators kept (each holds one compiled model and its data: a few MB).
CAPACITY = 16


class Simulators:
    """Idle simulators by key (the part, its cell and its task)."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self.capacity = capacity
        self._idle: OrderedDict[tuple[Hashable, int], Any] = OrderedDict()
        self._lock = threading.Lock()
        self.built = 0  # simulators compiled (what the cache saves shows in it)
        self.lent = 0

    @contextmanager
    def borrow(self, key: Hashable, build: Callable[[], Any]) -> Iterator[Any]:
        """A simulator for ``key``, kept from an earlier request where one is idle, else ``build()``;
        back in the cache once the request is done with it."""
        with self._lock:
            self.lent += 1
            entry = next((k for k in reversed(self._idle) if k[0] == key), None)
            sim = self._idle.pop(entry) if entry is not None else None
        if sim is None:
            sim = build()
            with self._lock:
                self.built += 1
        try:
            yield sim
        finally:
            with self._lock:
                self._idle[(key, id(sim))] = sim
                while len(self._idle) > self.capacity:
                    self._idle.popitem(last=False)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return {"kept": len(self._idle), "built": self.built, "lent": self.lent}
