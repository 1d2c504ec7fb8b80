"""Reference grasp trials for the speed ratios of ``benchmarks/sim_throughput.py`` (issue 40): the
project's parts, gripper and trial script, written the way a user of each engine would write them.

* ``pybullet_480hz``: PyBullet 3.2.7 (the paper's engine) at 480 Hz (the paper's rate), its default
  solver (50 iterations) and collision margins; the part a URDF link of a convex mesh per piece, the
  hand a URDF of x, y, z slides, a yaw hinge and two finger slides coupled by a gear constraint, moved
  by position motors and closed by force-limited velocity motors.
* ``mujoco_plain``: a straightforward MJCF: a mesh geom per piece, all colliding with a table plane;
  the hand on the same slides with gravity compensation and position actuators, a grip motor on a
  tendon over the finger slides and an equality keeping them symmetric; MuJoCo's default solver,
  integrator and contacts, a 2 ms step.

Both take ``part.pieces`` (part frame, m) at the nominal density, the default cell's gripper (opening,
finger and pad sizes, palm, grip force per pad, closing speed, hand mass) and robot pushes, and the
``exact`` noise model's pair frictions (pad-part 0.8, part-table 0.5). The script (:func:`trial`),
written once with :class:`~asmgrasp.sim.config.SimConfig`'s numbers: drop the part 0.2 mm above the
table at a random planar pose, settle (slower than 2 mm/s; 0.02-0.3 s); open fully, descend from
above the part at 0.2 m/s to the grasp height or the first contact; close with the grip force until
the fingers stop (20 ms under 2 mm/s; 0.6 s at most); if both pads touch the part, lift 10 cm
(0.5 m/s, 5 m/s^2) and hold 0.1 s, ended once no pad touched it for 30 ms; held: both pads on it and
its centre 5 cm higher. Every step is taken and checked from Python, as such scripts are. No
execution error, no depth image, no pre-shape.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Protocol

import mujoco
import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from asmgrasp.cell import Gripper
from asmgrasp.parts.part import NOMINAL_DENSITY, Part
from asmgrasp.sim.config import SimConfig
from asmgrasp.types import Grasp

try:  # the optional extra `bench` (pyproject.toml); without it only the MuJoCo reference runs
    import pybullet as pb
except ImportError:  # pragma: no cover - depends on the environment
    pb = None

Array = NDArray[np.float64]

#: The paper's simulator and rate (Zhao, Troniak and Kroemer, CoRL 2020: PyBullet at 480 Hz).
PYBULLET_HZ = 480
#: The step MuJoCo users pick for contact-rich manipulation (MuJoCo's own default).
MUJOCO_TIMESTEP = 0.002
#: Pair frictions: the ``exact`` noise model's pad-part and part-table coefficients.
MU_PAD, MU_TABLE = 0.8, 0.5
#: The part is dropped this far above the table (as in the project's trial); the hand waits this high meanwhile, m.
DROP, PARK_Z = 0.0002, 0.3


def engines() -> tuple[list[str], str | None]:
    """The references this environment can run, and a line saying what is missing (or None)."""
    if pb is None:
        return ["mujoco_plain"], "PyBullet is not installed (pip install -e '.[bench]'): only the MuJoCo reference runs"
    return ["pybullet_480hz", "mujoco_plain"], None


class Engine(Protocol):
    """What the trial script asks of an engine (world z up, the table top at z = 0; the hand's z is
    its grasp point's, between the pads' centres; SI units)."""

    dt: float

    def reset(self, position: Array, yaw: float) -> None: ...  # the part frame's origin and yaw; the hand parked, open
    def step(self) -> None: ...
    def part(self) -> tuple[Array, Array, float]: ...  # the part frame's origin, rotation matrix and speed
    def place_hand(self, x: float, y: float, z: float, yaw: float) -> None: ...  # at rest, open; its y axis closes
    def move_z(self, z: float) -> None: ...
    def hand_z(self) -> float: ...
    def close(self) -> None: ...
    def finger_speed(self) -> float: ...
    def touches(self) -> tuple[bool, bool, bool]: ...  # left pad on the part, right pad on it, any of the hand on anything


def _lift_speeds(cfg: SimConfig, dt: float) -> list[float]:
    """The lift's speed at each step (trapezoidal: ``lift_accel`` up to ``lift_speed`` and down),
    then the hold's zeros."""
    duration = cfg.lift_height / cfg.lift_speed + cfg.lift_speed / cfg.lift_accel
    t = (np.arange(round(duration / dt)) + 0.5) * dt
    speeds = np.minimum(cfg.lift_speed, cfg.lift_accel * np.minimum(t, duration - t))
    return [*speeds.tolist(), *[0.0] * round(cfg.hold / dt)]


