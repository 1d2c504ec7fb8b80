"""``asmgrasp plan``: a grasp for a part (generated or a user's mesh) from the cascade."""

from __future__ import annotations

import argparse
import sys
from dataclasses import astuple, dataclass, fields
from typing import Any

from asmgrasp.cli.base import command, integer, refuse_orphans, setting_arguments, typed
from asmgrasp.cli.inputs import (
    MeshOptions,
    cell_arguments,
    cell_of,
    floats,
    load_mesh,
    mesh_arguments,
    task_argument,
    task_of,
    task_part,
)
from asmgrasp.parts.registry import family_names_text
from asmgrasp.planner.spec import PlanOptions

#: The plan's request as flags: every field of :class:`asmgrasp.planner.spec.PlanOptions`.
OPTION_FIELDS = tuple(f.name for f in fields(PlanOptions) if f.init and f.name != "limits")


def _plan_arguments(p: argparse.ArgumentParser) -> None:
    what = p.add_mutually_exclusive_group()
    what.add_argument("--part", help="a part file")
    what.add_argument("--mesh", help="a CAD mesh (.stl, .obj, .ply) lying on its bottom face")
    mesh_arguments(p)
    task_argument(p)
    p.add_argument("--pose", help="with --mesh: X,Y,YAW where the part lies on the table (m, rad; default 0,0,0)")
    p.add_argument("--family", help=f"{family_names_text()} (the task; default with --task: the task's)")
    p.add_argument("--models", help="a models directory (default: the shipped models)")
    p.add_argument("--seed", type=integer, default=0, help="where the part lies (as trial SEED places it) and the candidates")
    setting_arguments(p, PlanOptions, OPTION_FIELDS)
    p.add_argument("--onnx", help="run the networks on ONNX Runtime from this export directory instead")
    cell_arguments(p, "the cell the plan is for (its gripper, robot and camera; the verification runs in it)")
    p.add_argument(
        "--json", action="store_true", help="print the plan as one JSON object (with robot: its poses in the robot's base frame)"
    )
    p.add_argument(
        "--tcp",
        metavar="OFFSET",
        help="the flange-to-TCP transform, x,y,z,qx,qy,qz,qw (m) or a JSON file of a 4 x 4 matrix (rows): the robot "
        "poses are then the flange's that put the TCP there (default: the TCP's; docs/robot.md)",
    )
    p.add_argument("--out", help="PNG: the plan and the runners-up on the depth image, with the masks")
    seen = p.add_argument_group("the part located by a camera (instead of --pose; docs/perception.md)")
    seen.add_argument("--depth", help="the camera's depth image: a 16-bit PNG, .npy/.npz in metres, or a ROS 2 bag / .mcap")
    seen.add_argument("--camera", help="its intrinsics: BOP camera.json, a ROS CameraInfo YAML or fx,fy,cx,cy")
    seen.add_argument(
        "--camera-pose",
        help="the camera's pose in the robot base frame: x,y,z,qx,qy,qz,qw (m) or a JSON file of its 4 x 4 matrix (rows)",
    )
    seen.add_argument(
        "--depth-scale", type=float, help="metres per unit of a 16-bit PNG (default: the camera file's, else 0.001)"
    )
    seen.add_argument("--topic", help="the bag's image topic (when it has several)")
    seen.add_argument(
        "--networks-see",
        choices=("rendered", "measured"),
        help="what the networks see: the height image rendered from the located pose (default: the paper's route, "
        "better in docs/sensors.md) or the camera's depth image resampled onto it",
    )
    region = seen.add_mutually_exclusive_group()
    region.add_argument("--roi", help="the part's region in the image, X,Y,W,H pixels")
    region.add_argument("--mask", help="the part's mask (PNG or .npy, nonzero = the part)")


@dataclass(frozen=True)
class PartRequest:
    """Where the part comes from, as the command line gave it: a part file, a mesh (its options and
    where it lies) or a task directory; its family and the cell."""

    part: str | None
    mesh: str | None
    task: str | None
    pose: str | None
    family: str | None
    mesh_options: MeshOptions


def _check_family(given: PartRequest) -> None:
    """What can be refused before any work: the part's source and its family."""
    from asmgrasp.errors import InputError
    from asmgrasp.parts.registry import FAMILIES

    if not given.part and not given.mesh and not given.task:
        raise InputError("plan needs --part (a part file), --mesh (a CAD mesh) or --task (a task directory and its part)")
    if given.family is None and not given.task and not given.part:
        raise InputError(f"plan needs --family ({family_names_text()}) unless --part or --task gives it")
    if given.family is not None and given.family not in FAMILIES:
        raise InputError(f"--family must be one of {', '.join(FAMILIES)}, got {given.family!r}")


