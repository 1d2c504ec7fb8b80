"""The grasp scene, built in code with ``mujoco.MjSpec``: table, part, floating parallel-jaw gripper.

The gripper is the cell's (:class:`asmgrasp.cell.Gripper`: its opening, fingers, pads, palm, grip
force and closing speed; the default, the Franka Hand, cites its datasheet in
``asmgrasp/cells/franka_hand.toml``), the arm's pushes the cell's robot's, the contacts' stiffness
the cell's material's. Both fingers are driven by one force actuator on a tendon over the two finger
joints, and an equality keeps them symmetric (a rack-and-pinion hand): driving one finger and
coupling the other shifts parts sideways (notes). The hand is a floating body on x, y, z slides and
a yaw hinge, with gravity compensation, held by stiff servos (z by a velocity servo, so descents
and lifts run at a set speed).

Collision bits: the table meets the gripper and a single convex-hull *proxy* of the part; the
part's convex pieces meet the gripper only. A gear of tens of pieces otherwise makes ~120 table
contacts; the proxy gives the same outcomes at 2-3x the speed (notes). The proxy has no mass.
Geom groups: 0 table, 1 part pieces, 2 gripper, 3 proxy, 4 fixture (the ray-cast depth image
sees groups 0 and 1). An assembly fixture, when given, is static, stands on the table at
``asmgrasp.parts.fixtures.FIXTURE_ORIGIN`` (far from where the part is grasped), or farther along x
where a fixture that long would reach into the grasp area (:func:`fixture_origin`), and meets the
part's pieces and the gripper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from asmgrasp.cell import Cell, Gripper
from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import FIXTURE_ORIGIN, Fixture
from asmgrasp.parts.part import Part

TABLE, GRIPPER, PIECES, PROXY, FIXTURE = 1, 2, 4, 8, 16  # contype bits
#: The part's sliding friction on the fixture: dry metal or plastic on a machined fixture. The
#: fixture's geoms outrank the part's (MuJoCo's geom priority), whose friction is the pads' draw
#: (0.6-1.0, rubber): with MuJoCo's default, the larger of the two, a peg held 0.3 mm off a 45 degree
#: chamfer sat inside its friction cone and stalled (docs/assembly.md).
FIXTURE_FRICTION = 0.5
#: The table's box: half its size and its centre (world, m); its top is z = 0.
TABLE_HALF, TABLE_CENTRE = (1.2, 0.6, 0.02), (0.5, 0.0, -0.02)
#: How far a fixture keeps from the grasp area (m): from the farthest the part and the open hand
#: around it can reach where the part is dropped.
FIXTURE_GAP = 0.03


def fixture_origin(part: Part, fixture: Fixture | None, gripper: Gripper, placement_range: float) -> tuple[float, float, float]:
    """Where ``fixture``'s frame stands in the world (m): ``FIXTURE_ORIGIN``, or farther along x
    where its pieces would otherwise come within ``FIXTURE_GAP`` of the grasp area: the part
    dropped anywhere in its placement range (``placement_range`` in x and y from the table's
    centre; its farthest point from its geometric centre, in any yaw) and the open hand around it
    (its fingers at full stroke, its palm). A long part's row of slots, pegs or jigs moves away;
    every other fixture stands where it always stood. A fixture the table cannot then hold is
    refused."""
    if fixture is None:
        return FIXTURE_ORIGIN
    verts = np.asarray(part.mesh.vertices, dtype=np.float64) - np.asarray(part.geometric_center)
    radius = float(np.max(np.hypot(verts[:, 0], verts[:, 1])))
    palm = float(np.hypot(*gripper.palm_half_size[:2]))
    hand = max(gripper.stroke + gripper.finger_recess + gripper.finger_thickness, palm)
    reach = math.sqrt(2.0) * placement_range + radius + hand + FIXTURE_GAP
    corners = np.concatenate([piece.vertices() for piece in fixture.pieces])
    x0, y0, z0 = FIXTURE_ORIGIN
    x = max(x0, reach - float(corners[:, 0].min()))
    far = x + float(corners[:, 0].max())
    if far > TABLE_CENTRE[0] + TABLE_HALF[0]:
        raise InputError(
            f"fixture {fixture.name!r} is {1e3 * float(np.ptp(corners[:, 0])):.0f} mm long and must stand at least "
            f"{1e3 * reach:.0f} mm from where part {part.name!r} is grasped: its far end, x = {far:.3f} m, is off the "
            f"table, which ends at x = {TABLE_CENTRE[0] + TABLE_HALF[0]:.3f} m; expected a fixture at most "
            f"{1e3 * (TABLE_CENTRE[0] + TABLE_HALF[0] - reach):.0f} mm long"
        )
    return (x, y0, z0)


@dataclass(frozen=True)
class SceneIds:
    """Indices into the compiled model."""

    part_body: int
    part_qpos: int  # first of the free joint's 7 qpos
    part_dof: int
    hand_qpos: int  # x, y, z, yaw
    hand_dof: int
    finger_qpos: tuple[int, int]
    finger_dof: tuple[int, int]
    act_x: int
    act_y: int
    act_z: int
    act_yaw: int
    act_grip: int
    part_geoms: np.ndarray
    proxy_geom: int
    finger_geoms: tuple[int, int]
    gripper_geoms: np.ndarray
    table_geom: int
    fixture_geoms: np.ndarray


def _geom_defaults(geom: mujoco.MjsGeom, solref: float = 0.004) -> None:
    geom.solref = [solref, 1.0]  # stiff: at least twice the 2 ms step (notes)
    geom.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
    geom.condim = 3


@dataclass(frozen=True)
class _GeomNames:
    """The names of the geoms that ``SceneIds`` lists, as the building steps made them."""

    pieces: tuple[str, ...]  # the part's convex pieces, in order
    fixture: tuple[str, ...]  # the fixture's pieces (none without a fixture)
    finger_uppers: tuple[str, ...]  # the fingers' recessed upper parts, left then right


def build_scene(
    part: Part,
    cell: Cell,
    timestep: float = 0.002,
    proxy: bool = True,
    fixture: Fixture | None = None,
    origin: tuple[float, float, float] = FIXTURE_ORIGIN,
) -> tuple[mujoco.MjModel, SceneIds]:
    """Compile the grasp scene for ``part`` (the part frame's origin at the free body's origin) in
    ``cell``: its gripper, its robot's pushes and its material's contact time constant (s).

    ``proxy=False`` collides every piece with the table instead of the hull proxy (for checking
    that the proxy changes nothing); ``fixture`` adds an assembly fixture with its frame at
    ``origin`` (world; :func:`fixture_origin`).
    """
    solref = cell.material.contact_solref
    # the steps in the order the elements enter the spec (the compiled model's order)
    spec = _new_spec(part, timestep)
    _add_table(spec, solref, proxy)
    pieces = _add_part(spec, part, solref, proxy)
    fixture_geoms = _add_fixture(spec, fixture, solref, origin) if fixture is not None else ()
    uppers = _add_hand(spec, cell.gripper, solref)
    _add_grip_coupling(spec)
    _add_actuators(spec, cell)
    model = spec.compile()
    return model, _scene_ids(model, _GeomNames(pieces, fixture_geoms, uppers))


def _new_spec(part: Part, timestep: float) -> mujoco.MjSpec:
    """An empty spec named after ``part``, with the simulation options."""
    spec = mujoco.MjSpec()
    spec.modelname = f"grasp_{part.name}"
    opt = spec.option
    opt.timestep = timestep
    # implicitfast (notes). The NaNs it once gave came from rescaling a part's mass without
    # mj_setConst (stale contact softness); the trial now recomputes the constants.
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    # Newton to 1e-6 instead of 1e-8: the same outcomes in a quick comparison, slightly faster.
    opt.tolerance = 1e-6
    return spec


def _add_table(spec: mujoco.MjSpec, solref: float, proxy: bool) -> None:
    """The table: meets the gripper and the part's proxy (its pieces with ``proxy=False``)."""
    table = spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(TABLE_HALF), pos=list(TABLE_CENTRE))
    table.contype, table.conaffinity, table.group = TABLE, GRIPPER | PROXY, 0
    table.friction = [0.1, 0.005, 0.0001]
    if not proxy:
        table.conaffinity = GRIPPER | PIECES
    _geom_defaults(table, solref)


