"""Gears: 1 to 5 coaxial stacked layers with a 6.3 mm shaft hole through all of them.

Paper section 3.3: each layer a polygon of 4 to 50 vertices (more vertices = rounder), each layer's
radius strictly smaller than the layer under it. A layer is either a regular polygon or a toothed
outline (T trapezoidal teeth, 4 vertices per tooth). Each layer's circumradius is below the
inradius of the layer under it, so every layer rests fully on the one below, like a stepped
compound gear.

The shaft hole is a regular polygon *circumscribing* the 6.3 mm circle: the hole is never narrower
than nominal, so the peg clearances of issue 4 are lower bounds. The insertion frame is on the hole
axis at the bottom face, z along the axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely

from asmgrasp.config import check_range, check_value, is_integer_in
from asmgrasp.errors import ConfigError, ValidationError
from asmgrasp.parts import geometry2d as g2
from asmgrasp.parts.family import Draft, Family, recentre_offset
from asmgrasp.parts.part import Part
from asmgrasp.parts.solid import extrude
from asmgrasp.parts.validate import Slab
from asmgrasp.types import Pose

#: Shaft hole diameter, m (paper section 3.1).
HOLE_DIAMETER = 0.0063
#: The hole must admit a cylinder of this diameter along its whole length (issue 2).
HOLE_CLEAR_DIAMETER = 0.0062


@dataclass(frozen=True)
class GearConfig:
    """Gear generation ranges ([min, max], SI units). Defaults follow the paper."""

    layers: tuple[int, int] = (1, 5)
    vertices: tuple[int, int] = (4, 50)
    base_radius: tuple[float, float] = (0.015, 0.035)  # circumradius of the bottom layer, m
    min_radius: float = 0.008  # smallest layer circumradius, m
    layer_height: tuple[float, float] = (0.004, 0.012)
    toothed_probability: float = 0.5
    tooth_depth: tuple[float, float] = (0.0015, 0.005)
    step: float = 0.0005  # a layer's circumradius is at least this below the inradius under it, m
    hole_sides: int = 16  # a 16-gon circumscribing 6.3 mm: corners 0.06 mm out; fewer pieces than 24
    min_ligament: float = 0.002  # material between the hole and the outline, m

    def __post_init__(self) -> None:
        own = "GearConfig"
        check_range(own, "layers", self.layers, 1, 5, integer=True)
        check_range(own, "vertices", self.vertices, 4, 50, integer=True)
        check_range(own, "base_radius", self.base_radius, 0.006, 0.2)
        check_value(own, "min_radius", self.min_radius, HOLE_DIAMETER / 2 + 0.001, 0.2)
        check_range(own, "layer_height", self.layer_height, 0.001, 0.1)
        check_value(own, "toothed_probability", self.toothed_probability, 0.0, 1.0)
        check_range(own, "tooth_depth", self.tooth_depth, 0.0002, 0.05)
        check_value(own, "step", self.step, 0.0001, 0.05)
        if not is_integer_in(self.hole_sides, 8, 128):
            raise ConfigError(f"GearConfig.hole_sides must be an integer in [8, 128], got {self.hole_sides!r}")
        check_value(own, "min_ligament", self.min_ligament, 0.0005, 0.05)
        if self.base_radius[1] < self.min_radius:
            raise ConfigError(f"GearConfig.base_radius max {self.base_radius[1]} m is below min_radius {self.min_radius} m")


#: Radius kept in reserve per layer still to be stacked, m: a typical inradius loss per layer.
_LAYER_RESERVE = 0.004


def hole_polygon(sides: int) -> np.ndarray:
    """The shaft hole: a regular polygon whose inscribed circle is the 6.3 mm hole (CCW)."""
    r = HOLE_DIAMETER / 2.0 / math.cos(math.pi / sides) + g2.QUANTUM  # never narrower after snapping
    return g2.regular_polygon(sides, r, phase=math.pi / sides)


def toothed_outline(teeth: int, radius: float, depth: float, phase: float) -> np.ndarray:
    """T trapezoidal teeth: root, tip, tip, root vertices at 0, 0.15, 0.35, 0.5 of each pitch."""
    pitch = 2.0 * math.pi / teeth
    frac = np.array([0.0, 0.15, 0.35, 0.5])
    radii = np.array([radius - depth, radius, radius, radius - depth])
    ang = phase + (np.arange(teeth)[:, None] + frac[None, :]) * pitch
    r = np.broadcast_to(radii, ang.shape)
    return np.stack([(r * np.cos(ang)).ravel(), (r * np.sin(ang)).ravel()], axis=1)


def _inradius(outline: np.ndarray) -> float:
    return float(shapely.Polygon(outline).exterior.distance(shapely.Point(0.0, 0.0)))


def _draw_layer(rng: np.random.Generator, cfg: GearConfig, radius: float) -> dict[str, Any]:
    phase = float(rng.uniform(0.0, 2.0 * math.pi))
    max_teeth = cfg.vertices[1] // 4
    min_teeth = max(3, -(-cfg.vertices[0] // 4))
    if rng.random() < cfg.toothed_probability and max_teeth >= min_teeth:
        teeth = int(rng.integers(min_teeth, max_teeth + 1))
        depth = float(rng.uniform(*cfg.tooth_depth))
        outline = toothed_outline(teeth, radius, depth, phase)
        return {"kind": "toothed", "teeth": teeth, "tooth_depth": depth, "outline": outline}
    n = int(rng.integers(cfg.vertices[0], cfg.vertices[1] + 1))
    return {"kind": "polygon", "sides": n, "outline": g2.regular_polygon(n, radius, phase)}


def draft_gear(rng: np.random.Generator, cfg: GearConfig) -> Draft:
    n_layers = int(rng.integers(cfg.layers[0], cfg.layers[1] + 1))
    hole = g2.quantize(hole_polygon(cfg.hole_sides))
    hole_r = HOLE_DIAMETER / 2.0
    layers: list[dict[str, Any]] = []
    # Leave room for the layers still to come, so that tall stacks are not mostly rejected.
    reserve = _LAYER_RESERVE
    radius = float(
        rng.uniform(
            max(cfg.base_radius[0], min(cfg.base_radius[1], cfg.min_radius + (n_layers - 1) * reserve)), cfg.base_radius[1]
        )
    )
    z = 0.0
    for k in range(n_layers):
        if k > 0:
            upper = layers[-1]["inradius"] - cfg.step
            lower = cfg.min_radius + (n_layers - 1 - k) * reserve
            if upper < lower:
                raise ValidationError(f"no room for layer {k}: radius would be under {lower} m")
            radius = float(rng.uniform(lower, upper))
        layer = _draw_layer(rng, cfg, radius)
        layer["outline"] = g2.quantize(layer["outline"])
        layer["radius"] = radius
        layer["inradius"] = _inradius(layer["outline"])
        if layer["inradius"] < hole_r + cfg.min_ligament:
            raise ValidationError(f"layer {k} leaves under {cfg.min_ligament} m around the hole")
        height = float(g2.quantize(rng.uniform(*cfg.layer_height)))
        layer["z0"], layer["z1"] = z, float(g2.quantize(z + height))
        z = layer["z1"]
        layers.append(layer)

    shift = recentre_offset(layers[0]["outline"])
    hole = g2.quantize(hole + shift)
    pieces, design, params_layers = [], [], []
    for layer in layers:
        outline = g2.quantize(layer["outline"] + shift)
        pieces += extrude(outline, [hole], layer["z0"], layer["z1"])
        design.append(Slab(shapely.Polygon(outline, [hole[::-1]]), layer["z0"], layer["z1"]))
        entry = {k: v for k, v in layer.items() if k != "outline"}
        entry["vertices"] = len(outline)
        entry["outline"] = outline.tolist()
        params_layers.append(entry)
    axis = shift  # the hole axis, in the part frame
    params = {
        "hole_diameter": HOLE_DIAMETER,
        "hole_sides": cfg.hole_sides,
        "hole_axis": axis.tolist(),
        "layers": params_layers,
    }
    frame = Pose((float(axis[0]), float(axis[1]), 0.0))
    return Draft(params=params, pieces=pieces, design=design, insertion_frame=frame)


def check_gear(part: Part, cfg: GearConfig) -> None:
    """Layer counts and radii, containment, and a clear hole along the whole axis."""
    layers = part.params["layers"]
    if not cfg.layers[0] <= len(layers) <= cfg.layers[1]:
        raise ValidationError(f"gear has {len(layers)} layers, expected {cfg.layers[0]}-{cfg.layers[1]}")
    axis = np.asarray(part.insertion_frame.position[:2])
    for k, layer in enumerate(layers):
        if not cfg.vertices[0] <= layer["vertices"] <= cfg.vertices[1]:
            raise ValidationError(f"layer {k} has {layer['vertices']} vertices, expected {cfg.vertices}")
        outline = np.asarray(layer["outline"], float)
        tip = float(np.linalg.norm(outline - axis, axis=1).max())
        if abs(tip - layer["radius"]) > 1e-7:
            raise ValidationError(f"layer {k} outline radius {tip} differs from its recorded radius")
        if k > 0:
            below = layers[k - 1]
            if not layer["radius"] < below["radius"]:
                raise ValidationError(f"layer {k} radius {layer['radius']} m is not below layer {k - 1}'s")
            if not shapely.Polygon(below["outline"]).contains(shapely.Polygon(outline)):
                raise ValidationError(f"layer {k} overhangs layer {k - 1}")
    clear = HOLE_CLEAR_DIAMETER / 2.0
    for k, piece in enumerate(part.pieces):
        d = g2.distance_to_convex(axis, piece.polygon)
        if d < clear:
            raise ValidationError(
                f"piece {k} is {d * 1e3:.3f} mm from the hole axis: the hole must clear a {HOLE_CLEAR_DIAMETER * 1e3} mm cylinder"
            )
    if part.insertion_frame.position[2] != 0.0 or part.insertion_frame.quaternion != (1.0, 0.0, 0.0, 0.0):
        raise ValidationError("gear insertion frame must sit on the hole axis at the bottom face, z up")


GEAR = Family(
    name="gear",
    stream=2,
    config_type=GearConfig,
    draft=draft_gear,
    check=check_gear,
    code=1,
    task="pegs",
    help="stacked layers around a shaft hole, put onto pegs",
    context=1,
)
