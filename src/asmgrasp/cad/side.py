"""A seat entered from the side made from a fixture mesh (``asmgrasp tasks import --axis``).

The socket is given (``--frame X,Y,Z``, the mating frame in the fixture file) or found along the
axis (:func:`asmgrasp.tasks.side.openings`: a hole of the fixture's cross-sections across the
axis open towards the part, the table closing it below; the part's leading sections centred in
it across, lying on its floor, its leading end at its end or ``--depth`` past its entrance; of
several the tightest, several alike refused with the ``--frame`` of each). The part goes in with
its insertion frame's x along the axis: the seat's yaw is the axis's direction. The fixture is
simulated in convex pieces sliced across the axis (:func:`sliced_along`: exact for walls along
it, where slices down the vertical would step a round socket), or as ``--decompose coacd``'s hulls.

Refused in one line: an angled axis, ``--feature``/``--near`` (they look from above), a YAW; a
seat the part would hang above, overlap, stand beside or in front of, one below the table, one
with less than :data:`asmgrasp.tasks.side.HOLD` of the part outside the entrance for the fingers,
and pieces that narrow the socket. :class:`Seated` is the import's seat either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.errors import InputError
from asmgrasp.parts.part import Part
from asmgrasp.tasks import seat as seats
from asmgrasp.tasks import side


def check_level(axis: tuple[float, ...], frame: str | tuple[float, ...], feature: int | None, near: Any) -> None:
    """What a seat entered along a level ``axis`` does not take: a feature chosen from above, a YAW."""
    along = f"--axis {side.axis_text(axis)}"
    if feature is not None or near is not None:
        raise InputError(
            f"--feature and --near choose a feature found from above; a seat entered along {along} is found along "
            "it (or give --frame X,Y,Z)"
        )
    if not isinstance(frame, str) and len(frame) == 4:
        raise InputError(
            f"--frame's YAW is set by {along}: the part goes in with its insertion frame's x along the axis; give X,Y,Z"
        )


@dataclass(frozen=True)
class Seated:
    """Where the import seats the part: its pose (fixture frame: x, y, z of the part frame, its
    bottom at z, and yaw; m, rad), how far in from the entrance (``depth``), the fit, how it was
    chosen, the feature's record and the report's lines on it."""

    pose: tuple[float, float, float, float]
    depth: float
    clearance: float
    capture: float
    how: str
    feature: dict[str, Any]
    found: str
    seated: str
    pieces: tuple[Any, ...] = ()  # the fixture's convex pieces where the seat needs its own (else the import's)

    def place(self, point: Any) -> np.ndarray:
        """A point of the part frame (3,) in the fixture frame at the seat."""
        x, y, z, yaw = self.pose
        return np.array([x, y, z]) + side.turn(point, yaw)[0]


def sliced_along(fixture: Part, axis: tuple[float, ...]) -> list[Any]:
    """The fixture's convex pieces sliced across a level ``axis`` (fixture frame): exact where its
    faces run along the axis, as a socket's walls do (slicing down the vertical, the import's way,
    steps a round socket's wall)."""
    from asmgrasp.cad.settings import SECTION_TOLERANCE
    from asmgrasp.parts.sections import levels
    from asmgrasp.parts.slicing import slice_mesh
    from asmgrasp.parts.solid import Hull

    alpha = math.atan2(axis[1], axis[0])
    mesh, start = side.lengthwise(side.turn(fixture.mesh.vertices, -alpha), fixture.mesh.faces)
    pieces, _, _ = slice_mesh(mesh, levels(mesh, 0.002, 1e-5), SECTION_TOLERANCE)
    out = []
    for piece in pieces:
        q = np.asarray(piece.vertices())  # (s, z, a - start)
        out.append(Hull(side.turn(np.column_stack([q[:, 2] + start, q[:, 0], q[:, 1]]), alpha)))
    return out


def _socket_text(s: side.SideSeat, axis: tuple[float, ...], alpha: float) -> tuple[str, list[float]]:
    """The socket's description (fixture frame, mm) and its entrance's centre (fixture frame, m)."""
    if s.opening.is_empty:
        return f"a socket entered along {side.axis_text(axis)}", []
    x0, z0, x1, z1 = s.opening.bounds
    centre = side.turn([s.entrance, (x0 + x1) / 2, (z0 + z1) / 2], alpha)[0]
    text = (
        f"a socket {(x1 - x0) * 1e3:.2f} mm wide, {(z1 - z0) * 1e3:.2f} mm tall, entered along {side.axis_text(axis)}, "
        f"its entrance at ({', '.join(f'{1e3 * v:.2f}' for v in centre)}) mm, its floor at {z0 * 1e3:.2f} mm"
    )
    return text, [float(v) for v in centre]


