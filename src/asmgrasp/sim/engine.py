"""The simulated scene of one part in one cell (:class:`Scene`): the MuJoCo model compiled once,
stepped with a trial's checks (instability, too deep a contact), the trial's counters, contact
queries and the hand's and part's state. The grasp simulator (:mod:`asmgrasp.sim.trial`) and the
insertion simulator (:mod:`asmgrasp.sim.insert`) each have one, and so do the parts they are made
of: the hand's motions (:class:`asmgrasp.sim.grasp.Hand`) and the insertion's
(:class:`asmgrasp.sim.insert_motions.InsertionMotions`).

Frames: world z up with the table top at z = 0; the hand's pose is that of its grasp point (the
pads' centre) and its yaw; the part's that of its part frame (:mod:`asmgrasp.sim.results`). SI units.
"""

from __future__ import annotations

import math
import time
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.cell import Cell, get_cell
from asmgrasp.errors import ConfigError
from asmgrasp.parts.fixtures import Fixture
from asmgrasp.parts.part import Part
from asmgrasp.sim.config import SimConfig
from asmgrasp.sim.depth import DepthCamera, PlaneDepthCamera
from asmgrasp.sim.results import InvalidTrial
from asmgrasp.sim.scene import build_scene, fixture_origin
from asmgrasp.types import Pose

#: Geom kinds (bits) for contact queries.
GEOM_GRIPPER, GEOM_PART, GEOM_TABLE, GEOM_LEFT, GEOM_RIGHT, GEOM_FIXTURE = 1, 2, 4, 8, 16, 32
HAND = GEOM_GRIPPER | GEOM_LEFT | GEOM_RIGHT


