"""Industrial CAD parts through the whole pipeline: exact slices against CoACD's hulls.

The five parts of ``tests/cad_meshes.py`` (built by CSG as CAD exports them: a chamfered M12-like
hex nut and a spur gear with a hub, both gears on the peg board; a flat stamped L bracket and a bent
sheet-metal angle, both brackets in the corner; a peg with a chamfered top in its slots), each
decomposed both ways (CoACD uncached, threshold 0.05). Per part and decomposition: pieces,
decomposition time, top-down height error against the mesh, volume error, the clear bore left for
the pegs (gears), which one ``auto`` picks; then the same random grasps (the paper's sampler,
seeded) inserted with the true displacement: lift rate, and the share reaching Peg #6 (gears) or
Slot #4 (the peg), or the median corner error (brackets), and the simulation's time per trial.
Writes ``--out``/cad_parts.png (the mesh's height map and each decomposition's error map) and prints
one JSON line last.

Run: ``.venv/bin/python benchmarks/cad_parts.py [--grasps 60] [--out runs/bench/cad_parts]``.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*, tests.cad_meshes

from benchmarks import common

CORNER = (0.0, 0.0, 0.0, math.pi / 4)
PARTS = {  # name: (builder, family, insertion frame in the file's mm)
    "hex_nut": ("hex_nut", "gear", (0.0, 0.0, 0.0)),
    "spur_gear": ("spur_gear", "gear", (0.0, 0.0, 0.0)),
    "flat_bracket": ("flat_bracket", "bracket", CORNER),
    "bent_angle": ("bent_angle", "bracket", CORNER),
    "chamfered_peg": ("chamfered_peg", "shape", (0.0, 0.0, 15.0)),
}


def main() -> None:
    from tests import cad_meshes

    from asmgrasp.cad import clear_bore, load_mesh_part, mesh_heights
    from asmgrasp.sim.depth import DepthConfig, PlaneDepthCamera
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sampling import sample_grasps
    from asmgrasp.types import Pose

    ap = common.parser(__doc__)
    ap.add_argument("--grasps", type=int, default=60, help="random grasps per part (the same for both decompositions)")
    common.add(ap, out="runs/bench/cad_parts")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="asmgrasp_cad_"))
    results: dict[str, Any] = {}
    maps: dict[str, dict[str, np.ndarray]] = {}
    for name, (builder, family, frame) in PARTS.items():
        path = getattr(cad_meshes, builder)(work / f"{name}.stl")
        auto, _ = load_mesh_part(path, family, frame, units="mm", cache_dir=work / "cache")
        row: dict[str, Any] = {"family": family, "auto": auto.params["decomposition"]}
        maps[name] = {}
        for mode in ("slice", "coacd"):
            t0 = time.perf_counter()
            part, _ = load_mesh_part(path, family, frame, units="mm", decompose=mode, cache_dir=work / f"cache_{mode}")
            seconds = time.perf_counter() - t0
            mean, share = part.params["height_error"][mode]
            res: dict[str, Any] = {
                "pieces": len(part.pieces),
                "decompose_s": round(seconds, 2),
                "height_error_mm": round(1e3 * mean, 4),
                "pixels_off_pct": round(100 * share, 2),
                "volume_error_pct": round(100 * part.params["volume_error"], 2),
            }
            if family == "gear":
                res["bore_mm"] = round(1e3 * part.params["bore"], 3)
                res["clear_bore_mm"] = round(1e3 * clear_bore(list(part.pieces), np.zeros(2)), 3)
            sim = InsertionSimulator(part)
            grasps = sample_grasps(part, args.grasps, np.random.default_rng([7, len(name)]))
            outcomes, lifted = [], 0
            t0 = time.perf_counter()
            for k, g in enumerate(grasps):
                r = sim.insert(g, "true", k, "default")
                lifted += r.lifted
                if r.inserted:
                    outcomes.append(1e3 * float(r.error) if family == "bracket" else r.best)
            res["sim_ms_per_trial"] = round(1e3 * (time.perf_counter() - t0) / len(grasps), 1)
            res["lift_rate"] = round(lifted / len(grasps), 3)
            res["inserted"] = len(outcomes)
            if family == "shape":
                res["slot4_rate"] = round(float(np.mean([b == 4 for b in outcomes])), 3) if outcomes else None
            elif family == "gear":
                res["peg6_rate"] = round(float(np.mean([b == 6 for b in outcomes])), 3) if outcomes else None
                res["best_peg_mean"] = round(float(np.mean(outcomes)), 2) if outcomes else None
            else:
                res["error_mm_median"] = round(float(np.median(outcomes)), 3) if outcomes else None
            row[mode] = res
            # the error map on a 0.5 mm grid
            cfg = DepthConfig(pixels=160, pixel_size=0.0005)
            truth = mesh_heights(_original(path), cfg.pixels, cfg.pixel_size)  # the file's mesh, not the part's
            seen = PlaneDepthCamera(part.pieces, cfg).render(Pose.planar(0, 0, 0), np.zeros(2))
            maps[name]["mesh"] = truth
            maps[name][mode] = seen - truth
            print(f"{name:13s} {mode:6s} {json.dumps(res)}", flush=True)
        results[name] = row
    _figure(maps, out / "cad_parts.png")
    print(f"figure: {out / 'cad_parts.png'}")
    common.emit({"grasps": args.grasps, "parts": results})


def _original(path: Path) -> Any:
    """The mesh file as the loader places it (mm to m, bounding box centred, bottom at z = 0)."""
    import trimesh

    mesh = trimesh.load(path, force="mesh")
    mesh.apply_scale(0.001)
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return mesh


def _figure(maps: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(maps), 3, figsize=(10, 3.2 * len(maps)), squeeze=False)
    extent = [-40, 40, -40, 40]  # mm: 160 pixels of 0.5 mm
    for row, (name, m) in zip(axes, maps.items(), strict=True):
        im = row[0].imshow(1e3 * m["mesh"], extent=extent, cmap="viridis")
        row[0].set_title(f"{name}: mesh height (mm)")
        fig.colorbar(im, ax=row[0], fraction=0.046)
        for ax, mode in zip(row[1:], ("slice", "coacd"), strict=True):
            im = ax.imshow(1e3 * m[mode], extent=extent, cmap="RdBu_r", vmin=-2, vmax=2)
            ax.set_title(f"{mode} - mesh (mm)")
            fig.colorbar(im, ax=ax, fraction=0.046)
        for ax in row:
            ax.set_xlabel("x (mm)")
            ax.set_ylabel("y (mm)")
    fig.suptitle("Top-down height maps: each decomposition against the mesh (red: too high, blue: missing)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    main()