def trial(sim: Engine, part: Part, grasp: Grasp, rng: np.random.Generator, gripper: Gripper, cfg: SimConfig) -> tuple[bool, int]:
    """One trial of the script in the module docstring, the part dropped at a planar pose from
    ``rng``: whether the part was held after the lift, and the steps taken."""
    dt, steps, centre = sim.dt, 0, np.asarray(part.geometric_center)
    sim.reset(np.array([*(rng.uniform(-1.0, 1.0, 2) * cfg.placement_range), DROP]), float(rng.uniform(-math.pi, math.pi)))
    for k in range(round(cfg.settle_max / dt)):
        sim.step()
        steps += 1
        if (k + 1) * dt >= cfg.settle_min and sim.part()[2] < cfg.settle_speed:
            break
    pos, rot, _ = sim.part()
    rest_z = float((pos + rot @ centre)[2])
    target = pos + rot @ (centre + np.array([grasp.gx, grasp.gy, grasp.gz]))
    z = max(float(target[2]), gripper.pad_height / 2 + cfg.table_clearance)
    top = max(float((pos + piece.vertices() @ rot.T)[:, 2].max()) for piece in part.pieces)
    z_now = max(top + gripper.pad_height / 2 + cfg.approach_clearance, z)
    sim.place_hand(float(target[0]), float(target[1]), z_now, math.atan2(rot[1, 0], rot[0, 0]) + grasp.gtheta - math.pi / 2)
    while z_now > z:  # a guarded descent
        z_now = max(z, z_now - cfg.descent_speed * dt)
        sim.move_z(z_now)
        sim.step()
        steps += 1
        if sim.touches()[2]:
            sim.move_z(sim.hand_z())
            break
    sim.close()
    still, still_steps = 0, round(cfg.still_checks * cfg.chunk * cfg.timestep / dt)
    for _ in range(round(cfg.close_max / dt)):
        sim.step()
        steps += 1
        still = still + 1 if sim.finger_speed() < 2e-3 else 0
        if still >= still_steps:
            break
    if not all(sim.touches()[:2]):  # closed on nothing: nothing to lift
        return False, steps
    z_now, loose, drop_steps = sim.hand_z(), 0, round(cfg.drop_checks * cfg.chunk * cfg.timestep / dt)
    for speed in _lift_speeds(cfg, dt):
        z_now += speed * dt
        sim.move_z(z_now)
        sim.step()
        steps += 1
        loose = 0 if any(sim.touches()[:2]) else loose + 1
        if loose >= drop_steps:
            break
    pos, rot, _ = sim.part()
    return all(sim.touches()[:2]) and float((pos + rot @ centre)[2]) >= rest_z + cfg.success_height, steps


def finger_boxes(g: Gripper, sign: float) -> list[tuple[Array, Array]]:
    """A finger's pad and recessed upper part as boxes (half sizes, centres in the hand frame, open), as in
    the project's scene: the pad's inner face at ``sign`` x the stroke on the y axis, its centre at z = 0."""
    upper = g.finger_length - g.pad_height
    y_pad, y_top = sign * (g.stroke + g.finger_thickness / 2), sign * (g.stroke + g.finger_recess + g.finger_thickness / 2)
    return [
        (np.array([g.pad_width, g.finger_thickness, g.pad_height]) / 2, np.array([0.0, y_pad, 0.0])),
        (np.array([g.pad_width, g.finger_thickness, upper]) / 2, np.array([0.0, y_top, g.pad_height / 2 + upper / 2])),
    ]


