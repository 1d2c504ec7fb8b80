"""The hand seen in the in-hand view (perception.hand): the fingers' points registered to the
gripper's boxes give the view pose's placement error, only along the directions they pin down, and
the in-hand estimate read against them no longer carries that error (issue 38's sloppy world)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asmgrasp import api
from asmgrasp.cell import load_cell_file
from asmgrasp.perception.hand import HandConfig, fit_hand, nearest_faces
from asmgrasp.planner.observe import ObserveConfig, Observer
from asmgrasp.sim.inhand import Boxes
from asmgrasp.sim.insert import InsertionSimulator

SLOPPY = Path(__file__).resolve().parents[1] / "docs" / "results" / "cells" / "franka_hand_sloppy.toml"


def _two_pads() -> Boxes:
    """Two 20 x 8 x 20 mm pads 30 mm apart, turned 30 deg about z."""
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centres = np.array([rot @ [0.0, 0.019, 0.0], rot @ [0.0, -0.019, 0.0]])
    return Boxes(centres, np.stack([rot, rot]), np.array([[0.01, 0.004, 0.01]] * 2))


def _on_faces(
    boxes: Boxes, faces: list[tuple[int, float]], per_face: int, rng: np.random.Generator, inset: float = 0.0
) -> np.ndarray:
    """Points on the named faces ((axis, sign) of every box), ``inset`` (m) in from their edges."""
    out = []
    for c, r, h in zip(boxes.centres, boxes.rotations, boxes.halves, strict=True):
        for axis, sign in faces:
            q = rng.uniform(-h + inset, h - inset, (per_face, 3))
            q[:, axis] = sign * h[axis]
            out.append(c + q @ r.T)
    return np.concatenate(out)


@settings(max_examples=25, deadline=None)
@given(st.floats(-0.0015, 0.0015), st.floats(-0.0015, 0.0015), st.floats(-0.0015, 0.0015), st.integers(0, 2**31 - 1))
def test_a_shifted_view_of_three_faces_is_put_back(dx: float, dy: float, dz: float, seed: int) -> None:
    """Points on the bottoms, the outer sides and the fronts, moved by a placement error and noised
    by 0.2 mm: the fit finds the error within 0.05 mm, all three directions pinned."""
    rng = np.random.default_rng(seed)
    boxes = _two_pads()
    pts = _on_faces(boxes, [(2, -1.0), (0, 1.0)], 150, rng)
    pts = np.concatenate([pts, _on_faces(Boxes(boxes.centres[:1], boxes.rotations[:1], boxes.halves[:1]), [(1, 1.0)], 150, rng)])
    offset = np.array([dx, dy, dz])
    seen = pts - offset + rng.normal(0.0, 0.0002, pts.shape)
    fit = fit_hand(seen, boxes)
    assert fit.pinned == 3
    assert np.linalg.norm(fit.shift - offset) < 5e-5
    assert fit.inliers > 0.9


def test_the_bottoms_alone_pin_the_height_only() -> None:
    """Seen only from straight below (the bottoms' middles, not their edges, which would tell the
    outline), the pads tell the height and nothing across: x, y stay zero."""
    rng = np.random.default_rng(3)
    boxes = _two_pads()
    pts = _on_faces(boxes, [(2, -1.0)], 200, rng, inset=0.0015)
    fit = fit_hand(pts - np.array([0.0008, -0.0006, 0.0004]), boxes)
    assert fit.pinned == 1
    np.testing.assert_allclose(fit.shift, [0.0, 0.0, 0.0004], atol=2e-5)


def test_too_few_points_or_a_far_fit_give_no_shift() -> None:
    rng = np.random.default_rng(4)
    boxes = _two_pads()
    few = _on_faces(boxes, [(2, -1.0)], 10, rng)
    assert fit_hand(few, boxes).pinned == 0  # 20 points, fewer than min_points
    pts = _on_faces(boxes, [(2, -1.0), (0, 1.0), (1, 1.0)], 100, rng)
    far = fit_hand(pts - np.array([0.0, 0.0, 0.0025]), boxes, HandConfig(max_shift_m=0.002))
    assert far.pinned == 0 and not far.shift.any()


def test_nearest_faces_signs_outward() -> None:
    boxes = _two_pads()
    below = boxes.centres[0] + np.array([0.0, 0.0, -0.0105])  # 0.5 mm under the first pad's bottom
    inside = boxes.centres[0] + np.array([0.0, 0.0, -0.0095])  # 0.5 mm above it, inside
    d, n = nearest_faces(np.stack([below, inside]), boxes)
    np.testing.assert_allclose(d, [0.0005, -0.0005], atol=1e-12)
    np.testing.assert_allclose(n, [[0.0, 0.0, -1.0]] * 2, atol=1e-12)


@pytest.mark.parametrize("hand", [False, True])
def test_the_sloppy_view_read_against_the_fingers(hand: bool) -> None:
    """In a world of 0.5 mm placement error the view pose's error is in the estimate read against
    the commanded hand (0.3 mm and more here), and gone (under 0.1 mm) read against the fingers."""
    part = api.generate_part("gear", seed=5, index=1)
    planned = api.plan(part, seed=1)
    sim = InsertionSimulator(part, cell=load_cell_file(SLOPPY))
    g = sim.run(planned.plan.best.grasp, 1)
    assert g.lifted
    c = np.asarray(part.geometric_center)
    truth = sim.part_pose_now().apply(c)
    obs = Observer(sim, part, planned.plan.estimate, seed=7, config=ObserveConfig(hand=hand))
    obs(g)
    assert obs.last is not None and obs.last.pose is not None, obs.last
    err = float(np.linalg.norm(obs.last.pose.apply(c) - truth))
    rng = np.random.default_rng([7, 0x1A4D])  # the view's own draw: the view pose's placement error
    robot = sim.cell.robot
    offset = rng.normal(0.0, [robot.place_xy_std, robot.place_xy_std, robot.place_z_std])
    if hand:
        assert obs.hand is not None and obs.hand.pinned == 3
        np.testing.assert_allclose(obs.hand.shift, offset, atol=1e-4)
        assert err < 1e-4
    else:
        assert obs.hand is None
        assert err > 0.5 * np.linalg.norm(offset) > 1.5e-4
