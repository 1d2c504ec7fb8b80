"""The wrist compliant in yaw about the held part's own mating axis while it searches
(:class:`YawCompliance`): what a remote-centre-compliance device does, or a force-controlled arm
whose stiffness frame is set at the part's tip. The torque the fixture puts on hand and part about
that axis (what a wrist's force-torque sensor tells, taken to the axis) turns the hand about it,
against a spring back to the commanded yaw. Two pins' chamfers turn a plate onto both pins; a round
peg's chamfer pushes through its axis and turns nothing, and the part is not pushed sideways by the
turn (the turn is about the part, not about the hand's own axis, as ``Search.twist``'s is).

An admittance on the arm's commands, once per control chunk: the yaw's rate is the torque beyond a
dead band less the spring's, over a damping (capped); the hand's x, y and yaw commands turn by it
about the axis. Frames: world z up; SI units (m, rad, N m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from asmgrasp.sim.engine import GEOM_FIXTURE, GEOM_GRIPPER, GEOM_PART, Scene

#: Torque about the axis below which the wrist does not turn (N m: the pads' and the contacts'
#: friction while the spiral slides, measured at 0.002-0.02 N m on the round pegs).
DEAD_BAND = 0.005
#: The admittance's damping (N m s/rad) and its fastest turn (rad/s).
DAMPING = 0.2
MAX_RATE = 0.5


def fixture_torque(scene: Scene, centre: NDArray[np.float64]) -> float:
    """The torque (N m) about the vertical through ``centre`` (world x, y) that the fixture's contacts
    put on the part and the gripper now."""
    d, m, kind = scene.data, scene.model, scene.kinds
    held = GEOM_PART | GEOM_GRIPPER
    tau = 0.0
    force = np.empty(6)
    for i in range(d.ncon):
        con = d.contact[i]
        k1, k2 = kind[con.geom1], kind[con.geom2]
        if k1 & GEOM_FIXTURE and k2 & held:
            sign = 1.0  # the contact frame's force is geom1's on geom2
        elif k2 & GEOM_FIXTURE and k1 & held:
            sign = -1.0
        else:
            continue
        mujoco.mj_contactForce(m, d, i, force)
        f = sign * (con.frame.reshape(3, 3).T @ force[:3])
        r = con.pos[:2] - centre
        tau += float(r[0] * f[1] - r[1] * f[0])
    return tau


@dataclass
class YawCompliance:
    """The wrist's yaw compliance about the part's mating axis: ``compliance`` rad per N m (the
    spring's inverse), the axis where the robot believes it is in the hand's frame (``in_hand``,
    x, y m); what it has turned so far (``turned``, rad) and moved the hand by (``shift``, world x, y m)."""

    compliance: float
    in_hand: NDArray[np.float64]
    turned: float = 0.0
    shift: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))

    def axis(self, scene: Scene) -> NDArray[np.float64]:
        """Where the axis is now (world x, y), carried by the hand."""
        x, y, _, yaw = scene.hand_pose()
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([x + c * self.in_hand[0] - s * self.in_hand[1], y + s * self.in_hand[0] + c * self.in_hand[1]])

    def step(self, scene: Scene, seconds: float) -> None:
        """One chunk of the admittance: turn the hand's commands about the axis by the torque's rate."""
        ids, d = scene.ids, scene.data
        centre = self.axis(scene)
        tau = fixture_torque(scene, centre)
        drive = (tau - math.copysign(DEAD_BAND, tau) if abs(tau) > DEAD_BAND else 0.0) - self.turned / self.compliance
        turn = max(-MAX_RATE, min(MAX_RATE, drive / DAMPING)) * seconds
        if turn == 0.0:
            return
        c, s = math.cos(turn), math.sin(turn)
        rel = np.array([d.ctrl[ids.act_x], d.ctrl[ids.act_y]]) - centre
        moved = centre + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
        self.shift += moved - (centre + rel)
        self.turned += turn
        d.ctrl[ids.act_x], d.ctrl[ids.act_y] = moved
        d.ctrl[ids.act_yaw] += turn
