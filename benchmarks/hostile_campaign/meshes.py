"""Mesh files for the cases, good and damaged: the ring of the brief, a box, a cube as OBJ and PLY
written by hand (so a header can lie), an n-gon prism, ASCII STL of given triangles. Numbers in mm
unless a case says otherwise."""

from __future__ import annotations

import math
import re
from typing import Any

from .builders import builder


def _trimesh() -> Any:
    import trimesh

    return trimesh


def ring_mesh(scale: float = 1.0, sections: int = 48) -> Any:
    """The ring of the brief: 40 mm across, an 8 mm bore, 8 mm tall, lying on z=0 (numbers in mm)."""
    tm = _trimesh()
    m = tm.creation.annulus(r_min=4, r_max=20, height=8, sections=sections)
    m.apply_translation([0, 0, 4])
    if scale != 1.0:
        m.apply_scale(scale)
    return m


def export(mesh: Any, kind: str = "stl") -> bytes:
    """``mesh`` as ``kind``: stl (binary), stl_ascii, obj, ply (binary) or ply_ascii."""
    if kind == "ply_ascii":
        out = mesh.export(file_type="ply", encoding="ascii")
    elif kind == "ply":
        out = mesh.export(file_type="ply", encoding="binary")
    else:
        out = mesh.export(file_type=kind)
    return out if isinstance(out, bytes) else str(out).encode()


