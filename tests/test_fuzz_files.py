"""Property-based fuzzing of the file readers: a mesh, a part file, a cell file.

The one contract every reader owes a user, whatever the bytes: the file loads, or an
:class:`asmgrasp.errors.AsmgraspError` (an ``InputError`` as a rule) is raised whose message names
the file. Never another exception (an ``IndexError`` from a face index, a ``KeyError`` from a
missing key), never a warning, never a hang (:data:`HANG_SECONDS` per example).

Readers and what they are given:

* :func:`asmgrasp.cad.mesh.load_mesh_part` (``decompose="slice"``, units mm): structured .stl
  (ASCII and binary), .obj and .ply (ASCII and binary_little_endian) files of a 24-section ring with
  fuzzed counts, face indices out of range, non-finite or huge coordinates, truncated bodies,
  extra properties, zero faces, non-UTF-8 bytes and mixed line endings; raw mutations (bit flips,
  truncations, insertions, deletions) of the good files; random bytes.
* :func:`asmgrasp.parts.files.load_part`: a generated gear's JSON with values replaced by random
  JSON (NaN and infinities included), keys deleted and added, raw text mutations, and a damaged
  STL beside it.
* :func:`asmgrasp.cell.get_cell` (a path: :func:`load_cell_file`): the ``robotiq_2f85`` preset's
  TOML with values replaced by random TOML values (huge, negative, nan, inf, strings, dates,
  arrays, tables), keys and sections deleted and added, raw byte mutations.

Examples are derandomized (CI tries the same ones every run) and scaled by ``ASMGRASP_SWEEP``
(``benchmarks/fuzz_files.py`` runs a long sweep). With ``ASMGRASP_FUZZ_STATS=FILE`` the counts of
examples tried, loaded and refused per reader are written to FILE as JSON when the module ends.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import itertools
import json
import logging
import math
import os
import re
import signal
import struct
import tomllib
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument

from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.cell import get_cell
from asmgrasp.errors import AsmgraspError
from asmgrasp.parts.directory import generate_to_dir
from asmgrasp.parts.files import load_part
from asmgrasp.parts.part import Part
from conftest import SWEEP, examples

#: The longest one example may take (s) before it counts as a hang; a valid ring loads in ~0.3 s.
HANG_SECONDS = 30.0
#: Per reader: examples tried, loaded, refused (AsmgraspError naming the file), broken (anything else).
STATS: dict[str, Counter[str]] = {reader: Counter() for reader in ("mesh", "part", "cell")}

#: Big examples are the point here (a mesh file is kilobytes), and a valid mesh takes ~0.3 s to import.
SUPPRESS = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example]
#: CI (sweep 1) shrinks and reports the first bug a test finds (each shrink reloads files: minutes for
#: several); a sweep reports every distinct one. The fixed cases (KNOWN_*) name the bugs found so far.
REPORT_ALL = SWEEP > 1


@pytest.fixture(scope="module", autouse=True)
def _write_stats() -> Iterator[None]:
    yield
    target = os.environ.get("ASMGRASP_FUZZ_STATS")
    if target:
        Path(target).write_text(json.dumps({k: dict(v) for k, v in STATS.items()}, sort_keys=True))


# --- the contract ---------------------------------------------------------------------------------


class _Hang(BaseException):
    """Raised by the alarm; a BaseException so that no reader's ``except Exception`` swallows it."""


@contextlib.contextmanager
def _deadline(seconds: float) -> Iterator[None]:
    def alarm(signum: int, frame: object) -> None:
        raise _Hang

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    except _Hang:
        raise AssertionError(f"the reader hung: still running after {seconds:g} s") from None
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


