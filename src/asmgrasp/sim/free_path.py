"""The held part's way through free space, simulated once per held state and replayed for every
later attempt of the same insertion (:class:`FreePath`).

Every attempt of an ordinal task (a gear over Peg #1 to #6, a shape into Slot #1 to #4) starts from
the same held state: the carry puts hand and part, at rest, at the attempt's pose, and the same
commands lower them. Until the part or the hand touches the fixture or the table, nothing in the
scene tells one attempt's pose from another's: gravity is vertical, the hand's servos are the same
in x and y, and the only contacts are the pads' on the part. So the motion is the same in the frame
of the placed hand, for every placement (moved and turned about the vertical). It is simulated in
the first attempt, chunk by chunk, in that frame, and the later attempts take its chunks, moved
and turned to their own placement, up to the first chunk at which their part or hand would touch
something else: from the chunk before it, they are simulated. The checks between chunks are the
insertion's own (:meth:`asmgrasp.sim.insert_motions.InsertionMotions.advance` checks at the end of
every chunk what touched).

What a chunk's replay costs is the kinematics and the collision test at its end; a chunk's
simulation is its steps. What it changes: the last bits (MuJoCo's contact generation is not
exactly invariant to a turn in floating point), so a replayed attempt is the simulated one's
physics, not its digits (docs/speed.md: the paired check of outcomes).

The path is left (and the attempt simulated from there on) as soon as a chunk's commands differ
from the recorded chunk's (the servos' set points in the placed hand's frame, their force limits,
the chunk's length), a servo pushing sideways saturates (its limit is a box in x and y, not turned
with the hand), or the wrist is compliant (:mod:`asmgrasp.sim.wrist`). A new trial, or a held
state other than the recorded one, starts a new recording.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.sim.engine import GEOM_GRIPPER, GEOM_PART, GEOM_TABLE, Scene
from asmgrasp.sim.scene import FIXTURE, PIECES

#: Two starts within this (m, rad and their velocities) are the same held state.
SAME_START = 1e-9
#: The relative margin below a sideways servo's force limit within which it counts as saturated.
SATURATED = 1e-6


@dataclass(frozen=True)
class _Chunk:
    """One recorded chunk: the commands it ran under and the state at its end, both in the placed
    hand's frame, and its time since the placement (s)."""

    commands: tuple[float, ...]
    qpos: NDArray[np.float64]
    qvel: NDArray[np.float64]
    warm: NDArray[np.float64]
    elapsed: float
    depth: float  # the deepest contact at its end (the pads' on the part), m


