from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from asmgrasp import Displacement, Grasp, InputError, Pose
from asmgrasp.types import wrap_angle, wrap_half_turn

angles = st.floats(-50.0, 50.0, allow_nan=False)


@given(angles)
def test_wrap_angle_range_and_equivalence(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@given(angles)
def test_wrap_half_turn_range_and_equivalence(a: float) -> None:
    w = wrap_half_turn(a)
    assert -math.pi / 2 <= w < math.pi / 2
    # same line: the direction differs by a multiple of pi
    assert abs(math.sin(w - a)) < 1e-9


def test_wrap_boundaries() -> None:
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_half_turn(math.pi / 2) == -math.pi / 2


@given(st.floats(-1, 1), st.floats(-1, 1), angles)
def test_planar_pose_yaw_and_apply(x: float, y: float, yaw: float) -> None:
    pose = Pose.planar(x, y, yaw)
    assert math.isclose(math.cos(pose.yaw - yaw), 1.0, abs_tol=1e-9)
    p = pose.apply([1.0, 0.0, 0.0])
    np.testing.assert_allclose(p, [x + math.cos(yaw), y + math.sin(yaw), 0.0], atol=1e-12)
    np.testing.assert_allclose(pose.rotation_matrix() @ pose.rotation_matrix().T, np.eye(3), atol=1e-12)


def test_pose_rejects_bad_values() -> None:
    with pytest.raises(InputError, match=r"pose quaternion must have unit norm, got norm 2"):
        Pose((0, 0, 0), (2, 0, 0, 0))
    with pytest.raises(InputError, match=r"pose position must be finite"):
        Pose((0, float("nan"), 0))
    with pytest.raises(InputError, match=r"pose position must have shape \(3,\), got \(2,\)"):
        Pose((0, 0))  # type: ignore[arg-type]


def test_pose_json_round_trip() -> None:
    pose = Pose.planar(0.1, -0.2, 0.7, z=0.3)
    assert Pose.from_json(pose.to_json()) == pose
    with pytest.raises(InputError, match="a pose must be an object"):
        Pose.from_json([1, 2, 3])


def test_grasp_range_and_errors() -> None:
    g = Grasp(0.01, 0.0, 0.02, -math.pi / 2)
    assert g.as_array()[3] == -math.pi / 2
    with pytest.raises(InputError, match=r"gtheta must be in \[-pi/2, pi/2\), got 1.5707963"):
        Grasp(0.0, 0.0, 0.0, math.pi / 2)
    with pytest.raises(InputError, match="must be finite"):
        Grasp(float("nan"), 0.0, 0.0, 0.0)
    assert Grasp.wrapped(0, 0, 0, math.pi / 2 + 0.1).gtheta == pytest.approx(-math.pi / 2 + 0.1)


def test_displacement_range() -> None:
    assert Displacement.zero().as_array().tolist() == [0.0, 0.0, 0.0, 0.0]
    assert Displacement(0, 0, 0, math.pi).dtheta == math.pi
    with pytest.raises(InputError, match=r"dtheta must be in \(-pi, pi\]"):
        Displacement(0, 0, 0, -math.pi)


def test_a_pose_is_built_to_the_bit_as_numpy_would_and_refuses_the_same_inputs() -> None:
    """The pose's fast checks (plain floats, no NumPy round trip) give the position and the
    normalised quaternion exactly as ``q / np.linalg.norm(q)`` does, and refuse what it refused."""
    rng = np.random.default_rng(40)
    for _ in range(2000):
        q = rng.normal(size=4)
        q = q / np.linalg.norm(q) * (1 + rng.uniform(-9e-7, 9e-7))
        p = rng.normal(size=3)
        for position, quaternion in ((tuple(p), tuple(q)), (p, q), (list(p), list(q))):
            pose = Pose(position, quaternion)
            assert pose.position == tuple(float(v) for v in p)
            assert pose.quaternion == tuple(float(v) for v in q / np.linalg.norm(q))
    for position, quaternion, says in (
        ((0, 0, float("nan")), (1, 0, 0, 0), "finite"),
        ((0, 0), (1, 0, 0, 0), "shape"),
        (("a", 0, 0), (1, 0, 0, 0), "finite numbers"),
        ((0, 0, 0), (1e200, 0, 0, 0), "norm inf"),
        ((0, 0, 0), (2, 0, 0, 0), "norm 2"),
        ([[0, 0, 0]], (1, 0, 0, 0), "shape"),
    ):
        with pytest.raises(InputError, match=says):
            Pose(position, quaternion)
