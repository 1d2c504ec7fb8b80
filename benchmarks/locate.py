"""Locating a known part in rendered camera scenes: pose error (translation mm, rotation deg, both
modulo the part's symmetry; ADD-S mm), the trusted rate, refusals and the time, per family and
sensor preset, with clutter (two to five other parts beside the target) and, in a share of the
scenes, a part standing between the camera and the target.

Each scene: a novel part of the family (its evaluation seed stream), dropped on a stable face at a
random place and yaw, clutter drawn from the other families' parts, a camera 0.4-0.8 m away at a
tilt of 0-35 deg (``asmgrasp.sim.camera_scene.random_scene``), the depth image through the
sensor's model. The locator sees only the depth image, the intrinsics and the mesh. One plan's
time on the same machine is measured beside it (``--plan-baseline``), as the issue's speed target
is a ratio.

The error is measured against the part's pose in the space the depth was measured in
(:func:`measured_pose`): a sensor's depth calibration error (the RealSense D405's is a scale of
1% sigma, a 6 mm shift at 0.6 m) moves every measured point along its ray, so that no pose in the
true camera frame fits the view, and no locator can see that error in one image; the error
against the truth itself, which adds the camera's, is reported beside it (``*_of_truth``). The
camera's pose error (its extrinsics) does not enter: the pose is the part's in the camera frame
the rays left from. A pose trusted up to a turn the view leaves free
(``Located.free_turn``: a gear whose teeth and layers look about the same turned about its axis)
is judged modulo that turn (its axis and centre); ``*_turn_included`` counts the turn as an error
too. Each sensor's summary says which of the issue's targets it meets
(``targets``: at least 99% of trusted poses within 5 mm / 5 deg, median within 1 mm / 1 deg, a
trusted pose more than 5 mm or 5 deg off in at most 0.5% of scenes, at most 3% refused, a median
locate under 1 s of CPU).

    .venv/bin/python benchmarks/locate.py --scenes 300 --sensors ideal,realsense_d405,phoxi_m

Prints one JSON line last; ``--out`` also writes it (and the per-scene rows) as JSON.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: the repository
import numpy as np

from benchmarks import common


def add_s(model: Any, estimate: np.ndarray, truth: np.ndarray) -> float:
    """ADD-S (m): the mean distance from each surface sample at the true pose to the nearest
    sample at the estimate (symmetric parts need no list of their symmetries)."""
    from scipy.spatial import cKDTree

    pts = model.surface.points[::4]
    a = pts @ truth[:3, :3].T + truth[:3, 3]
    b = pts @ estimate[:3, :3].T + estimate[:3, 3]
    d, _ = cKDTree(b).query(a)
    return float(np.mean(d))


def measured_pose(truth: np.ndarray, centre: np.ndarray, sensor: str, scene_seed: int, view: Any) -> np.ndarray:
    """The part's pose in the space the depth was measured in: a camera whose depth calibration is
    off (measured depth = true depth x (1 + scale) + offset) sees every point moved along its ray,
    the part's centre to ``c (1 + scale) + offset c / c_z``; no pose in the true camera frame fits
    that view, and no locator can tell the error from one image. This pose (the truth, its centre
    moved so) is what a locator can reach; the error against the truth itself is the sum of the
    two. The calibration is the scene's own (``random_scene`` draws it from the scene's seed)."""
    from asmgrasp.sim.sensors import get_sensor

    cal = get_sensor(sensor).calibration("scene", seed=scene_seed)
    moved = view.image.camera_pose.compose(cal.error()).matrix()
    assert np.allclose(moved, view.image.true_camera_pose.matrix(), atol=1e-9), "the scene's calibration is not the one drawn"
    c = truth[:3, :3] @ centre + truth[:3, 3]
    out = truth.copy()
    out[:3, 3] += cal.scale * c + cal.offset * c / c[2]
    return out


def scene_row(family: str, k: int, sensor: str, seed: int, occlusion: bool, free_turns: bool = False) -> dict[str, Any]:
    """One scene's row: the locator's verdict and time, its errors (the measured frame's and the truth's)."""
    import trimesh

    from asmgrasp.perception.locate import LocateConfig, locate, mesh_model
    from asmgrasp.sim.camera_scene import random_scene

    def mesh_of(fam: str, index: int) -> Any:
        part = common.eval_part(fam, seed, index)
        return trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)

    target = mesh_of(family, k)
    clutter = [mesh_of(f, k + 1000 * (j + 1)) for j, f in enumerate(common.FAMILIES)]
    scene_seed = seed * 100003 + k
    view = random_scene(target, clutter, scene_seed, sensor=sensor, occlusion=occlusion)
    t0 = time.process_time()
    model = mesh_model(target)
    t1 = time.process_time()
    found = locate(view.depth, view.camera, target, cfg=LocateConfig(free_turns=free_turns), model=model)
    t2 = time.process_time()
    row: dict[str, Any] = {
        "family": family,
        "scene": k,
        "sensor": sensor,
        "occluded": round(view.occluded, 3),
        "trusted": found.trusted,
        "reason": found.reason,
        "model_s": round(t1 - t0, 3),
        "locate_s": round(t2 - t1, 3),
        "symmetry": model.symmetry.label,
        "check": found.to_json()["check"],
        "hypothesis": found.hypothesis,
    }
    if found.pose is not None:
        truth = view.target_in_camera
        seen = measured_pose(truth, model.symmetry.centre, sensor, scene_seed, view)
        judged = model.symmetry if found.free_turn is None else model.symmetry.about(found.free_turn)
        moved, angle = judged.error(found.pose, seen)
        true_moved, true_angle = judged.error(found.pose, truth)
        strict_moved, strict_angle = model.symmetry.error(found.pose, seen)
        row.update(t_mm=moved * 1e3, r_deg=math.degrees(angle), adds_mm=add_s(model, found.pose, seen) * 1e3)
        row.update(t_true_mm=true_moved * 1e3, r_true_deg=math.degrees(true_angle))
        row.update(free_turn=found.free_turn is not None, t_strict_mm=strict_moved * 1e3, r_strict_deg=math.degrees(strict_angle))
    return row


def _run(job: tuple[str, int, str, int, bool, bool]) -> dict[str, Any]:
    return scene_row(*job)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    trusted = [r for r in rows if r["trusted"]]
    within = [r for r in trusted if r["t_mm"] <= 5 and r["r_deg"] <= 5]
    wrong = [r for r in trusted if r["t_mm"] > 5 or r["r_deg"] > 5]
    within_true = [r for r in trusted if r["t_true_mm"] <= 5 and r["r_true_deg"] <= 5]
    strict = [r for r in trusted if r.get("t_strict_mm", r["t_mm"]) <= 5 and r.get("r_strict_deg", r["r_deg"]) <= 5]

    def median(key: str, among: list[dict[str, Any]]) -> float | None:
        vals = [r[key] for r in among if key in r]
        return round(float(np.median(vals)), 3) if vals else None

    n = len(rows)
    out: dict[str, Any] = {
        "scenes": n,
        "trusted": len(trusted) / n if n else None,
        "refused": 1 - len(trusted) / n if n else None,
        "trusted_within_5mm_5deg": len(within) / len(trusted) if trusted else None,
        "trusted_wrong_share_of_scenes": len(wrong) / n if n else None,
        "median_t_mm": median("t_mm", trusted),
        "median_r_deg": median("r_deg", trusted),
        "median_adds_mm": median("adds_mm", trusted),
        "trusted_within_5mm_5deg_of_truth": len(within_true) / len(trusted) if trusted else None,
        "trusted_up_to_a_free_turn": sum(1 for r in trusted if r.get("free_turn")) / len(trusted) if trusted else None,
        "trusted_within_5mm_5deg_turn_included": len(strict) / len(trusted) if trusted else None,
        "median_t_mm_of_truth": median("t_true_mm", trusted),
        "median_locate_s": median("locate_s", rows),
        "p95_locate_s": round(float(np.percentile([r["locate_s"] for r in rows], 95)), 3) if rows else None,
        "median_model_s": median("model_s", rows),
        "refusals": _counts([r["reason"].split(" (")[0][:60] for r in rows if not r["trusted"]]),
    }
    out["targets"] = targets(out)
    return out


def targets(s: dict[str, Any]) -> dict[str, bool | None]:
    """Which of the issue's targets a summary meets (None: nothing trusted to judge)."""

    def at_most(key: str, limit: float) -> bool | None:
        return None if s[key] is None else bool(s[key] <= limit)

    within = s["trusted_within_5mm_5deg"]
    return {
        "trusted_within_5mm_5deg>=99%": None if within is None else bool(within >= 0.99),
        "median_t<=1mm": at_most("median_t_mm", 1.0),
        "median_r<=1deg": at_most("median_r_deg", 1.0),
        "trusted_wrong<=0.5%_of_scenes": at_most("trusted_wrong_share_of_scenes", 0.005),
        "refused<=3%": at_most("refused", 0.03),
        "median_locate<=1s": at_most("median_locate_s", 1.0),
    }