class _Records(logging.Handler):
    """The log records (WARNING and up) a reader emits: with no handler configured, Python prints
    them on stderr, a library's traceback included (trimesh logs what it fails to parse)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def check_contract(reader: str, load: Callable[[], object], *names: Path) -> str:
    """Run ``load``: it returns, or raises an AsmgraspError whose message contains one of ``names``
    (the file, or the file beside it that is damaged); no warning and no logged warning or error
    either way. Returns ``loaded`` or ``refused``; any other exception propagates (the example fails)."""
    stats = STATS[reader]
    stats["tried"] += 1
    outcome = "broken"
    logged = _Records()
    root = logging.getLogger()
    root.addHandler(logged)
    try:
        with warnings.catch_warnings(record=True) as caught, _deadline(HANG_SECONDS):
            warnings.simplefilter("always")
            try:
                load()
            except AsmgraspError as exc:
                message = str(exc)
                assert any(str(n) in message for n in names), (
                    f"{type(exc).__name__} does not name the file ({', '.join(str(n) for n in names)}): {message}"
                )
                outcome = "refused"
            else:
                outcome = "loaded"
        shown = [f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught]
        assert not shown, f"the reader warned ({outcome}): {shown}"
        said = [
            f"{r.name} {r.levelname}: {r.getMessage()}" + (" (with a traceback)" if r.exc_info else "") for r in logged.records
        ]
        assert not said, f"the reader logged on stderr ({outcome}): {said}"
        return outcome
    except BaseException:
        outcome = "broken"
        raise
    finally:
        root.removeHandler(logged)
        stats[outcome] += 1


_counter = itertools.count()


def _note(text: str) -> None:
    """Hypothesis's note (shown with a failing example); nothing outside a property test."""
    with contextlib.suppress(InvalidArgument):
        note(text)


def _fresh(directory: Path, name: str) -> Path:
    """The path of ``name`` in a new directory under ``directory`` (each example its own)."""
    d = directory / f"ex{next(_counter):06d}"
    d.mkdir()
    return d / name


# --- meshes -----------------------------------------------------------------------------------------

MESH_FORMATS = ("stl_ascii", "stl_binary", "obj", "ply_ascii", "ply_binary")
SUFFIX = {"stl_ascii": ".stl", "stl_binary": ".stl", "obj": ".obj", "ply_ascii": ".ply", "ply_binary": ".ply"}

RING = trimesh.creation.annulus(r_min=4.0, r_max=20.0, height=8.0, sections=24)  # mm
RING_VERTICES = np.asarray(RING.vertices, dtype=np.float64)
RING_FACES = np.asarray(RING.faces, dtype=np.int64)


def _exported(fmt: str) -> bytes:
    kind = {"stl_ascii": "stl_ascii", "stl_binary": "stl", "obj": "obj", "ply_ascii": "ply", "ply_binary": "ply"}[fmt]
    data = RING.export(file_type=kind, **({"encoding": "ascii"} if fmt == "ply_ascii" else {}))
    return data if isinstance(data, bytes) else data.encode("ascii")


#: The ring as trimesh writes it, per format: what the raw mutations start from.
GOOD_MESH = {fmt: _exported(fmt) for fmt in MESH_FORMATS}


class Case:
    """A fuzzed file: its bytes and, for the report of a failing example, how it was made
    (hypothesis shows the repr, not kilobytes of bytes)."""

    def __init__(self, fmt: str, data: bytes, how: list[str]) -> None:
        self.fmt, self.data, self.how = fmt, data, how

    def __repr__(self) -> str:
        return f"Case({self.fmt}, {len(self.data)} bytes: {'; '.join(self.how) or 'undamaged'})"


@pytest.fixture(scope="module")
def mesh_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz_mesh")


#: Coordinates a broken exporter writes.
bad_coordinate = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30, 1e300, 3.5e38, 1e-300, 0.0, -0.0, 1e6]),
    st.floats(allow_nan=True, allow_infinity=True),
)


def _bad_index(n_vertices: int) -> st.SearchStrategy[int]:
    return st.one_of(
        st.sampled_from([-1, -2, n_vertices, n_vertices + 1, 2**31 - 1, -(2**31), 2**32 - 1, 0]),
        st.integers(-2 * n_vertices, 2 * n_vertices),
    )


#: What :func:`structured_mesh` may damage (up to three at once).
MESH_DAMAGES = (
    "coordinates",
    "scale",
    "indices",
    "faces",
    "vertices",
    "polygons",
    "face_count",
    "vertex_count",
    "bytes",
    "truncate",
)