def _add_part(spec: mujoco.MjSpec, part: Part, solref: float, proxy: bool) -> tuple[str, ...]:
    """The part's free body: a mesh geom per convex piece, then the massless hull proxy; the
    pieces' geom names."""
    body = spec.worldbody.add_body(name="part", pos=[0, 0, 0])
    body.add_freejoint(name="part_free")
    all_vertices = []
    names: list[str] = []
    for k, piece in enumerate(part.pieces):
        verts = piece.vertices()
        all_vertices.append(verts)
        spec.add_mesh(name=f"piece_{k:03d}", uservert=verts.ravel().tolist())
        g = body.add_geom(name=f"piece_{k:03d}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"piece_{k:03d}")
        g.density = 1200.0
        g.contype, g.conaffinity, g.group = PIECES, GRIPPER | FIXTURE, 1
        g.friction = [0.8, 0.005, 0.0001]
        g.rgba = [0.55, 0.6, 0.75, 1.0]
        _geom_defaults(g, solref)
        names.append(f"piece_{k:03d}")
    spec.add_mesh(name="proxy", uservert=np.concatenate(all_vertices).ravel().tolist())
    hull = body.add_geom(name="proxy", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="proxy")
    hull.density = 0.0
    hull.contype, hull.conaffinity, hull.group = (PROXY, TABLE, 3) if proxy else (0, 0, 3)
    hull.friction = [0.5, 0.005, 0.0001]
    hull.rgba = [0, 0, 0, 0]
    _geom_defaults(hull, solref)
    return tuple(names)


def _add_fixture(spec: mujoco.MjSpec, fixture: Fixture, solref: float, origin: tuple[float, float, float]) -> tuple[str, ...]:
    """The fixture's pieces, static geoms of the world with their frame at ``origin``; their names."""
    names: list[str] = []
    for k, piece in enumerate(fixture.pieces):
        spec.add_mesh(name=f"fixture_{k:03d}", uservert=piece.vertices().ravel().tolist())
        fg = spec.worldbody.add_geom(
            name=f"fixture_{k:03d}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"fixture_{k:03d}", pos=list(origin)
        )
        fg.contype, fg.conaffinity, fg.group = FIXTURE, PIECES | GRIPPER, 4
        fg.friction = [FIXTURE_FRICTION, 0.005, 0.0001]
        fg.priority = 1  # the part slides on it with the fixture's friction, not the pads' (the part's geoms carry those)
        fg.rgba = [0.35, 0.45, 0.35, 1.0]
        _geom_defaults(fg, solref)
        names.append(fg.name)
    return tuple(names)


def _add_hand(spec: mujoco.MjSpec, gripper: Gripper, solref: float) -> tuple[str, ...]:
    """The floating hand (x, y, z slides, a yaw hinge), its palm and its two fingers; the names of
    the fingers' upper geoms."""
    hand = spec.worldbody.add_body(name="hand", pos=[0, 0, 0.5], gravcomp=1.0)
    for name, kind, axis in (
        ("hand_x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0]),
        ("hand_y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0]),
        ("hand_z", mujoco.mjtJoint.mjJNT_SLIDE, [0, 0, 1]),
        ("hand_yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1]),
    ):
        j = hand.add_joint(name=name, type=kind, axis=axis)
        j.armature = 0.01
    # The hand frame: origin at the grasp point (between the pads' centres), y along the closing axis.
    palm_size = list(gripper.palm_half_size)
    palm_z = gripper.palm_bottom + palm_size[2]  # on top of the fingers
    palm = hand.add_geom(name="palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=palm_size, pos=[0, 0, palm_z])
    palm.mass = gripper.hand_mass - 0.2
    palm.contype, palm.conaffinity, palm.group = GRIPPER, TABLE | PIECES | FIXTURE, 2
    palm.friction = [0.1, 0.005, 0.0001]
    _geom_defaults(palm, solref)
    return tuple(_add_finger(hand, side, sign, gripper, solref) for side, sign in (("left", 1.0), ("right", -1.0)))


def _add_finger(hand: mujoco.MjsBody, side: str, sign: float, gripper: Gripper, solref: float) -> str:
    """One finger on its slide (closing towards -``sign`` y): the pad, then the recessed upper part;
    the upper geom's name."""
    stroke, thickness, pad_width, pad_height = gripper.stroke, gripper.finger_thickness, gripper.pad_width, gripper.pad_height
    f = hand.add_body(name=f"finger_{side}", pos=[0, 0, 0], gravcomp=1.0)
    j = f.add_joint(name=f"finger_{side}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, -sign, 0])
    j.range = [0.0, stroke]
    j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    j.damping = [gripper.grip_force / gripper.closing_speed, 0.0, 0.0]
    # a stiff end stop (MuJoCo's default limit, 0.02 s, gave 2 mm under the grip force and a slow creep back)
    j.solref_limit = [solref, 1.0]
    j.solimp_limit = [0.95, 0.99, 0.001, 0.5, 2.0]
    j.armature = 0.01
    # The pad: the finger's bottom pad_height, its inner face at y = sign * stroke when open and
    # its centre at the grasp point's height. Above it the finger is recessed by finger_recess,
    # so a tall part touches the pad only (as on the Franka fingertips).
    g = f.add_geom(
        name=f"finger_{side}",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[pad_width / 2, thickness / 2, pad_height / 2],
        pos=[0, sign * (stroke + thickness / 2), 0.0],
    )
    g.mass = 0.05
    g.contype, g.conaffinity, g.group = GRIPPER, TABLE | PIECES | FIXTURE, 2
    g.friction = [0.1, 0.005, 0.0001]
    g.rgba = [0.3, 0.3, 0.3, 1.0]
    _geom_defaults(g, solref)
    upper = gripper.finger_length - pad_height
    u = f.add_geom(
        name=f"finger_{side}_upper",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[pad_width / 2, thickness / 2, upper / 2],
        pos=[0, sign * (stroke + gripper.finger_recess + thickness / 2), pad_height / 2 + upper / 2],
    )
    u.mass = 0.05
    u.contype, u.conaffinity, u.group = GRIPPER, TABLE | PIECES | FIXTURE, 2
    u.friction = [0.1, 0.005, 0.0001]
    u.rgba = [0.4, 0.4, 0.4, 1.0]
    _geom_defaults(u, solref)
    return u.name


def _add_grip_coupling(spec: mujoco.MjSpec) -> None:
    """The tendon over both finger joints (the grip actuator's) and the equality that keeps them
    symmetric."""
    tendon = spec.add_tendon(name="grip")
    tendon.wrap_joint("finger_left", 1.0)
    tendon.wrap_joint("finger_right", 1.0)
    eq = spec.add_equality(name="symmetric", type=mujoco.mjtEq.mjEQ_JOINT, name1="finger_left", name2="finger_right")
    eq.data[:5] = [0, 1, 0, 0, 0]


def _add_actuators(spec: mujoco.MjSpec, cell: Cell) -> None:
    """The hand's servos (x, y, yaw by position, z by velocity) and the grip's force actuator."""
    hand_mass, push_xy, push_z, grip_force = (
        cell.gripper.hand_mass,
        cell.robot.push_xy,
        cell.robot.push_z,
        cell.gripper.grip_force,
    )
    # critically damped servos: kv = 2 sqrt(kp * inertia), the hand's mass for x, y and for yaw its
    # moment of inertia about z (a 0.73 kg, 210 mm wide hand: ~0.003 kg m^2) plus the armature
    for name, kp, inertia in (("hand_x", 2e4, hand_mass), ("hand_y", 2e4, hand_mass), ("hand_yaw", 200.0, 0.013)):
        a = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=kp, kv=2 * np.sqrt(kp * inertia))
        if name != "hand_yaw":  # the arm pushes sideways at most this hard (an insertion's push)
            a.forcerange = [-push_xy, push_xy]
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    a = spec.add_actuator(name="hand_z", target="hand_z", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    a.set_to_velocity(kv=2e3)
    # a guarded move: the arm pushes at most this hard (Franka's default contact thresholds are
    # 20-25 N); enough to lift the heaviest part at the lift's acceleration
    a.forcerange = [-push_z, push_z]
    a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    grip = spec.add_actuator(name="grip", target="grip", trntype=mujoco.mjtTrn.mjTRN_TENDON)
    grip.gainprm[0] = 1.0
    grip.ctrlrange = [-grip_force, grip_force]
    grip.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _scene_ids(model: mujoco.MjModel, names: _GeomNames) -> SceneIds:
    """The indices the simulator uses, looked up by name in the compiled model."""
    gid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    jid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    aid = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)  # noqa: E731
    part_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "part")
    free = jid("part_free")
    fl, fr = jid("finger_left"), jid("finger_right")
    return SceneIds(
        part_body=part_body,
        part_qpos=int(model.jnt_qposadr[free]),
        part_dof=int(model.jnt_dofadr[free]),
        hand_qpos=int(model.jnt_qposadr[jid("hand_x")]),
        hand_dof=int(model.jnt_dofadr[jid("hand_x")]),
        finger_qpos=(int(model.jnt_qposadr[fl]), int(model.jnt_qposadr[fr])),
        finger_dof=(int(model.jnt_dofadr[fl]), int(model.jnt_dofadr[fr])),
        act_x=aid("hand_x"),
        act_y=aid("hand_y"),
        act_z=aid("hand_z"),
        act_yaw=aid("hand_yaw"),
        act_grip=aid("grip"),
        part_geoms=np.array([gid(n) for n in names.pieces]),
        proxy_geom=gid("proxy"),
        finger_geoms=(gid("finger_left"), gid("finger_right")),
        gripper_geoms=np.array([gid(n) for n in ("palm", "finger_left", "finger_right", *names.finger_uppers)]),
        table_geom=gid("table"),
        fixture_geoms=np.array([gid(n) for n in names.fixture], dtype=np.int64),
    )