def _moved(mesh: Any, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> Any:
    m = mesh.copy()
    m.apply_translation([dx, dy, dz])
    return m


def _raw_mesh(vertices: Any, faces: Any) -> Any:
    return _trimesh().Trimesh(vertices=vertices, faces=faces, process=False)


def _with_faces(mesh: Any, extra_vertices: list[list[float]], extra_faces: list[list[int]]) -> Any:
    """``mesh`` with vertices and faces appended (no processing: degenerate faces stay)."""
    import numpy as np

    v = np.vstack([mesh.vertices, np.array(extra_vertices, dtype=float).reshape(-1, 3)])
    f = np.vstack([mesh.faces, np.array(extra_faces, dtype=int).reshape(-1, 3)])
    return _raw_mesh(v, f)


@builder("ring")
def ring(
    kind: str = "stl",
    scale: float = 1.0,
    sections: int = 48,
    move: list[float] | None = None,
    rotate: tuple[float, list[float]] | None = None,
) -> bytes:
    """The ring as ``kind``, scaled, moved by ``move`` (dx, dy, dz) or turned by ``rotate`` (angle, axis)."""
    m = ring_mesh(scale, sections)
    if move is not None:
        m = _moved(m, *move)
    if rotate is not None:
        m = m.copy()
        m.apply_transform(_trimesh().transformations.rotation_matrix(rotate[0], tuple(rotate[1])))
    return export(m, kind)


@builder("ring_ascii")
def ring_ascii(first_vertex: str | None = None, upper: bool = False, newline: str = "\n", half: bool = False) -> bytes:
    """The ring's ASCII STL with its first vertex line replaced, upper-cased, other line ends, or cut in half."""
    text = ring(kind="stl_ascii").decode()
    if first_vertex is not None:
        found = re.search(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text)
        assert found is not None
        text = text.replace(found.group(0), first_vertex, 1)
    if upper:
        text = text.upper()
    if newline != "\n":
        text = text.replace("\n", newline)
    if half:
        text = text[: len(text) // 2]
    return text.encode()


@builder("ring_binary")
def ring_binary(count: int | None = None, solid_header: bool = False, trailing: int = 0) -> bytes:
    """The ring's binary STL whose triangle count says ``count``, whose header starts ``solid``, or
    with ``trailing`` zero bytes after it."""
    data = bytearray(ring())
    if count is not None:
        data[80:84] = count.to_bytes(4, "little")
    if solid_header:
        data[:6] = b"solid "
    return bytes(data) + b"\x00" * trailing


@builder("ring_defect")
def ring_defect(defect: str) -> bytes:
    """The ring's binary STL with a defect of its mesh: duplicate-faces, zero-area-face,
    collinear-face, open, inverted-normals, or stacked (a second ring on top, touching)."""
    r = ring_mesh()
    nv = len(r.vertices)
    import numpy as np

    meshes = {
        "duplicate-faces": lambda: _raw_mesh(r.vertices, np.vstack([r.faces, r.faces])),
        "zero-area-face": lambda: _with_faces(r, [], [[0, 0, 1]]),
        "collinear-face": lambda: _with_faces(r, [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[nv, nv + 1, nv + 2]]),
        "open": lambda: _raw_mesh(r.vertices, r.faces[1:]),
        "inverted-normals": lambda: _raw_mesh(r.vertices, r.faces[:, ::-1]),
        "stacked": lambda: _trimesh().util.concatenate([ring_mesh(), _moved(ring_mesh(), dz=8.0)]),
    }
    return export(meshes[defect](), "stl")


@builder("flat_square")
def flat_square() -> bytes:
    """A 30 mm square of two triangles: no volume."""
    import numpy as np

    return export(_raw_mesh(np.array([[0, 0, 0], [30, 0, 0], [30, 30, 0], [0, 30, 0]], float), np.array([[0, 1, 2], [0, 2, 3]])))


@builder("box")
def box(x: float = 40.0, y: float = 30.0, z: float = 20.0, kind: str = "stl") -> bytes:
    """A box lying on z=0 (numbers in whatever units)."""
    m = _trimesh().creation.box(extents=[x, y, z])
    m.apply_translation([0, 0, z / 2])
    return export(m, kind)


@builder("stl_over")
def stl_over(limit: int) -> bytes:
    """A valid binary STL ring just over ``limit`` bytes."""
    sections = 48
    while True:
        data = export(ring_mesh(sections=sections), "stl")
        if len(data) > limit:
            return data
        sections *= 2


@builder("ascii_stl")
def ascii_stl(triangles: list[list[list[str]]], name: str = "x") -> bytes:
    """An ASCII STL of triangles given as vertex strings (so NaN, inf or junk can be written)."""
    lines = [f"solid {name}"]
    for tri in triangles:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {a} {b} {c}" for a, b, c in tri]
        lines += [" endloop", "endfacet"]
    lines.append(f"endsolid {name}")
    return ("\n".join(lines) + "\n").encode()


CUBE_V = [(0, 0, 0), (30, 0, 0), (30, 30, 0), (0, 30, 0), (0, 0, 30), (30, 0, 30), (30, 30, 30), (0, 30, 30)]
CUBE_QUADS = [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6), (3, 4, 8, 7), (4, 1, 5, 8)]


@builder("cube_obj")
def cube_obj(style: str = "quads") -> bytes:
    """A 30 mm cube as OBJ: quads, tris, negative (relative) indices, texture and normal indices, zero
    or out-of-range indices, or no faces."""
    lines = ["# a 30 mm cube", "o cube"] + [f"v {x} {y} {z}" for x, y, z in CUBE_V]
    faces = {
        "negative": lambda q: [str(i - 9) for i in q],
        "zero": lambda q: [str(i - 1) for i in q],
        "out_of_range": lambda q: [str(i + 8) for i in q],
        "slashes_only": lambda q: [f"{i}//" for i in q],
    }
    if style == "texcoords":
        lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1", "vn 0 0 1"]
        lines += ["f " + " ".join(f"{i}/{k + 1}/1" for k, i in enumerate(q)) for q in CUBE_QUADS]
    elif style in faces:
        lines += ["f " + " ".join(faces[style](q)) for q in CUBE_QUADS]
    elif style == "tris":
        for a, b, c, d in CUBE_QUADS:
            lines += [f"f {a} {b} {c}", f"f {a} {c} {d}"]
    elif style == "groups":
        lines += ["mtllib missing.mtl", "usemtl steel", "g a", "s 1"]
        lines += ["f " + " ".join(str(i) for i in q) for q in CUBE_QUADS[:3]]
        lines += ["g b", "l 1 2", "p 3"] + ["f " + " ".join(str(i) for i in q) for q in CUBE_QUADS[3:]]
    elif style != "no_faces":
        lines += ["f " + " ".join(str(i) for i in q) for q in CUBE_QUADS]
    return ("\n".join(lines) + "\n").encode()


@builder("prism_obj")
def prism_obj(sides: int = 6, radius: float = 15.0, height: float = 10.0) -> bytes:
    """An n-gon prism whose caps are single n-gon faces."""
    lines = []
    for z in (0.0, height):
        lines += [
            f"v {radius * math.cos(2 * math.pi * k / sides):.6f} {radius * math.sin(2 * math.pi * k / sides):.6f} {z}"
            for k in range(sides)
        ]
    lines.append("f " + " ".join(str(k + 1) for k in reversed(range(sides))))
    lines.append("f " + " ".join(str(sides + k + 1) for k in range(sides)))
    for k in range(sides):
        a, b = k + 1, (k + 1) % sides + 1
        lines.append(f"f {a} {b} {b + sides} {a + sides}")
    return ("\n".join(lines) + "\n").encode()


@builder("cube_ply")
def cube_ply(
    header_vertices: int | None = None, header_faces: int | None = None, extra: str = "", fmt: str = "ascii 1.0"
) -> bytes:
    """A 30 mm cube as ASCII PLY with a header that may lie about its counts, or carry extra
    properties (``extra``: 'normals', 'colors', 'edge', 'comment', 'no_end', 'face_uint', 'face_props')."""
    tris = [(a - 1, b - 1, c - 1) for q in CUBE_QUADS for (a, b, c) in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    nv = len(CUBE_V) if header_vertices is None else header_vertices
    nf = len(tris) if header_faces is None else header_faces
    head = ["ply", f"format {fmt}"]
    if extra == "comment":
        head += ["comment made by a hostile user", "obj_info units inches"]
    head += [f"element vertex {nv}", "property float x", "property float y", "property float z"]
    if extra == "normals":
        head += ["property float nx", "property float ny", "property float nz"]
    if extra == "colors":
        head += ["property uchar red", "property uchar green", "property uchar blue", "property uchar alpha"]
    head.append(f"element face {nf}")
    head.append("property list uint8 uint32 vertex_indices" if extra == "face_uint" else "property list uchar int vertex_indices")
    if extra == "face_props":
        head += ["property uchar red", "property float quality"]
    if extra == "edge":
        head += ["element edge 1", "property int vertex1", "property int vertex2"]
    if extra != "no_end":
        head.append("end_header")
    body = []
    for x, y, z in CUBE_V:
        row = f"{x} {y} {z}"
        if extra == "normals":
            row += " 0 0 1"
        if extra == "colors":
            row += " 200 100 50 255"
        body.append(row)
    for a, b, c in tris:
        body.append(f"3 {a} {b} {c}" + (" 7 0.5" if extra == "face_props" else ""))
    if extra == "edge":
        body.append("0 1")
    return ("\n".join(head + body) + "\n").encode()