def _counts(items: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for i in items:
        out[i] = out.get(i, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


def plan_seconds(seed: int) -> float:
    """One cascade plan's CPU time on this machine (the shipped networks, a bracket): the baseline."""
    from asmgrasp import api

    part = api.generate_part("bracket", seed)
    models = api.load_models()
    api.plan(part, models, seed=seed)  # warm
    t0 = time.process_time()
    api.plan(part, models, seed=seed + 1)
    return time.process_time() - t0


def main() -> None:
    from tqdm import tqdm

    from asmgrasp.pool import init_worker, pool_context

    ap = common.parser(__doc__)
    common.add(ap, seed=(7, "the scenes' seed stream"), families="bracket,gear,shape", workers=common.cores(), out="")
    ap.add_argument("--seeds", default="", help="comma-separated seed streams, each run in turn (default: --seed)")
    ap.add_argument("--scenes", type=int, default=20, help="scenes per family, sensor and seed")
    ap.add_argument("--sensors", default="ideal,realsense_d405,phoxi_m", help="comma-separated sensor presets")
    ap.add_argument("--occluded", type=float, default=0.3, help="share of the scenes with a part in front of the target")
    ap.add_argument("--plan-baseline", action="store_true", help="time one plan beside it (the speed ratio)")
    ap.add_argument("--free-turns", action="store_true", help="trust a pose up to a turn the view leaves free (LocateConfig)")
    args = ap.parse_args()
    sensors = [s for s in args.sensors.split(",") if s]
    seeds = [int(v) for v in args.seeds.split(",") if v] or [args.seed]
    jobs = [
        (f, k, s, seed, k < round(args.occluded * args.scenes), args.free_turns)
        for seed in seeds
        for f in common.families(args)
        for s in sensors
        for k in range(args.scenes)
    ]
    with pool_context().Pool(max(1, min(args.workers, len(jobs))), initializer=init_worker) as pool:
        rows = list(tqdm(pool.imap(_run, jobs), total=len(jobs), desc="locate", file=sys.stderr))
    for row, job in zip(rows, jobs, strict=True):
        row["seed"] = job[3]
    result: dict[str, Any] = {"benchmark": "locate", "seeds": seeds, "scenes_per_case": args.scenes}
    result["free_turns"] = args.free_turns
    result["by_case"] = {
        f"{f}/{s}": summary([r for r in rows if r["family"] == f and r["sensor"] == s])
        for f in common.families(args)
        for s in sensors
    }
    result["by_sensor"] = {s: summary([r for r in rows if r["sensor"] == s]) for s in sensors}
    result["by_seed_and_sensor"] = {
        f"{seed}/{s}": summary([r for r in rows if r["seed"] == seed and r["sensor"] == s]) for seed in seeds for s in sensors
    }
    result["all"] = summary(rows)
    if args.plan_baseline:
        plan_s = plan_seconds(seeds[0])
        result["plan_s"] = round(plan_s, 3)
        result["locate_over_plan"] = round(result["all"]["median_locate_s"] / plan_s, 2) if plan_s > 0 else None
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({**result, "rows": rows}, indent=1))
    common.emit(result)


if __name__ == "__main__":
    main()