def _text(values: Array | Sequence[float]) -> str:  # numbers as MJCF and URDF write them, at full precision
    return " ".join(repr(float(v)) for v in np.ravel(values))


# --- MuJoCo, plain ------------------------------------------------------------------------------


def mujoco_xml(part: Part, g: Gripper, push_xy: float, push_z: float) -> str:
    """The plain MJCF: a table plane, the part's free body of mesh pieces, the floating hand."""
    meshes = "".join(f'<mesh name="m{k}" vertex="{_text(p.vertices())}"/>' for k, p in enumerate(part.pieces))
    pieces = "".join(
        f'<geom type="mesh" mesh="m{k}" density="{NOMINAL_DENSITY}" friction="{MU_TABLE} 0.005 0.0001"/>'
        for k in range(len(part.pieces))
    )
    fingers = ""
    for side, sign in (("left", 1.0), ("right", -1.0)):
        (pad_half, pad_pos), (top_half, top_pos) = finger_boxes(g, sign)
        fingers += (
            f'<body name="{side}" gravcomp="1"><joint name="{side}" type="slide" axis="0 {-sign} 0" range="0 {g.stroke}" '
            f'damping="{g.grip_force / g.closing_speed}"/>'  # the grip force closes a free finger at the closing speed
            f'<geom name="pad_{side}" type="box" size="{_text(pad_half)}" pos="{_text(pad_pos)}" mass="0.05" '
            f'friction="{MU_PAD} 0.005 0.0001"/>'
            f'<geom type="box" size="{_text(top_half)}" pos="{_text(top_pos)}" mass="0.05"/></body>'
        )
    palm = f'size="{_text(g.palm_half_size)}" pos="0 0 {g.palm_bottom + g.palm_half_size[2]}" mass="{g.hand_mass - 0.2}"'
    servos = "".join(
        f'<position joint="{j}" kp="{kp}" dampratio="1" forcelimited="true" forcerange="{-f} {f}"/>'
        for j, kp, f in (("x", 1e4, push_xy), ("y", 1e4, push_xy), ("z", 1e4, push_z), ("yaw", 50.0, 10.0))
    )
    return f"""<mujoco model="reference_{part.name}">
  <option timestep="{MUJOCO_TIMESTEP}"/>
  <asset>{meshes}</asset>
  <worldbody>
    <geom name="table" type="plane" size="0.5 0.5 0.01" friction="{MU_TABLE} 0.005 0.0001"/>
    <body name="part"><freejoint name="part"/>{pieces}</body>
    <body name="hand" gravcomp="1">
      <joint name="x" type="slide" axis="1 0 0"/><joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/><joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="palm" type="box" {palm}/>{fingers}
    </body>
  </worldbody>
  <contact><exclude body1="left" body2="right"/></contact>
  <tendon><fixed name="grip"><joint joint="left" coef="1"/><joint joint="right" coef="1"/></fixed></tendon>
  <equality><joint joint1="left" joint2="right"/></equality>
  <actuator>{servos}<motor tendon="grip" ctrllimited="true" ctrlrange="{-g.grip_force} {g.grip_force}"/></actuator>
</mujoco>"""


