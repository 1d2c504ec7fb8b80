"""asmgrasp from Python: load a part, load the networks, plan a grasp, simulate its insertion,
evaluate the planner on parts. What the command line, the service and the page call.

    >>> from asmgrasp import api
    >>> part = api.generate_part("gear", seed=0)          # or api.load_part("my_gear.stl", "gear", units="mm")
    >>> planned = api.plan(part, seed=3)                  # the shipped networks, the default cell
    >>> planned.plan.best.grasp                           # Grasp(gx, gy, gz, gtheta): m and rad, part frame
    >>> planned.insertion_target["position"]              # where the hand brings the insertion frame (hand frame, m)
    >>> result = api.insert(planned, seed=3)              # grasp, carry and insert it in simulation
    >>> result.outcome, result.best                       # 'inserted', the best peg it fits

Units are SI (metres, radians) everywhere. Frames: the **part frame** has its bottom face at z = 0
and its bounding-box centre on the z axis; a :class:`Grasp` is the grasp point (gx, gy, gz) from
the part's geometric centre in the part frame and gtheta, the closing axis's yaw in it; a
:class:`Pose` is a world pose (the table's top at z = 0); a :class:`Displacement` is how the part
moved in the hand between the grasp and the lift (dx, dy, dz world-aligned, dtheta about the
vertical); the insertion target is in the **hand frame** (origin at the grasp point, x along the
closing axis, z up).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from asmgrasp.cell import Cell, get_cell, presets
from asmgrasp.errors import InputError
from asmgrasp.models.io import Models
from asmgrasp.parts.part import Part
from asmgrasp.planner import arguments as check
from asmgrasp.planner.cascade import Plan
from asmgrasp.planner.run import Planned, insertion_target
from asmgrasp.planner.spec import PlanOptions, PlanSpec, register_spec
from asmgrasp.types import Displacement, Grasp, Pose

__all__ = [
    "Cell",
    "Displacement",
    "Grasp",
    "Models",
    "Part",
    "Plan",
    "PlanOptions",
    "PlanSpec",
    "Planned",
    "Pose",
    "evaluate",
    "generate_part",
    "get_cell",
    "insert",
    "insertion_target",
    "load_models",
    "load_part",
    "load_task",
    "locate",
    "observe",
    "observe_image",
    "plan",
    "plan_located",
    "plan_options",
    "planned_variants",
    "presets",
    "register_spec",
    "robot_poses",
]


def generate_part(family: str, seed: int = 0, index: int = 0) -> Part:
    """Part ``index`` of ``family`` (a registered family: bracket, gear, shape, ...) generated under ``seed``: the same part
    as ``asmgrasp parts generate --family FAMILY --seed SEED`` gives at that index."""
    from asmgrasp.parts import FAMILIES
    from asmgrasp.parts import generate_part as generate

    seed, index = check.check_generate(family, seed, index)
    if family not in FAMILIES:
        raise InputError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    return generate(FAMILIES[family], seed, index)


def load_part(
    path: str | Path,
    family: str | None = None,
    *,
    units: str = "m",
    insertion_frame: tuple[float, ...] | str = "auto",
    bore: float | None = None,
    decompose: str = "auto",
    body: str | int | None = None,
) -> Part:
    """The part in ``path``: a part file (``.json``, written by ``asmgrasp parts generate`` or
    ``parts import``), or a CAD mesh (``.stl``, ``.obj``, ``.ply``) lying on its bottom face, made
    into a part of ``family`` (required for a mesh): repaired, decomposed into convex pieces (cached),
    its insertion frame found (``"auto"``) or given as x, y, z [, yaw] in the mesh's coordinates and
    ``units`` (``"m"`` or ``"mm"``); ``bore`` a gear's bore diameter (m; default: measured); ``body``
    which of several separate bodies is the part (``"largest"`` or its number; default: refused)."""
    check.check_load_part(path, family)
    p = Path(path)
    if p.suffix.lower() == ".json":
        from asmgrasp.parts.files import load_part as load

        part = load(p)
        if family is not None and part.family != family:
            raise InputError(f"{str(p)!r} holds a {part.family}, not a {family}")
        return part
    if family is None:
        from asmgrasp.parts.registry import family_names_text

        raise InputError(f"a mesh needs its family ({family_names_text()}): load_part({str(p)!r}, family=...)")
    from asmgrasp.cad import load_mesh_part

    part, _ = load_mesh_part(p, family, insertion_frame, units, bore=bore, decompose=decompose, body=body)
    return part


def load_task(directory: str | Path) -> Any:
    """A user's assembly (a directory written by ``asmgrasp tasks import``): its fixture, seat and
    part, to plan and insert into instead of the family's fixture."""
    from asmgrasp.tasks.assembly import load_task as load

    check.check_path(directory, "directory")
    return load(directory)