class FreePath:
    """The free way of the held part in ``scene`` (see the module docstring; ``enabled`` False:
    nothing is recorded or replayed). ``replayed`` and ``simulated`` count the chunks taken each
    way since the simulator was built."""

    def __init__(self, scene: Scene, enabled: bool = True) -> None:
        self.scene = scene
        self.enabled = enabled
        ids = scene.ids
        self._hand, self._part = ids.hand_qpos, ids.part_qpos
        self._hand_dof, self._part_dof = ids.hand_dof, ids.part_dof
        self._acts = np.array([ids.act_x, ids.act_y, ids.act_z, ids.act_yaw, ids.act_grip])
        self._chunks: list[_Chunk] = []
        self._start: NDArray[np.float64] | None = None
        self._trial = -1
        self._index: int | None = None  # this attempt's place on the path; None: off it
        self._origin = np.zeros(4)  # the placed hand's x, y, z joint and yaw (world)
        self._set_turns()
        self._time0 = 0.0
        self._saved = np.empty(mujoco.mj_stateSize(scene.model, mujoco.mjtState.mjSTATE_INTEGRATION))
        # the collision masks of the check: the part's pieces and the hand meet the fixture and the
        # table only (their contacts with each other are the recorded ones)
        model = scene.model
        self._affinity = model.geom_conaffinity.copy()
        self._check_affinity = self._affinity.copy()
        self._check_affinity[ids.part_geoms] = FIXTURE
        self._check_affinity[ids.gripper_geoms] &= ~PIECES
        self.replayed = 0
        self.simulated = 0
        self.wanted = True  # False: no later attempt would replay it (a one-target task), so nothing is recorded

    # --- an attempt ---------------------------------------------------------------------------

    def begin(self, on: bool) -> None:
        """The carry has just placed hand and part at rest (``on``: on a way the path may hold;
        False: an attempt that leaves it from the start, as a crashed carry)."""
        self._index = None
        d, h = self.scene.data, self._hand
        self._origin = d.qpos[h : h + 4].copy()
        self._set_turns()
        self._time0 = float(d.time)
        if not on or not self.enabled or not self.wanted:
            return
        start = np.concatenate([self._canonical_qpos(d.qpos), self._model_state()])
        trial = self.scene.trials
        same = self._start is not None and trial == self._trial and float(np.abs(start - self._start).max()) <= SAME_START
        if not same:
            self._chunks, self._start, self._trial = [], start, trial
        self._index = 0

    def leave(self) -> None:
        """The attempt leaves the path (what follows is simulated and not recorded)."""
        self._index = None

    def replay(self, n: int, wrist: bool) -> bool:
        """Take the next ``n`` steps from the recording if they are on it and touch nothing but the
        pads (the state at their end set, the counters moved on); whether it did. ``wrist``: a
        compliant wrist acts between the steps (never replayed)."""
        k = self._index
        if k is None or k >= len(self._chunks):
            return False
        chunk = self._chunks[k]
        if wrist or chunk.commands != self._commands(n):
            self._index = None
            return False
        scene = self.scene
        m, d = scene.model, scene.data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_getState(m, d, self._saved, spec)
        self._place(chunk)
        mujoco.mj_kinematics(m, d)
        m.geom_conaffinity[:] = self._check_affinity
        mujoco.mj_collision(m, d)
        m.geom_conaffinity[:] = self._affinity
        if d.ncon:  # the part or the hand would touch the fixture or the table: simulated from the chunk before
            mujoco.mj_setState(m, d, self._saved, spec)  # the step that follows computes the rest
            self._index = None
            return False
        scene.partial_contacts = True
        scene.steps += n
        scene.penetration = max(scene.penetration, chunk.depth)
        self._index = k + 1
        self.replayed += 1
        return True

    def record(self, n: int, touched: bool) -> None:
        """After ``n`` simulated steps (``touched``: the part or the hand touched the fixture or the
        table at their end): extend the recording if this attempt is at its end, else leave it."""
        self.simulated += 1
        k = self._index
        if k is None:
            return
        d, ids = self.scene.data, self.scene.ids
        model = self.scene.model
        if touched or k != len(self._chunks) or self.scene.touching(GEOM_PART | GEOM_GRIPPER, GEOM_TABLE):
            self._index = None
            return
        for a in (ids.act_x, ids.act_y, ids.act_yaw):  # a saturated sideways servo's limit does not turn with the hand
            most = (1 - SATURATED) * float(np.abs(model.actuator_forcerange[a]).min())
            if model.actuator_forcelimited[a] and abs(d.actuator_force[a]) >= most:
                self._index = None
                return
        qvel, warm = self._canonical_velocity(d.qvel), self._canonical_velocity(d.qacc_warmstart)
        commands = self._commands(n)
        depth = -min(d.contact.dist[: d.ncon].tolist()) if d.ncon else 0.0
        self._chunks.append(_Chunk(commands, self._canonical_qpos(d.qpos), qvel, warm, float(d.time) - self._time0, depth))
        self._index = k + 1

    # --- frames -------------------------------------------------------------------------------
    # The turns into and out of the placed hand's frame are :func:`turn_xy`'s and :func:`turn_quat`'s,
    # written out on the few coordinates they move with the placement's cosines and sines worked
    # out once (:meth:`_set_turns`): the same numbers, in a tenth of the time.

    def _set_turns(self) -> None:
        """The cosines and sines (and the quaternions) of the turns by the placed hand's yaw (out of
        its frame) and by minus it (into it)."""
        yaw = float(self._origin[3])
        self._out, self._in = (math.cos(yaw), math.sin(yaw)), (math.cos(-yaw), math.sin(-yaw))
        self._quat_out = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        self._quat_in = np.array([math.cos(-yaw / 2), 0.0, 0.0, math.sin(-yaw / 2)])

    def _commands(self, n: int) -> tuple[float, ...]:
        """The chunk's commands in the placed hand's frame: the servos' set points (x, y, yaw
        relative to the placement; z velocity; grip force), their force limits and the chunk's length."""
        d, model, o = self.scene.data, self.scene.model, self._origin
        ctrl = d.ctrl[self._acts].tolist()
        c, s = self._in
        x, y = ctrl[0] - o[0], ctrl[1] - o[1]
        ctrl[0], ctrl[1] = float(c * x - s * y), float(s * x + c * y)
        ctrl[3] = float(ctrl[3] - o[3])
        limits = model.actuator_forcerange[self._acts].ravel().tolist()
        limited = [float(v) for v in model.actuator_forcelimited[self._acts].tolist()]
        return (*ctrl, *limits, *limited, float(n))

    def _model_state(self) -> NDArray[np.float64]:
        """What of the model the trial draws (the part's mass, the pads' and the table's friction)."""
        m, ids = self.scene.model, self.scene.ids
        return np.array([m.body_mass[ids.part_body], m.geom_friction[ids.part_geoms[0], 0], m.geom_friction[ids.proxy_geom, 0]])

    def _canonical_qpos(self, qpos: NDArray[np.float64]) -> NDArray[np.float64]:
        q = qpos.copy()
        o, c, s = self._origin, *self._in
        for i in (self._hand, self._part):
            x, y = q[i] - o[0], q[i + 1] - o[1]
            q[i], q[i + 1] = c * x - s * y, s * x + c * y
            q[i + 2] -= o[2]
        q[self._hand + 3] -= o[3]
        p = self._part
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, self._quat_in, q[p + 3 : p + 7].copy())
        q[p + 3 : p + 7] = quat
        return q

    def _canonical_velocity(self, v: NDArray[np.float64], sign: float = -1.0) -> NDArray[np.float64]:
        """Velocities (or accelerations) turned into (``sign`` -1) or out of (+1) the placed hand's
        frame: the hand's and the part's linear x, y (world); the free joint's angular part is in
        the part's own frame, and z and the yaw rate do not turn."""
        out = v.copy()
        self._turn_velocity(out, self._in if sign < 0 else self._out)
        return out

    def _turn_velocity(self, v: NDArray[np.float64], turn: tuple[float, float]) -> None:
        """Turn ``v``'s hand and part linear x, y in place by (cos, sin) ``turn``."""
        c, s = turn
        for i in (self._hand_dof, self._part_dof):
            x, y = v[i], v[i + 1]
            v[i], v[i + 1] = c * x - s * y, s * x + c * y

    def _place(self, chunk: _Chunk) -> None:
        """Set the scene to ``chunk``'s end state, moved and turned to this attempt's placement."""
        d, o, p = self.scene.data, self._origin, self._part
        c, s = self._out
        q = d.qpos
        q[:] = chunk.qpos
        for i in (self._hand, p):
            x, y = q[i], q[i + 1]
            q[i], q[i + 1] = c * x - s * y + o[0], s * x + c * y + o[1]
            q[i + 2] += o[2]
        q[self._hand + 3] += o[3]
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, self._quat_out, chunk.qpos[p + 3 : p + 7].copy())
        q[p + 3 : p + 7] = quat
        d.qvel[:] = chunk.qvel
        self._turn_velocity(d.qvel, self._out)
        d.qacc_warmstart[:] = chunk.warm
        self._turn_velocity(d.qacc_warmstart, self._out)
        d.time = self._time0 + chunk.elapsed


def turn_xy(xy: NDArray[np.float64], angle: float) -> NDArray[np.float64]:
    """The horizontal vector ``xy`` turned by ``angle`` (rad) about the vertical."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * xy[0] - s * xy[1], s * xy[0] + c * xy[1]])


def turn_quat(angle: float, quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """``quat`` turned by ``angle`` about the world's vertical (the turn applied first in the world)."""
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.array([math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)]), np.asarray(quat, dtype=np.float64))
    return out
