"""``plan`` from a rendered scene's depth image against ``plan`` with the true pose (issue 37), paired.

Each scene: a novel part of the family (``common.eval_part``: part ``k`` of the evaluation seed
``--seed``) lying on its bottom face at a random planar pose (x, y within 0.1 m of the origin, any
yaw), dropped there in MuJoCo and settled (the true pose); a camera ``look_at`` the part's centre
(within 2 cm) from 0.4-0.7 m (within the sensor's range) at a tilt of 0-35 deg from the vertical,
any azimuth and roll, the whole part in view; the image rendered through each sensor preset
(``CameraScene``; a camera of its own calibration error per scene, as ``random_scene`` draws it).
The part is located in the image (``perception.locate.locate``: no region of interest, no mask;
the locator finds the part above the table plane), its pose on the table taken through the
camera's believed pose (``planner.located.table_pose_of``, as ``api.plan_located`` and ``asmgrasp
plan --depth`` do) and planned there (``api.plan(..., pose=located)``: the networks' image rendered
from the located pose); the same part is planned at its true pose with the same seed (the same
candidates). Both grasps are executed in simulation on the part where it truly lies, under the
scene's one draw of the unknowns (density, friction, the robot's errors): the true pose's plan as
``api.insert`` executes a plan, the located plan's grasp taken from where the robot believes the
part is to the true part (``pipeline.trials.executed_grasp``) and the robot's belief the located pose
(``InsertionSimulator.insert(..., belief=located)``: the insertion is aimed from it), as the
evaluation executes a plan made on a pose estimate.

Reported per family and sensor: the refusals (not trusted: the locator's reason; not lying on its
bottom face: ``table_pose_of``'s tilt), the located pose's error (on the table: x, y and yaw, as
the planner takes it, with the camera's calibration error in it; in the camera frame: the centre
and the rotation modulo the part's symmetry, the locator's own), whether the same grasp was
chosen (the same candidate, and the executed grasps within 2 mm / 2 deg, modulo the part's
symmetry), and the paired outcomes (lifted, inserted, the graded success the cascade estimates
and the task's measure: bracket error mm, best peg, best slot) with the 95% bootstrap interval of
the paired difference located - true. ``modulo_symmetry`` repeats it with a located pose that
``table_pose_of`` refuses as tilted taken as the symmetric equivalent that lies on its bottom face
(a flipped gear: ``planner.located.on_table``, as ``plan --depth`` takes it), where the part has
one. Each arm is planned twice through ``api.plan_located``, as ``plan --depth --networks-see``
does: the networks see the height image rendered from the located pose (``rendered``, the arm's
own numbers) or the camera's depth image resampled onto it (``measured``: the same scene, seed,
candidates and draw of the unknowns; ``measured_minus_rendered`` pairs the two, and ``image_mm``
says how far the two images are apart). Every draw comes from ``--seed``; each scene's row
goes to ``--out``/scenes.jsonl as it is done, and a rerun with the same settings takes the rows
there (resumable; a row of another commit's code is not taken back). One JSON line last;
``--json-out`` writes it.

    .venv/bin/python benchmarks/plan_from_camera.py --scenes 100 --sensors ideal,realsense_d405,phoxi_m \\
        --json-out docs/results/plan_from_camera.json
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common
from benchmarks.common import FAMILIES
from benchmarks.plan_from_camera_summary import markdown, quantiles, summarise

#: The camera's distance from the part's centre (m) and its tilt from the vertical (deg).
DISTANCE = (0.4, 0.7)
TILT_DEG = (0.0, 35.0)
#: The part's x, y on the table (m, each within this of the origin).
PLACEMENT = 0.1
#: The same grasp: within this distance (m) and angle (deg).
SAME_M, SAME_DEG = 0.002, 2.0
#: The stream of the scenes' seeds, beside --seed.
STREAM = 0x37CA


def scene_seeds(seed: int, family: str, k: int) -> dict[str, Any]:
    """Scene ``k``'s recorded seeds: the part's pose, the camera's pose, the sensor's noise, the
    camera's calibration and the trial (the unknowns' draw and the candidates)."""
    ss = np.random.SeedSequence([seed, STREAM, FAMILIES.index(family), k])
    pose, camera, noise, calibration, trial = (int(s.generate_state(1, np.uint64)[0] >> np.uint64(1)) for s in ss.spawn(5))
    return {"pose": pose, "camera": camera, "noise": noise, "calibration": calibration, "trial": trial}


def _camera_pose(rng: np.random.Generator, sensor: Any, world: np.ndarray, centre: np.ndarray) -> tuple[Any, dict[str, float]]:
    """A camera looking at ``centre`` (within 2 cm) from 0.4-0.7 m (within the sensor's range) at a
    tilt of 0-35 deg, any azimuth and roll, the part's every vertex (``world``) in view. The draws
    are the same for every sensor (the distance a share of the sensor's span)."""
    from asmgrasp.sim.camera_scene import DEFAULT_CAMERA
    from asmgrasp.sim.placement import in_view, look_at

    lo, hi = max(DISTANCE[0], sensor.min_range + 0.05), min(DISTANCE[1], sensor.max_range - 0.15)
    for _ in range(50):
        u, tilt = rng.random(), math.radians(rng.uniform(*TILT_DEG))
        azimuth, roll = rng.uniform(0.0, 2 * math.pi), rng.uniform(-math.pi, math.pi)
        aim = centre + np.append(rng.uniform(-0.02, 0.02, 2), 0.0)
        distance = lo + u * (hi - lo)
        eye = aim + distance * np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)])
        pose = look_at(eye, aim, roll)
        if in_view(DEFAULT_CAMERA, pose, world, 8.0):
            return pose, {"distance_m": round(distance, 4), "tilt_deg": round(math.degrees(tilt), 2)}
    raise RuntimeError("no camera pose sees the whole part")