def load_models(
    path: str | Path | None = None, cell: Cell | str | None = None, *, onnx: str | Path | None = None, task: Any = None
) -> Models:
    """The planner's networks: those in the models directory ``path`` (default: the shipped ones for
    ``cell``'s gripper), or an ONNX export directory ``onnx``; with ``task``, the task's own IQN where
    ``asmgrasp adapt`` trained one."""
    check.check_load_models(path, onnx, task)
    if onnx is not None:
        from asmgrasp.models.export import load_onnx_models

        models: Models = load_onnx_models(onnx)
    else:
        from asmgrasp.models.io import load_models as load

        models = load(path, None if cell is None else get_cell(cell))
    directory = getattr(task, "directory", None)
    if directory is not None and (Path(directory) / "adapted").is_dir():
        from asmgrasp.pipeline.adapt import adapted_models

        models = adapted_models(models, task)
    return models


def plan_options(**fields: Any) -> PlanOptions:
    """A plan's request from :class:`PlanOptions`' fields by name (``variant``, ``candidates``,
    ``verify``, ...), checked: an unknown name is refused naming the fields."""
    import dataclasses

    from asmgrasp.planner.spec import check_given

    names = [f.name for f in dataclasses.fields(PlanOptions) if f.init and f.name != "limits"]
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise InputError(f"unknown plan option {unknown[0]!r}; expected one of {', '.join(names)}")
    return check_given(PlanOptions(**fields), fields)  # the verification's draws with no verification: refused


def plan(
    part: Part,
    models: Models | None = None,
    *,
    cell: Cell | str | None = None,
    seed: int = 0,
    pose: Pose | tuple[float, float, float] | None = None,
    task: Any = None,
    options: PlanOptions | None = None,
    simulator: Any = None,
    **fields: Any,
) -> Planned:
    """Plan a grasp for ``part`` (the cascade GQN -> GDN -> IQN) in ``cell`` (a :class:`Cell`, a
    preset's name or a TOML file; default: the networks' cell) with ``models`` (default: the shipped
    networks). The part lies on the table at ``pose`` (a world :class:`Pose` or x, y, yaw), or else
    where trial ``seed`` drops it; the candidates come from ``seed``. The rest is the request, as
    ``options`` or as :class:`PlanOptions`' fields by name: ``variant`` (one of
    :func:`planned_variants`), ``candidates``, ``verify`` K > 0 (check the best K grasps in
    simulation under ``verify_draws`` draws each, on ``verify_workers`` threads, and take the one
    that inserts best, into ``task``'s assembly (:func:`load_task`) or the family's fixture),
    ``verify_robust``, ``allow_other_gripper``. ``simulator``: the verification's, kept between
    plans of this part and cell (default: one built now). The same plan as ``asmgrasp plan`` with
    the same options."""
    from asmgrasp.planner.run import plan as plan_through_the_door

    seed = check.check_plan_arguments(part, models, seed, task, simulator)
    if options is not None and fields:
        raise InputError(f"give options or the fields by name ({', '.join(sorted(fields))}), not both")
    check.check_options(options)
    request = options if options is not None else plan_options(**fields)
    if task is not None and task.family != part.family:
        raise InputError(f"the task {task.name!r} assembles {task.family}s; the part is a {part.family}")
    models = models if models is not None else load_models(None, cell, task=task)
    the_cell = models.cell if cell is None else get_cell(cell)
    return plan_through_the_door(
        part, request, models=models, cell=the_cell, task=task, seed=seed, pose=check.planar_pose(pose), simulator=simulator
    )


