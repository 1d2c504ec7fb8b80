"""``asmgrasp demo``: the main job on its embedded default."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from asmgrasp.cli.base import command, integer
from asmgrasp.parts.part import Part


def _demo_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/demo", help="output directory (default runs/demo)")
    p.add_argument("--count", type=integer, default=8, help="parts per family (default 8)")
    p.add_argument("--seed", type=integer, default=0, help="seed (default 0)")


@command(
    "demo",
    None,
    "the main job on its embedded default: parts, fixtures, a grasp and an insertion trial each, pictures",
    _demo_arguments,
)
def demo(args: argparse.Namespace) -> None:
    from asmgrasp.io import claim_output_dir, mark_output_dir
    from asmgrasp.parts import fixtures as fx
    from asmgrasp.parts.directory import generate_to_dir
    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name
    from asmgrasp.parts.registry import FAMILIES
    from asmgrasp.parts.render import contact_sheet, fixtures_sheet

    root = claim_output_dir(args.out, "demo")
    shapes: list[Part] = []
    for family in FAMILIES:
        summary = generate_to_dir(family, args.count, args.seed, root / "parts" / family)
        print(summary.line())
        parts = [load_part(summary.out / f"{part_name(family, i)}.json") for i in range(args.count)]  # just these
        print(f"  picture: {contact_sheet(parts, root / f'{family}_sheet.png')}")
        print(_table(parts))
        shapes = parts if family == "shape" else shapes
    shape = shapes[0]
    made = [fx.peg_board(), fx.corners(), fx.slots(shape)]
    print(f"fixtures picture: {fixtures_sheet(made, root / 'fixtures.png')}")
    _demo_trials(root, args.count)
    from asmgrasp.pipeline.reproduce import reproduce

    print("the whole pipeline at its tiny scale (asmgrasp reproduce --scale tiny):")
    reproduce("tiny", root / "reproduce", args.seed, 0, False)
    mark_output_dir(root / "reproduce", "run")
    mark_output_dir(root, "demo")


def _demo_trials(root: Path, count: int) -> None:
    """A grasp trial on each family's first part: centred, closing across its narrower side."""
    import math

    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name
    from asmgrasp.parts.registry import FAMILIES
    from asmgrasp.sim.render import trial_picture
    from asmgrasp.sim.trial import GraspSimulator
    from asmgrasp.types import Grasp

    for family in FAMILIES:
        part = load_part(root / "parts" / family / f"{part_name(family, 0)}.json")
        theta = 0.0 if part.size[0] <= part.size[1] else -math.pi / 2
        result = GraspSimulator(part).run(Grasp(0.0, 0.0, 0.0, theta), seed=0)
        print(
            f"grasp trial on {part.name}: lifted={result.lifted} valid={result.valid}, displacement "
            f"{result.displacement.text()} "
            f"-> {trial_picture(part, result, root / f'trial_{family}.png')}"
        )
    _demo_insertions(root)


def _demo_insertions(root: Path) -> None:
    """An insertion per family: the first of the paper's random grasps on part 0 that lifts and
    leaves the part flat in the hand (a tilt is what the 4-DOF displacement does not describe),
    its in-hand pose corrected by the true displacement and by none."""
    import math

    import numpy as np

    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name
    from asmgrasp.parts.registry import FAMILIES
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.render import insertion_picture
    from asmgrasp.sim.sampling import sample_grasps

    for family in FAMILIES:
        part = load_part(root / "parts" / family / f"{part_name(family, 0)}.json")
        sim = InsertionSimulator(part)
        for k, grasp in enumerate(sample_grasps(part, 60, np.random.default_rng(0))):
            true = sim.insert(grasp, "true", k)
            if true.inserted and true.grasp.tilt < math.radians(2.0):
                break
        else:
            print(f"insertion on {part.name}: none of 60 random grasps lifted it flat")
            continue
        zero = sim.insert(grasp, "zero", k)
        print(
            f"insertion on {part.name} (random grasp {k}): true estimate {true.outcome}, zero estimate {zero.outcome} "
            f"-> {insertion_picture(part, true, sim.fixture, root / f'insert_{family}.png', sim.scene.fixture_origin)}"
        )


def _table(parts: Sequence[Part]) -> str:
    rows = ["  name           size x*y*z (mm)     volume (cm^3)  pieces  resamples"]
    for p in parts:
        s = p.size * 1e3
        rows.append(
            f"  {p.name:<14} {s[0]:5.1f} x{s[1]:5.1f} x{s[2]:5.1f}  {p.volume * 1e6:12.2f}  {len(p.pieces):6d}  {p.resamples:9d}"
        )
    return "\n".join(rows)
