"""MJCF of a part or fixture: a body made of its convex pieces.

Written with ElementTree rather than ``MjSpec.to_xml`` because the latter prints 6 significant
digits (0.1 um at these sizes), which would open gaps and overlaps between pieces; here every
coordinate keeps the part file's precision. The simulator builds its scenes with ``MjSpec``
directly from the pieces and does not read these files; they are for users and other tools.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence

from asmgrasp.parts.part import JSON_DECIMALS, NOMINAL_DENSITY, Part
from asmgrasp.parts.solid import Piece


def _fmt(values: Sequence[float]) -> str:
    out = []
    for v in values:
        r = round(float(v), JSON_DECIMALS)
        out.append(repr(0.0 if r == 0.0 else r))
    return " ".join(out)


def body_mjcf(
    name: str,
    pieces: Sequence[Piece],
    *,
    free: bool,
    density: float = NOMINAL_DENSITY,
    rgba: str = "0.55 0.6 0.7 1",
) -> str:
    """An MJCF model holding one body made of ``pieces`` (a free body if ``free``)."""
    root = ET.Element("mujoco", model=name)
    ET.SubElement(root, "compiler", angle="radian")
    asset = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    body = ET.SubElement(world, "body", name=name, pos="0 0 0")
    if free:
        ET.SubElement(body, "freejoint", name=f"{name}_free")
    for k, piece in enumerate(pieces):
        mesh_name = f"{name}_piece_{k:03d}"
        ET.SubElement(asset, "mesh", name=mesh_name, vertex=_fmt(piece.vertices().ravel().tolist()))
        ET.SubElement(
            body,
            "geom",
            name=mesh_name,
            type="mesh",
            mesh=mesh_name,
            density=repr(float(density)),
            rgba=rgba,
        )
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def part_mjcf(part: Part) -> str:
    """MJCF of the part as a free body of its convex pieces, at the nominal density."""
    return body_mjcf(part.name, part.pieces, free=True)