@st.composite
def structured_mesh(draw: st.DrawFn, damaged: bool = True) -> Case:
    """A ring in one of the five formats, its header valid-looking, with drawn damages (none:
    ``damaged=False``): coordinates, face indices, counts, properties, line endings, bytes."""
    fmt = draw(st.sampled_from(MESH_FORMATS))
    how: list[str] = []
    v = RING_VERTICES.copy()
    f = RING_FACES.copy()
    n_v = len(v)
    # zero_based: OBJ indices from 0, not 1 (a damage: OBJ has no vertex 0, and the reader refuses it)
    style = draw(st.sampled_from(["repr", "short", "exp", "zero_based"] if damaged else ["repr", "short", "exp"]))
    if style != "repr":
        how.append(f"numbers {style}")
    if not damaged:
        return Case(fmt, _serialize(fmt, v, f, 3, 0, 0, "none", style), how)
    count = draw(st.sampled_from([0, 0, 1, 1, 1, 2, 3]))  # a third undamaged but for the format's variations
    damages = draw(st.lists(st.sampled_from(MESH_DAMAGES), min_size=count, max_size=count, unique=True))
    if "coordinates" in damages:
        for _ in range(draw(st.integers(1, 3))):
            i, axis, x = draw(st.integers(0, n_v - 1)), draw(st.integers(0, 2)), draw(bad_coordinate)
            v[i, axis] = x
            how.append(f"v[{i},{axis}]={x!r}")
    if "scale" in damages:  # huge or tiny parts, the wrong units
        k = draw(st.sampled_from([1e-6, 1e-3, 0.5, 2.0, 1e3, 1e20]))
        v = v * k
        how.append(f"scaled {k:g}")
    if "indices" in damages:
        for _ in range(draw(st.integers(1, 2))):
            j, corner, idx = draw(st.integers(0, len(f) - 1)), draw(st.integers(0, 2)), draw(_bad_index(n_v))
            f[j, corner] = idx
            how.append(f"f[{j},{corner}]={idx}")
    if "faces" in damages:
        n = draw(st.sampled_from([0, 1, 2, len(f) - 1, len(f) // 2]))
        f = f[:n]
        how.append(f"{n} faces")
    if "vertices" in damages:  # vertices dropped though faces still use them
        n = draw(st.integers(0, n_v - 1))
        v = v[:n]
        how.append(f"{n} vertices")
    polygon = draw(st.sampled_from([0, 1, 2, 4])) if "polygons" in damages else 3  # corners per face
    face_lie = draw(st.sampled_from([-1, 1, 7, -len(f) - 1, 2**31, 2**32 - 1])) if "face_count" in damages else 0
    vertex_lie = draw(st.sampled_from([-1, 1, -n_v, 2**31])) if "vertex_count" in damages else 0
    extra = draw(st.sampled_from(["none", "none", "vertex_property", "face_property", "element", "bad_type", "list_type"]))
    how += [f"{polygon}-gons"] if polygon != 3 else []
    how += [f"face count {face_lie:+d}"] if face_lie else []
    how += [f"vertex count {vertex_lie:+d}"] if vertex_lie else []
    how += [extra] if extra != "none" else []
    data = _serialize(fmt, v, f, polygon, face_lie, vertex_lie, extra, style)
    eol = draw(st.sampled_from(["\n", "\n", "\r\n", "\r", "mixed"]))
    if eol != "\n" and fmt != "stl_binary":
        how.append(f"line ends {eol!r}")
        head, sep, body = data.partition(b"end_header\n") if fmt == "ply_binary" else (data, b"", b"")
        if eol == "mixed":
            lines = head.split(b"\n")
            ends = draw(st.lists(st.sampled_from([b"\n", b"\r\n", b"\r"]), min_size=len(lines), max_size=len(lines)))
            head = b"".join(line + end for line, end in zip(lines, ends, strict=True))
        else:
            head = head.replace(b"\n", eol.encode())
        data = head + sep + body
    if "bytes" in damages:  # bytes that are not UTF-8 (or a NUL) somewhere
        at, junk = (
            draw(st.integers(0, len(data))),
            draw(st.sampled_from([b"\xff\xfe", b"\x80", b"\xc3\x28", b"\x00", b"\xed\xa0\x80"])),
        )
        data = data[:at] + junk + data[at:]
        how.append(f"{junk!r} at {at}")
    if "truncate" in damages:
        n = draw(st.integers(0, len(data) - 1))
        data = data[:n]
        how.append(f"truncated to {n}")
    return Case(fmt, data, how)


def _serialize(
    fmt: str, v: np.ndarray, f: np.ndarray, polygon: int, face_lie: int, vertex_lie: int, extra: str, style: str
) -> bytes:
    """The mesh ``v``, ``f`` (mm) as ``fmt``'s bytes, with ``polygon`` corners per face (the
    triangle's repeated), the header's counts off by ``face_lie`` and ``vertex_lie``, and ``extra``."""

    def num(x: float) -> str:
        return repr(float(x)) if style == "repr" else f"{x:.6e}" if style == "exp" else f"{x:.4g}"

    def corners(face: np.ndarray) -> list[int]:
        idx = [int(i) for i in face]
        return (idx + idx)[:polygon]

    def point(i: int) -> np.ndarray:
        return v[i] if 0 <= i < len(v) else np.full(3, math.nan)  # STL has no indices: a missing vertex is NaN

    if fmt == "stl_ascii":
        out = ["solid ring"]
        for face in f:
            out += [" facet normal 0 0 0", "  outer loop"]
            out += ["   vertex " + " ".join(num(x) for x in point(i)) for i in corners(face)]
            out += ["  endloop", " endfacet"]
        out.append("endsolid ring")
        return ("\n".join(out) + "\n").encode("ascii")
    if fmt == "stl_binary":
        header = b"solid ring binary".ljust(80, b" ") if extra == "bad_type" else b"fuzzed ring".ljust(80, b"\0")
        tri = np.zeros((len(f), 12), dtype="<f4")
        with np.errstate(over="ignore", invalid="ignore"):
            for k, face in enumerate(f):
                tri[k, 3:] = np.concatenate([point(int(i)) for i in face]).astype("<f4")
        rec = np.zeros(len(f), dtype=[("t", "<f4", 12), ("attr", "<u2")])
        rec["t"] = tri
        return header + struct.pack("<I", (len(f) + face_lie) % 2**32) + rec.tobytes()
    if fmt == "obj":
        lines = ["# fuzzed ring", "o ring"]
        lines += [f"v {num(p[0])} {num(p[1])} {num(p[2])}" + (" 1.0 0.5" if extra == "vertex_property" else "") for p in v]
        lines += ["vt 0.5 0.5", "vn 0 0 1"] if extra == "element" else []
        for face in f:
            # OBJ counts from 1 (negative indices count back from the last vertex)
            tokens = [str(i + 1 if i >= 0 and style != "zero_based" else i) for i in corners(face)]
            if extra == "face_property":
                tokens = [f"{t}/1/1" for t in tokens]
            elif extra == "bad_type":
                tokens = [f"{t}//x" for t in tokens]
            lines.append("f " + " ".join(tokens))
        return ("\n".join(lines) + "\n").encode("ascii")
    binary = fmt == "ply_binary"
    vtype = "double" if extra == "bad_type" else "float"
    ply_header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0", "comment fuzzed ring"]
    ply_header += [f"element vertex {len(v) + vertex_lie}", *(f"property {vtype} {c}" for c in "xyz")]
    ply_header += ["property float nx"] if extra == "vertex_property" else []
    ply_header += [
        f"element face {len(f) + face_lie}",
        f"property list {'int' if extra == 'list_type' else 'uchar'} int vertex_indices",
    ]
    ply_header += ["property uchar red"] if extra == "face_property" else []
    ply_header += ["element edge 1", "property int vertex1", "property int vertex2"] if extra == "element" else []
    ply_head = ("\n".join([*ply_header, "end_header"]) + "\n").encode("ascii")
    rows = [[*p, 0.5] if extra == "vertex_property" else list(p) for p in v]
    faces = [corners(face) for face in f]
    red = [200] if extra == "face_property" else []
    if not binary:
        body = [" ".join(num(x) for x in row) for row in rows] + [" ".join(map(str, [len(c), *c, *red])) for c in faces]
        body += ["0 1"] if extra == "element" else []
        return ply_head + ("\n".join(body) + "\n").encode("ascii")
    body_bytes = bytearray(ply_head)
    with np.errstate(over="ignore"):
        for row in rows:
            body_bytes += np.asarray(row[:3], dtype="<f8" if vtype == "double" else "<f4").tobytes()
            body_bytes += np.asarray(row[3:], dtype="<f4").tobytes()
    for c in faces:
        body_bytes += struct.pack("<i" if extra == "list_type" else "<B", len(c))
        body_bytes += np.asarray(c, dtype=np.int64).clip(-(2**31), 2**31 - 1).astype("<i4").tobytes() + bytes(red)
    body_bytes += struct.pack("<ii", 0, 1) if extra == "element" else b""
    return bytes(body_bytes)


#: Raw mutations: (what, where, what else), positions taken modulo the file's length.
byte_mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 2**20), st.integers(0, 7)),
    st.tuples(st.just("truncate"), st.integers(0, 2**20), st.just(0)),
    st.tuples(st.just("insert"), st.integers(0, 2**20), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("delete"), st.integers(0, 2**20), st.integers(1, 64)),
    st.tuples(st.just("overwrite"), st.integers(0, 2**20), st.binary(min_size=1, max_size=16)),
    st.tuples(st.just("duplicate"), st.integers(0, 2**20), st.integers(1, 256)),
)


