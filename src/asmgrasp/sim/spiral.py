"""One round of the spiral search (:class:`asmgrasp.tasks.base.Search`) of the insertion's motions
(:class:`asmgrasp.sim.insert_motions.InsertionMotions`): where the lowered part stopped on the
fixture above its seat, the hand presses lightly and moves along an Archimedean spiral until the
part drops into an opening or the budget is spent. World frame, SI units.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from asmgrasp.sim.finger_floor import FLOOR_TOLERANCE
from asmgrasp.sim.wrist import YawCompliance
from asmgrasp.tasks.base import Search

#: How often a search's wiggle turns the hand either way (Hz).
WIGGLE_HZ = 2.0


class Searching(Protocol):
    """What a spiral round uses of the insertion's motions (:class:`asmgrasp.sim.insert_motions.InsertionMotions`)."""

    scene: Any  # asmgrasp.sim.engine.Scene
    insert_config: Any  # asmgrasp.sim.insert_config.InsertConfig
    wrist: YawCompliance | None
    searched: float
    search_found: bool
    xy_range: NDArray[np.float64]

    def advance(self, n: int) -> None: ...

    def hand_z(self) -> float: ...


def spiral_round(motions: Searching, search: Search, state: list[float], floor: float = -math.inf) -> bool:
    """The spiral search (:class:`asmgrasp.tasks.base.Search`) about where the descent first
    stalled, from where its last round stopped (``state``: centre x, y, angle, time; empty at
    the first round, filled here): whether the part dropped into an opening within the budget
    (the search's drop, or down to ``floor``, where the fingers land on the fixture), else the
    hand goes back to the centre. Its simulated time adds to ``motions.searched``."""
    scene, icfg = motions.scene, motions.insert_config
    cfg, d, ids = scene.config, scene.data, scene.ids
    model = scene.model
    model.actuator_forcerange[ids.act_z] = [-search.force, scene.cell.robot.push_z]
    model.actuator_forcerange[[ids.act_x, ids.act_y]] = [[-icfg.push_force, icfg.push_force]] * 2
    d.ctrl[ids.act_z] = -icfg.descent_speed  # pressing: the velocity loop saturates at the force limit
    dt = cfg.timestep * cfg.chunk
    if not state:
        state[:] = [float(d.ctrl[ids.act_x]), float(d.ctrl[ids.act_y]), 0.0, 0.0, float(d.ctrl[ids.act_yaw])]
    centre, (theta, t), yaw0 = np.array(state[:2]), state[2:4], state[4]
    start_t, z0 = t, motions.hand_z()
    b = search.pitch / (2 * math.pi)  # r = b theta
    found = False
    while t < search.time and b * theta <= search.radius:
        r = b * theta
        theta += search.speed * dt / max(math.hypot(r, b), 1e-9)  # ds = sqrt(r^2 + b^2) dtheta
        r = min(b * theta, search.radius)
        shift, turned = (motions.wrist.shift, motions.wrist.turned) if motions.wrist else (0.0, 0.0)  # the wrist's turn so far
        d.ctrl[ids.act_x], d.ctrl[ids.act_y] = centre + shift + r * np.array([math.cos(theta), math.sin(theta)])
        if search.wiggle:
            d.ctrl[ids.act_yaw] = yaw0 + turned + search.wiggle * math.sin(2 * math.pi * WIGGLE_HZ * t)
        motions.advance(cfg.chunk)
        t += dt
        if motions.hand_z() < max(z0 - search.drop, floor + FLOOR_TOLERANCE):
            found = True
            break
    if not found:  # nothing found within the budget: back to where the search began, the best guess
        d.ctrl[ids.act_yaw] = yaw0 + (motions.wrist.turned if motions.wrist else 0.0)
        centre = centre + (motions.wrist.shift if motions.wrist else 0.0)  # ... as the wrist has turned it
        back = np.array([d.ctrl[ids.act_x], d.ctrl[ids.act_y]])
        steps = max(1, math.ceil(float(np.linalg.norm(back - centre)) / (search.speed * dt)))
        for k in range(1, steps + 1):
            d.ctrl[ids.act_x], d.ctrl[ids.act_y] = back + (centre - back) * k / steps
            motions.advance(cfg.chunk)
            t += dt
    state[2:4] = [theta, t]
    motions.searched += t - start_t
    motions.search_found = motions.search_found or found
    d.ctrl[ids.act_z] = 0.0
    model.actuator_forcerange[[ids.act_x, ids.act_y]] = motions.xy_range
    return found