class Scene:
    """The compiled scene of one part (and its fixture, if any) in one cell (default:
    :data:`asmgrasp.cell.DEFAULT_CELL`), with the settings checked against the cell.

    What the parts built on it (the hand, the trial, the insertion's motions) share, all public:
    ``part``, ``config``, ``fixture``, ``cell``, ``gripper``, ``model``, ``data``, ``ids``,
    ``camera``, ``compile_s``; the part as compiled (``mass``, ``inertia``: the body's; ``centre``:
    its geometric centre, part frame; ``vertices``: its mesh's, part frame); ``fixture_origin``:
    where the fixture's frame stands (world, :func:`asmgrasp.sim.scene.fixture_origin`); ``kinds``: each geom's
    ``GEOM_*`` bits; ``finger_joints``: the fingers' joint ids; and the trial's counters ``steps``
    (taken since the trial began) and ``penetration`` (the deepest contact seen at the checks, m)."""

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
        self.fixture_origin = fixture_origin(part, fixture, self.gripper, cfg.placement_range)
        self.model, self.ids = build_scene(part, self.cell, cfg.timestep, cfg.table_proxy, fixture, self.fixture_origin)
        self.data = mujoco.MjData(self.model)
        self.compile_s = time.perf_counter() - t0
        depth = self.config.depth
        self.camera = PlaneDepthCamera(part.pieces, depth) if depth.method == "planes" else DepthCamera(self.model, depth)
        self.mass = float(self.model.body_mass[self.ids.part_body])
        self.inertia = self.model.body_inertia[self.ids.part_body].copy()
        self.centre = np.asarray(part.geometric_center)
        self.steps = 0
        self.penetration = 0.0
        self.trials = 0  # trials begun on this scene (:meth:`begin_trial`)
        # the contacts now leave out the hand's on the part (a free way's check, asmgrasp.sim.free_path):
        # :meth:`touching_each` completes them when it is asked about those
        self.partial_contacts = False
        kind = np.zeros(self.model.ngeom, dtype=np.int64)
        kind[self.ids.gripper_geoms] |= GEOM_GRIPPER
        kind[self.ids.part_geoms] |= GEOM_PART
        kind[self.ids.proxy_geom] |= GEOM_PART  # the table meets the part through it
        kind[self.ids.table_geom] |= GEOM_TABLE
        kind[self.ids.fixture_geoms] |= GEOM_FIXTURE
        kind[self.ids.finger_geoms[0]] |= GEOM_LEFT
        kind[self.ids.finger_geoms[1]] |= GEOM_RIGHT
        self.kinds: list[int] = kind.tolist()
        joint = mujoco.mjtObj.mjOBJ_JOINT
        self.finger_joints = [mujoco.mj_name2id(self.model, joint, n) for n in ("finger_left", "finger_right")]
        self.vertices = np.asarray(part.mesh.vertices, dtype=np.float64)

    # --- moving on ------------------------------------------------------------------------------

    def step(self, n: int) -> None:
        """Advance ``n`` steps, checking the state every ``chunk`` steps (counted in ``steps``;
        raises :class:`InvalidTrial` on an instability or a too deep contact)."""
        chunk = self.config.chunk
        while n > 0:
            k = min(n, chunk)
            mujoco.mj_step(self.model, self.data, nstep=k)
            self.partial_contacts = False
            self.steps += k
            n -= k
            self._check()

    def lift_hand_if_clear(self, height: float) -> bool:
        """Raise the hand ``height`` (m) at once, at rest, if it touches neither the part nor the
        fixture anywhere on the way (an open hand's rise: simulating it would change nothing but
        the clock): checked at heights closer together than the pads are tall, so the checks'
        boxes cover the whole path. Otherwise the hand stays where it is. Whether it rose."""
        d, ids, model = self.data, self.ids, self.model
        z = ids.hand_qpos + 2
        start = float(d.qpos[z])
        checks = math.ceil(height / (self.gripper.pad_height / 2))
        for k in range(checks + 1):
            d.qpos[z] = start + height * k / checks
            mujoco.mj_forward(model, d)
            if self.touching(GEOM_GRIPPER, GEOM_PART | GEOM_FIXTURE):
                d.qpos[z] = start
                mujoco.mj_forward(model, d)
                return False
        d.qvel[ids.hand_dof : ids.hand_dof + 4] = 0.0
        mujoco.mj_forward(model, d)
        return True

    def step_counts(self) -> tuple[int, float]:
        """The steps taken since the trial began and the deepest contact seen at the checks (m)."""
        return self.steps, self.penetration

    def begin_trial(self) -> None:
        """A new trial begins: the counters start from zero and ``trials`` counts it."""
        self.restore_counts(0, 0.0)
        self.trials += 1

    def restore_counts(self, steps: int, penetration: float) -> None:
        """Set the counters back to what :meth:`step_counts` said, together with a restored
        simulation state (the instability check compares the step count with the clock); (0, 0.0)
        at a trial's start."""
        self.steps, self.penetration = steps, penetration

    # --- the state now ----------------------------------------------------------------------------

    def touching(self, kind_a: int, kind_b: int) -> bool:
        """Whether a geom of kind ``kind_a`` touches one of ``kind_b`` (bit masks of the ``GEOM_*``
        kinds)."""
        return self.touching_each(((kind_a, kind_b),))[0]

    def touching_each(self, queries: tuple[tuple[int, int], ...]) -> list[bool]:
        """:meth:`touching` for each (``kind_a``, ``kind_b``) of ``queries``, in one pass over the
        contacts (ended once every query has its answer)."""
        found = [False] * len(queries)
        if self.partial_contacts and any((a & HAND and b & GEOM_PART) or (b & HAND and a & GEOM_PART) for a, b in queries):
            mujoco.mj_collision(self.model, self.data)
            self.partial_contacts = False
        n = self.data.ncon
        if n == 0:
            return found
        kind, left = self.kinds, len(queries)
        for g1, g2 in self.data.contact.geom[:n].tolist():
            k1, k2 = kind[g1], kind[g2]
            for q, (a, b) in enumerate(queries):
                if not found[q] and ((k1 & a and k2 & b) or (k2 & a and k1 & b)):
                    found[q], left = True, left - 1
            if not left:
                break
        return found

    def hand_height(self) -> float:
        """The hand's grasp point's height now (m, world): :meth:`hand_pose`'s z, without building it."""
        return float(self.data.qpos[self.ids.hand_qpos + 2]) + 0.5

    def hand_pose(self) -> NDArray[np.float64]:
        """The hand now: x, y, z of the grasp point (m, world) and its yaw (rad)."""
        h = self.ids.hand_qpos
        x, y, z, yaw = self.data.qpos[h : h + 4]
        return np.array([x, y, z + 0.5, yaw])

    def part_qpos(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The part frame's position and quaternion now, as simulated (copies; the quaternion as
        integrated, not normalised)."""
        q = self.data.qpos[self.ids.part_qpos : self.ids.part_qpos + 7]
        return q[:3].copy(), q[3:].copy()

    def part_pose_now(self) -> Pose:
        """The part frame's pose now (world; the quaternion normalised)."""
        pos, quat = self.part_qpos()
        return Pose(tuple(pos), tuple(quat / np.linalg.norm(quat)))

    def centre_world(self) -> NDArray[np.float64]:
        """The part's geometric centre now (m, world)."""
        pos, quat = self.part_qpos()
        return Pose(tuple(pos), tuple(quat)).apply(self.centre)

    def world_vertices(self, pose: Pose) -> NDArray[np.float64]:
        """The part's mesh vertices (m, world) with the part frame at ``pose``."""
        return pose.apply(self.vertices)

    def snapshot(self) -> dict[str, Any]:
        """The scene's state for the pictures: the part's pose, the hand (:meth:`hand_pose`) and
        the fingers' joint positions (m)."""
        pos, quat = self.part_qpos()
        f = self.ids.finger_qpos
        return {
            "part": Pose(tuple(pos), tuple(quat / np.linalg.norm(quat))),
            "hand": self.hand_pose(),
            "fingers": (float(self.data.qpos[f[0]]), float(self.data.qpos[f[1]])),
        }

    def _check(self) -> None:
        d = self.data
        # On a NaN or huge qpos/qvel/qacc MuJoCo warns and resets the simulation itself (time back
        # to 0), after which the trial would go on from a fresh state: a clock that does not
        # show every step taken means such a reset happened.
        if abs(d.time - self.steps * self.model.opt.timestep) > 0.5 * self.model.opt.timestep:
            raise InvalidTrial("instability")
        if d.ncon:
            depth = -min(d.contact.dist[: d.ncon].tolist())
            self.penetration = max(self.penetration, depth)
            if depth > self.config.max_penetration:
                raise InvalidTrial("penetration")
