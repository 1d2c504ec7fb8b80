"""Each check rejects a part that breaks its constraint (mutations of valid parts)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from asmgrasp.errors import ValidationError
from asmgrasp.parts import FAMILIES, Part, generate_part
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.bracket import BracketConfig, check_bracket
from asmgrasp.parts.gear import GearConfig, check_gear
from asmgrasp.parts.shape import ShapeConfig, check_shape
from asmgrasp.parts.solid import Prism
from asmgrasp.parts.validate import check_mesh, check_pieces
from asmgrasp.types import Pose


def _with(part: Part, **changes: object) -> Part:
    fields = {f.name: getattr(part, f.name) for f in dataclasses.fields(part) if f.init}
    fields.update(changes)
    return Part(**fields)  # type: ignore[arg-type]


def test_valid_parts_pass_their_checks() -> None:
    check_bracket(generate_part(FAMILIES["bracket"], 0, 1), BracketConfig())
    check_gear(generate_part(FAMILIES["gear"], 0, 1), GearConfig())
    check_shape(generate_part(FAMILIES["shape"], 0, 1), ShapeConfig())


def test_bracket_corner_off_90_degrees_is_rejected() -> None:
    part = next(p for p in (generate_part(FAMILIES["bracket"], 0, i) for i in range(50)) if p.params["style"] == "rectilinear")
    plate = np.asarray(part.params["plate"])
    # turn the edge into the corner by 0.2 degrees about the corner
    nxt = plate[1] - plate[0]
    c, s = math.cos(math.radians(0.2)), math.sin(math.radians(0.2))
    plate[1] = plate[0] + np.array([c * nxt[0] - s * nxt[1], s * nxt[0] + c * nxt[1]])
    with pytest.raises(ValidationError, match=r"insertion corner is 89\.8"):
        check_bracket(_with(part, params={**part.params, "plate": plate.tolist()}), BracketConfig())


def test_bracket_frame_off_the_bisector_or_corner_is_rejected() -> None:
    part = generate_part(FAMILIES["bracket"], 0, 2)
    p = part.insertion_frame.position
    with pytest.raises(ValidationError, match="not along the corner's bisector"):
        check_bracket(_with(part, insertion_frame=Pose.planar(p[0], p[1], math.pi / 4 + 0.01)), BracketConfig())
    with pytest.raises(ValidationError, match="not at the corner vertex"):
        check_bracket(_with(part, insertion_frame=Pose.planar(p[0] + 1e-4, p[1], math.pi / 4)), BracketConfig())


def test_bracket_wall_height_out_of_range_is_rejected() -> None:
    part = generate_part(FAMILIES["bracket"], 0, 3)
    walls = [dict(w) for w in part.params["walls"]]
    walls[0]["height"] = 0.055
    with pytest.raises(ValidationError, match=r"wall height 55\.00 mm out of range"):
        check_bracket(_with(part, params={**part.params, "walls": walls}), BracketConfig())


def test_gear_hole_narrower_than_6_2_mm_is_rejected() -> None:
    part = generate_part(FAMILIES["gear"], 0, 4)
    axis = np.asarray(part.insertion_frame.position[:2])
    # a sliver piece reaching 3.0 mm from the axis
    wedge = Prism(axis + np.array([[0.003, -0.0005], [0.004, -0.0005], [0.004, 0.0005], [0.003, 0.0005]]), 0.0, 0.001)
    with pytest.raises(ValidationError, match=r"piece \d+ is 3.000 mm from the hole axis"):
        check_gear(_with(part, pieces=(*part.pieces, wedge)), GearConfig())


def test_gear_layers_not_shrinking_are_rejected() -> None:
    part = next(p for p in (generate_part(FAMILIES["gear"], 0, i) for i in range(50)) if len(p.params["layers"]) >= 2)
    layers = [dict(layer) for layer in part.params["layers"]]
    layers[1]["radius"] = layers[0]["radius"] + 0.001
    with pytest.raises(ValidationError, match=r"differs from its recorded radius|is not below layer 0"):
        check_gear(_with(part, params={**part.params, "layers": layers}), GearConfig())


def test_shape_detached_cuboid_and_frame_off_com_are_rejected() -> None:
    part = next(p for p in (generate_part(FAMILIES["shape"], 0, i) for i in range(50)) if len(p.params["cuboids"]) >= 2)
    cuboids = [dict(c) for c in part.params["cuboids"]]
    cuboids[-1]["min"] = [v + 0.5 for v in cuboids[-1]["min"]]
    cuboids[-1]["max"] = [v + 0.5 for v in cuboids[-1]["max"]]
    with pytest.raises(ValidationError, match="not connected"):
        check_shape(_with(part, params={**part.params, "cuboids": cuboids}), ShapeConfig())
    p = part.insertion_frame.position
    with pytest.raises(ValidationError, match="not at the centre of mass"):
        check_shape(_with(part, insertion_frame=Pose((p[0] + 1e-4, p[1], p[2]))), ShapeConfig())


def test_mesh_with_a_missing_face_or_flipped_face_is_rejected() -> None:
    part = generate_part(FAMILIES["shape"], 0, 5)
    check_mesh(part.mesh, part.volume)
    with pytest.raises(ValidationError, match="not watertight"):
        check_mesh(TriMesh(part.mesh.vertices, part.mesh.faces[1:]), part.volume)
    flipped = part.mesh.faces.copy()
    flipped[0] = flipped[0][::-1]
    with pytest.raises(ValidationError, match="not watertight"):
        check_mesh(TriMesh(part.mesh.vertices, flipped), part.volume)
    with pytest.raises(ValidationError, match="differs from the pieces'"):
        check_mesh(part.mesh, part.volume * 1.01)
    with pytest.raises(ValidationError, match="not positive"):
        check_mesh(TriMesh(part.mesh.vertices, part.mesh.faces[:, ::-1]), part.volume)


def test_non_convex_piece_is_rejected() -> None:
    dart = np.array([[0, 0], [0.01, 0], [0.004, 0.004], [0, 0.01]], float)
    with pytest.raises(ValidationError, match="piece 0 is not a convex"):
        check_pieces([Prism(dart, 0.0, 0.01)])
