"""A CAD gear as industry exports it against generated gears, in one run (issue 40): the gear of
``tests/cad_meshes.hub_gear`` (32 filleted involute teeth, a hub, an 8 mm bore, chamfers; 47,220
unwelded faces) imported as a user would (``parts import --family gear``, ``auto``), its pieces,
and its grasp trial's time against generated gears' (the family's generator, novel seeds).

The same seeded random grasps (uniform in each part's bounding box, yaw in +-90 deg, the trial's
default noise) run on each part, the parts alternated within each round (CAD gear, then the
generated ones; the next round the other way round) so that a day's load falls on both alike.
Timed: each trial's ``GraspSimulator.run`` (settle, render, grasp; the model is compiled once per
part, outside the timing). Reports, last, one JSON line: ``pieces`` (the CAD gear's; the target is
at most 150), the generated gears' pieces, ``ms_per_trial`` of each (the rounds' medians),
``ratio`` (CAD over generated; the target is at most 1.5x), ``steps_per_trial`` and the per-step
ratio, the lift rates, and ``ratio_lifted``: the same over lifted trials only (a lifted trial runs
its lift and hold, a failed one ends early, so a part that lifts more often costs more per trial).
Then one more pass of the same trials, not timed (the same trials to the bit): ``finger_contacts``,
the fingers' contacts with the part's pieces per checked chunk of steps, and ``finger_pieces``, the
distinct pieces they touch, both means over the chunks; a step's collision and constraint work
grows with them.

    .venv/bin/python benchmarks/cad_gear_trial.py [--grasps 16 --rounds 3 --parts 6] [--teeth 32 --module 1.175]
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _grasps(part: Any, count: int, seed: int) -> list[Any]:
    """``count`` seeded random grasps in ``part``'s bounding box (the part frame, about its centre)."""
    from asmgrasp.types import Grasp

    rng = np.random.default_rng([seed, 0xCAD])
    lo, hi = part.bbox
    return [
        Grasp(*(rng.uniform(lo, hi) - part.geometric_center), float(rng.uniform(-math.pi / 2, math.pi / 2))) for _ in range(count)
    ]


def _timed(sim: Any, grasps: list[Any], seed: int) -> tuple[float, float, float, float]:
    """Every grasp on ``sim``: the mean ms per trial, steps per trial, the lift rate and the mean ms
    per lifted trial (nan: none lifted; a lifted trial runs its lift and hold, a failed one ends early)."""
    steps, lifted, times = 0, [], []
    for k, g in enumerate(grasps):
        t0 = time.perf_counter()
        r = sim.run(g, seed + k)
        times.append(time.perf_counter() - t0)
        steps += r.steps
        lifted.append(bool(r.lifted))
    n = len(grasps)
    up = [t for t, ok in zip(times, lifted, strict=True) if ok]
    return sum(times) * 1e3 / n, steps / n, sum(lifted) / n, (sum(up) * 1e3 / len(up)) if up else math.nan


def _contacts(sim: Any, grasps: list[Any], seed: int) -> tuple[float, float]:
    """Every grasp on ``sim`` again, untimed, with its steps wrapped: the fingers' contacts with the
    part's pieces and the distinct pieces they touch, means per checked chunk."""
    ids, step = sim.ids, sim.scene.step
    fingers, pieces = set(ids.finger_geoms), {int(g) for g in ids.part_geoms}
    seen: list[tuple[int, int]] = []

    def counted(n: int) -> None:
        step(n)
        d = sim.data
        touching = [
            (c.geom1, c.geom2)
            for c in d.contact[: d.ncon]
            if (c.geom1 in fingers and c.geom2 in pieces) or (c.geom2 in fingers and c.geom1 in pieces)
        ]
        seen.append((len(touching), len({g for pair in touching for g in pair} & pieces)))

    sim.scene.step = counted
    try:
        for k, g in enumerate(grasps):
            sim.run(g, seed + k)
    finally:
        sim.scene.step = step
    counts = np.array(seen, dtype=np.float64)
    return float(counts[:, 0].mean()), float(counts[:, 1].mean())