def mutate(data: bytes, mutations: list[tuple[str, int, Any]]) -> bytes:
    out = bytearray(data)
    for op, where, arg in mutations:
        at = where % len(out) if out else 0
        if op == "flip" and out:
            out[at] ^= 1 << arg
        elif op == "truncate":
            del out[at:]
        elif op == "insert":
            out[at:at] = arg
        elif op == "delete":
            del out[at : at + arg]
        elif op == "overwrite":
            out[at : at + len(arg)] = arg
        elif op == "duplicate":
            out[at:at] = out[at : at + arg]
    return bytes(out)


def _mesh_case(mesh_dir: Path, case: Case) -> str:
    path = _fresh(mesh_dir, f"ring{SUFFIX[case.fmt]}")
    path.write_bytes(case.data)
    _note(f"{case!r}; its first bytes {case.data[:160]!r}")
    return check_contract(
        "mesh", lambda: load_mesh_part(path, "gear", units="mm", decompose="slice", cache_dir=mesh_dir / "cache"), path
    )


@pytest.mark.parametrize("fmt", MESH_FORMATS)
def test_good_ring_loads(mesh_dir: Path, fmt: str) -> None:
    """The files the mutations start from load."""
    assert _mesh_case(mesh_dir, Case(fmt, GOOD_MESH[fmt], [])) == "loaded"


