"""Insertion outcomes with the true displacement, a zero and a wrong estimate, per family.

Random grasps (the paper's sampler) on ``--parts`` parts per family, ``default`` noise; every grasp
that lifts is inserted three times from the same state: with the true displacement as the estimate
(an oracle), with a zero estimate (task-agnostic grasping), and with the true one 5 cm off (the
part put down beside its target: never inserted, the success tests' check). Grasps are split by
where their centre lies: the contact area (at least 2 cm from the insertion frame) or the no-go
area, and by the tilt the grasp left the part with (which the 4-DOF displacement does not
describe). Prints per family and estimate the distribution (gears: best peg, with the paper's
precision in mm; shapes: best slot; brackets: error in mm and the fraction seated flat at the
corner), writes histograms to ``--out``/insertion_quality.png, and prints one JSON line last.
Run: ``.venv/bin/python benchmarks/insertion_quality.py [--parts 20 --grasps 40]``.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _work(job: tuple[str, int, int]) -> list[dict[str, Any]]:
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sampling import sample_grasps
    from asmgrasp.types import Displacement

    family, index, grasps = job
    part = generate_part(FAMILIES[family], 4242, index)
    sim = InsertionSimulator(part)
    rows = []
    for k, g in enumerate(sample_grasps(part, grasps, np.random.default_rng([3, index]))):
        seed = 1000 * index + k
        true = sim.insert(g, "true", seed)
        if not true.inserted:
            continue
        zero = sim.insert(g, "zero", seed)
        d = true.displacement  # a wrong estimate: the true one 5 cm off, the part put down beside its target
        beside = sim.insert(g, Displacement(d.dx, d.dy + 0.05, d.dz, d.dtheta), seed)
        c = true.grasp.grasp_world
        f = true.grasp.part_pose.apply(np.asarray(part.insertion_frame.position))
        rows.append(
            {
                "part": index,
                "distance": math.hypot(c[0] - f[0], c[1] - f[1]),
                "displaced_mm": 1e3 * float(np.linalg.norm(true.displacement.as_array()[:3])),
                "tilt_deg": math.degrees(true.grasp.tilt),
                "true": true.error if family == "bracket" else true.best,
                "zero": (zero.error if family == "bracket" else zero.best) if zero.valid else None,
                "hit": any(a.gripper_hit for a in true.attempts),
                "seated": bool(true.attempts[0].success) if family == "bracket" else None,
                "beside": (beside.error if family == "bracket" else beside.best) if beside.valid else None,
            }
        )
    return rows


def _summary(family: str, values: list[float]) -> dict[str, Any]:
    from asmgrasp.tasks.pegs import precision_mm

    v = np.asarray(values, dtype=float)
    if not len(v):
        return {"n": 0}
    if family == "bracket":
        mm = 1e3 * v
        return {
            "n": len(v),
            "error_mm_median": round(float(np.median(mm)), 3),
            "error_mm_mean": round(float(mm.mean()), 3),
            "error_mm_p90": round(float(np.percentile(mm, 90)), 3),
            "under_1mm": round(float(np.mean(mm < 1.0)), 3),
        }
    top = 6 if family == "gear" else 4
    out = {
        "n": len(v),
        "mean": round(float(v.mean()), 3),
        "std": round(float(v.std()), 3),
        "at_top": round(float(np.mean(v == top)), 3),
        "histogram": [int(np.sum(v == k)) for k in range(top + 1)],
    }
    if family == "gear":
        out["precision_mm"] = round(precision_mm(float(v.mean())), 3)
    return out


def main() -> None:
    parser = common.parser(__doc__)
    common.add(parser, parts=(20, "parts per family"))
    parser.add_argument("--grasps", type=int, default=40, help="random grasps per part")
    common.add(parser, out=("runs/insertion_quality", "directory for the picture"))
    parser.add_argument("--processes", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    jobs = [(f, i, args.grasps) for f in ("gear", "bracket", "shape") for i in range(args.parts)]
    with mp.get_context("fork").Pool(args.processes) as pool:
        results = pool.map(_work, jobs, chunksize=1)
    report: dict[str, Any] = {}
    rows_by_family: dict[str, list[dict[str, Any]]] = {}
    for (family, _, _), rows in zip(jobs, results, strict=True):
        rows_by_family.setdefault(family, []).extend(rows)
    for family, rows in rows_by_family.items():
        fam: dict[str, Any] = {}
        splits = (
            ("all", lambda r: True),
            ("contact", lambda r: r["distance"] >= 0.02),
            ("no_go", lambda r: r["distance"] < 0.02),
            ("contact_tilt_under_1deg", lambda r: r["distance"] >= 0.02 and r["tilt_deg"] < 1.0),
            ("tilt_over_1deg", lambda r: r["tilt_deg"] >= 1.0),
        )
        for area, keep in splits:
            sel = [r for r in rows if keep(r) and r["zero"] is not None]
            fam[area] = {"true": _summary(family, [r["true"] for r in sel]), "zero": _summary(family, [r["zero"] for r in sel])}
        hit = [r for r in rows if r["hit"]]
        fam["gripper_hit_fixture"] = round(len(hit) / max(1, len(rows)), 3)
        off = [r["beside"] for r in rows if r["beside"] is not None]
        fam["beside_5cm"] = _summary(family, off)  # a wrong estimate: must never count as inserted
        if family == "bracket":
            fam["true_seated"] = round(float(np.mean([r["seated"] for r in rows])), 3) if rows else None
        report[family] = fam
        print(family, json.dumps(fam), flush=True)
    _picture(rows_by_family, Path(args.out))
    common.emit({"parts_per_family": args.parts, "grasps_per_part": args.grasps, "families": report})


def _picture(rows_by_family: dict[str, list[dict[str, Any]]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), dpi=110)
    for ax, family in zip(axes, ("gear", "bracket", "shape"), strict=True):
        rows = [r for r in rows_by_family.get(family, []) if r["zero"] is not None]
        if family == "bracket":
            bins = np.linspace(0, 60, 31)
            for key, colour in (("true", "#1b9e77"), ("zero", "#d95f02")):
                ax.hist([min(1e3 * r[key], 60) for r in rows], bins=bins, alpha=0.6, color=colour, label=f"{key} estimate")
            ax.set_xlabel("bracket error (mm, 60 = 60 or more)")
        else:
            top = 6 if family == "gear" else 4
            x = np.arange(top + 1)
            for shift, key, colour in ((-0.2, "true", "#1b9e77"), (0.2, "zero", "#d95f02")):
                counts = [sum(r[key] == k for r in rows) for k in x]
                ax.bar(x + shift, counts, width=0.4, color=colour, label=f"{key} estimate")
            ax.set_xlabel("best peg" if family == "gear" else "best slot")
        ax.set_title(f"{family}: {len(rows)} lifted grasps", fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = save_figure(fig, out / "insertion_quality.png")
    print(f"picture: {path}", flush=True)


if __name__ == "__main__":
    main()