def _image_difference(measured: np.ndarray, rendered: np.ndarray) -> dict[str, float]:
    """How far the measured height image is from the rendered one (mm): the median absolute
    difference over the part's pixels (rendered above the table), the mean over all, and the share
    of pixels more than 5 mm apart."""
    d = np.abs(np.asarray(measured, float) - np.asarray(rendered, float)) * 1e3
    on_part = np.asarray(rendered) > 0
    return {
        "part_median": round(float(np.median(d[on_part])), 3) if on_part.any() else 0.0,
        "mean": round(float(d.mean()), 3),
        "over_5mm_share": round(float(np.mean(d > 5.0)), 4),
    }


def _grasp_distance(part: Any, a: Any, b: Any, symmetry: Any) -> tuple[float, float]:
    """How far grasp ``a`` is from ``b`` (both in the part frame): the grasp points' distance (m)
    and the closing axes' angle (deg, modulo a half turn), the least over the turns of the part's
    symmetry that keep it upright (any turn about a body of revolution's axis)."""
    c = np.asarray(part.geometric_center)
    pa, pb = c + a.as_array()[:3], c + b.as_array()[:3]
    best = (math.inf, math.inf)

    def compare(p: np.ndarray, theta: float) -> None:
        nonlocal best
        dist = float(np.linalg.norm(pa - p))
        angle = abs(math.degrees(math.remainder(a.gtheta - theta, math.pi)))
        if (dist, angle) < best:
            best = (dist, angle)

    for e in symmetry.elements:
        if e[2, 2] < 0.99:  # a flip: a grasp from above becomes one from below
            continue
        compare(e[:3, :3] @ pb + e[:3, 3], b.gtheta + math.atan2(e[1, 0], e[0, 0]))
    if symmetry.axis is not None and abs(float(symmetry.axis[2])) > 0.99:  # a body of revolution standing on its face
        centre = np.asarray(symmetry.centre)
        ra, rb = (pa - centre)[:2], (pb - centre)[:2]
        turn = math.atan2(ra[1], ra[0]) - math.atan2(rb[1], rb[0])
        cs, sn = math.cos(turn), math.sin(turn)
        q = pb - centre
        compare(centre + np.array([cs * q[0] - sn * q[1], sn * q[0] + cs * q[1], q[2]]), b.gtheta + turn)
    return best


_models: Any = None