def _lowered_bottom_vertex() -> bytes:
    """The ring as OBJ with one bottom vertex 0.2 mm lower than the rest of its bottom face (a warped export)."""
    v = RING_VERTICES.copy()
    k = int(np.flatnonzero((v[:, 2] == v[:, 2].min()) & (np.hypot(v[:, 0], v[:, 1]) < 5.0))[1])  # on the bore
    v[k, 2] -= 0.2
    return _serialize("obj", v, RING_FACES, 3, 0, 0, "none", "repr")


def _junk_after_normal() -> bytes:
    """The ring as ASCII STL with a stray token after one facet's normal."""
    return re.sub(rb"(facet normal [^\n]*)\n", rb"\1 x\n", GOOD_MESH["stl_ascii"], count=1)


#: Files the fuzz found, kept as fixed cases (the first two), and two neighbours of theirs that load.
KNOWN_MESHES = {
    "obj_lowered_bottom_vertex": ("obj", _lowered_bottom_vertex),
    "stl_ascii_junk_after_normal": ("stl_ascii", _junk_after_normal),
    "stl_ascii_crlf": ("stl_ascii", lambda: GOOD_MESH["stl_ascii"].replace(b"\n", b"\r\n")),
    "stl_binary_says_solid": ("stl_binary", lambda: b"solid ring".ljust(80, b" ") + GOOD_MESH["stl_binary"][80:]),
}


@pytest.mark.parametrize("name", sorted(KNOWN_MESHES))
def test_known_mesh_loads_or_is_refused(mesh_dir: Path, name: str) -> None:
    fmt, make = KNOWN_MESHES[name]
    _mesh_case(mesh_dir, Case(fmt, make(), [name]))


