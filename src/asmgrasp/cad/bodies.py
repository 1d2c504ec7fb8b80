"""A mesh's shells and bodies: shells written twice dropped, and the one solid body picked out.

A body is an outer shell with the shells inside it (voids, and bodies in voids), found by the
generalised winding number (:func:`winding_number`). Coordinates in metres.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from asmgrasp.errors import InputError


def one_body(mesh: Any, source: str, body: str | int | None, notes: list[str]) -> Any:
    """The mesh's one solid body (its shells: the outer surface and the voids inside it).

    A shell inside another (a void, or a body in a void) belongs to the shell that holds it. With
    several outer shells, ``body`` picks one (``"largest"``, or its number ordered by volume,
    largest first); without it the mesh is refused, naming each body's size and volume. The body
    kept of several is noted in ``notes``."""
    import trimesh

    shells = mesh.split(only_watertight=False)
    if len(shells) <= 1:
        _one_of_one(body, source)
        return mesh
    order = sorted(range(len(shells)), key=lambda k: -abs(float(shells[k].volume)))
    shells = [shells[k] for k in order]
    outer: list[int] = []  # indices of shells inside no other
    owner: dict[int, int] = {}
    for k, shell in enumerate(shells):
        probe = np.asarray(shell.vertices[0], dtype=np.float64)
        holders = [j for j in range(k) if abs(winding_number(shells[j], probe)) > 0.5]
        if holders:
            owner[k] = holders[-1]  # the smallest shell that holds it
        else:
            outer.append(k)
    if len(outer) == 1:
        _one_of_one(body, source)
        return mesh
    sizes = "; ".join(
        f"{k + 1}: {' x '.join(f'{1e3 * e:.1f}' for e in shells[j].extents)} mm, {1e9 * abs(float(shells[j].volume)):.4g} mm^3"
        for k, j in enumerate(outer[:4])
    )
    more = f"; and {len(outer) - 4} more" if len(outer) > 4 else ""
    if body is None:
        raise InputError(
            f"{source} holds {len(outer)} separate bodies ({sizes}{more}); expected one part: give --body largest or --body N"
        )
    pick = 0 if body == "largest" else int(body) - 1
    if not 0 <= pick < len(outer):
        raise InputError(f"--body {body}: {source} holds {len(outer)} separate bodies ({sizes}{more})")

    def root(k: int) -> int:
        while k in owner:
            k = owner[k]
        return k

    kept = [s for k, s in enumerate(shells) if root(k) == outer[pick]]
    notes.append(f"kept body {pick + 1} of {len(outer)} ({' x '.join(f'{1e3 * e:.1f}' for e in shells[outer[pick]].extents)} mm)")
    return trimesh.util.concatenate(kept) if len(kept) > 1 else kept[0]


def _one_of_one(body: str | int | None, source: str) -> None:
    if body not in (None, "largest", 1):
        raise InputError(f"--body {body}: {source} holds one body (give --body 1, largest, or none)")


def winding_number(mesh: Any, point: np.ndarray) -> float:
    """The generalised winding number of a closed mesh about ``point`` (its triangles' solid
    angles over 4 pi; Jacobson et al. 2013): +-1 inside, 0 outside."""
    tri = np.asarray(mesh.triangles, dtype=np.float64) - point
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb
    return float(2.0 * np.arctan2(num, den).sum() / (4.0 * np.pi))


def drop_duplicate_shells(mesh: Any) -> tuple[Any, int]:
    """The mesh without shells whose vertices (to 1 um) repeat an earlier shell's.

    Vectorised over the shells: a CAD export of loose triangles is one shell per triangle (10^5
    of them), which a loop over the shells took half a minute for."""
    import trimesh

    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    if labels.max(initial=0) == 0:
        return mesh, 0
    faces = np.asarray(mesh.faces)
    _, point = np.unique(np.round(np.asarray(mesh.vertices) / 1e-6).astype(np.int64), axis=0, return_inverse=True)
    point = point.reshape(-1)
    members = np.unique(np.column_stack([np.repeat(labels, 3), point[faces].reshape(-1)]), axis=0)  # (shell, point), sorted
    starts = np.flatnonzero(np.r_[True, members[1:, 0] != members[:-1, 0]])
    seen: set[bytes] = set()
    repeated = np.zeros(int(labels.max()) + 1, dtype=bool)
    for label, points in zip(members[starts, 0], np.split(members[:, 1], starts[1:]), strict=True):
        key = points.tobytes()
        repeated[label] = key in seen
        seen.add(key)
    dropped = int(repeated.sum())
    if not dropped:
        return mesh, 0
    out = trimesh.Trimesh(mesh.vertices.copy(), faces[~repeated[labels]], process=False)
    out.remove_unreferenced_vertices()
    return out, dropped