class MujocoPlain:
    """The plain MuJoCo reference of one part (:func:`mujoco_xml`; actuators x, y, z, yaw, grip)."""

    def __init__(self, part: Part, gripper: Gripper, push_xy: float, push_z: float) -> None:
        self.model = m = mujoco.MjModel.from_xml_string(mujoco_xml(part, gripper, push_xy, push_z))
        self.data = mujoco.MjData(m)
        self.dt, self.grip_force = float(m.opt.timestep), gripper.grip_force
        self.q_part, self.v_part = int(m.jnt_qposadr[m.joint("part").id]), int(m.jnt_dofadr[m.joint("part").id])
        self.q_hand = [int(m.jnt_qposadr[m.joint(n).id]) for n in ("x", "y", "z", "yaw")]
        self.v_fingers = [int(m.jnt_dofadr[m.joint(n).id]) for n in ("left", "right")]
        self.is_part = m.geom_bodyid == m.body("part").id
        self.is_hand = np.isin(m.geom_bodyid, [m.body(n).id for n in ("hand", "left", "right")])
        self.pads = [m.geom("pad_left").id, m.geom("pad_right").id]

    def reset(self, position: Array, yaw: float) -> None:
        m, d, q = self.model, self.data, self.q_part
        mujoco.mj_resetData(m, d)
        d.qpos[q : q + 7] = [*position, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        d.qpos[self.q_hand] = d.ctrl[:4] = [0.0, 0.0, PARK_Z, 0.0]
        d.ctrl[4] = -self.grip_force  # held open
        mujoco.mj_forward(m, d)

    def step(self) -> None:
        mujoco.mj_step(self.model, self.data)

    def part(self) -> tuple[Array, Array, float]:
        d, q, rot = self.data, self.data.qpos[self.q_part : self.q_part + 7], np.zeros(9)
        mujoco.mju_quat2Mat(rot, q[3:] / np.linalg.norm(q[3:]))
        return q[:3].copy(), rot.reshape(3, 3), float(np.linalg.norm(d.qvel[self.v_part : self.v_part + 3]))

    def place_hand(self, x: float, y: float, z: float, yaw: float) -> None:
        d = self.data
        d.qpos[self.q_hand] = d.ctrl[:4] = [x, y, z, yaw]
        d.qvel[self.v_part + 6 :] = 0.0  # the hand's joints follow the part's
        mujoco.mj_forward(self.model, d)

    def move_z(self, z: float) -> None:
        self.data.ctrl[2] = z

    def hand_z(self) -> float:
        return float(self.data.qpos[self.q_hand[2]])

    def close(self) -> None:
        self.data.ctrl[4] = self.grip_force

    def finger_speed(self) -> float:
        return float(np.abs(self.data.qvel[self.v_fingers]).sum())

    def touches(self) -> tuple[bool, bool, bool]:
        pairs = self.data.contact.geom[: self.data.ncon]
        a, b = pairs[:, 0], pairs[:, 1]
        on_part = self.is_part[a] | self.is_part[b]
        left, right = ((on_part & ((a == p) | (b == p))).any() for p in self.pads)
        return bool(left), bool(right), bool((self.is_hand[a] | self.is_hand[b]).any())


# --- PyBullet at the paper's rate ---------------------------------------------------------------


def _urdf_link(
    name: str, mass: float, com: Sequence[float], inertia: Sequence[float], body: str, rpy: Sequence[float] = (0, 0, 0)
) -> str:
    """A URDF link: its inertial (principal moments ``inertia`` about axes at ``rpy``) and ``body``."""
    moments = "".join(f'{k}="{v!r}" ' for k, v in zip(("ixx", "iyy", "izz"), inertia, strict=True))
    return (
        f'<link name="{name}"><inertial><origin xyz="{_text(com)}" rpy="{_text(rpy)}"/><mass value="{mass!r}"/>'
        f'<inertia {moments}ixy="0" ixz="0" iyz="0"/></inertial>{body}</link>\n'
    )


def _urdf_box(half: Array, pos: Array) -> str:
    return f'<collision><origin xyz="{_text(pos)}"/><geometry><box size="{_text(2 * half)}"/></geometry></collision>'


def hand_urdf(g: Gripper) -> str:
    """The floating hand: x, y, z slides and a yaw hinge from a fixed base to the palm, then the two
    finger slides (a pad and the recessed upper part each)."""
    tiny, palm_z = (1e-6,) * 3, g.palm_bottom + g.palm_half_size[2]
    links = [_urdf_link("base", 0.0, (0, 0, 0), (0, 0, 0), "")]
    for name, kind, parent, axis, limits in (
        ("x", "prismatic", "base", "1 0 0", (-1.0, 1.0)),
        ("y", "prismatic", "x", "0 1 0", (-1.0, 1.0)),
        ("z", "prismatic", "y", "0 0 1", (-0.1, 1.0)),
        ("yaw", "revolute", "z", "0 0 1", (-7.0, 7.0)),
        ("left", "prismatic", "yaw", "0 -1 0", (0.0, g.stroke)),
        ("right", "prismatic", "yaw", "0 1 0", (0.0, g.stroke)),
    ):
        links.append(
            f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{name}"/><axis xyz="{axis}"/>'
            f'<limit lower="{limits[0]!r}" upper="{limits[1]!r}" effort="100" velocity="10"/></joint>'
        )
        if name == "yaw":  # the palm rides on the yaw hinge
            palm = _urdf_box(np.array(g.palm_half_size), np.array([0, 0, palm_z]))
            links.append(_urdf_link(name, g.hand_mass - 0.2, (0, 0, palm_z), (3e-3,) * 3, palm))
        elif name in ("left", "right"):
            sign = 1.0 if name == "left" else -1.0
            boxes = "".join(_urdf_box(half, pos) for half, pos in finger_boxes(g, sign))
            links.append(_urdf_link(name, 0.1, (0, sign * g.stroke, 0), (1e-5,) * 3, boxes))
        else:
            links.append(_urdf_link(name, 0.01, (0, 0, 0), tiny, ""))
    return f'<?xml version="1.0"?>\n<robot name="hand">{"".join(links)}</robot>'


class PyBullet480:
    """The PyBullet reference of one part at 480 Hz, in a client the caller connected; its files in
    ``folder``."""

    def __init__(self, part: Part, gripper: Gripper, push_xy: float, push_z: float, client: int, folder: str) -> None:
        c, self.dt, self.c = client, 1.0 / PYBULLET_HZ, client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=self.dt, physicsClientId=c)  # all else PyBullet's defaults
        table = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        hulls = [trimesh.convex.convex_hull(p.vertices()) for p in part.pieces]
        files = [os.path.join(folder, f"{part.name}_{k:03d}.obj") for k in range(len(hulls))]
        for hull, path in zip(hulls, files, strict=True):
            hull.export(path)
        union = trimesh.util.concatenate(hulls)  # its pieces do not overlap: the part's mass properties
        union.density = NOMINAL_DENSITY
        axes = union.principal_inertia_vectors.T * np.array([1.0, 1.0, np.linalg.det(union.principal_inertia_vectors)])
        self.com, self.axes = np.asarray(union.center_mass), axes  # the inertial frame in the part frame
        # one link of one collision mesh per piece (createCollisionShapeArray keeps 16 shapes; a gear has ~90)
        meshes = "".join(f'\n<collision><geometry><mesh filename="{f}"/></geometry></collision>' for f in files)
        rpy = Rotation.from_matrix(axes).as_euler("xyz")  # URDF's fixed-axis roll, pitch, yaw
        link = _urdf_link("part", float(union.mass), self.com, union.principal_inertia_components.tolist(), meshes, rpy)
        self.body = self._load(
            os.path.join(folder, "part.urdf"), f'<?xml version="1.0"?>\n<robot name="part">{link}</robot>', False
        )
        self.hand = self._load(os.path.join(folder, "hand.urdf"), hand_urdf(gripper), True)
        self.servos, self.fingers = [0, 1, 2, 3], [4, 5]  # the joints in the URDF's order
        # pair friction in Bullet is the product of the bodies': part 1, pads 0.8, table 0.5
        pb.changeDynamics(table, -1, lateralFriction=MU_TABLE, physicsClientId=c)
        pb.changeDynamics(self.body, -1, lateralFriction=1.0, physicsClientId=c)
        for j in self.fingers:
            pb.changeDynamics(self.hand, j, lateralFriction=MU_PAD, physicsClientId=c)
        gear = pb.createConstraint(self.hand, 4, self.hand, 5, pb.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0], physicsClientId=c)
        pb.changeConstraint(gear, gearRatio=-1, maxForce=100, physicsClientId=c)  # the fingers move together
        self.forces = [push_xy, push_xy, push_z + 9.81 * gripper.hand_mass, 10.0]  # z carries the hand: no gravity compensation
        self.grip_force, self.closing_speed = gripper.grip_force, gripper.closing_speed
        self.target = [0.0, 0.0, PARK_Z, 0.0]
        self.state = pb.saveState(physicsClientId=c)

    def _load(self, path: str, urdf: str, fixed: bool) -> int:
        with open(path, "w") as f:
            f.write(urdf)
        return int(pb.loadURDF(path, useFixedBase=fixed, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.c))

    def _servo(self) -> None:
        pb.setJointMotorControlArray(
            self.hand, self.servos, pb.POSITION_CONTROL, targetPositions=self.target, forces=self.forces, physicsClientId=self.c
        )

    def _grip(self, closing: bool) -> None:
        v, f = (self.closing_speed if closing else -self.closing_speed), self.grip_force
        pb.setJointMotorControlArray(
            self.hand, self.fingers, pb.VELOCITY_CONTROL, targetVelocities=[v, v], forces=[f, f], physicsClientId=self.c
        )

    def reset(self, position: Array, yaw: float) -> None:
        pb.restoreState(self.state, physicsClientId=self.c)
        rot = Rotation.from_euler("z", yaw).as_matrix()
        quat = Rotation.from_matrix(rot @ self.axes).as_quat().tolist()  # x, y, z, w as Bullet's
        pb.resetBasePositionAndOrientation(self.body, (position + rot @ self.com).tolist(), quat, physicsClientId=self.c)
        pb.resetBaseVelocity(self.body, [0, 0, 0], [0, 0, 0], physicsClientId=self.c)
        self.place_hand(0.0, 0.0, PARK_Z, 0.0)

    def step(self) -> None:
        pb.stepSimulation(physicsClientId=self.c)

    def part(self) -> tuple[Array, Array, float]:
        pos, quat = pb.getBasePositionAndOrientation(self.body, physicsClientId=self.c)  # the inertial frame's
        rot = np.array(pb.getMatrixFromQuaternion(quat, physicsClientId=self.c)).reshape(3, 3) @ self.axes.T
        speed = float(np.linalg.norm(pb.getBaseVelocity(self.body, physicsClientId=self.c)[0]))
        return np.asarray(pos) - rot @ self.com, rot, speed

    def place_hand(self, x: float, y: float, z: float, yaw: float) -> None:
        for j, q in zip(self.servos + self.fingers, (x, y, z, yaw, 0.0, 0.0), strict=True):
            pb.resetJointState(self.hand, j, q, 0.0, physicsClientId=self.c)
        self.target = [x, y, z, yaw]
        self._servo()
        self._grip(closing=False)

    def move_z(self, z: float) -> None:
        self.target[2] = z
        self._servo()

    def hand_z(self) -> float:
        return float(pb.getJointState(self.hand, 2, physicsClientId=self.c)[0])

    def close(self) -> None:
        self._grip(closing=True)

    def finger_speed(self) -> float:
        return float(sum(abs(s[1]) for s in pb.getJointStates(self.hand, self.fingers, physicsClientId=self.c)))

    def touches(self) -> tuple[bool, bool, bool]:
        points = [p for p in pb.getContactPoints(bodyA=self.hand, physicsClientId=self.c) if p[8] <= 0.0]
        on_part = {p[3] for p in points if p[2] == self.body}  # the hand's links touching the part
        return 4 in on_part, 5 in on_part, bool(points)