def main() -> None:
    import trimesh
    from tests.cad_meshes import hub_gear

    from asmgrasp.cad import load_mesh_part
    from asmgrasp.sim.trial import GraspSimulator

    ap = common.parser(__doc__)
    common.add(ap, parts=(6, "generated gears (novel seeds)"), seed=40)
    ap.add_argument("--grasps", type=int, default=16, help="random grasps per part and round")
    ap.add_argument("--rounds", type=int, default=3, help="rounds, the parts alternated")
    ap.add_argument("--teeth", type=int, default=32, help="the CAD gear's teeth (default 32: tests/test_cad_gear.py's)")
    ap.add_argument("--module", type=float, default=1.175, help="their module, mm (default 1.175)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        mesh = hub_gear(Path(tmp) / "hub_gear.stl", teeth=args.teeth, module=args.module)
        faces = len(trimesh.load(mesh, process=False).faces)
        t0 = time.perf_counter()
        cad, _ = load_mesh_part(mesh, "gear", "auto", units="mm", cache_dir=Path(tmp) / "cache")
        import_s = time.perf_counter() - t0
    generated = [common.eval_part("gear", args.seed, i) for i in range(args.parts)]
    sims = {"cad": GraspSimulator(cad), **{f"generated_{i}": GraspSimulator(p) for i, p in enumerate(generated)}}
    parts = {"cad": cad, **{f"generated_{i}": p for i, p in enumerate(generated)}}
    grasps = {k: _grasps(p, args.grasps, args.seed) for k, p in parts.items()}
    rows: dict[str, list[tuple[float, float, float, float]]] = {k: [] for k in sims}
    for r in tqdm(range(args.rounds), desc="rounds", file=sys.stderr):
        order = list(sims) if r % 2 == 0 else list(reversed(sims))
        for k in order:
            rows[k].append(_timed(sims[k], grasps[k], 1000 * r))
    touch = {k: _contacts(sims[k], grasps[k], 0) for k in sims}
    ms = {k: statistics.median(x[0] for x in v) for k, v in rows.items()}
    steps = {k: statistics.median(x[1] for x in v) for k, v in rows.items()}
    lift = {k: float(np.mean([x[2] for x in v])) for k, v in rows.items()}
    lifted_ms = {k: float(np.nanmedian([x[3] for x in v])) for k, v in rows.items()}
    gen_ms = statistics.mean(ms[k] for k in ms if k != "cad")
    gen_steps = statistics.mean(steps[k] for k in steps if k != "cad")
    gen_lifted = float(np.nanmean([lifted_ms[k] for k in lifted_ms if k != "cad"]))
    out = {
        "config": vars(args),
        "faces": faces,
        "pieces": len(cad.pieces),
        "import_s": round(import_s, 2),
        "generated_pieces": [len(p.pieces) for p in generated],
        "ms_per_trial": {k: round(v, 2) for k, v in ms.items()},
        "steps_per_trial": {k: round(v, 1) for k, v in steps.items()},
        "lift_rate": {k: round(v, 3) for k, v in lift.items()},
        "ratio": round(ms["cad"] / gen_ms, 3),
        "ratio_per_step": round((ms["cad"] / steps["cad"]) / (gen_ms / gen_steps), 3),
        "ms_per_lifted_trial": {k: round(v, 2) for k, v in lifted_ms.items()},
        "ratio_lifted": round(lifted_ms["cad"] / gen_lifted, 3),
        "finger_contacts": {k: round(v[0], 2) for k, v in touch.items()},
        "finger_pieces": {k: round(v[1], 2) for k, v in touch.items()},
    }
    print(
        f"pieces {out['pieces']} (generated {out['generated_pieces']}); ms per trial {out['ms_per_trial']}; ratio {out['ratio']}"
    )
    common.emit(out)


if __name__ == "__main__":
    main()
