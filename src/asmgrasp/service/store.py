"""The service's memory of uploads and of the parts parsed from them: one store bounded by bytes,
least recently used out first (:class:`Store`), what a part holds, measured (:func:`nbytes`), and
glibc's ``malloc_trim``, which hands freed pages back to the system (:func:`libc_trim`). The
"Memory" paragraph of :mod:`asmgrasp.service.app` says how the service uses them."""

from __future__ import annotations

import sys
import threading
import types
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

#: What the store counts for an upload beyond its bytes (the entry, its key, its name).
UPLOAD_OVERHEAD = 512


class Upload:
    """A stored upload: its bytes, its suffix and the name the client gave it (sanitised)."""

    __slots__ = ("data", "name", "suffix")

    def __init__(self, data: bytes, suffix: str, name: str) -> None:
        self.data, self.suffix, self.name = data, suffix, name


class Store:
    """Uploads (by mesh id) and the parts parsed from them (by ``(mesh id, ...)``) in one store of at
    most ``max_bytes``, least recently used out first. Thread-safe. Using a part uses its mesh; a mesh
    that goes takes its parts."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.bytes = 0
        self._items: OrderedDict[tuple[Any, ...], tuple[Any, int]] = OrderedDict()  # oldest first
        self._parts: dict[str, set[tuple[Any, ...]]] = {}  # a mesh's parts' keys
        self._lock = threading.Lock()
        self.evicted = 0  # bytes evicted, all told

    def counts(self) -> tuple[int, int]:
        """How many uploads and parts it holds."""
        with self._lock:
            return len(self._parts), len(self._items) - len(self._parts)

    def mesh(self, mesh_id: str) -> Upload | None:
        with self._lock:
            found = self._items.get(("mesh", mesh_id))
            if found is None:
                return None
            self._items.move_to_end(("mesh", mesh_id))
            return found[0]

    def part(self, mesh_id: str, key: tuple[Any, ...]) -> Any:
        """The part under ``key`` (None: not here); a hit uses its mesh too."""
        with self._lock:
            found = self._items.get(("part", mesh_id, *key))
            if found is None:
                return None
            self._items.move_to_end(("mesh", mesh_id))
            self._items.move_to_end(("part", mesh_id, *key))
            return found[0]

    def put_mesh(self, mesh_id: str, upload: Upload) -> None:
        size = len(upload.data) + UPLOAD_OVERHEAD
        with self._lock:
            old = self._items.pop(("mesh", mesh_id), None)
            if old is not None:
                self.bytes -= old[1]
            else:
                self._parts[mesh_id] = set()
            self._items[("mesh", mesh_id)] = (upload, size)
            self.bytes += size
            self._evict(keep={("mesh", mesh_id)})

    def put_part(self, mesh_id: str, key: tuple[Any, ...], part: Any, size: int) -> bool:
        """Keep ``part`` (``size`` bytes) beside its mesh, unless the mesh has gone or the two do not
        fit in the store together; whether it was kept."""
        full = ("part", mesh_id, *key)
        with self._lock:
            mesh = self._items.get(("mesh", mesh_id))
            if mesh is None or full in self._items or mesh[1] + size > self.max_bytes:
                return False
            self._items.move_to_end(("mesh", mesh_id))
            self._items[full] = (part, size)
            self._parts[mesh_id].add(full)
            self.bytes += size
            self._evict(keep={("mesh", mesh_id), full})
            return True

    def clear(self) -> None:
        """Nothing kept (not counted as evicted): the server's warm-up leaves no part of its own."""
        with self._lock:
            self._items.clear()
            self._parts.clear()
            self.bytes = 0

    def _evict(self, keep: set[tuple[Any, ...]]) -> None:
        while self.bytes > self.max_bytes:
            key = next((k for k in self._items if k not in keep), None)
            if key is None:
                return
            self._drop(key)

    def _drop(self, key: tuple[Any, ...]) -> None:
        before = self.bytes
        self.bytes -= self._items.pop(key)[1]
        if key[0] == "mesh":
            for part in self._parts.pop(key[1]):
                self.bytes -= self._items.pop(part)[1]
        else:
            self._parts[key[1]].discard(key)
        self.evicted += before - self.bytes


def libc_trim() -> Callable[[], None]:
    """glibc's ``malloc_trim(0)``, or nothing (another C library): hands the free pages inside the
    allocator's heaps (one per thread that allocated) back to the system."""
    import ctypes
    import ctypes.util

    try:
        trim = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError):
        return lambda: None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int

    def release() -> None:
        trim(0)

    return release


def nbytes(obj: Any) -> int:
    """Memory an object holds, walked recursively: numpy arrays by ``nbytes`` (a view by its base's),
    everything else by ``sys.getsizeof`` (shared objects once; classes, modules and functions not at
    all)."""
    seen: set[int] = set()
    total = 0
    stack = [obj]
    while stack:
        o = stack.pop()
        if id(o) in seen or isinstance(o, type | types.ModuleType | types.FunctionType | types.MethodType):
            continue
        seen.add(id(o))
        if isinstance(o, np.ndarray):
            total += sys.getsizeof(o) - (o.nbytes if o.flags.owndata else 0)  # the header
            root = o
            while isinstance(root.base, np.ndarray):  # a view holds its whole base
                root = root.base
            if root is o or id(root) not in seen:
                seen.add(id(root))
                total += root.nbytes
            continue
        total += sys.getsizeof(o)
        if isinstance(o, str | bytes | bytearray | int | float | complex | bool) or o is None:
            continue
        if isinstance(o, dict):
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, list | tuple | set | frozenset):
            stack.extend(o)
        else:
            if isinstance(getattr(o, "__dict__", None), dict):
                stack.append(o.__dict__)
            for cls in type(o).__mro__:
                for slot in getattr(cls, "__slots__", ()):
                    if isinstance(slot, str) and hasattr(o, slot):
                        stack.append(getattr(o, slot))
    return total