def from_the_side(
    source: str,
    fx_part: Part,
    part: Part,
    axis: tuple[float, float, float],
    frame: str | tuple[float, ...],
    depth: float | None,
    decompose: str,
    scale: float,
    shift: Any,
) -> Seated:
    """The seat in a socket entered along the level ``axis`` (fixture frame) of the fixture
    ``fx_part`` (read from ``source``): the part, lying as it lay on the table, its insertion
    frame's x turned along the axis, pushed in level; at ``frame`` (X, Y, Z in the file's units
    ``scale`` m, its origin at ``shift`` in the fixture frame) or found along the axis (its leading
    end ``depth`` past the entrance, default the socket's end). ``decompose``: the fixture's pieces
    (coacd: its own; else sliced across the axis)."""
    alpha = math.atan2(axis[1], axis[0])
    turn = -part.insertion_frame.yaw  # the part's turn in the axis frame
    fixture = side.sections(side.turn(fx_part.mesh.vertices, -alpha), fx_part.mesh.faces)
    local = side.sections(side.turn(part.mesh.vertices, turn), part.mesh.faces)
    tip = side.turn(part.insertion_frame.position, turn)[0]
    along = f"--axis {side.axis_text(axis)}"
    if isinstance(frame, str):
        s, how = _find_socket(source, fixture, local, depth, along, (alpha, shift, scale, tip))
    else:
        given = tuple(float(v) for v in frame[:3])
        at = side.turn(np.asarray(given) * scale + shift, -alpha)[0] - tip
        s = _check_side(fixture, local, (float(at[0]), float(at[1]), float(at[2])), given, along, scale)
        how = "given"
    _check_reach(s, along)
    pieces, cut = _side_pieces(fx_part, local, s, (axis, decompose))
    origin = side.turn(s.at, alpha)[0]
    pose = (float(origin[0]), float(origin[1]), float(origin[2]), float((alpha + turn) % (2 * math.pi)))
    text, centre = _socket_text(s, axis, alpha)
    feature: dict[str, Any] = {"label": "socket", "axis": list(axis), "centre": centre, "description": text}
    if not s.opening.is_empty:
        x0, z0, x1, z1 = s.opening.bounds
        feature.update(width=float(x1 - x0), height=float(z1 - z0), entrance=float(s.entrance), floor=float(z0))
    return Seated(
        pose,
        s.depth,
        s.clearance,
        s.capture,
        how,
        feature,
        f"feature ({how}): {text} (fixture frame)",
        f"seated: the part's leading end {s.depth * 1e3:.2f} mm in past the entrance, {s.out * 1e3:.2f} mm of it outside for "
        f"the fingers; clearance {s.clearance * 1e3:.3f} mm per side across the axis (beside and above it: it lies on the "
        f"floor), capture {s.capture * 1e3:.3f} mm (with the chamfers); {cut}",
        tuple(pieces),
    )


def _side_pieces(fx_part: Part, part: list[seats.Layer], s: side.SideSeat, choice: tuple[Any, str]) -> tuple[list[Any], str]:
    """The fixture's convex pieces for a side seat (sliced across the axis, or the ``--decompose
    coacd`` hulls) and what the report says of them; refused where they narrow the socket the
    mesh measured (the simulation would push the part into another fixture than the task's);
    ``choice``: the axis and ``--decompose``."""
    axis, decompose = choice
    alpha = math.atan2(axis[1], axis[0])
    if decompose == "coacd":
        pieces, how = list(fx_part.pieces), "the fixture's CoACD hulls"
    else:
        pieces, how = sliced_along(fx_part, axis), "the fixture sliced across the axis"
    gap = side.pieces_clearance(pieces, alpha, side.placed_layers(part, s.at), s.entrance)
    if gap < s.clearance - max(1e-5, 0.2 * s.clearance):
        other = (
            "--decompose slice (cut across the axis)"
            if decompose == "coacd"
            else "a mesh whose socket's walls run along the axis"
        )
        raise InputError(
            f"{how} ({len(pieces)} convex pieces, as the simulation holds it) narrow the socket: the seated part "
            f"{f'clears them by {gap * 1e3:.3f} mm' if gap >= 0 else 'overlaps them'}, the mesh by "
            f"{s.clearance * 1e3:.3f} mm; give {other}"
        )
    return pieces, f"simulated as {how}, {len(pieces)} convex pieces (clearance to them {gap * 1e3:.3f} mm)"