@settings(
    max_examples=examples(8), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(case=structured_mesh(damaged=False))
def test_structured_writer_undamaged_loads(mesh_dir: Path, case: Case) -> None:
    """The structured files with no damage load (else the structured fuzz tests only the parsers' first line)."""
    assert _mesh_case(mesh_dir, case) == "loaded"


@settings(
    max_examples=examples(100), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(case=structured_mesh())
def test_structured_mesh_loads_or_is_refused(mesh_dir: Path, case: Case) -> None:
    _mesh_case(mesh_dir, case)


@settings(
    max_examples=examples(60), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(fmt=st.sampled_from(MESH_FORMATS), mutations=st.lists(byte_mutation, min_size=1, max_size=4))
def test_mutated_mesh_loads_or_is_refused(mesh_dir: Path, fmt: str, mutations: list[tuple[str, int, Any]]) -> None:
    _mesh_case(mesh_dir, Case(fmt, mutate(GOOD_MESH[fmt], mutations), [repr(m) for m in mutations]))


@settings(
    max_examples=examples(30), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(fmt=st.sampled_from(MESH_FORMATS), head=st.sampled_from([b"", b"solid x\n", b"ply\n", b"v 1 2 3\n"]), data=st.binary())
def test_random_bytes_mesh_loads_or_is_refused(mesh_dir: Path, fmt: str, head: bytes, data: bytes) -> None:
    _mesh_case(mesh_dir, Case(fmt, head + data, ["random"]))


# --- JSON and TOML documents: paths into nested values and edits at them ---------------------------------

#: Values a hand edit, a bug or a hostile file put where a number, a name or a list was; half the draws.
SPECIAL_VALUES: list[Any] = [
    math.inf,
    -math.inf,
    math.nan,
    10**400,
    -(10**400),
    1e300,
    -1e300,
    2**63,
    -1,
    0,
    -0.0,
    5e-324,
    True,
    None,
]
SPECIAL_VALUES += ["", "x", "gear", "../x.stl", [], {}, [math.nan, 0.0, 0.0], [1e300, 1e300, 1e300], [[]], {"": None}]

json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
json_values = st.one_of(
    st.sampled_from(SPECIAL_VALUES).map(copy.deepcopy),
    st.recursive(
        json_scalars,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
        max_leaves=8,
    ),
)


def _draw_path(draw: Callable[..., Any], doc: Any, min_depth: int = 1) -> list[Any]:
    """A path (keys and indices) to a value inside ``doc``, drawn by walking down from the root."""
    path: list[Any] = []
    node = doc
    while isinstance(node, dict | list) and len(node):
        if len(path) >= min_depth and draw(st.integers(0, 2)) == 0:
            break
        key = draw(st.sampled_from(sorted(node, key=str))) if isinstance(node, dict) else draw(st.integers(0, len(node) - 1))
        path.append(key)
        node = node[key]
    return path


def _edit(draw: Callable[..., Any], doc: Any, values: st.SearchStrategy[Any], keys: st.SearchStrategy[str]) -> str:
    """One edit of ``doc`` in place: replace, delete or add at a drawn path; what was done."""
    path = _draw_path(draw, doc)
    if not path:
        return "nothing"
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "swap_type"]))
    if op == "replace":
        parent[last] = draw(values)
    elif op == "delete":
        del parent[last]
    elif op == "add":
        target = parent[last] if isinstance(parent[last], dict | list) else parent
        value = draw(values)
        if isinstance(target, dict):
            target[draw(keys)] = value
        else:
            target.insert(draw(st.integers(0, len(target))), value)
    else:  # the same value in another type: a number as a string, a list as its first element, ...
        old = parent[last]
        parent[last] = str(old) if not isinstance(old, list | dict) else (old[0] if isinstance(old, list) and old else [old])
    return f"{op} {path!r}"


# --- part files -----------------------------------------------------------------------------------------


class GoodPart:
    """A generated gear's JSON document and STL bytes (a short repr: hypothesis prints it)."""

    def __init__(self, doc: dict[str, Any], stl: bytes, name: str) -> None:
        self.doc, self.stl, self.name = doc, stl, name

    def __repr__(self) -> str:
        return f"GoodPart({self.name})"


@pytest.fixture(scope="module")
def good_part(tmp_path_factory: pytest.TempPathFactory) -> GoodPart:
    """A generated gear (``asmgrasp parts generate --family gear --count 1 --seed 3``)."""
    out = tmp_path_factory.mktemp("good_part")
    generate_to_dir("gear", 1, 3, out, progress=False)
    (path,) = out.glob("gear_*.json")  # beside it: the batch's summary
    doc = json.loads(path.read_text())
    return GoodPart(doc, (out / doc["mesh"]).read_bytes(), path.name)


@pytest.fixture(scope="module")
def part_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz_part")


#: Damages of the STL beside a part file (positions modulo its length); ("keep",): none.
stl_damage = st.one_of(
    st.just(("keep",)),
    st.tuples(st.just("truncate"), st.integers(0, 2**20)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.integers(0, 2**20), st.integers(0, 7)), min_size=1, max_size=8)),
    st.tuples(st.just("count"), st.sampled_from([0, 1, 2**32 - 1, -1])),  # -1: one more than it holds
    st.tuples(
        st.just("nan"), st.integers(0, 2**20), st.integers(0, 8), st.sampled_from([math.nan, math.inf, -math.inf, 3e38, 0.0])
    ),
    st.just(("ascii",)),
    st.just(("empty",)),
    st.just(("delete",)),
    st.tuples(st.just("random"), st.binary(max_size=300)),
    st.tuples(st.just("pad"), st.integers(1, 49)),
)


