"""One grasp trial: place, settle, image, descend, close, lift, hold, measure (paper section 3.3.2).

Frames: world z up with the table top at z = 0. The part is placed at a random planar pose; a grasp
(gx, gy, gz, gtheta) is relative to the part's geometric centre in the part frame, gtheta the yaw of
the closing axis. The displacement is that of the part's geometric centre relative to the hand,
from the moment the hand reached the grasp pose to the end of the hold, in world-aligned axes
(the hand does not turn during a trial), and dtheta the change of the part's yaw relative to the
hand, wrapped to (-pi, pi]. ``tilt`` is the angle between the part's z axis at those two moments.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Cell, get_cell
from asmgrasp.config import check_value
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.parts.fixtures import Fixture
from asmgrasp.parts.part import Part
from asmgrasp.sim.depth import DepthCamera, DepthConfig, PlaneDepthCamera
from asmgrasp.sim.noise import NoiseModel, get_noise_model
from asmgrasp.sim.sampling import sample_grasps as sample_grasps  # where it was
from asmgrasp.sim.scene import build_scene
from asmgrasp.types import Displacement, Grasp, Pose, wrap_angle


@dataclass(frozen=True)
class SimConfig:
    """Trial settings (SI). Defaults: the settings measured to work (docs/notes.md)."""

    timestep: float = 0.002
    placement_range: float = 0.02  # the part's centre lands within +-this of the table centre, m
    settle_min: float = 0.02  # s (the part is placed 0.2 mm above the table)
    settle_max: float = 0.3  # s
    settle_speed: float = 0.002  # m/s: settled below this
    approach_clearance: float = 0.005  # pads start this far above the part's top, m
    descent_speed: float = 0.2  # m/s (contact is checked every chunk of steps)
    preshape: bool = True  # open the fingers only to the part's width under the pads plus a margin
    preshape_margin: float = 0.005  # m per finger (covers the execution noise; the close starts this far out)
    close_max: float = 0.6  # s
    still_checks: int = 2  # the close ends when the fingers moved slower than 2 mm/s at this many checks in a row
    drop_checks: int = 3  # the lift ends when neither finger touched the part at this many checks in a row
    lift_height: float = 0.10  # m
    lift_speed: float = 0.5  # m/s, cruise (a Franka arm: up to 1.7 m/s; the accelerations set the loads)
    lift_accel: float = 5.0  # m/s^2: a robot arm's, not the servo's (the stiff servo alone jerks the part)
    hold: float = 0.1  # s (the held state is steady by then: benchmarks/sim_settings.py compares 0.2 s)
    success_height: float = 0.05  # lifted: at least this above the rest height, m
    table_clearance: float = 0.001  # fingertips stop at least this above the table, m
    max_penetration: float = 0.003  # deeper contact: the trial is invalid, m
    chunk: int = 5  # steps between checks
    table_proxy: bool = True  # collide the table with the part's hull, not its pieces
    depth: DepthConfig = field(default_factory=DepthConfig)

    def __post_init__(self) -> None:
        own = "SimConfig"
        check_value(own, "timestep", self.timestep, 1e-4, 0.01)
        check_value(own, "lift_height", self.lift_height, 0.01, 0.5)
        check_value(own, "success_height", self.success_height, 0.001, self.lift_height)
        check_value(own, "preshape_margin", self.preshape_margin, 0.001, 0.05)
        check_value(own, "lift_speed", self.lift_speed, 0.01, 2.0)
        for key in ("still_checks", "drop_checks"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 100:
                raise ConfigError(f"SimConfig.{key} must be an integer in [1, 100], got {value!r}")
        if not isinstance(self.chunk, int) or not 1 <= self.chunk <= 50:
            raise InputError(f"SimConfig.chunk must be an integer in [1, 50], got {self.chunk!r}")


@dataclass(frozen=True, eq=False)
class GraspResult:
    """The outcome of one trial (SI units; see the module docstring for frames)."""

    lifted: bool
    displacement: Displacement
    tilt: float
    tilt_roll_pitch: tuple[float, float]  # the part's relative rotation about world x and y, rad
    valid: bool
    reason: str
    depth: NDArray[np.float32]
    part_pose: Pose  # of the part frame on the table before the grasp (world)
    grasp_world: tuple[float, float, float, float]  # executed: hand x, y, z (grasp point) and closing-axis yaw
    seed: int
    noise_model: str
    noise: dict[str, Any]  # the model's full parameters (a custom model may reuse a name)
    draws: dict[str, float]
    steps: int
    timings: dict[str, float]
    max_penetration: float = 0.0  # deepest contact seen at the checks, m
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "lifted": self.lifted,
            "displacement": self.displacement.as_array().tolist(),
            "tilt": self.tilt,
            "tilt_roll_pitch": list(self.tilt_roll_pitch),
            "valid": self.valid,
            "reason": self.reason,
            "part_pose": self.part_pose.to_json(),
            "grasp_world": list(self.grasp_world),
            "seed": self.seed,
            "noise_model": self.noise_model,
            "noise": self.noise,
            "draws": self.draws,
            "steps": self.steps,
            "max_penetration": self.max_penetration,
            "units": "SI: metres, radians",
        }


#: Part heights within this of a pad's bottom count as under it, and the pads' sweep is this much
#: wider than the pads (the settled pose's tilt and contact depths are a fraction of this), m.
_Z_TOLERANCE = 0.001

#: Geom kinds (bits) for contact queries.
GEOM_GRIPPER, GEOM_PART, GEOM_TABLE, GEOM_LEFT, GEOM_RIGHT, GEOM_FIXTURE = 1, 2, 4, 8, 16, 32

#: The deepest a pad sinks into a top it lands on (at the descent speed and the arm's force), m.
_REST_DEPTH = 0.002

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


def _trapezoid(distance: float, speed: float, accel: float, dt: float) -> list[tuple[float, int]]:
    """(speed, intervals of dt) segments that cover ``distance``: ramp up, cruise, ramp down."""
    ramp = max(1, round(speed / accel / dt))
    ramp_speeds = [speed * (k + 0.5) / ramp for k in range(ramp)]
    covered = 2 * sum(ramp_speeds) * dt
    cruise = max(0, round((distance - covered) / (speed * dt)))
    return [(v, 1) for v in ramp_speeds] + [(speed, cruise)] + [(v, 1) for v in reversed(ramp_speeds)]


def _noise_model(noise: NoiseModel | str, cell: Cell) -> NoiseModel:
    if isinstance(noise, str):
        return get_noise_model(noise, cell)
    if isinstance(noise, NoiseModel):
        return noise
    raise InputError(f"noise must be a noise model or its name, got {type(noise).__name__}")


class InvalidTrial(Exception):
    """Raised inside a trial when it becomes invalid (caught there: the result says why)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass(eq=False)