def _part_and_task(given: PartRequest, said: list[str] | None = None) -> tuple[Any, Any, Any]:
    """The part (of --part, --mesh or --task), where --mesh's lies (else None: where trial --seed
    drops it), and the task; the mesh's import report into ``said`` (:func:`load_mesh`)."""
    from asmgrasp import bounds
    from asmgrasp.errors import InputError
    from asmgrasp.parts.files import load_part

    pose = None
    if given.mesh:
        from asmgrasp.types import Pose

        x, y, yaw = floats("--pose", given.pose or "0,0,0", (3,))
        bounds.check_vector((x, y, yaw), (bounds.TABLE, bounds.TABLE, bounds.ANGLE), "--pose", ("X", "Y", "YAW"))
        part = load_mesh(given.mesh, given.family, given.mesh_options, said)
        pose = Pose.planar(x, y, yaw)
    elif given.part:
        given.mesh_options.refuse("--part", given.pose)
        part = load_part(given.part)
    else:
        assert given.task is not None
        given.mesh_options.refuse("--task", given.pose)
        part = task_part(given.task)
    task = task_of(given.task)
    family = given.family or part.family
    if task is not None and task.family != part.family:
        raise InputError(f"--task {given.task!r} assembles {task.family}s; the part is a {part.family}")
    if family != part.family:
        raise InputError(f"--family {family!r} does not match the part, a {part.family}")
    return part, pose, task


def _shipped_for_another_gripper(options: PlanOptions, models: Any, cell: Any, named: bool, verify_given: bool) -> PlanOptions:
    """A preset's cell whose gripper has no shipped networks of its own (the Robotiq 2F-85) plans
    with the shipped ones, its full plan verified in that cell's simulation (``--verify 4`` unless
    a --verify was given: ``verify_given``), and says so in one line; networks the user ``named``
    (--models, --onnx) are refused for another gripper unless --allow-other-gripper, as before."""
    import dataclasses

    if named or options.allow_other_gripper:
        return options
    if models.cell.gripper.digest() == cell.gripper.digest():
        return options
    verify = options.verify
    if not verify_given and options.variant == "full":
        verify = 4
    checked = f", each plan's best candidates checked in this cell's simulation (--verify {verify})" if verify else ""
    print(
        f"asmgrasp: no shipped networks for the {cell.gripper.name}: planning with the {models.cell.gripper.name}'s"
        f"{checked} (asmgrasp reproduce --cell {cell.source or 'CELL'} trains its own)",
        file=sys.stderr,
    )
    return dataclasses.replace(options, allow_other_gripper=True, verify=verify)


@command("plan", None, "plan a grasp for a part with the cascade GQN -> GDN -> IQN", _plan_arguments)
def plan(args: argparse.Namespace) -> None:
    import json

    import numpy as np

    from asmgrasp import api
    from asmgrasp.io import check_picture_file

    out = check_picture_file(args.out) if args.out else None
    tcp = None
    if args.tcp is not None:
        from asmgrasp.cli.inputs import parse_transform
        from asmgrasp.planner.robot import check_tcp

        tcp = check_tcp(parse_transform("--tcp", args.tcp), "--tcp")
    options = PlanOptions(**{name: getattr(args, name) for name in OPTION_FIELDS})  # the request, checked once
    refuse_orphans(options, typed(vars(args)))  # --verify-draws without --verify: refused
    given = PartRequest(args.part, args.mesh, args.task, args.pose, args.family, MeshOptions.given(vars(args)))
    _check_family(given)
    imported: list[str] = []  # the mesh's import report: said once the plan is made (a refusal is one line)
    part, pose, task = _part_and_task(given, imported)
    cell = cell_of(args.cell)
    seen = CameraRequest(
        args.depth, args.camera, args.camera_pose, args.depth_scale, args.topic, args.roi, args.mask, args.networks_see
    )
    located, said = _seen(seen, args.pose, args.mesh, given.mesh_options.value("units"), part, cell), None
    models = api.load_models(args.models, cell, onnx=args.onnx, task=task)
    own_networks = args.models is not None or args.onnx is not None
    options = _shipped_for_another_gripper(options, models, cell, own_networks, "verify" in typed(vars(args)))
    if located is None:
        planned = api.plan(part, models, cell=cell, seed=args.seed, pose=pose, task=task, options=options)
    else:
        planned = api.plan_located(part, models=models, cell=cell, seed=args.seed, task=task, options=options, **located.request)
        said = located.said
    plan, planner, depth, pose = planned.plan, planned.planner, planned.depth, planned.pose
    for line in imported:
        print(line, file=sys.stderr)
    if out is not None:
        from asmgrasp.sim.render import plan_picture

        plan_picture(part, depth, pose, plan, out, planner.cell.gripper)
    task = planned.task if planned.task is not None else task  # with the request's --search
    observed = _observed(planned, args.seed, task) if options.observe else None
    robot = api.robot_poses(planned, cell=cell, tcp=tcp, task=task) if args.json or tcp is not None else None
    if args.json:
        extra = {} if task is None else {"task": task.name}
        named = {"part": part.name, "family": part.family, **extra, "models": planner.models.source}
        if said is not None:
            named["located"] = said
        named["inputs"] = plan_inputs(given, args.cell, part)
        print(json.dumps({**named, **planned.to_json(), **({"observed": observed} if observed else {}), "robot": robot}))
        return
    g, b = plan.best.grasp, plan.best
    if plan.verification is not None:
        best = plan.verification["outcomes"][0]
        print(
            f"verified: {plan.verification['checked']} grasps x {plan.verification['draws']} draws; took the cascade's "
            f"#{plan.verification['cascade_rank'] + 1} (graded success {best['graded_success']:.2f}, lifted "
            f"{best['lift_rate']:.0%} of the draws)"
        )
    scores = f"Q_G {b.quality:.3f}"
    if b.insertion is not None:
        scores += f", Q_I {b.insertion:.3f}, expected success {b.expected_success:.3f}"
    spread = "" if b.spread is None else f" (std {1e3 * float(np.linalg.norm(b.spread[:3])):.1f} mm)"
    print(
        f"{part.name}: grasp {g.gx * 1e3:.1f}, {g.gy * 1e3:.1f}, {g.gz * 1e3:.1f} mm, {g.gtheta:.3f} rad; {scores}; "
        f"predicted displacement {plan.estimate.text()}{spread}; {plan.timings_ms['total']:.1f} ms"
        + (f" -> {out}" if out else "")
    )
    if robot is not None:
        _print_robot(robot)
    if observed:
        seen = observed["displacement"]
        print(
            f"observed in the hand ({observed['view']}): {seen[0] * 1e3:.1f}, {seen[1] * 1e3:.1f}, {seen[2] * 1e3:.1f} mm, "
            f"{np.degrees(seen[3]):.1f} deg; simulated insertion: {observed['outcome']}"
        )