def damage_stl(stl: bytes, damage: tuple[Any, ...]) -> bytes | None:
    """The part's binary STL damaged (None: deleted)."""
    op, *args = damage
    data = bytearray(stl)
    n_tri = (len(data) - 84) // 50
    if op == "truncate":
        del data[args[0] % len(data) :]
    elif op == "flip":
        for at, bit in args[0]:
            data[at % len(data)] ^= 1 << bit
    elif op == "count":
        data[80:84] = struct.pack("<I", n_tri + 1 if args[0] == -1 else args[0])
    elif op == "nan":  # a coordinate of a triangle: not a number, infinite or huge, the byte count right
        at = 84 + 50 * (args[0] % n_tri) + 12 + 4 * args[1]
        data[at : at + 4] = struct.pack("<f", args[2])
    elif op == "ascii":
        return b"solid x\nfacet normal 0 0 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n"
    elif op == "empty":
        return b""
    elif op == "delete":
        return None
    elif op == "random":
        return bytes(args[0])
    elif op == "pad":
        data += b"\0" * args[0]
    return bytes(data)


def _write_json(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=True).encode("utf-8")  # NaN and Infinity as Python writes (and reads) them


def _part_case(part_dir: Path, good: GoodPart, doc: bytes, stl: bytes | None) -> str:
    path = _fresh(part_dir, good.name)
    path.write_bytes(doc)
    stl_path = path.with_name(good.doc["mesh"])
    if stl is not None:
        stl_path.write_bytes(stl)
    return check_contract("part", lambda: _usable(load_part(path)), path, stl_path)


def _usable(part: Part) -> Part:
    """A part that loads has a finite, positive volume (its file states it and it is checked)."""
    assert math.isfinite(part.volume) and part.volume > 0, f"a part loaded with volume {part.volume!r}"
    return part


def test_good_part_loads(part_dir: Path, good_part: GoodPart) -> None:
    assert _part_case(part_dir, good_part, _write_json(good_part.doc), good_part.stl) == "loaded"


#: Edits the fuzz found (or that border on them), kept as fixed cases: (path in the JSON, value).
KNOWN_PART_EDITS: list[tuple[list[Any], Any]] = [
    (["family"], []),
    (["family"], {}),
    (["seed"], math.inf),
    (["index"], -math.inf),
    (["resamples"], math.inf),
    (["seed"], math.nan),
    (["insertion_frame", "position", 0], 10**400),
    (["insertion_frame", "quaternion", 0], 1e300),
    (["pieces", 0, 0, 0], 10**400),
    (["pieces", 0], [[1e300, 0, 0], [0, 1e300, 0], [0, 0, 1e300], [1, 1, 1]]),
    (["volume"], 10**400),
    (["mesh"], None),
]


def _case_id(path: list[Any], value: Any) -> str:
    shown = "10**400" if value == 10**400 else "huge_tetrahedron" if path == ["pieces", 0] else repr(value)
    return f"{'.'.join(map(str, path))}={shown}"


@pytest.mark.parametrize(("path", "value"), KNOWN_PART_EDITS, ids=[_case_id(p, v) for p, v in KNOWN_PART_EDITS])
def test_known_part_edit_loads_or_is_refused(part_dir: Path, good_part: GoodPart, path: list[Any], value: Any) -> None:
    doc = json.loads(json.dumps(good_part.doc))
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = copy.deepcopy(value)
    _part_case(part_dir, good_part, _write_json(doc), good_part.stl)