class _TrialState:
    """What a trial's steps have found so far: :meth:`GraspSimulator.run` fills it step by step (the
    look, then the grasp: reached, closed, measured). A field a trial that became invalid did not
    reach keeps its default: None where the result's default depends on the trial (the placement,
    the image size), otherwise the result's. SI units; frames as in the module docstring."""

    pose: Pose | None = None  # the settled part frame's pose (world), from the look
    depth: NDArray[np.float32] | None = None  # the depth image of it, m
    snapshots: dict[str, dict[str, Any]] = field(default_factory=dict)  # "reached", "closed", "held"
    grasp_world: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # executed: hand x, y, z (m), closing-axis yaw (rad)
    rot0: NDArray[np.float64] | None = None  # the part's rotation matrix (world) at the grasp pose
    hand_yaw0: float | None = None  # the hand's yaw at the grasp pose, rad
    displacement: Displacement = field(default_factory=Displacement.zero)  # grasp pose to end of hold, m and rad
    tilt: float = 0.0  # of the part's z axis over the same span, rad
    tilt_roll_pitch: tuple[float, float] = (0.0, 0.0)  # the part's relative rotation about world x and y, rad
    lifted: bool = False  # held by both fingers at least ``success_height`` above its rest height


class GraspSimulator:
    """Runs grasp trials on one part in one cell (default: :data:`asmgrasp.cell.DEFAULT_CELL`);
    the model is compiled once and reset for every trial. The noise model ``"default"`` is the
    cell's unknowns (:meth:`asmgrasp.cell.Cell.noise`)."""

    def __init__(
        self, part: Part, config: SimConfig | None = None, fixture: Fixture | None = None, cell: Cell | str | None = None
    ) -> None:
        self.part = part
        self.config = config or SimConfig()
        self.fixture = fixture
        self.cell = get_cell(cell)
        self.gripper = self.cell.gripper
        cfg = self.config
        if cfg.preshape_margin > self.gripper.stroke:
            raise ConfigError(
                f"SimConfig.preshape_margin = {cfg.preshape_margin} is out of range: expected at most the "
                f"{self.gripper.name}'s stroke, {self.gripper.stroke} m"
            )
        if cfg.timestep * 2 > self.cell.material.contact_solref:
            raise ConfigError(
                f"SimConfig.timestep = {cfg.timestep} is too long for the cell's contact_solref "
                f"{self.cell.material.contact_solref} s: expected at most half of it"
            )
        t0 = time.perf_counter()
        self.model, self.ids = build_scene(part, self.cell, cfg.timestep, cfg.table_proxy, fixture)
        self.data = mujoco.MjData(self.model)
        self.compile_s = time.perf_counter() - t0
        depth = self.config.depth
        self.camera = PlaneDepthCamera(part.pieces, depth) if depth.method == "planes" else DepthCamera(self.model, depth)
        self._mass = float(self.model.body_mass[self.ids.part_body])
        self._inertia = self.model.body_inertia[self.ids.part_body].copy()
        self._centre = np.asarray(part.geometric_center)
        self._steps = 0
        self._penetration = 0.0
        self._top = float(part.bbox[1][2])
        # the pieces' footprint edges (part frame) for the preshape opening
        starts, ends, index = [], [], []
        for k, piece in enumerate(part.pieces):
            starts.append(piece.polygon)
            ends.append(np.roll(piece.polygon, -1, axis=0))
            index.append(np.full(len(piece.polygon), k))
        self._edge_a = np.concatenate(starts)
        self._edge_b = np.concatenate(ends)
        self._edge_piece = np.concatenate(index)
        kind = np.zeros(self.model.ngeom, dtype=np.int64)
        kind[self.ids.gripper_geoms] |= GEOM_GRIPPER
        kind[self.ids.part_geoms] |= GEOM_PART
        kind[self.ids.proxy_geom] |= GEOM_PART  # the table meets the part through it
        kind[self.ids.table_geom] |= GEOM_TABLE
        kind[self.ids.fixture_geoms] |= GEOM_FIXTURE
        kind[self.ids.finger_geoms[0]] |= GEOM_LEFT
        kind[self.ids.finger_geoms[1]] |= GEOM_RIGHT
        self._kind = kind.tolist()
        self._piece_top = np.array([p.z1 for p in part.pieces])
        self._geom_top = np.full(self.model.ngeom, -np.inf)  # a part piece's top (part frame), by geom id
        self._geom_top[self.ids.part_geoms] = self._piece_top
        joint = mujoco.mjtObj.mjOBJ_JOINT
        self._finger_joints = [mujoco.mj_name2id(self.model, joint, n) for n in ("finger_left", "finger_right")]
        self._vertices = np.asarray(part.mesh.vertices, dtype=np.float64)

    def replica(self) -> GraspSimulator:
        """A simulator of the same part, settings and cell (its own model and data): one more
        worker for trials in parallel, which gives every trial the results this one would."""
        return GraspSimulator(self.part, self.config, self.fixture, self.cell)

    def replicas(self, n: int) -> list[GraspSimulator]:
        """This simulator and ``n - 1`` replicas, built once and kept (a verification's workers)."""
        kept: list[GraspSimulator] = self.__dict__.setdefault("_replicas", [])
        while len(kept) < n - 1:
            kept.append(self.replica())
        return [self, *kept[: n - 1]]

    # --- for subclasses -------------------------------------------------------------------------
    # What a subclass (asmgrasp.sim.insert.InsertionSimulator) may use besides the public attributes
    # (part, config, fixture, model, data, ids, camera): moving the simulation on with its checks,
    # the trial's counters, contact queries and the hand's and part's state. Everything with an
    # underscore is this class's own.

    def step(self, n: int) -> None:
        """For subclasses: advance ``n`` steps, checking the state every ``chunk`` steps (counted in
        :meth:`step_counts`; raises :class:`InvalidTrial` on an instability or a too deep contact)."""
        chunk = self.config.chunk
        while n > 0:
            k = min(n, chunk)
            mujoco.mj_step(self.model, self.data, nstep=k)
            self._steps += k
            n -= k
            self._check()

    def step_counts(self) -> tuple[int, float]:
        """For subclasses: the steps taken since the trial began and the deepest contact seen at
        the checks (m)."""
        return self._steps, self._penetration

    def restore_counts(self, steps: int, penetration: float) -> None:
        """For subclasses: set the counters back to what :meth:`step_counts` said, together with a
        restored simulation state (the instability check compares the step count with the clock)."""
        self._steps, self._penetration = steps, penetration

    def touching(self, kind_a: int, kind_b: int) -> bool:
        """For subclasses: whether a geom of kind ``kind_a`` touches one of ``kind_b`` (bit masks of
        the ``GEOM_*`` kinds)."""
        n = self.data.ncon
        if n == 0:
            return False
        kind = self._kind
        contact = self.data.contact
        for g1, g2 in zip(contact.geom1[:n].tolist(), contact.geom2[:n].tolist(), strict=True):
            k1, k2 = kind[g1], kind[g2]
            if (k1 & kind_a and k2 & kind_b) or (k2 & kind_a and k1 & kind_b):
                return True
        return False

    def hand_pose(self) -> NDArray[np.float64]:
        """For subclasses: the hand now: x, y, z of the grasp point (m, world) and its yaw (rad)."""
        h = self.ids.hand_qpos
        x, y, z, yaw = self.data.qpos[h : h + 4]
        return np.array([x, y, z + 0.5, yaw])

    def part_pose_now(self) -> Pose:
        """For subclasses: the part frame's pose now (world; the quaternion normalised)."""
        pos, quat = self._part_pose()
        return Pose(tuple(pos), tuple(quat / np.linalg.norm(quat)))

    def world_vertices(self, pose: Pose) -> NDArray[np.float64]:
        """For subclasses: the part's mesh vertices (m, world) with the part frame at ``pose``."""
        return pose.apply(self._vertices)

    def snapshot(self) -> dict[str, Any]:
        """For subclasses: the scene's state for the pictures: the part's pose, the hand
        (:meth:`hand_pose`) and the fingers' joint positions (m)."""
        pos, quat = self._part_pose()
        f = self.ids.finger_qpos
        return {
            "part": Pose(tuple(pos), tuple(quat / np.linalg.norm(quat))),
            "hand": self.hand_pose(),
            "fingers": (float(self.data.qpos[f[0]]), float(self.data.qpos[f[1]])),
        }

    # --- state helpers -------------------------------------------------------------------------

    def _part_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q = self.data.qpos[self.ids.part_qpos : self.ids.part_qpos + 7]
        return q[:3].copy(), q[3:].copy()

    def _centre_world(self) -> NDArray[np.float64]:
        pos, quat = self._part_pose()
        return Pose(tuple(pos), tuple(quat)).apply(self._centre)

    def _check(self) -> None:
        d = self.data
        # On a NaN or huge qpos/qvel/qacc MuJoCo warns and resets the simulation itself (time back
        # to 0), after which the trial would go on from a fresh state: a clock that does not
        # show every step taken means such a reset happened.
        if abs(d.time - self._steps * self.model.opt.timestep) > 0.5 * self.model.opt.timestep:
            raise InvalidTrial("instability")
        if d.ncon:
            depth = -float(d.contact.dist[: d.ncon].min())
            self._penetration = max(self._penetration, depth)
            if depth > self.config.max_penetration:
                raise InvalidTrial("penetration")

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
                self._steps += 1
                if abs(float(np.dot(d.cvel[body, :3], axis))) > 0.5:
                    return tau
            return None
        finally:
            d.xfrc_applied[body] = 0.0

    # --- a trial --------------------------------------------------------------------------------

    def observe(self, seed: int, noise: NoiseModel | str = "default", at: Pose | None = None) -> tuple[Pose, NDArray[np.float32]]:
        """What a planner sees of trial ``seed`` before it chooses a grasp: the part's settled pose
        and the depth image, exactly those of ``run(any grasp, seed, noise, at=at)``."""
        model_noise = _noise_model(noise, self.cell)
        _, depth_seed, _, _ = self._begin(seed, model_noise, at=at)
        self._settle()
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
            placement, yaw0 = np.asarray(at.apply(np.asarray(self._centre)))[:2], at.yaw
        self._steps = 0
        self._penetration = 0.0
        self._reset(draws, placement, yaw0)
        return draws, depth_seed, placement, yaw0

    def _look(self, noise: NoiseModel, depth_seed: int) -> tuple[Pose, NDArray[np.float32]]:
        """The settled part's pose and the depth image of it."""
        pose = self.part_pose_now()
        centre = self._centre_world()[:2]
        if isinstance(self.camera, PlaneDepthCamera):
            return pose, self.camera.render(pose, centre, noise.depth_std, depth_seed)
        world = self.world_vertices(pose)
        bounds = np.concatenate([world[:, :2].min(axis=0), world[:, :2].max(axis=0), world[:, 2].max(keepdims=True)])
        return pose, self.camera.render(self.data, centre, noise.depth_std, depth_seed, bounds)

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
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        offset = float(np.linalg.norm(grasp.as_array()[:3]))
        if offset > MAX_GRASP_OFFSET:
            raise InputError(f"grasp is {offset:.3g} m from the part's geometric centre; expected at most {MAX_GRASP_OFFSET} m")
        check_reachable(self.part, grasp)
        model_noise = _noise_model(noise, self.cell)
        timings: dict[str, float] = {"compile": self.compile_s}
        t0 = time.perf_counter()
        if redraw is not None and (isinstance(redraw, bool) or not isinstance(redraw, int) or redraw < 0):
            raise InputError(f"redraw must be a non-negative integer or None, got {redraw!r}")
        draws, depth_seed, placement, yaw0 = self._begin(seed, model_noise, redraw, at)
        state = _TrialState()
        reason, valid = "ok", True
        try:
            self._settle()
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
            steps=self._steps,
            timings=timings,
            max_penetration=self._penetration,
            snapshots=state.snapshots,
        )

    def _reset(self, draws: dict[str, float], placement: NDArray[np.float64], yaw: float) -> None:
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetData(m, d)
        for j in self._finger_joints:
            m.jnt_range[j, 0] = 0.0  # fully open (a preshape moves this limit)
        scale = draws["density"] / 1200.0
        m.body_mass[ids.part_body] = self._mass * scale
        m.body_inertia[ids.part_body] = self._inertia * scale
        m.geom_friction[ids.part_geoms, 0] = draws["friction_pad"]
        m.geom_friction[ids.proxy_geom, 0] = draws["friction_table"]
        # Recompute the constants derived from mass (body_invweight0 sets the contacts' softness):
        # without this a steel part kept the plastic part's much softer contacts, sank and crept.
        mujoco.mj_setConst(m, d)
        # the part frame's origin such that the geometric centre lands at `placement`
        c = self._centre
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

    def _settle(self) -> None:
        cfg = self.config
        dof = self.ids.part_dof
        for _ in range(max(1, int(cfg.settle_max / (cfg.timestep * cfg.chunk)))):
            self.step(cfg.chunk)
            slow = float(np.linalg.norm(self.data.qvel[dof : dof + 3])) < cfg.settle_speed
            if slow and self._steps * cfg.timestep >= cfg.settle_min:
                return

    def _band(
        self, pose: Pose, x: float, y: float, axis_yaw: float, half_width: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int_]]:
        """The part's footprint clipped to the band of ``half_width`` across the closing axis through
        (x, y): the clipped pieces' vertices as positions along the closing axis (m, from the grasp
        point) and the index of their piece. Exact for convex pieces: a clipped convex polygon's
        vertices are its vertices inside the band and its edges' crossings of the band's sides."""
        rot = pose.rotation_matrix()[:2, :2]
        shift = np.asarray(pose.position[:2]) - np.array([x, y])
        a = self._edge_a @ rot.T + shift
        b = self._edge_b @ rot.T + shift
        u_dir = np.array([math.cos(axis_yaw), math.sin(axis_yaw)])
        v_dir = np.array([-u_dir[1], u_dir[0]])
        ua, va, ub, vb = a @ u_dir, a @ v_dir, b @ u_dir, b @ v_dir
        inside = np.abs(va) <= half_width
        us, pieces = [ua[inside]], [self._edge_piece[inside]]
        for line in (half_width, -half_width):
            cross = (va - line) * (vb - line) < 0
            t = (line - va[cross]) / (vb[cross] - va[cross])
            us.append(ua[cross] + t * (ub[cross] - ua[cross]))
            pieces.append(self._edge_piece[cross])
        return np.concatenate(us), np.concatenate(pieces)

    def free_opening(self, pose: Pose, x: float, y: float, pad_bottom: float, axis_yaw: float, within: float = math.inf) -> float:
        """Half an opening (m) whose pads' path is free of the part: the farthest point of the part's
        footprint within the pads' sweep (the pad width plus ``_Z_TOLERANCE`` across the closing axis;
        pieces reaching above ``pad_bottom``; points at most ``within`` from the grasp point along
        the closing axis, i.e. between pads standing there) plus the margin, for a grasp at (x, y)
        with closing axis ``axis_yaw`` on the part at ``pose``. Not clamped to the stroke: larger
        than the stroke means the pads cannot pass beside the part."""
        u, piece = self._band(pose, x, y, axis_yaw, self.gripper.pad_width / 2 + _Z_TOLERANCE)
        count = len(self.part.pieces)
        lo, hi = np.full(count, np.inf), np.full(count, -np.inf)
        np.minimum.at(lo, piece, u)  # a clipped convex piece spans an interval along the closing axis
        np.maximum.at(hi, piece, u)
        lo, hi = np.maximum(lo, -within), np.minimum(hi, within)  # its part between pads at +-within
        tall = (self._piece_top + pose.position[2] > pad_bottom) & (lo <= hi)
        far = float(np.maximum(np.abs(lo[tall]), np.abs(hi[tall])).max()) if np.any(tall) else 0.0
        return far + self.config.preshape_margin

    def landing(self, pose: Pose, x: float, y: float, axis_yaw: float) -> float:
        """The highest the pads' bottom can be when the fully open hand, descending at (x, y), first
        touches the part (m, world; -inf when nothing is below it): the top of the highest piece
        under a pad or an upper finger, or under the palm less the palm's height above the pads.
        An upper bound: the descent runs on from a clearance above it to the real contact."""
        pose_z = pose.position[2]
        best = -math.inf
        u, piece = self._band(pose, x, y, axis_yaw, self.gripper.pad_width / 2 + _Z_TOLERANCE)
        if u.size:
            lo = np.full(len(self.part.pieces), np.inf)
            hi = np.full(len(self.part.pieces), -np.inf)
            np.minimum.at(lo, piece, u)
            np.maximum.at(hi, piece, u)
            g = self.gripper
            inner = g.stroke - _Z_TOLERANCE
            outer = g.stroke + g.finger_recess + g.finger_thickness + _Z_TOLERANCE
            under = ((hi >= inner) & (lo <= outer)) | ((lo <= -inner) & (hi >= -outer))
            if np.any(under):
                best = float(self._piece_top[under].max()) + pose_z
        palm_x, palm_y, _ = self.gripper.palm_half_size
        u, piece = self._band(pose, x, y, axis_yaw, palm_x + _Z_TOLERANCE)
        palm = np.unique(piece[np.abs(u) <= palm_y + _Z_TOLERANCE])
        if palm.size:
            best = max(
                best, float(self._piece_top[palm].max()) + pose_z - (self.gripper.palm_bottom + self.gripper.pad_height / 2)
            )
        return best

    def _descend(self, z: float) -> None:
        """Descend at a set speed; stop at the grasp height ``z``, or at first contact (checked every
        step: a guarded move)."""
        cfg, ids, d = self.config, self.ids, self.data
        d.ctrl[ids.act_z] = -cfg.descent_speed
        step_drop = cfg.descent_speed * cfg.timestep
        for _ in range(int((self.hand_pose()[2] - z) / step_drop) + 2):
            if self.hand_pose()[2] - z <= step_drop:
                break
            self.step(1)
            if self.touching(GEOM_GRIPPER, GEOM_PART | GEOM_TABLE):
                break
        d.ctrl[ids.act_z] = 0.0

    def _close_over_rest(self, axis_yaw: float) -> None:
        """After a descent that stopped on the part, move the fingers in over what lies below them up
        to a margin away from the part above them (a fast close in free space). The pads rest on the
        top of the highest piece they touch that reaches at most ``_REST_DEPTH`` above their bottom
        (contact depth); pieces above that top (by ``_Z_TOLERANCE``) are in their way. Resting on a
        top, the pads press on it with almost no force, so sliding over it moves nothing."""
        d, ids = self.data, self.ids
        h = self.hand_pose()
        pose = self.part_pose_now()
        bottom = h[2] - self.gripper.pad_height / 2
        rest = bottom
        n = d.ncon
        if n:
            kind = np.asarray(self._kind)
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
        now = self.gripper.stroke - max(d.qpos[f[0]], d.qpos[f[1]])
        # what stands outside the pads cannot be in their way; a piece reaching from between them
        # to beyond them counts up to where they stand
        half = self.free_opening(pose, h[0], h[1], rest + _Z_TOLERANCE, axis_yaw, within=now + _Z_TOLERANCE)
        if half < now:
            self._open_to(half)

    def _open_to(self, half: float) -> None:
        """Open the fingers to ``half`` the opening: the joints' outer limit moves in, so the opening
        force holds them there as it holds them at the full stroke."""
        m, d = self.model, self.data
        travel = self.gripper.stroke - half
        for j in self._finger_joints:
            m.jnt_range[j, 0] = travel
            d.qpos[m.jnt_qposadr[j]] = travel
            d.qvel[m.jnt_dofadr[j]] = 0.0
        mujoco.mj_forward(m, d)

    def _set_hand(self, x: float, y: float, z: float, yaw: float) -> None:
        d, ids = self.data, self.ids
        h = ids.hand_qpos
        d.qpos[h : h + 4] = [x, y, z - 0.5, yaw]
        d.qvel[ids.hand_dof : ids.hand_dof + 4] = 0.0
        d.ctrl[ids.act_x], d.ctrl[ids.act_y], d.ctrl[ids.act_yaw] = x, y, yaw
        d.ctrl[ids.act_z] = 0.0
        mujoco.mj_forward(self.model, d)

    def _grasp(self, grasp: Grasp, draws: dict[str, float], state: _TrialState) -> None:
        cfg, ids, d = self.config, self.ids, self.data
        pose = state.pose
        assert pose is not None  # the look came first
        target = pose.apply(self._centre + np.array([grasp.gx, grasp.gy, grasp.gz]))
        x = float(target[0] + draws["grasp_dx"])
        y = float(target[1] + draws["grasp_dy"])
        g = self.gripper
        z_min = g.pad_height / 2 + cfg.table_clearance
        z = max(float(target[2] + draws["grasp_dz"]), z_min)
        axis_yaw = wrap_angle(pose.yaw + grasp.gtheta + draws["grasp_dyaw"])
        hand_yaw = axis_yaw - math.pi / 2  # the hand's y axis is the closing axis
        part_top = float(np.max(self.world_vertices(pose)[:, 2]))
        # Pre-shape (a robot opens its hand to the part's width before it descends; Franka Hand:
        # ``move(width)``): if the pads and fingers can pass beside the part, the hand moves to the
        # grasp pose in free space, touching nothing, so it is placed there and the close starts a
        # margin away from the part; otherwise the hand opens fully, descends at a set speed from
        # above the part and stops at first contact, as without a pre-shape.
        half = self.free_opening(pose, x, y, z - g.pad_height / 2 - _Z_TOLERANCE, axis_yaw)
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
        self.step(cfg.chunk)
        state.snapshots = {"reached": self.snapshot()}
        hand0 = self.hand_pose()
        state.grasp_world = (float(hand0[0]), float(hand0[1]), float(hand0[2]), float(axis_yaw))
        centre0 = self._centre_world()
        _, quat0 = self._part_pose()
        rel0 = centre0 - hand0[:3]
        state.rot0 = Pose((0, 0, 0), tuple(quat0 / np.linalg.norm(quat0))).rotation_matrix()
        state.hand_yaw0 = float(hand0[3])
        z_axis0 = state.rot0[:, 2]
        rest_z = float(centre0[2])

        # close with the set force until the fingers stop; the pre-shape's end stop goes, so a part
        # that wedges the fingers apart can open them as far as the stroke (the drive is backdrivable)
        for j in self._finger_joints:
            self.model.jnt_range[j, 0] = 0.0
        d.ctrl[ids.act_grip] = g.grip_force
        f = ids.finger_dof
        still = 0
        for _ in range(int(cfg.close_max / (cfg.timestep * cfg.chunk))):
            self.step(cfg.chunk)
            still = still + 1 if abs(d.qvel[f[0]]) + abs(d.qvel[f[1]]) < 2e-3 else 0
            if still >= cfg.still_checks:
                break
        state.snapshots["closed"] = self.snapshot()
        grasped = self.touching(GEOM_LEFT, GEOM_PART) and self.touching(GEOM_RIGHT, GEOM_PART)
        if grasped:
            self._lift_and_hold()
        self._measure(state, rel0, z_axis0, rest_z)

    def _lift_and_hold(self) -> None:
        """Lift on a trapezoidal speed profile, then hold. Skipped when the fingers closed on
        nothing (a part not held by both fingers cannot be lifted), and ended once neither finger
        has touched the part for ``drop_checks`` checks (it fell: it cannot be lifted any more, and
        the displacement of a dropped part is where it was then)."""
        cfg, ids, d = self.config, self.ids, self.data
        profile = _trapezoid(cfg.lift_height, cfg.lift_speed, cfg.lift_accel, cfg.timestep * cfg.chunk)
        profile.append((0.0, max(1, round(cfg.hold / (cfg.timestep * cfg.chunk)))))
        loose = 0
        for speed, chunks in profile:
            d.ctrl[ids.act_z] = speed
            for _ in range(chunks):
                self.step(cfg.chunk)
                loose = 0 if self.touching(GEOM_LEFT | GEOM_RIGHT, GEOM_PART) else loose + 1
                if loose >= cfg.drop_checks:
                    d.ctrl[ids.act_z] = 0.0
                    return
        d.ctrl[ids.act_z] = 0.0

    def _measure(self, state: _TrialState, rel0: NDArray[np.float64], z_axis0: NDArray[np.float64], rest_z: float) -> None:
        cfg = self.config
        assert state.rot0 is not None and state.hand_yaw0 is not None  # set at the grasp pose
        state.snapshots["held"] = self.snapshot()
        hand1 = self.hand_pose()
        centre1 = self._centre_world()
        _, quat1 = self._part_pose()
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
