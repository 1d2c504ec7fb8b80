"""Reading a mesh file: its bytes (a regular file, bounded), its name, and the checks of what
trimesh parses from it (faces, encoding, finite coordinates, the part's size once in metres)."""

from __future__ import annotations

import contextlib
import io
import logging
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.cad.repair import check_finite
from asmgrasp.errors import InputError

# trimesh logs what it could not parse (with a traceback) and carries on; what it gives back is
# checked here, so its log stays out of a user's terminal (no handler: Python's last resort would print it)
logging.getLogger("trimesh").addHandler(logging.NullHandler())


@contextlib.contextmanager
def trimesh_quiet() -> Any:
    """trimesh's own log muted meanwhile: what it read is checked and refused here, in one line."""
    logger = logging.getLogger("trimesh")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        logger.setLevel(level)


#: The least and the most a part may measure across (its largest extent, once in metres).
SIZE_RANGE = (0.005, 0.3)  # m


def part_name_of(path: Path | str, name: str | None) -> str:
    """A part's name: ``name`` (1-64 letters, digits, ``-`` and ``_``), or the mesh file's stem with
    anything else replaced by ``_``."""
    if name is not None and not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}", name):
        raise InputError(f"--name must be 1-64 letters, digits, - and _ (starting with a letter or digit), got {name!r}")
    return name or re.sub(r"[^A-Za-z0-9_-]", "_", Path(path).stem)[:64] or "mesh"


#: The largest mesh file read (bytes): 2 million triangles of binary STL are 100 MB.
MAX_MESH_BYTES = 200 * 2**20


def read_mesh_bytes(p: Path, limit: int = MAX_MESH_BYTES) -> bytes:
    """The bytes of the mesh file ``p``: a regular file (never a pipe or a device, which could
    block or never end) of at most ``limit`` bytes."""
    import stat

    try:
        st = p.stat()
    except OSError as exc:
        raise InputError(f"cannot read mesh {str(p)!r}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"mesh {str(p)!r} is not a regular file (a directory, pipe or device); expected a mesh file")
    if st.st_size > limit:
        raise InputError(f"mesh {str(p)!r} is {st.st_size / 2**20:.0f} MB; expected at most {limit / 2**20:.0f} MB")
    try:
        with open(p, "rb") as fh:
            return fh.read(limit + 1)
    except OSError as exc:
        raise InputError(f"cannot read mesh {str(p)!r}: {exc.strerror or exc}") from None


def read_mesh(data: bytes, p: Path, max_faces: int) -> Any:
    """The mesh in the file's bytes (trimesh, not processed), refused when it holds no triangles
    or a coordinate that is not a finite number, or more faces than ``max_faces`` (counted before
    it is parsed where the file says how many)."""
    import trimesh

    hint = face_count_hint(data, p.suffix.lower())
    check_encoding(data, p)
    if hint > max_faces:
        raise InputError(
            f"{str(p)!r} has {hint:,} faces; expected at most {max_faces:,} (--max-faces): simplify it in the CAD tool"
        )

    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"), trimesh_quiet():  # NaNs, overflows: refused below
            warnings.simplefilter("ignore", RuntimeWarning)
            mesh = trimesh.load(io.BytesIO(data), file_type=p.suffix.lower()[1:], force="mesh", process=False)
            if isinstance(mesh, trimesh.Trimesh) and len(mesh.faces):
                check_finite(mesh, repr(str(p)))
    except InputError:
        raise
    except Exception as exc:  # unreadable file: trimesh raises many kinds
        raise InputError(f"cannot read mesh {str(p)!r}: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{str(p)!r} holds no triangle mesh")
    check_faces(mesh, repr(str(p)), max_faces)
    if p.suffix.lower() == ".ply" and hint and len(mesh.faces) < hint:
        raise InputError(f"{str(p)!r}: its header says {hint} faces but it holds {len(mesh.faces)}: the file is cut short")
    return mesh


def face_count_hint(data: bytes, suffix: str) -> int:
    """How many faces the file's bytes say it holds, read without parsing the mesh (a binary STL's
    count, a PLY header's, OBJ ``f`` lines, ASCII STL facets); 0 when it does not say."""
    import struct

    if suffix == ".stl" and len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * count:
            return int(count)
        return data.count(b"facet normal") if data[:5].lower() == b"solid" else 0
    if suffix == ".ply":
        head = data[: data.find(b"end_header")] if b"end_header" in data[:65536] else b""
        found = re.search(rb"element\s+face\s+(\d+)", head)
        return int(found.group(1)) if found else 0
    if suffix == ".obj":
        return data.count(b"\nf ") + int(data.startswith(b"f "))
    return 0


def check_encoding(data: bytes, p: Path) -> None:
    """What trimesh reads past: a PLY of another format version than 1.0, an OBJ face that names
    vertex 0 (OBJ counts from 1; negative counts back from the last)."""
    suffix = p.suffix.lower()
    if suffix == ".ply" and data[:3] == b"ply":
        head = data[: min(len(data), 65536)].split(b"end_header")[0]
        found = re.search(rb"^format\s+(\S+)\s+(\S+)", head, re.M)
        if found and found.group(2) != b"1.0":
            raise InputError(f"{str(p)!r} is a PLY of format version {found.group(2).decode(errors='replace')!r}; expected 1.0")
    if suffix == ".obj":
        for line in data.splitlines():
            if line[:2] == b"f " and any(t.split(b"/")[0] == b"0" for t in line.split()[1:]):
                face = line[:60].decode(errors="replace")
                raise InputError(f"{str(p)!r}: a face names vertex 0 ({face!r}); OBJ counts vertices from 1")


def check_faces(mesh: Any, source: str, max_faces: int) -> None:
    """Refuse faces that are not triangles of the file's own vertices, and more than ``max_faces`` of them."""
    faces = np.asarray(mesh.faces)
    nv = len(mesh.vertices)
    if len(faces) > max_faces:
        raise InputError(
            f"{source} has {len(faces):,} triangles; expected at most {max_faces:,} (--max-faces): simplify it in the CAD tool"
        )
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise InputError(f"{source}: its faces are not triangles of vertex indices (shape {faces.shape}, {faces.dtype})")
    bad = np.flatnonzero((faces < 0).any(axis=1) | (faces >= nv).any(axis=1))
    if len(bad):
        k = int(bad[0])
        raise InputError(
            f"{source}: {len(bad)} of {len(faces)} faces refer to vertices it does not have (face {k}: {faces[k].tolist()}; "
            f"the file has {nv} vertices, 0-{nv - 1})"
        )


def check_size(mesh: Any, p: Path, units: str) -> None:
    """Refuse a mesh (in metres) whose largest extent lies outside :data:`SIZE_RANGE`, with a hint
    where millimetres look read as metres."""
    extent = float(mesh.extents.max())
    if not SIZE_RANGE[0] <= extent <= SIZE_RANGE[1]:
        hint = " (millimetres read as metres? try --units mm)" if extent > SIZE_RANGE[1] and units == "m" else ""
        raise InputError(
            f"{str(p)!r} is {extent * 1e3:.3g} mm across; expected {SIZE_RANGE[0] * 1e3:g}-{SIZE_RANGE[1] * 1e3:g} mm{hint}"
        )