def planned_variants() -> tuple[str, ...]:
    """The registered planner variants the networks alone choose by (``variant``'s choices)."""
    from asmgrasp.planner.spec import planned_names

    return planned_names()


def insert(
    planned: Planned,
    seed: int = 0,
    *,
    cell: Cell | str | None = None,
    task: Any = None,
    estimate: Displacement | str | None = None,
    noise: str = "default",
) -> Any:
    """Execute ``planned`` in simulation: the part placed where it was planned (its pose), grasped
    with the plan's grasp under trial ``seed``'s draws of what the planner cannot know (density,
    friction, execution error), carried to the fixture (``task``'s assembly, or the family's) and
    inserted, corrected by ``estimate`` (default: the plan's; ``"zero"``: uncorrected; ``"true"``:
    the true displacement). Returns an :class:`asmgrasp.sim.insert_results.InsertionResult` (``outcome``,
    ``best`` peg or slot, ``error`` in m, ``displacement``, pictures' snapshots)."""
    seed = check.check_execution(planned, seed)
    sim, at = _execution(planned, cell, task)
    chosen = planned.plan.estimate if estimate is None else estimate
    return sim.insert(planned.plan.best.grasp, chosen, seed, noise, at=at)


def _execution(planned: Planned, cell: Cell | str | None, task: Any) -> tuple[Any, Pose]:
    """Where ``planned`` is executed: a simulator of its part in ``cell`` (default: the plan's) with
    ``task``'s assembly, and the planar pose the part is dropped at (where it was planned)."""
    from asmgrasp.sim.insert import InsertionSimulator

    check.check_task(task)
    the_cell = planned.planner.cell if cell is None else get_cell(cell)
    sim = InsertionSimulator(planned.part, cell=the_cell, task=task if task is not None else planned.task)
    return sim, Pose.planar(*planned.pose.position[:2], planned.pose.yaw)


def observe(planned: Planned, seed: int = 0, *, task: Any = None, noise: str = "default") -> Any:
    """Execute ``planned`` in simulation as :func:`insert` does, the insertion corrected by the
    in-hand view instead of the prediction (the variant ``observed``): after the lift the held part
    is seen by the cell's in-hand camera and its mesh registered to the view; a view that cannot be
    trusted is refused and the prediction kept. Returns ``(result, estimate)``: the
    :class:`asmgrasp.sim.insert_results.InsertionResult` and the
    :class:`asmgrasp.planner.observe.InHandEstimate` (its ``reason``, ``inliers``, ``rmse``)."""
    from asmgrasp.planner.observe import Observer

    seed = check.check_execution(planned, seed)
    sim, at = _execution(planned, None, task)
    observer = Observer(sim, planned.part, planned.plan.estimate, seed)
    result = sim.insert(planned.plan.best.grasp, observer, seed, noise, at=at)
    return result, observer.last


