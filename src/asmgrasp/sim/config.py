"""The grasp trial's settings (:class:`SimConfig`): time step, placement, settling, the hand's
approach, close, lift and hold, the checks, the contact limits and the depth camera (SI units)."""

from __future__ import annotations

from dataclasses import dataclass, field

from asmgrasp.config import check_value, is_integer_in
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.sim.depth import DepthConfig


@dataclass(frozen=True)
class SimConfig:
    """Trial settings (SI). Defaults: the settings measured to work (docs/notes.md)."""

    timestep: float = 0.002
    placement_range: float = 0.02  # the part's centre lands within +-this of the table centre, m
    settle_min: float = 0.02  # s (the part is placed 0.2 mm above the table)
    settle_max: float = 0.3  # s
    settle_speed: float = 0.002  # m/s: settled below this
    approach_clearance: float = 0.005  # pads start this far above the part's top, m
    descent_speed: float = 0.2  # m/s (contact is checked every chunk of steps)
    preshape: bool = True  # open the fingers only to the part's width under the pads plus a margin
    preshape_margin: float = 0.005  # m per finger (covers the execution noise; the close starts this far out)
    close_max: float = 0.6  # s
    skip_free_close: bool = True  # the fingers' travel through free space before the close is not simulated
    still_checks: int = 2  # the close ends when the fingers moved slower than 2 mm/s at this many checks in a row
    drop_checks: int = 3  # the lift ends when neither finger touched the part at this many checks in a row
    lift_height: float = 0.10  # m
    lift_speed: float = 0.5  # m/s, cruise (a Franka arm: up to 1.7 m/s; the accelerations set the loads)
    lift_accel: float = 5.0  # m/s^2: a robot arm's, not the servo's (the stiff servo alone jerks the part)
    hold: float = 0.1  # s (the held state is steady by then: benchmarks/sim_settings.py compares 0.2 s)
    success_height: float = 0.05  # lifted: at least this above the rest height, m
    table_clearance: float = 0.001  # fingertips stop at least this above the table, m
    max_penetration: float = 0.003  # deeper contact: the trial is invalid, m
    chunk: int = 5  # steps between checks
    table_proxy: bool = True  # collide the table with the part's hull, not its pieces
    depth: DepthConfig = field(default_factory=DepthConfig)

    def __post_init__(self) -> None:
        own = "SimConfig"
        check_value(own, "timestep", self.timestep, 1e-4, 0.01)
        check_value(own, "lift_height", self.lift_height, 0.01, 0.5)
        check_value(own, "success_height", self.success_height, 0.001, self.lift_height)
        check_value(own, "preshape_margin", self.preshape_margin, 0.001, 0.05)
        check_value(own, "lift_speed", self.lift_speed, 0.01, 2.0)
        for key in ("still_checks", "drop_checks"):
            value = getattr(self, key)
            if not is_integer_in(value, 1, 100):
                raise ConfigError(f"SimConfig.{key} must be an integer in [1, 100], got {value!r}")
        if not isinstance(self.skip_free_close, bool):
            raise ConfigError(f"SimConfig.skip_free_close must be true or false, got {self.skip_free_close!r}")
        if not isinstance(self.chunk, int) or not 1 <= self.chunk <= 50:
            raise InputError(f"SimConfig.chunk must be an integer in [1, 50], got {self.chunk!r}")
