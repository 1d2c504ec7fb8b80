"""How far a heavy bar held off-centre tilts between the pads (the known pad-torsion defect).

A 70 x 20 x 20 mm steel bar (0.22 kg, pad friction 0.6) is grasped across its width at several
distances from its centre with 6 mm and 20 mm pads; printed: the tilt after the hold. Coulomb
friction spread over a 6 x 20 mm pad at 10 N resists about 61 mN m, the bar's weight 20 mm
off-centre is 43 mN m and 33 mm off-centre 71 mN m, so at 33 mm a narrow pad should let it swing.
Prints one JSON line last. Run: ``.venv/bin/python benchmarks/pad_torsion.py``.
"""

from __future__ import annotations

import json
import math

from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.parts.shape import ShapeConfig
from asmgrasp.sim.noise import NoiseModel
from asmgrasp.sim.trial import GraspSimulator, SimConfig
from asmgrasp.types import Grasp


def main() -> None:
    cfg = ShapeConfig(cuboids=(1, 1), length=(0.07, 0.07), width=(0.02, 0.02), height=(0.02, 0.02))
    bar = generate_part(FAMILIES["shape"], 0, 0, cfg)
    steel = NoiseModel.fixed("steel", density=7800.0, friction_pad=0.6, friction_table=0.5)
    tilt_deg: dict[str, dict[str, float]] = {}
    for width in (0.006, 0.02):
        row = {}
        for offset in (0.015, 0.02, 0.03, 0.033):
            r = GraspSimulator(bar, SimConfig(pad_width=width)).run(Grasp(offset, 0.0, 0.0, -math.pi / 2), 0, steel)
            row[f"{offset * 1e3:g}mm"] = round(math.degrees(r.tilt), 2) if r.lifted else float("nan")
        tilt_deg[f"pad_{width * 1e3:g}mm"] = row
        print(width, row, flush=True)
    print(json.dumps({"mass_kg": round(bar.volume * 7800.0, 4), "tilt_deg": tilt_deg}))


if __name__ == "__main__":
    main()