def observe_image(
    planned_or_plan_json: Planned | dict[str, Any] | str | Path,
    depth: Any,
    camera: Any,
    camera_pose: Any,
    hand_pose: Any = None,
    *,
    depth_scale: float | None = None,
    topic: str | None = None,
    task: Any = None,
    config: Any = None,
) -> Any:
    """The in-hand view from a real camera's image, as ``asmgrasp observe`` gives it: the plan (a
    :class:`Planned`, ``plan --json``'s object or its file: its part and cell reloaded from what it
    records), the in-hand camera's ``depth`` and ``camera`` (as :func:`locate` reads them),
    ``camera_pose`` its pose in the robot base frame (OpenCV axes; a :class:`Pose`, x, y, z, qx, qy,
    qz, qw or a 4 x 4), ``hand_pose`` the TCP's (or the plan's flange's) pose in the base frame then
    (default: the plan's view pose, ``robot.view.pose``); registered with the simulated view's
    registration and trust check. Returns an :class:`asmgrasp.planner.observe_image.ImageObservation`
    (``estimate``, ``observed``, the insertion's base-frame poses ``corrected`` and ``planned``,
    ``to_json()``). See docs/inhand.md."""
    from asmgrasp.planner.observe_image import observe_record, read_image
    from asmgrasp.planner.plan_record import plan_record, read_plan_file

    given = planned_or_plan_json
    if isinstance(given, Planned):
        plan = {**given.to_json(), "robot": robot_poses(given, task=task)}
        record = plan_record(plan, part=given.part, cell=given.planner.cell, task=task)
    else:
        record = plan_record(given if isinstance(given, dict) else read_plan_file(given), task=task)
    image, cam, _ = read_image(depth, camera, depth_scale, topic)
    return observe_record(record, image, cam, camera_pose, hand_pose, config)


def robot_poses(
    planned: Planned,
    *,
    cell: Cell | str | None = None,
    tcp: Any = None,
    part_pose: Pose | None = None,
    task: Any = None,
) -> dict[str, Any]:
    """``planned``'s poses in the robot's base frame, as ``plan --json``'s ``robot`` gives them: the
    pre-grasp, the grasp, the lift, the pre-insertion and the insertion (each a 4 x 4 matrix of rows
    and x, y, z, qx, qy, qz, qw; metres), of the TCP in ``cell``'s tool frame (default: the plan's
    cell, its ``[frames]``), or with ``tcp`` (the flange-to-TCP transform: a :class:`Pose`, x, y, z,
    qx, qy, qz, qw or a 4 x 4) of the flange that puts the TCP there; with the gripper's openings
    and each target's moves. They are where the simulated hand went when the plan was executed
    (noise ``exact``) on the part lying at the world ``part_pose`` (default: where it was planned),
    into ``task``'s assembly (default: the family's fixture). See docs/robot.md."""
    from asmgrasp.planner.robot import robot_poses as poses

    check.check_execution(planned, 0, task, part_pose)
    return poses(planned, cell=cell, tcp=tcp, part_pose=part_pose, task=task)


def locate(
    depth: Any,
    camera: Any = None,
    mesh: Any = None,
    *,
    units: str = "m",
    roi: str | None = None,
    mask: Any = None,
    depth_scale: float | None = None,
    topic: str | None = None,
    config: Any = None,
) -> Any:
    """A known part's 6D pose in the camera frame from one depth image, as ``asmgrasp locate``
    gives it: a :class:`asmgrasp.perception.model.Located` (``pose``: 4 x 4 of the mesh's own
    coordinates in metres into the camera frame, OpenCV axes: x right, y down, z forward;
    ``trusted``; the check's numbers; ``to_json()``). ``depth``: a file (16-bit PNG, ``.npy`` /
    ``.npz`` in metres, a ROS 2 bag or ``.mcap``) or an array in metres; ``camera``: a file (BOP
    ``camera.json``, a ROS ``CameraInfo`` YAML), ``"fx,fy,cx,cy"`` or a
    :class:`asmgrasp.types.PinholeCamera` (None: a bag's ``CameraInfo``); ``mesh``: a mesh file (in
    ``units``) or a ``trimesh.Trimesh`` in metres; ``roi`` ``"X,Y,W,H"`` or ``mask`` (a file or a
    boolean array): where the part is in the image."""
    from asmgrasp.perception.request import locate_scene, read_scene

    if mesh is None:
        raise InputError("locate needs the part's mesh (a mesh file or a trimesh.Trimesh)")
    scene = read_scene(depth, camera, mesh, units, roi, mask, depth_scale, topic)
    return locate_scene(scene, config)


