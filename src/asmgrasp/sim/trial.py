"""One grasp trial (:class:`GraspSimulator`): place, settle, image, descend, close, lift, hold,
measure (paper section 3.3.2).

The trial's unknowns are drawn from its seed through a noise model; the part is dropped at a random
planar pose, settles and is imaged; the hand executes the grasp with the drawn execution error
(:mod:`asmgrasp.sim.grasp`) and the part's displacement in the hand is measured. Frames and the
result's quantities: :mod:`asmgrasp.sim.results`; the settings: :mod:`asmgrasp.sim.config`.

The simulator is made of parts it has, not a class it extends: its :class:`~asmgrasp.sim.engine.Scene`
(``scene``: the compiled model stepped with its checks) and its :class:`~asmgrasp.sim.grasp.Hand`
(``hand``: the hand's motions in that scene); the insertion simulator has a grasp simulator.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Cell
from asmgrasp.config import is_integer_in
from asmgrasp.errors import InputError
from asmgrasp.parts.fixtures import Fixture
from asmgrasp.parts.part import Part
from asmgrasp.sim.config import SimConfig as SimConfig  # where it was
from asmgrasp.sim.depth import PlaneDepthCamera
from asmgrasp.sim.engine import GEOM_LEFT, GEOM_PART, GEOM_RIGHT, Scene
from asmgrasp.sim.grasp import Hand
from asmgrasp.sim.noise import NoiseModel, get_noise_model
from asmgrasp.sim.results import GraspResult, InvalidTrial, TrialState
from asmgrasp.sim.sampling import sample_grasps as sample_grasps  # where it was
from asmgrasp.sim.sensors import SENSOR_STREAM, get_sensor
from asmgrasp.types import Displacement, Grasp, Pose, wrap_angle

#: Grasps farther than this from the part's geometric centre are refused (m).
MAX_GRASP_OFFSET = 0.5


#: How far (m) below the part's bottom a grasp's centre may be asked for: the table is there.
BELOW_BOTTOM = 0.001


def check_reachable(part: Part, grasp: Grasp) -> None:
    """Refuse a grasp whose centre is below the part's bottom, inside the table: no hand goes there
    (the fingertips stop above the table, so it would be a different grasp, reported as this one).
    A grasp above or beside the part is reachable: it closes on nothing and lifts nothing."""
    bottom = float(part.bbox[0][2]) - float(part.geometric_center[2])
    if grasp.gz < bottom - BELOW_BOTTOM:
        raise InputError(
            f"grasp GZ {grasp.gz:.4g} m is {1e3 * (bottom - grasp.gz):.1f} mm below the part's bottom, inside the table; "
            f"expected GZ >= {bottom:.4g} m (the part's bottom, from its geometric centre)"
        )


def _noise_model(noise: NoiseModel | str, cell: Cell) -> NoiseModel:
    if isinstance(noise, str):
        return get_noise_model(noise, cell)
    if isinstance(noise, NoiseModel):
        return noise
    raise InputError(f"noise must be a noise model or its name, got {type(noise).__name__}")


class GraspSimulator:
    """Runs grasp trials on one part in one cell (default: :data:`asmgrasp.cell.DEFAULT_CELL`);
    the model is compiled once and reset for every trial. The noise model ``"default"`` is the
    cell's unknowns (:meth:`asmgrasp.cell.Cell.noise`).

    It has a ``scene`` (:class:`~asmgrasp.sim.engine.Scene`) and a ``hand``
    (:class:`~asmgrasp.sim.grasp.Hand`), and shows what callers read of them under the names they
    had (``part``, ``config``, ``fixture``, ``cell``, ``gripper``, ``model``, ``data``, ``ids``,
    ``camera``, ``compile_s``; the scene's queries and the hand's ``free_opening`` and ``landing``)."""

    def __init__(
        self, part: Part, config: SimConfig | None = None, fixture: Fixture | None = None, cell: Cell | str | None = None
    ) -> None:
        self.scene = scene = Scene(part, config, fixture, cell)
        self.hand = hand = Hand(scene)
        # the scene's and the hand's, under the names callers know
        self.part, self.config, self.fixture, self.cell = part, scene.config, fixture, scene.cell
        self.gripper, self.model, self.data, self.ids = scene.gripper, scene.model, scene.data, scene.ids
        self.camera, self.compile_s = scene.camera, scene.compile_s
        self.step, self.step_counts, self.restore_counts = scene.step, scene.step_counts, scene.restore_counts
        self.touching, self.hand_pose, self.part_pose_now = scene.touching, scene.hand_pose, scene.part_pose_now
        self.world_vertices, self.snapshot = scene.world_vertices, scene.snapshot
        self.free_opening, self.landing = hand.free_opening, hand.landing
        self.kept: list[GraspSimulator] = []  # the replicas built so far (:meth:`replicas`)

    def replica(self) -> GraspSimulator:
        """A simulator of the same part, settings and cell (its own model and data): one more
        worker for trials in parallel, which gives every trial the results this one would."""
        return GraspSimulator(self.part, self.config, self.fixture, self.cell)

    def replicas(self, n: int) -> list[GraspSimulator]:
        """This simulator and ``n - 1`` replicas, built once and kept (a verification's workers)."""
        while len(self.kept) < n - 1:
            self.kept.append(self.replica())
        return [self, *self.kept[: n - 1]]

    # --- probes ---------------------------------------------------------------------------------

    def slip_torque(
        self, grasp: Grasp, seed: int, noise: NoiseModel | str = "exact", max_torque: float = 0.5, ramp_s: float = 5.0
    ) -> float | None:
        """The torque (N m) about the closing axis at which a held part starts to turn between the
        pads: a trial is run, then an external torque about the closing axis through the part's
        centre of mass grows linearly from 0 to ``max_torque`` over ``ramp_s`` until the part turns
        faster than 0.5 rad/s. None when the grasp did not lift or nothing slipped. With the part
        grasped at its centre of mass, this is the pads' torsional friction capacity (Coulomb with
        uniform pressure: friction x grip force x the mean distance of the contact patch from its
        centre, per pad)."""
        result = self.run(grasp, seed, noise)
        if not result.lifted:
            return None
        m, d = self.model, self.data
        body = self.ids.part_body
        yaw = float(d.qpos[self.ids.hand_qpos + 3])
        axis = np.array([-math.sin(yaw), math.cos(yaw), 0.0])  # the hand's y axis: the closing axis
        steps = max(1, round(ramp_s / m.opt.timestep))
        try:
            for k in range(steps):
                tau = max_torque * (k + 1) / steps
                d.xfrc_applied[body, 3:] = tau * axis
                mujoco.mj_step(m, d)
                self.scene.steps += 1
                if abs(float(np.dot(d.cvel[body, :3], axis))) > 0.5:
                    return tau
            return None
        finally:
            d.xfrc_applied[body] = 0.0

    # --- a trial --------------------------------------------------------------------------------

    def table_view(
        self, seed: int, noise: NoiseModel | str = "default", at: Pose | None = None
    ) -> tuple[Pose, NDArray[np.float32]]:
        """What a planner sees of trial ``seed`` before it chooses a grasp: the part's settled pose
        and the depth image, exactly those of ``run(any grasp, seed, noise, at=at)``."""
        model_noise = _noise_model(noise, self.cell)
        _, depth_seed, _, _ = self._begin(seed, model_noise, at=at)
        self.settle()
        return self._look(model_noise, depth_seed)

    def _begin(
        self, seed: int, noise: NoiseModel, redraw: int | None = None, at: Pose | None = None
    ) -> tuple[dict[str, float], int, NDArray[np.float64], float]:
        """Draw the trial's unknowns from its seed (always in this order) and place the part:
        the noise draws, the depth noise's seed, and the placement (x, y; yaw). ``redraw``: the
        same pose and image, but the noise (the part's properties and the execution error) drawn
        afresh from (seed, redraw): the same situation under another draw of what is unknown.
        ``at``: the part dropped where this planar pose puts it (its x, y and yaw; it settles from
        there) instead of where the seed places it; every other draw is the seed's."""
        rng = np.random.default_rng(np.random.SeedSequence([0x6A5, seed]))
        draws = noise.draw(rng)
        if redraw is not None:
            draws = noise.draw(np.random.default_rng(np.random.SeedSequence([0x6A6, seed, redraw])))
        placement = rng.uniform(-1.0, 1.0, 2) * self.config.placement_range
        yaw0 = float(rng.uniform(-math.pi, math.pi))
        depth_seed = int(rng.integers(2**63))
        if at is not None:
            placement, yaw0 = np.asarray(at.apply(np.asarray(self.scene.centre)))[:2], at.yaw
        self.scene.begin_trial()
        self._reset(draws, placement, yaw0)
        return draws, depth_seed, placement, yaw0

    def _look(self, noise: NoiseModel, depth_seed: int) -> tuple[Pose, NDArray[np.float32]]:
        """The settled part's pose and the depth image of it: the ideal sensor's (``depth_std``), or
        the noise model's sensor's (its own noise, drawn from the depth seed's sensor stream, in
        place of ``depth_std``; the table camera's calibration error)."""
        pose = self.part_pose_now()
        centre = self.scene.centre_world()[:2]
        sensor = get_sensor(noise.sensor)
        std = noise.depth_std if sensor.ideal else 0.0
        if isinstance(self.camera, PlaneDepthCamera):
            image = self.camera.render(pose, centre, std, depth_seed)
        else:
            world = self.world_vertices(pose)
            bounds = np.concatenate([world[:, :2].min(axis=0), world[:, :2].max(axis=0), world[:, 2].max(keepdims=True)])
            image = self.camera.render(self.data, centre, std, depth_seed, bounds)
        if not sensor.ideal:
            rng = np.random.default_rng(np.random.SeedSequence([depth_seed, SENSOR_STREAM]))
            image = sensor.apply_heights(image, self.camera.config.pixel_size, rng, sensor.calibration("table"))
        return pose, image

    def run(
        self,
        grasp: Grasp,
        seed: int,
        noise: NoiseModel | str = "default",
        redraw: int | None = None,
        at: Pose | None = None,
    ) -> GraspResult:
        """Run one trial; never raises for a physical failure (it returns an invalid result).
        ``redraw``: the trial's pose under a fresh draw of the noise; ``at``: the part placed at
        this planar pose instead of the seed's (see :meth:`_begin`)."""
        if not isinstance(grasp, Grasp):
            raise InputError(f"grasp must be a Grasp, got {type(grasp).__name__}")
        if not is_integer_in(seed, 0):
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        offset = float(np.linalg.norm(grasp.as_array()[:3]))
        if offset > MAX_GRASP_OFFSET:
            raise InputError(f"grasp is {offset:.3g} m from the part's geometric centre; expected at most {MAX_GRASP_OFFSET} m")
        check_reachable(self.part, grasp)
        model_noise = _noise_model(noise, self.cell)
        timings: dict[str, float] = {"compile": self.compile_s}
        t0 = time.perf_counter()
        if redraw is not None and not is_integer_in(redraw, 0):
            raise InputError(f"redraw must be a non-negative integer or None, got {redraw!r}")
        draws, depth_seed, placement, yaw0 = self._begin(seed, model_noise, redraw, at)
        state = TrialState()
        reason, valid = "ok", True
        try:
            self.settle()
            timings["settle"] = time.perf_counter() - t0
            t1 = time.perf_counter()
            state.pose, state.depth = self._look(model_noise, depth_seed)
            timings["render"] = time.perf_counter() - t1
            t2 = time.perf_counter()
            self._grasp(grasp, draws, state)
            timings["grasp"] = time.perf_counter() - t2
        except InvalidTrial as exc:
            reason, valid = exc.reason, False
        for key in ("settle", "render", "grasp"):
            timings.setdefault(key, 0.0)
        pose = state.pose if state.pose is not None else Pose.planar(float(placement[0]), float(placement[1]), yaw0)
        pixels = self.config.depth.pixels
        depth = state.depth if state.depth is not None else np.zeros((pixels, pixels), np.float32)
        return GraspResult(
            lifted=state.lifted and valid,
            displacement=state.displacement,
            tilt=state.tilt,
            tilt_roll_pitch=state.tilt_roll_pitch,
            valid=valid,
            reason=reason,
            depth=depth,
            part_pose=pose,
            grasp_world=state.grasp_world,
            seed=seed,
            noise_model=model_noise.name,
            noise=model_noise.to_json(),
            draws=draws,
            steps=self.scene.steps,
            timings=timings,
            max_penetration=self.scene.penetration,
            snapshots=state.snapshots,
        )

    def _reset(self, draws: dict[str, float], placement: NDArray[np.float64], yaw: float) -> None:
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetData(m, d)
        for j in self.scene.finger_joints:
            m.jnt_range[j, 0] = 0.0  # fully open (a preshape moves this limit)
        scale = draws["density"] / 1200.0
        m.body_mass[ids.part_body] = self.scene.mass * scale
        m.body_inertia[ids.part_body] = self.scene.inertia * scale
        m.geom_friction[ids.part_geoms, 0] = draws["friction_pad"]
        m.geom_friction[ids.proxy_geom, 0] = draws["friction_table"]
        # Recompute the constants derived from mass (body_invweight0 sets the contacts' softness):
        # without this a steel part kept the plastic part's much softer contacts, sank and crept.
        mujoco.mj_setConst(m, d)
        # the part frame's origin such that the geometric centre lands at `placement`
        c = self.scene.centre
        cy, sy = math.cos(yaw), math.sin(yaw)
        origin = placement - np.array([cy * c[0] - sy * c[1], sy * c[0] + cy * c[1]])
        q = ids.part_qpos
        d.qpos[q : q + 3] = [origin[0], origin[1], 0.0002]
        d.qpos[q + 3 : q + 7] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        h = ids.hand_qpos
        d.qpos[h : h + 4] = [0.0, 0.0, 0.0, 0.0]  # hand parked 0.5 m up
        d.ctrl[:] = 0.0
        d.ctrl[ids.act_grip] = -self.gripper.grip_force  # open
        mujoco.mj_forward(m, d)

    def settle(self) -> None:
        """Let the dropped part come to rest (at least ``settle_min``, at most ``settle_max`` s)."""
        cfg = self.config
        dof = self.ids.part_dof
        for _ in range(max(1, int(cfg.settle_max / (cfg.timestep * cfg.chunk)))):
            self.step(cfg.chunk)
            slow = float(np.linalg.norm(self.data.qvel[dof : dof + 3])) < cfg.settle_speed
            if slow and self.scene.steps * cfg.timestep >= cfg.settle_min:
                return

    def _grasp(self, grasp: Grasp, draws: dict[str, float], state: TrialState) -> None:
        """Execute ``grasp`` with the drawn execution error on the part where the look saw it:
        reach, close, lift and hold if both fingers hold it, measure."""
        cfg = self.config
        pose = state.pose
        assert pose is not None  # the look came first
        target = pose.apply(self.scene.centre + np.array([grasp.gx, grasp.gy, grasp.gz]))
        x = float(target[0] + draws["grasp_dx"])
        y = float(target[1] + draws["grasp_dy"])
        z_min = self.gripper.pad_height / 2 + cfg.table_clearance
        z = max(float(target[2] + draws["grasp_dz"]), z_min)
        axis_yaw = wrap_angle(pose.yaw + grasp.gtheta + draws["grasp_dyaw"])
        self.hand.reach(pose, x, y, z, axis_yaw)
        state.snapshots = {"reached": self.snapshot()}
        hand0 = self.hand_pose()
        state.grasp_world = (float(hand0[0]), float(hand0[1]), float(hand0[2]), float(axis_yaw))
        centre0 = self.scene.centre_world()
        _, quat0 = self.scene.part_qpos()
        rel0 = centre0 - hand0[:3]
        state.rot0 = Pose((0, 0, 0), tuple(quat0 / np.linalg.norm(quat0))).rotation_matrix()
        state.hand_yaw0 = float(hand0[3])
        z_axis0 = state.rot0[:, 2]
        rest_z = float(centre0[2])
        self.hand.close()
        state.snapshots["closed"] = self.snapshot()
        grasped = self.touching(GEOM_LEFT, GEOM_PART) and self.touching(GEOM_RIGHT, GEOM_PART)
        if grasped:
            self.hand.lift_and_hold()
        self._measure(state, rel0, z_axis0, rest_z)

    def _measure(self, state: TrialState, rel0: NDArray[np.float64], z_axis0: NDArray[np.float64], rest_z: float) -> None:
        cfg = self.config
        assert state.rot0 is not None and state.hand_yaw0 is not None  # set at the grasp pose
        state.snapshots["held"] = self.snapshot()
        hand1 = self.hand_pose()
        centre1 = self.scene.centre_world()
        _, quat1 = self.scene.part_qpos()
        pose1 = Pose((0, 0, 0), tuple(quat1 / np.linalg.norm(quat1)))
        rel1 = centre1 - hand1[:3]
        delta = rel1 - rel0
        # the part's rotation relative to the hand (the hand keeps its yaw): R1 R0^T in world axes,
        # split into a twist about the vertical (dtheta) and the tilt of the part's z axis
        turn = pose1.rotation_matrix() @ state.rot0.T
        dtheta = wrap_angle(math.atan2(turn[1, 0] - turn[0, 1], turn[0, 0] + turn[1, 1]) - (hand1[3] - state.hand_yaw0))
        state.displacement = Displacement(float(delta[0]), float(delta[1]), float(delta[2]), dtheta)
        state.tilt = float(math.acos(float(np.clip(np.dot(z_axis0, pose1.rotation_matrix()[:, 2]), -1.0, 1.0))))
        state.tilt_roll_pitch = (
            float(math.atan2(turn[2, 1], turn[2, 2])),
            float(math.asin(float(np.clip(-turn[2, 0], -1.0, 1.0)))),
        )
        held = self.touching(GEOM_LEFT, GEOM_PART) and self.touching(GEOM_RIGHT, GEOM_PART)
        state.lifted = bool(held and centre1[2] >= rest_z + cfg.success_height)
