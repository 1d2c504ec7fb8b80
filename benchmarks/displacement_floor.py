"""The floor no displacement predictor can beat: how far the displacement of one grasp spreads when
only what is unknown changes.

For ``--parts`` parts per family (a fresh seed, ``--seed``; part ``i`` of that seed) and a fixed
settled pose (trial seed), random grasps (the paper's sampler) that lift are re-run under
``--draws`` fresh draws of the noise model (``GraspSimulator.run(..., redraw=r)``: the same pose
and image, the part's density and friction and the execution error drawn afresh). The spread of the
4-DOF displacement across the lifted draws is what neither the image nor the grasp can tell:

* ``floor_rmse_mm``: the RMSE of a perfect predictor of each grasp's *expected* displacement
  (deviations from each group's mean, with Bessel's correction), per family;
* ``spread_mm_p10`` (and p25, p50, p75): quantiles of the per-grasp spread (the RMS deviation of
  one grasp's draws), per family: how predictable the most predictable grasps are;
* the fraction of groups whose lift outcome flips between draws.

Three noise models: ``default``; ``no_execution_error`` (the grasp executed exactly; properties
still unknown); ``properties_fixed`` (density and friction fixed at each part's first draw; only the
execution error). Prints a table, writes ``--out``/displacement_floor.png, and prints one JSON line
last. Default run (8 parts x 8 grasps x 6 draws x 3 noise models per family) under 3 minutes here:
``.venv/bin/python benchmarks/displacement_floor.py``.
"""

from __future__ import annotations

import dataclasses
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

FAMILIES = ("bracket", "gear", "shape")
MODELS = ("default", "no_execution_error", "properties_fixed")


def _noise(name: str, first: dict[str, float] | None) -> Any:
    from asmgrasp.sim.noise import get_noise_model

    base = get_noise_model("default")
    if name == "default":
        return base
    if name == "no_execution_error":
        return dataclasses.replace(base, name=name, grasp_xy_std=0.0, grasp_z_std=0.0, grasp_yaw_std=0.0)
    assert first is not None
    return dataclasses.replace(
        base,
        name=name,
        density=(first["density"],) * 2,
        friction_pad=(first["friction_pad"],) * 2,
        friction_table=(first["friction_table"],) * 2,
    )


def _work(job: tuple[str, int, int, int, int, int]) -> list[dict[str, Any]]:
    from asmgrasp.parts import FAMILIES as PART_FAMILIES
    from asmgrasp.parts import generate_part
    from asmgrasp.sim.sampling import sample_grasps
    from asmgrasp.sim.trial import GraspSimulator

    family, seed, index, grasps, draws, tries = job
    part = generate_part(PART_FAMILIES[family], seed, index)
    sim = GraspSimulator(part)
    trial = int(np.random.SeedSequence([seed, index, 0xF1]).generate_state(1)[0])
    rows: list[dict[str, Any]] = []
    first = sim.run(sample_grasps(part, 1, np.random.default_rng(0))[0], trial, "default").draws
    for model in MODELS:
        noise = _noise(model, first)
        found = 0
        for g in sample_grasps(part, tries, np.random.default_rng([seed, index, 7])):
            r0 = sim.run(g, trial, noise)
            if not r0.valid or not r0.lifted:
                continue
            results = [sim.run(g, trial, noise, redraw=k) for k in range(draws)]
            lifted = [r for r in results if r.valid and r.lifted]
            d = np.array([r.displacement.as_array() for r in lifted]).reshape(-1, 4)
            rows.append(
                {
                    "family": family,
                    "model": model,
                    "part": index,
                    "draws": len(results),
                    "lifted": len(lifted),
                    "flips": len(lifted) < len(results),
                    "t": (d[:, :3] * 1e3).tolist(),
                    "theta": np.degrees(d[:, 3]).tolist(),
                }
            )
            found += 1
            if found == grasps:
                break
    return rows


