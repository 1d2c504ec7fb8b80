"""Torsion between the pads: the slip torque about the closing axis, and how far a heavy bar tilts.

1. Slip torque: a 70 x 20 x 20 mm bar (plastic, pad friction 0.6, 10 N per pad) is held at its
   centre with 6 mm and 20 mm wide pads and a torque about the closing axis grows until it turns
   (``GraspSimulator.slip_torque``). Printed beside two predictions: Coulomb friction with uniform
   pressure over the 20 mm tall contact (2 pads x mu N x the patch's mean distance from its
   centre) and all the load at the patch's corners (2 x mu N x half its diagonal), where MuJoCo
   puts a face contact's points.
2. Tilt: the same bar in steel (0.22 kg) grasped 15-33 mm from its centre; printed: the tilt after
   the hold (the lift's acceleration swings it; the hold then keeps it).
Prints one JSON line last. Run: ``.venv/bin/python benchmarks/pad_torsion.py``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from asmgrasp.cell import default_cell
from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.parts.shape import ShapeConfig
from asmgrasp.sim.config import SimConfig
from asmgrasp.sim.noise import NoiseModel
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

MU = 0.6


def _mean_distance(a: float, b: float, n: int = 400) -> float:
    x = ((np.arange(n) + 0.5) / n - 0.5) * a
    y = ((np.arange(n) + 0.5) / n - 0.5) * b
    return float(np.hypot(*np.meshgrid(x, y)).mean())


def main() -> None:
    cfg = ShapeConfig(cuboids=(1, 1), length=(0.07, 0.07), width=(0.02, 0.02), height=(0.02, 0.02))
    bar = generate_part(FAMILIES["shape"], 0, 0, cfg)
    light = NoiseModel.fixed("plastic", density=1000.0, friction_pad=MU, friction_table=0.5)
    steel = NoiseModel.fixed("steel", density=7800.0, friction_pad=MU, friction_table=0.5)
    centre = Grasp(0.0, 0.0, 0.0, -math.pi / 2)
    slip: dict[str, dict[str, float | None]] = {}
    tilt_deg: dict[str, dict[str, float]] = {}
    GRIP_FORCE, PAD_HEIGHT = default_cell().gripper.grip_force, default_cell().gripper.pad_height
    for width in (0.006, 0.02):
        key = f"pad_{width * 1e3:g}mm"
        cell = default_cell().with_values(gripper={"pad_width": width})
        tau = GraspSimulator(bar, SimConfig(), cell=cell).slip_torque(centre, 0, light)
        uniform = 2 * MU * GRIP_FORCE * _mean_distance(width, PAD_HEIGHT)
        corners = 2 * MU * GRIP_FORCE * math.hypot(width, PAD_HEIGHT) / 2
        slip[key] = {
            "slip_torque_Nm": None if tau is None else round(tau, 4),
            "coulomb_uniform_Nm": round(uniform, 4),
            "corners_Nm": round(corners, 4),
            "ratio_to_uniform": None if tau is None else round(tau / uniform, 2),
        }
        row = {}
        for offset in (0.015, 0.02, 0.03, 0.033):
            r = GraspSimulator(bar, SimConfig(), cell=cell).run(Grasp(offset, 0.0, 0.0, -math.pi / 2), 0, steel)
            row[f"{offset * 1e3:g}mm"] = round(math.degrees(r.tilt), 2) if r.lifted else float("nan")
        tilt_deg[key] = row
        print(key, slip[key], row, flush=True)
    common.emit({"steel_mass_kg": round(bar.volume * 7800.0, 4), "slip": slip, "tilt_deg": tilt_deg})


if __name__ == "__main__":
    main()
