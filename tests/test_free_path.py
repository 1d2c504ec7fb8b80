"""The held part's free way, simulated once and replayed (asmgrasp.sim.free_path): the physics it
rests on (a held part's free motion is the same wherever and however turned the hand is placed), the
replay's bookkeeping, and insertions with and without it."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from asmgrasp.errors import ConfigError
from asmgrasp.parts import FAMILIES, generate_part
from asmgrasp.sim.free_path import FreePath
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.insert_config import InsertConfig
from asmgrasp.sim.sampling import sample_grasps
from asmgrasp.types import Grasp


@cache
def _held() -> tuple[InsertionSimulator, Grasp, int]:
    """A gear's insertion simulator, a grasp of it that lifts, and the trial's seed."""
    sim = InsertionSimulator(generate_part(FAMILIES["gear"], 23, 0))
    for k, g in enumerate(sample_grasps(sim.part, 100, np.random.default_rng(3))):
        if sim.run(g, k, "exact").lifted:
            return sim, g, k
    raise AssertionError("no grasp of the gear lifted")


def _descend_high(sim: InsertionSimulator, hand: np.ndarray, psi: float, chunks: int) -> list[np.ndarray]:
    """Carry the held part to ``hand`` (well above the fixture) at yaw ``psi`` and lower it for
    ``chunks`` chunks through free space; the states at the chunks' ends, in the placed hand's frame."""
    m = sim.motions
    m.carry(hand, psi)
    path = m.path
    out = []
    d, ids = sim.data, sim.ids
    d.ctrl[ids.act_z] = -m.insert_config.descent_speed
    for _ in range(chunks):
        m.advance(sim.config.chunk)
        out.append(np.concatenate([path._canonical_qpos(d.qpos), path._canonical_velocity(d.qvel)]))
    return out


def test_a_held_parts_free_motion_is_the_same_in_the_placed_hands_frame_wherever_it_is_placed() -> None:
    """The premise of the replay: from the same held state, the motion through free space after a
    carry to two poses 12 cm and 100 degrees apart is the same in the placed hand's frame (within
    1e-9 m, rad and their rates: the last bits of a turn), while the part goes down by millimetres."""
    sim, g, k = _held()
    plain = InsertionSimulator(sim.part, insert_config=InsertConfig(replay_free=False))
    assert plain.run(g, k, "exact").lifted
    held = plain.motions.save()
    a = _descend_high(plain, np.array([0.50, 0.05, 0.25]), 0.3, 20)
    plain.motions.restore(held)
    b = _descend_high(plain, np.array([0.62, -0.07, 0.21]), 0.3 + math.radians(100), 20)
    gap = max(float(np.abs(x - y).max()) for x, y in zip(a, b, strict=True))
    moved = float(np.abs(a[-1][:7] - a[0][:7]).max())  # the part's pose in the placed hand's frame
    assert gap < 1e-9, gap
    assert moved > 0.003, moved


def test_later_attempts_replay_the_recorded_way_and_end_as_the_simulated_ones() -> None:
    """A gear's insertions with the free way replayed and simulated: the same attempts succeed, the
    errors agree within 0.1 mm, and most of the later attempts' free chunks were replayed."""
    sim, _, _ = _held()
    plain = InsertionSimulator(sim.part, insert_config=InsertConfig(replay_free=False))
    compared = 0
    before = sim.motions.path.replayed
    for k, g in enumerate(sample_grasps(sim.part, 40, np.random.default_rng(5))):
        a = plain.insert(g, "true", 500 + k, "exact")
        if not a.lifted:
            continue
        b = sim.insert(g, "true", 500 + k, "exact")
        assert [x.success for x in a.attempts] == [x.success for x in b.attempts], k
        assert a.best == b.best and a.steps == b.steps, k
        for x, y in zip(a.attempts, b.attempts, strict=True):
            assert abs(x.error - y.error) < 1e-4, (k, x.id, x.error, y.error)
        compared += 1
        if compared == 4:
            break
    assert compared == 4
    assert sim.motions.path.replayed - before > 40
    assert plain.motions.path.replayed == 0


def test_the_replay_is_left_where_the_commands_differ_and_restarted_by_a_new_trial() -> None:
    """A chunk under other commands than the recorded one is simulated, and so is every chunk
    after it in that attempt; a new trial's first attempt records afresh."""
    sim, g, k = _held()
    assert sim.run(g, k, "exact").lifted
    held, m = sim.motions.save(), sim.motions
    _descend_high(sim, np.array([0.5, 0.0, 0.25]), 0.0, 4)
    path: FreePath = m.path
    recorded = len(path._chunks)
    assert recorded == 5  # the carry's chunk and four of the descent
    m.restore(held)
    replayed = path.replayed
    m.carry(np.array([0.55, 0.02, 0.24]), 1.0)  # the carry's chunk: replayed
    assert path.replayed == replayed + 1
    sim.data.ctrl[sim.ids.act_z] = -0.5 * m.insert_config.descent_speed  # another command
    m.advance(sim.config.chunk)
    m.advance(sim.config.chunk)
    assert path.replayed == replayed + 1 and path._index is None
    assert sim.run(g, k, "exact").lifted  # a new trial (the same seed): its carry starts a new recording
    m.carry(np.array([0.5, 0.0, 0.25]), 0.0)
    assert len(path._chunks) == 1 and path.replayed == replayed + 1
    with pytest.raises(ConfigError, match="replay_free"):
        InsertConfig(replay_free="yes")  # type: ignore[arg-type]