def plan_inputs(given: PartRequest, cell: str | None, part: Any) -> dict[str, Any]:
    """What ``plan --json`` records to reload its part and cell later (``asmgrasp observe``): the
    part file, the mesh with its options (as :func:`asmgrasp.cad.load_mesh_part` takes them: m), or
    the task directory, each an absolute path; the cell (a preset's name or a TOML file's absolute
    path; None: the default); the part's digest (:func:`asmgrasp.planner.plan_record.part_digest`)."""
    from pathlib import Path

    from asmgrasp.planner.plan_record import part_digest

    def absolute(path: str) -> str:
        return str(Path(path).resolve())

    out: dict[str, Any] = {"cell": absolute(cell) if cell is not None and Path(cell).is_file() else cell}
    out["digest"] = part_digest(part)
    if given.task:
        out["task"] = absolute(given.task)
    if given.mesh:
        mesh = given.mesh_options
        frame = str(mesh.value("insertion_frame")).strip()
        options = {
            "insertion_frame": "auto" if frame == "auto" else list(floats("--insertion-frame", frame, (3, 4), "or auto")),
            "units": mesh.value("units"),
            "bore": None if mesh.bore is None else mesh.bore * 1e-3,
            "decompose": mesh.value("decompose"),
            "concavity": mesh.value("concavity"),
            "tolerance": mesh.value("tolerance") * 1e-3,
            "coacd_budget": mesh.value("coacd_budget"),
            "max_faces": mesh.value("max_faces"),
            "body": mesh.body if mesh.body in (None, "largest") else int(mesh.body),
            "name": mesh.name,
        }
        out.update({"mesh": absolute(given.mesh), "family": part.family, "mesh_options": options})
    elif given.part:
        out["part_file"] = absolute(given.part)
    return out


@dataclass(frozen=True)
class CameraRequest:
    """Where a camera saw the part, as the command line gave it (``plan --depth``), and what the
    networks see of it (``networks_see``: None, the default, rendered)."""

    depth: str | None
    camera: str | None
    camera_pose: str | None
    depth_scale: float | None
    topic: str | None
    roi: str | None
    mask: str | None
    networks_see: str | None = None


@dataclass(frozen=True)
class Located:
    """``plan --depth``'s part, located: what :func:`asmgrasp.api.plan_located` takes (``request``:
    the locator's answer, the camera's pose, the mesh's offset, the image and what the networks
    see) and what the plan's JSON says of the location (``said``)."""

    request: dict[str, Any]
    said: dict[str, Any]


