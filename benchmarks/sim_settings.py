"""Check the simulator settings recorded in docs/notes.md against a 0.5 ms reference.

For a fixed, seeded set of random grasps on one part of each family, every variant runs the same
trials as the reference (timestep 0.5 ms); printed per variant: the share of trials with the same
lift result, the median difference of the displacement (mm, trials lifted in both), the deepest
contact (mm) and the time per trial. Prints one JSON line last.
Run: ``.venv/bin/python benchmarks/sim_settings.py [--grasps 50]``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from asmgrasp.cell import Cell, default_cell
from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.sim.config import SimConfig
from asmgrasp.sim.results import GraspResult
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def _solref(value: float) -> Cell:
    """The default cell with contacts of time constant ``value`` (s)."""
    return default_cell().with_values(material={"contact_solref": value})


VARIANTS: dict[str, tuple[SimConfig, Cell]] = {
    "ref_0.5ms": (SimConfig(timestep=0.0005), default_cell()),
    "1ms": (SimConfig(timestep=0.001), default_cell()),
    "2ms": (SimConfig(), default_cell()),
    "5ms": (SimConfig(timestep=0.005), _solref(0.01)),
    "2ms_default_solref": (SimConfig(), _solref(0.02)),
    "2ms_no_proxy": (SimConfig(table_proxy=False), default_cell()),
    "2ms_no_preshape": (SimConfig(preshape=False), default_cell()),  # descend fully open from above the part
    "2ms_hold_0.2s": (SimConfig(hold=0.2), default_cell()),
}


def _trials(setting: tuple[SimConfig, Cell], grasps: int) -> tuple[list[GraspResult], float]:
    cfg, cell = setting
    out, t = [], 0.0
    for f in ("bracket", "gear", "shape"):
        part = generate_part(FAMILIES[f], 77, 0)
        sim = GraspSimulator(part, cfg, cell=cell)
        rng = np.random.default_rng(5)
        lo, hi = part.bbox
        for k in range(grasps):
            g = rng.uniform(lo, hi) - part.geometric_center
            t0 = time.perf_counter()
            out.append(sim.run(Grasp(*g, float(rng.uniform(-math.pi / 2, math.pi / 2))), k, "exact"))
            t += time.perf_counter() - t0
    return out, t / len(out)


def main() -> None:
    parser = common.parser(__doc__)
    parser.add_argument("--grasps", type=int, default=50, help="grasps per family")
    args = parser.parse_args()
    runs = {name: _trials(cfg, args.grasps) for name, cfg in VARIANTS.items()}
    ref, _ = runs["ref_0.5ms"]
    report = {}
    for name, (res, ms) in runs.items():
        same = np.mean([a.lifted == b.lifted for a, b in zip(res, ref, strict=True)])
        both = [(a, b) for a, b in zip(res, ref, strict=True) if a.lifted and b.lifted]
        diff = [float(np.linalg.norm(a.displacement.as_array()[:3] - b.displacement.as_array()[:3])) for a, b in both]
        report[name] = {
            "same_lift": round(float(same), 3),
            "displacement_diff_mm_median": round(1e3 * float(np.median(diff)), 3) if diff else None,
            "displacement_diff_mm_p90": round(1e3 * float(np.percentile(diff, 90)), 3) if diff else None,
            "max_penetration_mm": round(1e3 * max(r.max_penetration for r in res), 3),
            "invalid": int(sum(not r.valid for r in res)),
            "lift_rate": round(float(np.mean([r.lifted for r in res])), 3),
            "ms_per_trial": round(1e3 * ms, 2),
        }
        print(name, report[name], flush=True)
    common.emit({"grasps": 3 * args.grasps, "variants": report})


if __name__ == "__main__":
    main()
