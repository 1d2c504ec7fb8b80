"""Plan a grasp for your own CAD part and check it in simulation.

    python examples/plan_my_mesh.py my_gear.stl --family gear --units mm

Without a mesh it writes a sample one first (a generated gear's STL, in metres) and plans that.
Prints the grasp (part frame: mm from the part's geometric centre, and the closing axis's yaw),
the networks' scores, the predicted displacement in the hand, where the hand must bring the
insertion frame (the hand's frame), and how the simulated insertion went.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from asmgrasp import api
from asmgrasp.parts import family_names_text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", nargs="?", help="an .stl, .obj or .ply lying on its bottom face (default: a sample gear)")
    ap.add_argument("--family", default="gear", help=f"{family_names_text()}: the task the part is for")
    ap.add_argument("--units", default="m", help="the mesh's units, m or mm")
    ap.add_argument("--verify", type=int, default=2, help="check the best K grasps in simulation (0: the networks alone)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    mesh = args.mesh
    if mesh is None:
        from asmgrasp.parts.part import stl_bytes

        sample = api.generate_part("gear", seed=0)
        mesh = str(Path(tempfile.mkdtemp()) / "sample_gear.stl")
        Path(mesh).write_bytes(stl_bytes(sample.mesh, "sample_gear"))
        args.family, args.units = "gear", "m"

    part = api.load_part(mesh, args.family, units=args.units)  # repaired, framed, decomposed (cached)
    checked = {"verify": args.verify, "verify_draws": 2} if args.verify else {}  # draws only where grasps are checked
    planned = api.plan(part, pose=(0.0, 0.0, 0.0), seed=args.seed, **checked)
    best = planned.plan.best
    g = best.grasp
    print(f"{part.name} ({part.family}, {len(part.pieces)} convex pieces)")
    print(f"grasp: {g.gx * 1e3:.1f}, {g.gy * 1e3:.1f}, {g.gz * 1e3:.1f} mm, {g.gtheta:.3f} rad (part frame)")
    print(f"Q_G {best.quality:.3f}; predicted displacement {planned.plan.estimate.text()}")
    target = planned.insertion_target
    print(
        "insertion target (hand frame): "
        + ", ".join(f"{v * 1e3:.2f}" for v in target["position"])
        + f" mm, {target['yaw']:.3f} rad"
    )
    result = api.insert(planned, seed=args.seed)
    print(f"simulated: {result.outcome}")


if __name__ == "__main__":
    main()