def _stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    dev_t, dev_r, spread, weights = [], [], [], []
    for r in rows:
        t, th = np.array(r["t"]), np.array(r["theta"])
        n = len(t)
        if n < 2:
            continue
        bessel = n / (n - 1)
        e = ((t - t.mean(0)) ** 2).sum(1) * bessel
        a = np.array([math.remainder(x, 360.0) for x in th - th.mean()])
        dev_t.append(e.mean())
        dev_r.append((a**2).mean() * bessel)
        spread.append(math.sqrt(e.mean()))
        weights.append(n)
    s = np.array(spread)
    return {
        "groups": len(rows),
        "groups_with_2_lifted": len(s),
        "floor_rmse_mm": float(math.sqrt(np.average(dev_t, weights=weights))) if len(s) else math.nan,
        "floor_rmse_deg": float(math.sqrt(np.average(dev_r, weights=weights))) if len(s) else math.nan,
        **{f"spread_mm_p{q}": float(np.percentile(s, q)) if len(s) else math.nan for q in (10, 25, 50, 75)},
        "lift_flips": float(np.mean([r["flips"] for r in rows])) if rows else math.nan,
        "spreads": s.tolist(),
    }


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, parts=8)
    ap.add_argument("--grasps", type=int, default=8, help="lifted grasps per part and noise model")
    ap.add_argument("--draws", type=int, default=6)
    common.add(ap, seed=(90210, "the parts' seed (not one the shipped models were trained on)"), workers=common.cores())
    ap.add_argument("--out", type=Path, default=Path("runs/bench/displacement_floor"))
    args = ap.parse_args()
    from tqdm import tqdm

    jobs = [(f, args.seed, i, args.grasps, args.draws, 20 * args.grasps) for f in FAMILIES for i in range(args.parts)]
    rows: list[dict[str, Any]] = []
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for part_rows in tqdm(pool.imap_unordered(_work, jobs), total=len(jobs), unit="part"):
            rows += part_rows
    result: dict[str, Any] = {m: {} for m in MODELS}
    print("| noise | family | floor RMSE mm / deg | per-grasp spread p10 / p25 / p50 / p75 mm | lift flips |")
    print("|---|---|---|---|---|")
    for m in MODELS:
        for f in FAMILIES:
            st = _stats([r for r in rows if r["model"] == m and r["family"] == f])
            result[m][f] = st
            print(
                f"| {m} | {f} | {st['floor_rmse_mm']:.1f} / {st['floor_rmse_deg']:.1f} | "
                + " / ".join(f"{st[f'spread_mm_p{q}']:.2f}" for q in (10, 25, 50, 75))
                + " | "
                f"{st['lift_flips']:.0%} of {st['groups']} |"
            )
    _plot(result, args.out)
    common.emit(
        {
            "benchmark": "displacement_floor",
            "parts": args.parts,
            "grasps": args.grasps,
            "draws": args.draws,
            "seed": args.seed,
            "floor_rmse_mm": {f: round(result["default"][f]["floor_rmse_mm"], 3) for f in FAMILIES},
            "spread_mm_p10": {f: round(result["default"][f]["spread_mm_p10"], 3) for f in FAMILIES},
            "spread_mm_p50": {f: round(result["default"][f]["spread_mm_p50"], 3) for f in FAMILIES},
            "no_execution_error": {
                "floor_rmse_mm": {f: round(result["no_execution_error"][f]["floor_rmse_mm"], 3) for f in FAMILIES},
                "spread_mm_p10": {f: round(result["no_execution_error"][f]["spread_mm_p10"], 3) for f in FAMILIES},
            },
            "properties_fixed": {
                "floor_rmse_mm": {f: round(result["properties_fixed"][f]["floor_rmse_mm"], 3) for f in FAMILIES},
                "spread_mm_p50": {f: round(result["properties_fixed"][f]["spread_mm_p50"], 3) for f in FAMILIES},
            },
            "lift_flips": {f: round(result["default"][f]["lift_flips"], 3) for f in FAMILIES},
        }
    )


def _plot(result: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.3), dpi=110)
    for ax, f in zip(axes, FAMILIES, strict=True):
        for m in MODELS:
            s = np.sort(result[m][f]["spreads"])
            if len(s):
                ax.plot(s, np.arange(1, len(s) + 1) / len(s), label=f"{m} (floor {result[m][f]['floor_rmse_mm']:.1f} mm)")
        ax.set_xscale("log")
        ax.set_xlabel("per-grasp spread of the displacement (mm)", fontsize=8)
        ax.set_ylabel("fraction of grasps", fontsize=8)
        ax.set_title(f"{f}s", fontsize=9)
        ax.legend(fontsize=6)
    fig.suptitle("Displacement under fresh draws of the unknowns, same part, pose and grasp", fontsize=9)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out / "displacement_floor.png")


if __name__ == "__main__":
    main()
