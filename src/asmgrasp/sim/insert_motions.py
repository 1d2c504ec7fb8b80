"""The insertion's motions of the robot and the held part (:class:`InsertionMotions`, on a
:class:`asmgrasp.sim.engine.Scene`; what a task's attempt may do: :class:`asmgrasp.tasks.base.Motions`):
work out where the robot believes the part is, carry it, lower it, push it, release it and let it
settle.

The robot believes the part sits in the hand where it lay before the grasp, relative to the hand
at the grasp pose (both known: perception and the arm's encoders), moved by an *estimate* of the
displacement: zero (task-agnostic grasping), the true displacement (an oracle), or a given one
(later GDN's). It places the hand so that the believed insertion frame meets the target. Carrying
is a rigid move of hand and part together (the part keeps its contacts in the hand; horizontal
accelerations are not simulated); then everything is physical: the part meets the fixture, the
fingers meet the fixture's walls.

Frames: world z up, the hand's pose that of its grasp point (:mod:`asmgrasp.sim.engine`). SI units.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import ConfigError
from asmgrasp.sim.engine import GEOM_FIXTURE, GEOM_GRIPPER, GEOM_PART, GEOM_TABLE, Scene
from asmgrasp.sim.finger_floor import FLOOR_TOLERANCE, finger_floor
from asmgrasp.sim.free_path import FreePath, turn_quat, turn_xy
from asmgrasp.sim.insert_config import InsertConfig
from asmgrasp.sim.results import GraspResult, InvalidTrial
from asmgrasp.sim.spiral import spiral_round
from asmgrasp.sim.wrist import YawCompliance
from asmgrasp.tasks.base import Search
from asmgrasp.types import Displacement, Pose, wrap_angle


class InvalidStep(Exception):
    """An insertion step became invalid (instability or a deep contact)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class InsertionMotions:
    """The motions of an insertion after the grasp in ``scene`` (whose scene holds the fixture);
    ``insert_config`` sets their speeds, forces and tolerances.

    What the insertion simulator reads and sets, all public: ``belief`` (where the robot believes
    the part lay before the grasp; None: where the grasp trial saw it), and each attempt's ``hit``
    (the gripper touched the fixture), ``crashed`` (the carry was put down above the fixture) and
    ``contact`` (the insertion frame at the part's first touch of the fixture), reset by
    :meth:`begin_attempt`; :meth:`save`, :meth:`restore` and :meth:`restore_force_ranges`."""

    def __init__(self, scene: Scene, insert_config: InsertConfig | None = None) -> None:
        self.scene = scene
        self.part, self.fixture = scene.part, scene.fixture
        self.insert_config = icfg = insert_config or InsertConfig()
        robot = scene.cell.robot
        for key, value, most in (
            ("insert_force", icfg.insert_force, robot.push_z),
            ("push_force", icfg.push_force, robot.push_xy),
        ):
            if value > most:
                raise ConfigError(
                    f"InsertConfig.{key} = {value} is out of range: expected at most the {robot.name}'s push, {most} N"
                )
        model, ids = scene.model, scene.ids
        self.frame = np.asarray(self.part.insertion_frame.position)
        self.frame_yaw = self.part.insertion_frame.yaw
        self.fixture_origin = np.asarray(scene.fixture_origin)
        self._z_range = model.actuator_forcerange[ids.act_z].copy()
        self._fixture_top = float(max(p.z1 for p in self.fixture.pieces)) + scene.fixture_origin[2] if self.fixture else 0.0
        self.hit = False
        self.crashed = False
        self.contact: NDArray[np.float64] | None = None
        self.belief: Pose | None = None
        self.search = Search()  # what a stalled descent does (set by the insertion simulator)
        self.searched = 0.0  # the attempt's search time, simulated s
        self.wrist: YawCompliance | None = None  # the wrist's yaw compliance while it searches (Search.turn)
        self._frame_in_hand = np.zeros(2)  # the believed mating axis in the hand's frame (x, y m), set by hand_for
        self._believed_hand = (np.zeros(3), 0.0)  # the hand pose hand_for gave (grasp point, yaw): the robot's belief
        self._carried_ctrl = np.zeros(3)  # the servos' x, y, yaw set points the carry left (the placement error in them)
        self.search_found = False  # ... and whether the part dropped during it
        self.xy_range = model.actuator_forcerange[[ids.act_x, ids.act_y]].copy()
        self._yaw_limit = (int(model.actuator_forcelimited[ids.act_yaw]), model.actuator_forcerange[ids.act_yaw].copy())
        self.path = FreePath(scene, icfg.replay_free)  # the held part's free way, replayed in later attempts

    # --- state ------------------------------------------------------------------------------------

    def save(self) -> tuple[NDArray[np.float64], int, float]:
        """The simulation's state and the trial's counters (:meth:`Scene.step_counts`)."""
        scene = self.scene
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(scene.model, spec))
        mujoco.mj_getState(scene.model, scene.data, state, spec)
        steps, penetration = scene.step_counts()
        return state, steps, penetration

    def restore(self, saved: tuple[NDArray[np.float64], int, float]) -> None:
        """Back to what :meth:`save` said, with the arm's force limits as compiled."""
        scene = self.scene
        state, steps, penetration = saved
        mujoco.mj_setState(scene.model, scene.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.path.leave()
        self.restore_force_ranges()
        mujoco.mj_forward(scene.model, scene.data)
        scene.restore_counts(steps, penetration)

    def restore_force_ranges(self) -> None:
        """The arm's force limits as compiled (lower and push change them)."""
        model, ids = self.scene.model, self.scene.ids
        model.actuator_forcerange[ids.act_z] = self._z_range
        model.actuator_forcerange[[ids.act_x, ids.act_y]] = self.xy_range
        model.actuator_forcelimited[ids.act_yaw], model.actuator_forcerange[ids.act_yaw] = self._yaw_limit

    def begin_attempt(self) -> None:
        """An attempt starts: nothing hit, crashed or touched yet."""
        self.hit = self.crashed = False
        self.contact = None
        self.searched, self.search_found = 0.0, False

    def advance(self, n: int) -> None:
        """Step the scene ``n`` steps, keeping what touched (an unstable step: :class:`InvalidStep`);
        on the held part's free way, its recorded chunk (:mod:`asmgrasp.sim.free_path`)."""
        scene = self.scene
        if self.path.replay(n, self.wrist is not None):
            return  # it touched nothing but the pads
        try:
            scene.step(n)
        except InvalidTrial as exc:  # instability or a deep contact
            raise InvalidStep(exc.reason) from None
        hit, placed = scene.touching_each(((GEOM_GRIPPER, GEOM_FIXTURE), (GEOM_PART, GEOM_FIXTURE)))
        if hit:
            self.hit = True
        if self.contact is None and placed:
            self.contact = self.true_frame()[0]
        if self.wrist is not None:
            self.wrist.step(scene, scene.config.timestep * n)
        self.path.record(n, hit or placed)

    def snapshot(self) -> dict[str, Any]:
        """The scene's state for the pictures (:meth:`Scene.snapshot`)."""
        return self.scene.snapshot()

    def first_contact(self) -> NDArray[np.float64] | None:
        """The part's true insertion frame (world) when it first touched the fixture in this attempt (None: it did not)."""
        return self.contact

    # --- where the robot believes the part is ----------------------------------------------------

    def _believed(self, g: GraspResult, est: Displacement) -> tuple[NDArray[np.float64], float]:
        """The part's believed geometric centre relative to the hand, in the hand's frame at the
        end of the hold, and its yaw relative to the hand: the initial pose relative to the hand at
        the grasp pose, moved by the estimate (in world-aligned axes, as displacements are)."""
        reached, held = g.snapshots["reached"]["hand"], g.snapshots["held"]["hand"]
        initial = self.belief or g.part_pose
        centre0 = initial.apply(np.asarray(self.part.geometric_center))
        rel = centre0 - np.asarray(reached[:3]) + est.as_array()[:3]
        psi = float(held[3])
        c, s = math.cos(-psi), math.sin(-psi)
        in_hand = np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1], rel[2]])
        yaw = initial.yaw + (float(held[3]) - float(reached[3])) + est.dtheta
        return in_hand, wrap_angle(yaw - psi)

    def believed_part_yaw(self, g: GraspResult, est: Displacement) -> float:
        """The part's yaw the robot believes after the grasp: its initial yaw turned with the hand, plus the estimate's."""
        reached, held = g.snapshots["reached"]["hand"], g.snapshots["held"]["hand"]
        return (self.belief or g.part_pose).yaw + float(held[3]) - float(reached[3]) + est.dtheta

    def believed_relative_yaw(self, g: GraspResult, est: Displacement) -> float:
        """The believed yaw of the part relative to the hand at the end of the hold."""
        return self._believed(g, est)[1]

    def hand_yaw(self, g: GraspResult) -> float:
        """The hand's yaw at the end of the grasp's hold."""
        return float(g.snapshots["held"]["hand"][3])

    def hand_for(
        self, g: GraspResult, est: Displacement, part_yaw: float, frame_goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], float]:
        """The hand pose (grasp point, yaw) that puts the believed insertion frame at
        ``frame_goal`` (world) with the part at yaw ``part_yaw``."""
        in_hand, rel_yaw = self._believed(g, est)
        offset = self.frame - np.asarray(self.part.geometric_center)  # insertion frame from the centre
        c, s = math.cos(part_yaw), math.sin(part_yaw)
        centre = frame_goal - np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1], offset[2]])
        psi = wrap_angle(part_yaw - rel_yaw)
        c, s = math.cos(psi), math.sin(psi)
        hand = centre - np.array([c * in_hand[0] - s * in_hand[1], s * in_hand[0] + c * in_hand[1], in_hand[2]])
        rel = frame_goal[:2] - hand[:2]
        self._frame_in_hand = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
        self._believed_hand = (hand.copy(), psi)
        return hand, psi

    # --- moving ---------------------------------------------------------------------------------

    def carry(self, hand: NDArray[np.float64], psi: float) -> None:
        """Move hand and held part rigidly to the hand pose (grasp point ``hand``, yaw ``psi``). If
        the part or the gripper would be inside the fixture or the table there (the belief was that
        wrong), they are put down above the fixture instead and lowered: the crash is simulated."""
        scene = self.scene
        self._place(hand, psi)
        crashed = scene.touching(GEOM_PART | GEOM_GRIPPER, GEOM_FIXTURE | GEOM_TABLE)
        self.path.begin(on=not crashed)
        if crashed:
            self.crashed = True
            lowest = float(scene.world_vertices(scene.part_pose_now())[:, 2].min())
            lowest = min(lowest, hand[2] - scene.gripper.pad_height / 2)
            up = self._fixture_top + self.insert_config.clearance - lowest
            self._place(hand + np.array([0.0, 0.0, up]), psi)
            self.lower(hand[2])
        self.advance(scene.config.chunk)

    def _place(self, hand: NDArray[np.float64], psi: float) -> None:
        d, ids = self.scene.data, self.scene.ids
        h = ids.hand_qpos
        now = self.scene.hand_pose()
        turn = wrap_angle(psi - float(now[3]))
        q = ids.part_qpos
        rel = d.qpos[q : q + 3] - now[:3]
        d.qpos[q : q + 3] = hand + np.array([*turn_xy(rel[:2], turn), rel[2]])
        d.qpos[q + 3 : q + 7] = turn_quat(turn, d.qpos[q + 3 : q + 7].copy())
        d.qpos[h : h + 4] = [hand[0], hand[1], hand[2] - 0.5, float(now[3]) + turn]
        d.qvel[:] = 0.0
        d.ctrl[ids.act_x], d.ctrl[ids.act_y], d.ctrl[ids.act_yaw] = hand[0], hand[1], float(now[3]) + turn
        d.ctrl[ids.act_z] = 0.0
        self._carried_ctrl = np.array([d.ctrl[ids.act_x], d.ctrl[ids.act_y], d.ctrl[ids.act_yaw]])
        mujoco.mj_forward(self.scene.model, d)

    def lower(self, stop_z: float, search_above: float | None = None, entrance: float | None = None) -> None:
        """Lower the hand at the descent speed, pushing down at most the insertion force, until
        the grasp point reaches ``stop_z`` or the descent stalls. ``search_above``: the hand's
        height with the part in its seat; where the descent stalls more than the search's drop
        above it, :attr:`search` (a spiral) looks for the opening, and where the part drops the
        descent goes on (compliant sideways); where that descent stalls above the seat again (the
        part tipped rather than dropped in), the spiral goes on where it was, within its budget.
        The search starts only where the part itself stopped on the fixture (the contact a wrist's
        force sensor tells): fingers that touched first have nothing to search. With the search's
        ``twist``, the hand holds its yaw with at most that torque all the way down (a compliant
        wrist: a chamfer or a pin turns the part). With a search and its ``turn``, the wrist is compliant
        in yaw about the part's own mating axis all the way down (:mod:`asmgrasp.sim.wrist`).
        ``entrance``: the hand's height with the part at its opening's top. Where the fingers land
        on the fixture above the seat (the part is let go there: a bracket in a walled jig), a
        search's descent presses at most the search's force until the part is the search's
        ``touch`` below it (a touch, as a guarded approach is: pressed harder, a part that lands on
        the fixture's top tips in the fingers), and the search ends where the hand comes down to
        where its fingers land (:mod:`asmgrasp.sim.finger_floor`): the part is then as deep as the
        hand can take it. Where they clear it, the hand presses the insertion force all the way."""
        search, model, ids = self.search, self.scene.model, self.scene.ids
        if search.on and search.turn > 0 and search_above is not None:
            self.wrist = YawCompliance(search.turn, self._frame_in_hand.copy())
        if search.twist > 0:
            model.actuator_forcelimited[ids.act_yaw] = 1
            model.actuator_forcerange[ids.act_yaw] = [-search.twist, search.twist]
        try:
            self._lower(stop_z, search_above, entrance)
        finally:
            self.wrist = None
            model.actuator_forcelimited[ids.act_yaw], model.actuator_forcerange[ids.act_yaw] = self._yaw_limit

    def _lower(self, stop_z: float, search_above: float | None, entrance: float | None = None) -> None:
        """:meth:`lower` with the wrist's yaw as it is; with a search the descent is compliant
        sideways (at most the search's ``compliance``), the first as well: a chamfer centres the part."""
        scene, search = self.scene, self.search
        ids = scene.ids
        searching = search_above is not None and search.on
        spiral: list[float] = []  # the search's centre (x, y), its angle and time so far: kept between its rounds
        # a light touch where the fingers land on the fixture above the seat: the part is let go there, and must not tip
        gentle = searching and entrance is not None and search.touch > 0 and self.finger_floor() > search_above + search.drop  # type: ignore[operator]
        while True:
            if searching:
                lateral = search.compliance
                scene.model.actuator_forcerange[[ids.act_x, ids.act_y]] = [[-lateral, lateral]] * 2
            self._descend(stop_z, entrance - search.touch if gentle else None)  # type: ignore[operator]
            scene.model.actuator_forcerange[[ids.act_x, ids.act_y]] = self.xy_range
            if not searching:
                return
            floor = self.finger_floor()
            if not self._stopped_above(max(search_above + search.drop, floor + 2 * FLOOR_TOLERANCE)):  # type: ignore[operator]
                return
            if not spiral_round(self, search, spiral, floor):
                return

    def _stopped_above(self, z: float) -> bool:
        """Whether the descent stopped with the hand above ``z`` and the part itself on the fixture
        (a wrist's force sensor's contact), the fingers clear of it."""
        scene = self.scene
        on_it = scene.touching(GEOM_PART, GEOM_FIXTURE) and not scene.touching(GEOM_GRIPPER, GEOM_FIXTURE)
        return bool(on_it and self.hand_z() > z)

    def hand_z(self) -> float:
        """The hand's height (m, world): the robot reads it, registered to the fixture (the carry's
        height error moves where a descent starts, not what the robot reads)."""
        return self.scene.hand_height()

    def finger_floor(self) -> float:
        """Where the hand's fingers land on the fixture (:func:`asmgrasp.sim.finger_floor.finger_floor`)
        at the pose the robot believes it commanded: ``hand_for``'s, moved as the servos have been since the carry."""
        d, ids = self.scene.data, self.scene.ids
        moved = np.array([d.ctrl[ids.act_x], d.ctrl[ids.act_y], d.ctrl[ids.act_yaw]]) - self._carried_ctrl
        hand, psi = self._believed_hand
        return finger_floor(self.scene, (hand[:2] + moved[:2], psi + float(moved[2])))

    def _descend(self, stop_z: float, light_above: float | None = None) -> None:
        """:meth:`lower` without the search; above ``light_above`` (None: nowhere) pressing at most the search's force."""
        scene, icfg = self.scene, self.insert_config
        cfg, d, ids = scene.config, scene.data, scene.ids
        push = scene.cell.robot.push_z
        scene.model.actuator_forcerange[ids.act_z] = [-icfg.insert_force, push]  # lift any part, push gently
        d.ctrl[ids.act_z] = -icfg.descent_speed
        slow = 0
        limit = int(1.5 * (scene.hand_height() - stop_z) / (icfg.descent_speed * cfg.timestep * cfg.chunk)) + 20
        for _ in range(max(limit, 20)):
            if light_above is not None:
                light = self.hand_z() > light_above
                scene.model.actuator_forcerange[ids.act_z] = [-(self.search.force if light else icfg.insert_force), push]
            self.advance(cfg.chunk)
            if self.hand_z() <= stop_z:
                break
            slow = slow + 1 if abs(d.qvel[ids.hand_dof + 2]) < icfg.stall_speed else 0
            if slow >= icfg.stall_checks:
                break
        d.ctrl[ids.act_z] = 0.0
        self.advance(cfg.chunk)

    def push(self, direction: NDArray[np.float64], distance: float) -> None:
        """Move the hand ``distance`` along the horizontal ``direction`` at the push speed, pushing at
        most the push force (a guarded move), then hold a moment."""
        scene, icfg = self.scene, self.insert_config
        cfg, d, ids = scene.config, scene.data, scene.ids
        scene.model.actuator_forcerange[[ids.act_x, ids.act_y]] = [[-icfg.push_force, icfg.push_force]] * 2
        start = np.array([d.ctrl[ids.act_x], d.ctrl[ids.act_y]])
        chunks = max(1, round(distance / (icfg.push_speed * cfg.timestep * cfg.chunk)))
        for k in range(1, chunks + 1):
            goal = start + direction * distance * k / chunks
            d.ctrl[ids.act_x], d.ctrl[ids.act_y] = goal
            self.advance(cfg.chunk)
        self.advance(round(0.05 / cfg.timestep))

    def release(self) -> None:
        """Open the fingers, raise the hand, let the part settle."""
        scene, icfg = self.scene, self.insert_config
        cfg, d, ids = scene.config, scene.data, scene.ids
        self.path.leave()  # the hand's rise may be set, not simulated
        scene.model.actuator_forcerange[ids.act_z] = self._z_range
        d.ctrl[ids.act_grip] = -scene.gripper.grip_force
        if icfg.until_still:
            self._advance_until(lambda: not scene.touching(GEOM_GRIPPER, GEOM_PART), icfg.release, icfg.release_min)
        else:
            self.advance(round(icfg.release / cfg.timestep))
        settle = icfg.settle
        if icfg.retreat > 0:
            retreat_s = icfg.retreat / icfg.retreat_speed
            if icfg.until_still and icfg.lift_off and scene.lift_hand_if_clear(icfg.retreat):
                settle += retreat_s  # the rise touched nothing and was not simulated: the part settles on
            else:
                d.ctrl[ids.act_z] = icfg.retreat_speed
                self.advance(round(retreat_s / cfg.timestep))
                d.ctrl[ids.act_z] = 0.0
        if icfg.until_still:
            self._advance_until(self._part_still, settle)
        else:
            self.advance(round(icfg.settle / cfg.timestep))

    def _advance_until(self, done: Callable[[], bool], most: float, least: float = 0.0) -> None:
        """Advance at most ``most`` s, ending early once ``done()`` held at ``still_checks`` checks
        in a row after at least ``least`` s."""
        cfg, icfg = self.scene.config, self.insert_config
        dt = cfg.timestep * cfg.chunk
        chunks, first = round(most / dt), round(least / dt)
        row = 0
        for k in range(chunks):
            self.advance(cfg.chunk)
            row = row + 1 if k + 1 >= first and done() else 0
            if row >= icfg.still_checks:
                return

    def _part_still(self) -> bool:
        dof, icfg = self.scene.ids.part_dof, self.insert_config
        v = self.scene.data.qvel[dof : dof + 6]
        return float(np.linalg.norm(v[:3])) < icfg.still_speed and float(np.linalg.norm(v[3:])) < icfg.still_spin

    # --- the part now ------------------------------------------------------------------------------

    def true_frame(self) -> tuple[NDArray[np.float64], float]:
        """The part's true insertion frame position (world) and the part's tilt."""
        pose = self.part_pose()
        tilt = math.acos(float(np.clip(pose.rotation_matrix()[2, 2], -1.0, 1.0)))
        return pose.apply(self.frame), tilt

    def part_pose(self) -> Pose:
        """The part's true pose (world)."""
        return self.scene.part_pose_now()