@settings(
    max_examples=examples(200), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(data=st.data())
def test_edited_part_json_loads_or_is_refused(part_dir: Path, good_part: GoodPart, data: st.DataObject) -> None:
    doc = json.loads(json.dumps(good_part.doc))
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        _note(_edit(data.draw, doc, json_values, st.text(max_size=10)))
    damage = data.draw(st.one_of(st.just(("keep",)), stl_damage), label="stl")
    _part_case(part_dir, good_part, _write_json(doc), damage_stl(good_part.stl, damage))


@settings(
    max_examples=examples(80), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(
    mutations=st.lists(
        st.one_of(
            byte_mutation,
            st.tuples(
                st.just("insert"), st.integers(0, 2**20), st.sampled_from([b"NaN", b"-", b"1e999", b",", b"]", b"{", b'"'])
            ),
        ),
        min_size=1,
        max_size=4,
    ),
    damage=stl_damage,
)
def test_mutated_part_bytes_load_or_are_refused(
    part_dir: Path, good_part: GoodPart, mutations: list[tuple[str, int, Any]], damage: tuple[Any, ...]
) -> None:
    _part_case(part_dir, good_part, mutate(_write_json(good_part.doc), mutations), damage_stl(good_part.stl, damage))


# --- cell files -------------------------------------------------------------------------------------------

GOOD_CELL = get_cell("robotiq_2f85").to_toml()

#: As :data:`SPECIAL_VALUES`, in TOML (no null; dates and times instead).
TOML_SPECIAL: list[Any] = [math.inf, -math.inf, math.nan, 2**63 - 1, -(2**63), 1e300, -1e300, -1, 0, 2, -0.0, 5e-324, True, False]
TOML_SPECIAL += ["", " ", "x" * 81, "exact", "uniform", [], {}, [math.nan, 1.0], [1.0, 2.0, 3.0], [[1.0, 2.0]], [True, 1.0]]
TOML_SPECIAL += [datetime.date(2020, 1, 1), datetime.time(12, 0)]

toml_scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.dates(),
    st.datetimes(),
    st.times(),
)
toml_values = st.one_of(
    st.sampled_from(TOML_SPECIAL).map(copy.deepcopy),
    st.recursive(
        toml_scalars,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=3),
        max_leaves=6,
    ),
)
toml_keys = st.one_of(st.sampled_from(["name", "gripper", "extra", "fingers", "pad_friction", "density"]), st.text(max_size=10))


def _toml_string(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")  # a JSON string is a TOML basic string


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_string(k)} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")


def toml_text(doc: dict[str, Any]) -> str:
    """``doc`` as TOML: its top-level tables as sections, tables below them inline."""
    lines = [f"{_toml_string(k)} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{_toml_string(k)}]", *(f"{_toml_string(kk)} = {_toml_value(vv)}" for kk, vv in v.items())]
    return "\n".join(lines) + "\n"


def test_toml_writer_round_trips_the_preset() -> None:
    doc = tomllib.loads(GOOD_CELL)
    assert tomllib.loads(toml_text(doc)) == doc


@pytest.fixture(scope="module")
def cell_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz_cell")


def _cell_case(cell_dir: Path, data: bytes) -> str:
    path = _fresh(cell_dir, "cell.toml")
    path.write_bytes(data)
    _note(f"cell.toml ({len(data)} bytes): {data[:3000]!r}")
    return check_contract("cell", lambda: get_cell(str(path)), path)


def test_good_cell_loads(cell_dir: Path) -> None:
    assert _cell_case(cell_dir, GOOD_CELL.encode()) == "loaded"


@settings(
    max_examples=examples(250), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(data=st.data())
def test_edited_cell_loads_or_is_refused(cell_dir: Path, data: st.DataObject) -> None:
    doc = tomllib.loads(GOOD_CELL)
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        op = data.draw(st.sampled_from(["value"] * 6 + ["section_delete", "section_add", "top_add"]))
        if op == "value":
            _note(_edit(data.draw, doc, toml_values, toml_keys))
        elif op == "section_delete" and doc:
            key = data.draw(st.sampled_from(sorted(doc)))
            del doc[key]
            _note(f"delete {key!r}")
        elif op == "section_add":
            doc[data.draw(toml_keys)] = data.draw(st.dictionaries(toml_keys, toml_values, max_size=3))
        else:
            doc[data.draw(toml_keys)] = data.draw(toml_values)
    _cell_case(cell_dir, toml_text(doc).encode("utf-8"))


@settings(
    max_examples=examples(150), derandomize=True, deadline=None, suppress_health_check=SUPPRESS, report_multiple_bugs=REPORT_ALL
)
@given(
    start=st.one_of(st.none(), st.binary(max_size=400)),
    mutations=st.lists(
        st.one_of(
            byte_mutation,
            st.tuples(
                st.just("insert"),
                st.integers(0, 2**20),
                st.sampled_from([b"\xff", b"\x00", b"\r", b"\r\n", b"=", b"[", b"]", b'"', b"nan", b"1e999", b"\\", b"[[a]]\n"]),
            ),
        ),
        max_size=4,
    ),
    pad=st.sampled_from([0, 0, 0, 0, 0, 0, 0, 0, 0, 70_000]),
)
def test_mutated_cell_bytes_load_or_are_refused(
    cell_dir: Path, start: bytes | None, mutations: list[tuple[str, int, Any]], pad: int
) -> None:
    """The preset's TOML (or random bytes) mutated; sometimes past the size limit (a long comment)."""
    raw = mutate(GOOD_CELL.encode() if start is None else start, mutations)
    _cell_case(cell_dir, raw + (b"\n#" + b"x" * pad if pad else b""))