def _scene(job: tuple[str, int, int, tuple[str, ...], int]) -> dict[str, Any]:
    """One scene: the part, its true pose, the true pose's plan executed, then per sensor the image,
    the location, the located plan executed (see the module docstring)."""
    import trimesh

    from asmgrasp import api
    from asmgrasp.cell import get_cell
    from asmgrasp.errors import InputError
    from asmgrasp.perception.locate import locate, mesh_model
    from asmgrasp.perception.model import Located
    from asmgrasp.pipeline.trials import executed_grasp
    from asmgrasp.planner.located import NETWORKS_SEE, on_table, table_pose_of
    from asmgrasp.sim.camera_scene import DEFAULT_CAMERA, CameraScene
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sensors import get_sensor
    from asmgrasp.tasks import task_for
    from asmgrasp.types import Pose

    global _models
    family, k, seed, sensors, candidates = job
    if _models is None:
        import torch

        torch.set_num_threads(1)
        _models = api.load_models()
    seeds = scene_seeds(seed, family, k)
    cell = get_cell("franka_hand")
    task = task_for(family)
    part = common.eval_part(family, seed, k)
    mesh = trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)
    model = mesh_model(mesh)
    rng = np.random.default_rng(seeds["pose"])
    x, y = rng.uniform(-PLACEMENT, PLACEMENT, 2)
    at = Pose.planar(float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
    sim = InsertionSimulator(part, cell=cell)
    truth, _ = sim.table_view(seeds["trial"], "default", at=at)  # where it comes to rest: the true pose
    trial = seeds["trial"]

    def outcome(r: Any) -> dict[str, Any]:
        """The execution's outcome; ``value``: the task's (bracket error mm, best peg or slot; None: not inserted)."""
        value = None
        if r.inserted:
            value = float(r.best or 0) if task.metric.field == "best" else float(r.error) * 1e3
        return {"lifted": bool(r.lifted), "inserted": bool(r.inserted), "graded": task.graded(r), "value": value}

    t0 = time.perf_counter()
    true_plan = api.plan(part, _models, seed=trial, pose=truth, candidates=candidates)
    plan_s = time.perf_counter() - t0
    g_true = true_plan.plan.best.grasp
    true_result = sim.insert(g_true, true_plan.plan.estimate, trial, "default", at=at)  # api.insert's execution
    row: dict[str, Any] = {
        "family": family,
        "scene": k,
        "seeds": seeds,
        "symmetry": model.symmetry.label,
        "true_pose": [*truth.position[:2], truth.yaw],
        "true": {"grasp": g_true.as_array().tolist(), **outcome(true_result)},
        "plan_s": round(plan_s, 3),
        "sensors": {},
    }

    def executed(seen: Any, located: Any) -> dict[str, Any]:
        """The located plan's grasp executed on the true part, the robot believing it at ``seen``."""
        g_seen = located.plan.best.grasp
        grasp = executed_grasp(part, g_seen, seen, truth)
        r = sim.insert(grasp, located.plan.estimate, trial, "default", belief=seen, at=at)
        dist, angle = _grasp_distance(part, grasp, g_true, model.symmetry)
        _, yaw_mod = model.symmetry.error(seen.matrix(), truth.matrix())
        return {
            "table_pose": [*seen.position[:2], seen.yaw],
            "xy_mm": round(math.dist(seen.position[:2], truth.position[:2]) * 1e3, 3),
            "yaw_deg": round(abs(math.degrees(math.remainder(seen.yaw - truth.yaw, 2 * math.pi))), 3),
            "rotation_mod_symmetry_deg": round(math.degrees(yaw_mod), 3),
            "same_candidate": bool(np.allclose(g_seen.as_array(), g_true.as_array())),
            "grasp_mm": round(dist * 1e3, 3),
            "grasp_deg": round(angle, 3),
            "same_grasp": bool(dist <= SAME_M and angle <= SAME_DEG),
            "grasp": grasp.as_array().tolist(),
            **outcome(r),
        }

    scene = CameraScene(mesh, truth)
    world = truth.apply(np.asarray(mesh.vertices))
    centre = truth.apply(np.asarray(part.geometric_center))
    for name in sensors:
        sensor = get_sensor(name)
        camera, where = _camera_pose(np.random.default_rng(seeds["camera"]), sensor, world, centre)
        calibration = sensor.calibration("scene", seed=seeds["calibration"])
        image = scene.render(DEFAULT_CAMERA, camera, sensor, np.random.default_rng(seeds["noise"]), calibration)
        t0 = time.process_time()
        try:
            found = locate(image.depth, image.camera, mesh, model=model)
        except Exception as exc:  # the locator's own failure: counted as a refusal, measured as it is
            found = Located(None, False, f"the locator raised {type(exc).__name__}: {exc}")
        locate_s = time.process_time() - t0
        out: dict[str, Any] = {**where, "render_s": round(image.seconds, 3), "locate_cpu_s": round(locate_s, 3)}
        out["trusted"], out["reason"] = found.trusted, found.reason
        if found.pose is not None:
            moved, angle = model.symmetry.error(found.pose, scene.in_camera(image.true_camera_pose))
            out["camera_frame"] = {"centre_mm": round(moved * 1e3, 3), "rotation_deg": round(math.degrees(angle), 3)}
        arms: dict[str, Any] = {}
        if found.trusted and found.pose is not None:
            try:
                table_pose_of(found.pose, image.camera_pose, cell.frames)
                arms["as_is"] = None
            except InputError as exc:
                out["not_upright"] = str(exc).split(":")[0]
                try:  # the planner's own: a symmetric equivalent lying on its bottom face (planner.located.on_table)
                    out["equivalent"] = on_table(found.pose, image.camera_pose, cell.frames, symmetry=model.symmetry).to_json()[
                        "lying"
                    ]
                    arms["modulo_symmetry"] = None
                except InputError as why:
                    out["equivalent"] = str(why).split(":")[0]
        for arm in arms:
            for see in NETWORKS_SEE:
                located = api.plan_located(
                    part, found, image.camera_pose, _models, cell=cell, networks_see=see, depth=image.depth,
                    camera=image.camera, seed=trial, candidates=candidates,
                )  # fmt: skip
                seen = located.pose
                if see == "rendered":
                    out[arm] = executed(seen, located)
                    rendered = located.depth
                else:
                    out[arm]["measured"] = executed(seen, located)
                    out[arm]["measured"]["image_mm"] = _image_difference(located.depth, rendered)
        row["sensors"][name] = out
    return row


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--scenes", type=int, default=10, help="scenes per family (default 10)")
    ap.add_argument("--sensors", default="ideal,realsense_d405", help="sensor presets (default ideal,realsense_d405)")
    common.add(ap, seed=37, candidates=1000, families=",".join(FAMILIES), workers=1, out="runs/plan_from_camera")
    ap.add_argument("--json-out", default="", help="also write the result here (e.g. docs/results/plan_from_camera.json)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args()
    from tqdm import tqdm

    sensors = tuple(s for s in args.sensors.split(",") if s)
    from asmgrasp.sim.sensors import get_sensor

    for s in sensors:
        get_sensor(s)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows_file = out / "scenes.jsonl"
    from benchmarks.sensors_eval import code_version

    code = code_version()
    # a row is taken back only from a run of these settings on this code
    key = {"seed": args.seed, "candidates": args.candidates, "sensors": list(sensors), "code": code["commit"]}
    done: dict[tuple[str, int], dict[str, Any]] = {}
    if rows_file.is_file():
        for line in rows_file.read_text().splitlines():
            r = json.loads(line)
            if r.get("key") == key:
                done[(r["family"], r["scene"])] = r
    # scene by scene across the families, so that a run stopped early has as many of each
    jobs = [
        (f, k, args.seed, sensors, args.candidates)
        for k in range(args.scenes)
        for f in common.families(args)
        if (f, k) not in done
    ]
    t0 = time.perf_counter()
    bar = tqdm(total=len(jobs), unit="scene", disable=args.no_progress)
    with open(rows_file, "a") as fh:

        def keep(r: dict[str, Any]) -> None:
            r["key"] = key
            done[(r["family"], r["scene"])] = r
            fh.write(json.dumps(r) + "\n")
            fh.flush()
            bar.update(1)

        if args.workers <= 1:
            for job in jobs:
                keep(_scene(job))
        else:
            from asmgrasp.pool import init_worker, pool_context

            with pool_context().Pool(args.workers, initializer=init_worker) as pool:
                for r in pool.imap_unordered(_scene, jobs):
                    keep(r)
    bar.close()
    result: dict[str, Any] = {
        "config": vars(args),
        "code": code,
        "minutes_this_invocation": round((time.perf_counter() - t0) / 60, 1),
    }
    for family in common.families(args):
        rows = [done[(family, k)] for k in range(args.scenes)]
        result[family] = {s: summarise(rows, family, s, args.seed) for s in sensors}
        result[family]["plan_s"] = quantiles([r["plan_s"] for r in rows])
    if args.json_out:
        Path(args.json_out).write_text(json.dumps(result, indent=1) + "\n")
    print(markdown(result, sensors), flush=True)
    common.emit(result)


if __name__ == "__main__":
    main()