def _check_side(
    fixture: list[seats.Layer],
    part: list[seats.Layer],
    at: tuple[float, float, float],
    given: tuple[float, ...],
    along: str,
    scale: float,
) -> side.SideSeat:
    """The side seat of a given ``--frame`` (``at``: the part frame's origin, axis frame), refused
    where no seat can be: the part below the table, in front of or beside every socket, in the
    fixture, or hanging above what it would lie on (``given``: the frame in the file, its units)."""
    where, z = f"--frame {','.join(f'{v:g}' for v in given[:3])}", given[2]
    if at[2] < -1e-4:
        raise InputError(f"{where} puts the part's bottom {-at[2] * 1e3:.2f} mm below the table (the fixture stands on it)")
    s = side.side_seat(fixture, part, at)
    if s is None:
        raise InputError(
            f"{where}: the part pushed in along {along} from there meets no fixture (nothing within {side.NEAR * 1e3:.0f} mm "
            "across its path before its leading end): a seat is in a socket, not in front of or beside one"
        )
    shared = side.sharing(fixture, side.placed_layers(part, at))
    if any(side.overlaps(q, m) for q, m in shared):
        raise InputError(
            f"the part cannot sit at the given --frame: it overlaps the fixture there by {side.overlap_by(shared) * 1e3:.2f} mm"
        )
    sides = side.walled(fixture, side.placed_layers(part, at), s.entrance)
    if not all(sides):
        raise InputError(
            f"{where}: the part there has the fixture on {'no side' if not any(sides) else 'one side'} of it across "
            f"{along} (within {side.NEAR * 1e3:.0f} mm): a seat is in a socket, walled on both sides, not beside the fixture"
        )
    if s.drop > side.RESTS:
        raise InputError(
            f"{where} leaves the part {s.drop * 1e3:.2f} mm above what it lies on: pushed in level it rests on it, its "
            f"insertion frame at Z = {round((z * scale - s.drop) * 1e6) * 1e-6 / scale:.6g}: give that Z"
        )
    return s


def _check_reach(s: side.SideSeat, along: str) -> None:
    """A side seat the simulated hand can push the part into: some of the part left outside the
    entrance to hold. (The part's bottom is at or above the table, where it lay when the fingers
    took it; they stopped above the table then, so they stay above it at the seat.)"""
    if s.out < side.HOLD:
        raise InputError(
            f"the seated part is {s.depth * 1e3:.2f} mm into the socket along {along} and sticks out of its entrance "
            f"{s.out * 1e3:.2f} mm, less than the {side.HOLD * 1e3:.0f} mm the fingers need to hold it: the simulated hand "
            "cannot push it home"
        )


def _find_socket(
    source: str, fixture: list[seats.Layer], part: list[seats.Layer], depth: float | None, along: str, where: tuple[Any, ...]
) -> tuple[side.SideSeat, str]:
    """The socket along the axis the part fits (its leading sections lying centred on its floor,
    its leading end at its end or ``depth`` past its entrance), the tightest of several; equal
    fits in different places refused, listed as the ``--frame`` that chooses each (``where``: the
    axis's direction, rad, the file's origin in the fixture frame, its unit in m, and the insertion
    frame in the part's axis frame)."""
    alpha, shift, scale, tip = where
    lead = max(q.z1 for q in part)
    found = side.openings(fixture)
    fits = []
    for entrance, end, hole in found:
        reach = end - entrance if depth is None else depth
        if reach > end - entrance + 1e-7:
            continue
        shadow = shapely.union_all([q.region for q in part if q.z1 > lead - reach + 1e-7])
        moved = side.rest(shadow, hole)
        if moved is None:
            continue
        s = side.side_seat(fixture, part, (entrance + reach - lead, moved[0], moved[1]))
        if s is not None and s.clearance >= 0 and abs(s.entrance - entrance) < 1e-6:
            fits.append(s)
    if not fits:
        sizes = "; ".join(f"{_size(h)}, {(b - a) * 1e3:.2f} mm deep" for a, b, h in found[:6]) or "none"
        deep = "" if depth is None else f" {depth * 1e3:.2f} mm deep (--depth)"
        raise InputError(
            f"found no socket along {along} in {source!r} that the part fits{deep} ({len(found)} opening(s): {sizes}); "
            "give --frame X,Y,Z"
        )
    tightest = min(s.clearance for s in fits)
    equal = [s for s in fits if s.clearance <= tightest + seats.EQUAL_FIT]
    if len(equal) > 1:
        frames = "; ".join(
            "--frame " + ",".join(f"{v:.6g}" for v in (side.turn(np.asarray(s.at) + tip, alpha)[0] - shift) / scale)
            for s in equal
        )
        raise InputError(
            f"the part fits {len(equal)} sockets along {along} in {source!r} equally (clearance {tightest * 1e3:.3f} mm): "
            f"choose one with {frames}"
        )
    return equal[0], f"auto: along the axis, the tightest of {len(fits)}" if len(fits) > 1 else "auto: along the axis"


def _size(region: Any) -> str:
    """A socket's cross-section as wide x tall (mm)."""
    x0, z0, x1, z1 = region.bounds
    return f"{(x1 - x0) * 1e3:.2f} x {(z1 - z0) * 1e3:.2f} mm"