def _seen(seen: CameraRequest, pose: str | None, mesh: str | None, units: str, part: Any, cell: Any) -> Located | None:
    """The part located as ``seen`` asks (:func:`_located`), None without --depth (refused where
    another of the camera's flags, or --pose as well, is given)."""
    from asmgrasp.errors import InputError

    if seen.depth is None:
        if any(v is not None for v in astuple(seen)[1:]):
            raise InputError(
                "--camera, --camera-pose, --depth-scale, --topic, --roi, --mask and --networks-see locate the part in --depth: "
                "give --depth"
            )
        return None
    if pose is not None:
        raise InputError("--pose and --depth both say where the part lies: give one (--depth locates it)")
    return _located(seen, mesh, units, part, cell)


def _located(seen: CameraRequest, mesh_path: str | None, units: str, part: Any, cell: Any) -> Located:
    """``plan --depth``: the part located in the camera's image (the mesh file's coordinates where
    ``mesh_path`` is given, else the part's own mesh), its pose on the table (refused where it is
    not trusted or no pose of it modulo its symmetry lies on its bottom face), and what the locator
    said."""

    import numpy as np
    import trimesh

    from asmgrasp.cell import get_cell
    from asmgrasp.errors import InputError
    from asmgrasp.perception.locate import mesh_model
    from asmgrasp.perception.request import locate_scene, read_mesh_file, read_scene
    from asmgrasp.planner.located import on_table, part_offset
    from asmgrasp.planner.robot import pose_from_values

    if seen.camera_pose is None:
        raise InputError(
            "--depth needs --camera-pose: the camera's pose in the robot base frame (x,y,z,qx,qy,qz,qw or a JSON 4 x 4)"
        )
    from asmgrasp.cli.inputs import parse_transform

    camera_pose = pose_from_values(parse_transform("--camera-pose", seen.camera_pose), "--camera-pose")
    if mesh_path:
        mesh = read_mesh_file(mesh_path, units)
        offset = part_offset(mesh.vertices)
    else:
        mesh = trimesh.Trimesh(part.mesh.vertices, part.mesh.faces, process=False)
        offset = np.zeros(3)
    assert seen.depth is not None
    scene = read_scene(seen.depth, seen.camera, mesh, "m", seen.roi, seen.mask, seen.depth_scale, seen.topic)
    found = locate_scene(scene, model=mesh_model(mesh))
    if not found.trusted or found.pose is None:
        raise InputError(f"the part was not located where it can be trusted in {seen.depth!r}: {found.reason}")
    where = on_table(found.pose, camera_pose, get_cell(cell).frames, offset, found.symmetry)
    pose = where.pose
    flipped = "" if where.equivalent is None else f"; upside down, taken as its symmetric equivalent #{where.equivalent}"
    print(
        f"located: x {pose.position[0] * 1e3:.1f} mm, y {pose.position[1] * 1e3:.1f} mm, yaw {pose.yaw:.3f} rad on the table "
        f"({found.inliers:.0%} of its points on the mesh, {found.rmse * 1e3:.2f} mm RMS; {found.seconds:.2f} s{flipped})",
        file=sys.stderr,
    )
    networks_see = seen.networks_see or "rendered"
    request = {"located": found, "camera_pose": camera_pose, "mesh_offset": offset, "networks_see": networks_see}
    request.update(depth=scene.depth, camera=scene.camera)
    # the plan's JSON says the rest in located_on_table: how the part lies, what the networks saw
    return Located(request, {**found.to_json(), "table_pose": where.to_json()["table_pose"]})


def _observed(planned: Any, seed: int, task: Any) -> dict[str, Any]:
    """``plan --observe``: the plan executed in simulation (trial ``seed``'s draws), its insertion
    corrected by the in-hand view; what the view gave and how the insertion went."""
    from asmgrasp import api
    from asmgrasp.planner.observe import estimate_json

    result, seen = api.observe(planned, seed, task=task)
    said = estimate_json(seen)
    return {
        "view": said["view"],
        "trusted": said["trusted"],
        "view_inliers": said["inliers"],
        "displacement": result.estimate.as_array().tolist(),
        "true_displacement": result.displacement.as_array().tolist(),
        "lifted": bool(result.lifted),
        "outcome": result.outcome,
        "units": "m, rad; the displacement the insertion corrected by (the view's, or the prediction's where refused)",
    }


def _print_robot(robot: dict[str, Any]) -> None:
    """The robot's poses, one line each (mm and the quaternion x, y, z, w)."""
    print(f"robot poses of the {robot['of']} in {robot['frame']} (x, y, z mm; qx, qy, qz, qw):")
    for name in robot["order"]:
        given = robot["poses"][name]
        if given is None:
            print(f"  {name:14s} -  (the grasp did not lift in the simulated execution)")
            continue
        v = given["xyz_quat_xyzw"]
        print(f"  {name:14s} {v[0] * 1e3:8.1f} {v[1] * 1e3:8.1f} {v[2] * 1e3:8.1f}   {v[3]:.4f} {v[4]:.4f} {v[5]:.4f} {v[6]:.4f}")
