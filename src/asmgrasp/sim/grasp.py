"""The hand's motions of a grasp (:class:`Hand`, on a :class:`asmgrasp.sim.engine.Scene`): reach the
grasp pose, close, lift and hold.

Reaching: with the pre-shape (a robot opens its hand to the part's width before it descends;
Franka Hand: ``move(width)``) a hand whose pads and fingers can pass beside the part is placed at
the grasp pose in free space, opened a margin wider than the part under its pads
(:class:`asmgrasp.sim.footprint.Footprint`); otherwise it opens fully and descends at a set speed
from above the part to the grasp height or the first contact (a guarded move). Closing: with the
grip force until the fingers stop. Lifting: on a trapezoidal speed profile, then holding.

Frames as in :mod:`asmgrasp.sim.engine`: world z up, the hand's pose that of its grasp point; the
closing axis is the hand's y axis. SI units.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from asmgrasp.sim.engine import GEOM_GRIPPER, GEOM_LEFT, GEOM_PART, GEOM_RIGHT, GEOM_TABLE, Scene
from asmgrasp.sim.footprint import Z_TOLERANCE, Footprint
from asmgrasp.types import Pose

#: The deepest a pad sinks into a top it lands on (at the descent speed and the arm's force), m.
_REST_DEPTH = 0.002

#: How far short of the part the fingers are moved in over free space before a close (m), and how
#: far from the vertical the part's z axis may be for its footprint to tell (rad).
FREE_CLOSE_MARGIN = 0.0015
FLAT_TILT_FREE = math.radians(2.0)
#: The fastest any point of the part may move for it to count as at rest there (m/s): a settled
#: part rocks on the table's soft contact at a few hundredths of a radian per second.
FREE_CLOSE_SPEED = 0.005


def _trapezoid(distance: float, speed: float, accel: float, dt: float) -> list[tuple[float, int]]:
    """(speed, intervals of dt) segments that cover ``distance``: ramp up, cruise, ramp down."""
    ramp = max(1, round(speed / accel / dt))
    ramp_speeds = [speed * (k + 0.5) / ramp for k in range(ramp)]
    covered = 2 * sum(ramp_speeds) * dt
    cruise = max(0, round((distance - covered) / (speed * dt)))
    return [(v, 1) for v in ramp_speeds] + [(speed, cruise)] + [(v, 1) for v in reversed(ramp_speeds)]


class Hand:
    """The hand's grasp motions in ``scene`` (what the grasp trial does with the hand: :meth:`reach`,
    :meth:`close`, :meth:`lift_and_hold`); the part's footprint is worked out once for the
    pre-shape."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.footprint = Footprint(scene.part, scene.gripper)
        self._geom_top = np.full(scene.model.ngeom, -np.inf)  # a part piece's top (part frame), by geom id
        self._geom_top[scene.ids.part_geoms] = self.footprint.piece_top
        self.skipped = 0  # closes whose free travel was skipped (:meth:`_skip_free_travel`)
        self._reach = float(np.linalg.norm(scene.vertices, axis=1).max())  # the part's farthest point from its frame, m

    def free_opening(self, pose: Pose, x: float, y: float, pad_bottom: float, axis_yaw: float, within: float = math.inf) -> float:
        """Half an opening (m) whose pads' path is free of the part: the farthest point of the part's
        footprint within the pads' sweep (:meth:`Footprint.farthest`) plus the pre-shape's margin,
        for a grasp at (x, y) with closing axis ``axis_yaw`` on the part at ``pose``. Not clamped to
        the stroke: larger than the stroke means the pads cannot pass beside the part."""
        return self.footprint.farthest(pose, x, y, pad_bottom, axis_yaw, within) + self.scene.config.preshape_margin

    def landing(self, pose: Pose, x: float, y: float, axis_yaw: float) -> float:
        """The highest the pads' bottom can be when the fully open hand, descending at (x, y), first
        touches the part (m, world; -inf when nothing is below it; :meth:`Footprint.landing`)."""
        return self.footprint.landing(pose, x, y, axis_yaw)

    def reach(self, pose: Pose, x: float, y: float, z: float, axis_yaw: float) -> None:
        """Bring the hand to the grasp pose (grasp point x, y, z, m, world; closing axis
        ``axis_yaw``, rad) on the part at ``pose``, opened for the close (see the module docstring)."""
        scene = self.scene
        cfg, ids, d = scene.config, scene.ids, scene.data
        g = scene.gripper
        hand_yaw = axis_yaw - math.pi / 2  # the hand's y axis is the closing axis
        part_top = float(np.max(scene.world_vertices(pose)[:, 2]))
        # Pre-shape: if the pads and fingers can pass beside the part, the hand moves to the grasp
        # pose in free space, touching nothing, so it is placed there and the close starts a margin
        # away from the part; otherwise the hand opens fully, descends at a set speed from above the
        # part and stops at first contact, as without a pre-shape.
        half = self.free_opening(pose, x, y, z - g.pad_height / 2 - Z_TOLERANCE, axis_yaw)
        free = cfg.preshape and half <= g.stroke and part_top < z + g.palm_bottom - cfg.approach_clearance
        if free:
            self._set_hand(x, y, z, hand_yaw)
            self._open_to(half)
        else:
            z_start = max(part_top + g.pad_height / 2 + cfg.approach_clearance, z)
            if cfg.preshape:  # nothing is touched above the landing height: start a clearance above it
                z_start = min(z_start, max(z, self.landing(pose, x, y, axis_yaw) + g.pad_height / 2 + cfg.approach_clearance))
            self._set_hand(x, y, z_start, hand_yaw)
            self._open_to(g.stroke)
            self._descend(z)
            if cfg.preshape:
                self._close_over_rest(axis_yaw)
        d.ctrl[ids.act_z] = 0.0
        scene.step(cfg.chunk)

    def _descend(self, z: float) -> None:
        """Descend at a set speed; stop at the grasp height ``z``, or at first contact (checked every
        step: a guarded move)."""
        scene = self.scene
        cfg, ids, d = scene.config, scene.ids, scene.data
        d.ctrl[ids.act_z] = -cfg.descent_speed
        step_drop = cfg.descent_speed * cfg.timestep
        for _ in range(int((scene.hand_height() - z) / step_drop) + 2):
            if scene.hand_height() - z <= step_drop:
                break
            scene.step(1)
            if scene.touching(GEOM_GRIPPER, GEOM_PART | GEOM_TABLE):
                break
        d.ctrl[ids.act_z] = 0.0

    def _close_over_rest(self, axis_yaw: float) -> None:
        """After a descent that stopped on the part, move the fingers in over what lies below them up
        to a margin away from the part above them (a fast close in free space). The pads rest on the
        top of the highest piece they touch that reaches at most ``_REST_DEPTH`` above their bottom
        (contact depth); pieces above that top (by ``Z_TOLERANCE``) are in their way. Resting on a
        top, the pads press on it with almost no force, so sliding over it moves nothing."""
        scene = self.scene
        d, ids = scene.data, scene.ids
        h = scene.hand_pose()
        pose = scene.part_pose_now()
        bottom = h[2] - scene.gripper.pad_height / 2
        rest = bottom
        n = d.ncon
        if n:
            kind = np.asarray(scene.kinds)
            g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
            pads = GEOM_LEFT | GEOM_RIGHT
            touched = np.concatenate([g2[(kind[g1] & pads) != 0], g1[(kind[g2] & pads) != 0]])
            touched = touched[(kind[touched] & GEOM_PART) != 0]
            if touched.size:
                tops = self._geom_top[touched] + pose.position[2]
                tops = tops[tops <= bottom + _REST_DEPTH]
                if tops.size:
                    rest = max(rest, float(tops.max()))
        f = ids.finger_qpos
        now = scene.gripper.stroke - max(d.qpos[f[0]], d.qpos[f[1]])
        # what stands outside the pads cannot be in their way; a piece reaching from between them
        # to beyond them counts up to where they stand
        half = self.free_opening(pose, h[0], h[1], rest + Z_TOLERANCE, axis_yaw, within=now + Z_TOLERANCE)
        if half < now:
            self._open_to(half)

    def _open_to(self, half: float) -> None:
        """Open the fingers to ``half`` the opening: the joints' outer limit moves in, so the opening
        force holds them there as it holds them at the full stroke."""
        m, d = self.scene.model, self.scene.data
        travel = self.scene.gripper.stroke - half
        for j in self.scene.finger_joints:
            m.jnt_range[j, 0] = travel
            d.qpos[m.jnt_qposadr[j]] = travel
            d.qvel[m.jnt_dofadr[j]] = 0.0
        mujoco.mj_forward(m, d)

    def _set_hand(self, x: float, y: float, z: float, yaw: float) -> None:
        """Put the hand at rest with its grasp point at (x, y, z) (m, world) and yaw ``yaw`` (rad)."""
        d, ids = self.scene.data, self.scene.ids
        h = ids.hand_qpos
        d.qpos[h : h + 4] = [x, y, z - 0.5, yaw]
        d.qvel[ids.hand_dof : ids.hand_dof + 4] = 0.0
        d.ctrl[ids.act_x], d.ctrl[ids.act_y], d.ctrl[ids.act_yaw] = x, y, yaw
        d.ctrl[ids.act_z] = 0.0
        mujoco.mj_forward(self.scene.model, d)

    def close(self) -> None:
        """Close with the set force until the fingers stop (or ``close_max`` ran out)."""
        scene = self.scene
        cfg, ids, d = scene.config, scene.ids, scene.data
        # the pre-shape's end stop goes, so a part that wedges the fingers apart can open them as far
        # as the stroke (the drive is backdrivable)
        if cfg.skip_free_close:
            self._skip_free_travel()
        for j in scene.finger_joints:
            scene.model.jnt_range[j, 0] = 0.0
        d.ctrl[ids.act_grip] = scene.gripper.grip_force
        f = ids.finger_dof
        still = 0
        for _ in range(int(cfg.close_max / (cfg.timestep * cfg.chunk))):
            scene.step(cfg.chunk)
            still = still + 1 if abs(d.qvel[f[0]]) + abs(d.qvel[f[1]]) < 2e-3 else 0
            if still >= cfg.still_checks:
                break

    def _skip_free_travel(self) -> None:
        """Fingers about to close through free space are moved in to ``FREE_CLOSE_MARGIN`` short of
        where they first touch the part (the footprint's farthest point between them), as the
        pre-shape places them: when nothing of the hand touches the part, the part is at rest (its
        points slower than ``FREE_CLOSE_SPEED``) and lies flat (its z axis within ``FLAT_TILT_FREE``
        of the vertical), simulating that travel changes nothing but the clock. The fingers reach
        their closing speed within a millimetre (their drive's time constant is about a
        millisecond), so they meet the part as fast as they would have. Where the moved fingers
        would touch the part, they stay where they were."""
        scene = self.scene
        d, ids, g = scene.data, scene.ids, scene.gripper
        dof = ids.part_dof
        speed = float(np.linalg.norm(d.qvel[dof : dof + 3])) + float(np.linalg.norm(d.qvel[dof + 3 : dof + 6])) * self._reach
        if speed > FREE_CLOSE_SPEED or scene.touching(GEOM_GRIPPER, GEOM_PART):
            return
        pose = scene.part_pose_now()
        if pose.rotation_matrix()[2, 2] < math.cos(FLAT_TILT_FREE):
            return
        h = scene.hand_pose()
        f = ids.finger_qpos
        now = g.stroke - max(d.qpos[f[0]], d.qpos[f[1]])
        pad_bottom = h[2] - g.pad_height / 2 - Z_TOLERANCE
        first = self.footprint.farthest(pose, h[0], h[1], pad_bottom, h[3] + math.pi / 2, within=now + Z_TOLERANCE)
        half = first + FREE_CLOSE_MARGIN
        if half >= now - FREE_CLOSE_MARGIN:
            return
        before = d.qpos[[f[0], f[1]]].copy()
        self._open_to(half)  # its end stop goes with the close
        if scene.touching(GEOM_GRIPPER, GEOM_PART):
            d.qpos[[f[0], f[1]]] = before
            mujoco.mj_forward(scene.model, d)
        else:
            self.skipped += 1

    def lift_and_hold(self) -> None:
        """Lift on a trapezoidal speed profile, then hold. Skipped when the fingers closed on
        nothing (a part not held by both fingers cannot be lifted), and ended once neither finger
        has touched the part for ``drop_checks`` checks (it fell: it cannot be lifted any more, and
        the displacement of a dropped part is where it was then)."""
        scene = self.scene
        cfg, ids, d = scene.config, scene.ids, scene.data
        profile = _trapezoid(cfg.lift_height, cfg.lift_speed, cfg.lift_accel, cfg.timestep * cfg.chunk)
        profile.append((0.0, max(1, round(cfg.hold / (cfg.timestep * cfg.chunk)))))
        loose = 0
        for speed, chunks in profile:
            d.ctrl[ids.act_z] = speed
            for _ in range(chunks):
                scene.step(cfg.chunk)
                loose = 0 if scene.touching(GEOM_LEFT | GEOM_RIGHT, GEOM_PART) else loose + 1
                if loose >= cfg.drop_checks:
                    d.ctrl[ids.act_z] = 0.0
                    return
        d.ctrl[ids.act_z] = 0.0