def plan_located(
    part: Part, located: Any, camera_pose: Any, models: Models | None = None, *, cell: Cell | str | None = None,
    mesh_offset: Any = (0.0, 0.0, 0.0), networks_see: str = "rendered", depth: Any = None, camera: Any = None,
    options: PlanOptions | None = None, **plan_fields: Any,
) -> Planned:  # fmt: skip
    """Plan for ``part`` where a camera located it (:mod:`asmgrasp.planner.located`): ``located``
    (:func:`locate`'s answer, or its 4 x 4 pose), ``camera_pose`` the camera's in the robot base
    frame (a :class:`Pose`, x, y, z, qx, qy, qz, qw, or a 4 x 4), ``mesh_offset`` the mesh file's
    coordinates to the part frame (zero for the part's own mesh). A part not on its bottom face is
    refused with its tilt, unless a symmetric equivalent of it is (taken; its JSON's
    ``located_on_table`` says so). The networks see the height image rendered from the located pose
    (``networks_see="rendered"``, the paper's route) or the camera's ``depth`` image (m; ``camera``
    its intrinsics) resampled to it (``"measured"``). ``task``, ``seed``, ``simulator``, ``options``
    and the rest as :func:`plan`."""
    from asmgrasp.planner.located import plan_seen

    if options is not None and set(plan_fields) - {"task", "seed", "simulator"}:
        raise InputError(f"give options or the fields by name ({', '.join(sorted(plan_fields))}), not both")
    fixed = {k: plan_fields.pop(k) for k in ("task", "seed", "simulator") if k in plan_fields}
    fixed["seed"] = check.check_plan_arguments(part, models, fixed.get("seed", 0), fixed.get("task"), fixed.get("simulator"))
    request = options if options is not None else plan_options(**plan_fields)
    models = models if models is not None else load_models(None, cell, task=fixed.get("task"))
    the_cell = models.cell if cell is None else get_cell(cell)
    where = {"mesh_offset": mesh_offset, "networks_see": networks_see, "depth": depth, "camera": camera}
    return plan_seen(part, located, camera_pose, models, the_cell, request, **where, **fixed)


def evaluate(
    family: str,
    out: str | Path,
    *,
    parts: int = 10,
    trials: int = 3,
    seed: int = 0,
    models_dir: str | Path | None = None,
    parts_dir: str | Path | None = None,
    verify: int = 0,
    workers: int = 0,
    progress: bool = False,
    **settings: Any,
) -> dict[str, Any]:
    """The paired evaluation of every planner variant on ``parts`` novel parts of ``family`` (or the
    part files in ``parts_dir``), ``trials`` trials each, as ``asmgrasp evaluate``: writes
    ``out/metrics.json``, ``trials.jsonl``, ``report.md`` and figures, and returns the metrics
    (per variant: ``n``, ``lift_rate``, ``rmse_mm``, the task's measure, with 95% intervals).
    ``settings``: any other :class:`asmgrasp.pipeline.config.EvalConfig` field."""
    from asmgrasp.pipeline.config import EvalConfig
    from asmgrasp.pipeline.evaluate import evaluate as run

    workers, progress = check.check_evaluate(out, models_dir, parts_dir, workers, progress, EvalConfig, settings)
    cfg = EvalConfig(
        family=family,
        parts=parts,
        trials=trials,
        seed=seed,
        verify=verify,
        parts_dir=None if parts_dir is None else str(parts_dir),
        **settings,
    )
    check.check_orphans(cfg, settings)  # verify_draws without verify: refused
    return run(cfg, None if models_dir is None else str(models_dir), Path(out), workers, progress)
