"""Named noise models: the unknown object properties and robot errors of a trial.

Every draw of a trial comes from its seed through the noise model it names; results record the
model's name and the values drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from asmgrasp.cell import Cell, get_cell
from asmgrasp.cell.sensors import IDEAL, check_sensor
from asmgrasp.config import check_range, check_value
from asmgrasp.registry import Registry


@dataclass(frozen=True)
class NoiseModel:
    """Ranges of the per-trial draws (uniform unless noted; SI units).

    Attributes:
        name: how results refer to this model.
        density: part density, kg/m^3: PLA/ABS plastic (~1000) to steel (7850).
        friction_pad: part-pad sliding friction coefficient (rubber-ish pads on plastic/metal).
        friction_table: part-table sliding friction coefficient.
        grasp_xy_std: standard deviation of the executed grasp position, each horizontal axis, m.
        grasp_z_std: standard deviation of the executed grasp height, m.
        grasp_yaw_std: standard deviation of the executed grasp yaw, rad.
        depth_std: standard deviation of the depth image's per-pixel noise, m (0: exact).
        place_xy_std, place_z_std, place_yaw_std: the robot's error (std, m and rad) where it
            places the hand for an insertion, after carrying the part there: the repeatability of
            an arm like the Franka Panda (+-0.1 mm), so 0.05 mm and 0.05 degrees.
        sensor: the table camera's depth sensor (:mod:`asmgrasp.sim.sensors`; ``ideal``: ``depth_std``
            alone, as before sensors existed; another's noise model takes the place of ``depth_std``).
    """

    name: str
    density: tuple[float, float] = (1000.0, 7850.0)
    friction_pad: tuple[float, float] = (0.6, 1.0)
    friction_table: tuple[float, float] = (0.3, 0.6)
    grasp_xy_std: float = 0.001
    grasp_z_std: float = 0.001
    grasp_yaw_std: float = math.radians(1.0)
    depth_std: float = 0.0
    place_xy_std: float = 0.00005
    place_z_std: float = 0.00005
    place_yaw_std: float = math.radians(0.05)
    sensor: str = IDEAL

    def __post_init__(self) -> None:
        own = f"NoiseModel({self.name!r})"
        check_sensor(own, self.sensor)
        check_range(own, "density", self.density, 100.0, 25000.0)
        check_range(own, "friction_pad", self.friction_pad, 0.05, 3.0)
        check_range(own, "friction_table", self.friction_table, 0.05, 3.0)
        for key in ("grasp_xy_std", "grasp_z_std", "depth_std", "place_xy_std", "place_z_std"):
            check_value(own, key, getattr(self, key), 0.0, 0.02)
        check_value(own, "grasp_yaw_std", self.grasp_yaw_std, 0.0, 0.5)
        check_value(own, "place_yaw_std", self.place_yaw_std, 0.0, 0.5)

    @classmethod
    def fixed(cls, name: str, density: float, friction_pad: float, friction_table: float) -> NoiseModel:
        """A model with set properties and no execution or sensor error."""
        return cls(
            name,
            density=(density, density),
            friction_pad=(friction_pad, friction_pad),
            friction_table=(friction_table, friction_table),
            grasp_xy_std=0.0,
            grasp_z_std=0.0,
            grasp_yaw_std=0.0,
            place_xy_std=0.0,
            place_z_std=0.0,
            place_yaw_std=0.0,
        )

    def draw(self, rng: np.random.Generator) -> dict[str, float]:
        """One trial's values, in a fixed order (so a seed always gives the same draws)."""
        return {
            "density": float(rng.uniform(*self.density)),
            "friction_pad": float(rng.uniform(*self.friction_pad)),
            "friction_table": float(rng.uniform(*self.friction_table)),
            "grasp_dx": float(rng.normal(0.0, self.grasp_xy_std)) if self.grasp_xy_std else 0.0,
            "grasp_dy": float(rng.normal(0.0, self.grasp_xy_std)) if self.grasp_xy_std else 0.0,
            "grasp_dz": float(rng.normal(0.0, self.grasp_z_std)) if self.grasp_z_std else 0.0,
            "grasp_dyaw": float(rng.normal(0.0, self.grasp_yaw_std)) if self.grasp_yaw_std else 0.0,
        }

    def draw_place(self, rng: np.random.Generator) -> dict[str, float]:
        """One placement's error (an insertion attempt), in a fixed order."""
        return {
            "place_dx": float(rng.normal(0.0, self.place_xy_std)) if self.place_xy_std else 0.0,
            "place_dy": float(rng.normal(0.0, self.place_xy_std)) if self.place_xy_std else 0.0,
            "place_dz": float(rng.normal(0.0, self.place_z_std)) if self.place_z_std else 0.0,
            "place_dyaw": float(rng.normal(0.0, self.place_yaw_std)) if self.place_yaw_std else 0.0,
        }

    def to_json(self) -> dict[str, Any]:
        """Every value; the sensor only where it is not the ideal one (a record as before sensors)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}  # asdict's, without its deep copies: every value is immutable
        if self.sensor == IDEAL:
            del out["sensor"]
        return out


#: The registered models. ``default``: the cell's unknowns (:meth:`asmgrasp.cell.Cell.noise`; in
#: the default cell the paper's unknown properties and a robot with about a millimetre and a degree
#: of execution error). ``exact``: nominal plastic, no errors (tests, oracles).
NOISE_MODELS: Registry[NoiseModel] = Registry(
    "noise model", {m.name: m for m in (NoiseModel.fixed("exact", density=1200.0, friction_pad=0.8, friction_table=0.5),)}
)
#: The names a noise model is asked for by.
NOISE_NAMES = ("default", *NOISE_MODELS)


def cell_noise(cell: Cell, name: str = "default") -> NoiseModel:
    """The trial's unknowns in ``cell``: its material's density and table friction, its pads'
    friction, its robot's errors and its table camera's depth noise and sensor."""
    g, r, m = cell.gripper, cell.robot, cell.material
    return NoiseModel(
        name,
        density=m.density,
        friction_pad=g.pad_friction,
        friction_table=m.table_friction,
        grasp_xy_std=r.grasp_xy_std,
        grasp_z_std=r.grasp_z_std,
        grasp_yaw_std=r.grasp_yaw_std,
        depth_std=cell.perception.depth_std,
        sensor=cell.perception.sensor,
        place_xy_std=r.place_xy_std,
        place_z_std=r.place_z_std,
        place_yaw_std=r.place_yaw_std,
    )


def get_noise_model(name: str, cell: Cell | str | None = None) -> NoiseModel:
    """The noise model ``name``: ``default`` is ``cell``'s unknowns (None: the default cell's)."""
    if name == "default":
        return cell_noise(get_cell(cell))
    return NOISE_MODELS.lookup(name, also=("default",))
