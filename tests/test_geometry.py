"""Rigid-motion conventions against SciPy oracles."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from vscli.geometry import (
    body_twist_between,
    check_pose,
    invert_pose,
    pose_from_tq,
    se3_exp,
    se3_log,
    tq_from_pose,
)
from vscli.recordings.sequence import PoseTrack, TwistTrack


def twist_hat(xi: np.ndarray) -> np.ndarray:
    w = xi[3:]
    out = np.zeros((4, 4))
    out[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    out[:3, 3] = xi[:3]
    return out


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, 2.0, 3.1])
def test_se3_exp_matches_scipy_expm(angle: float) -> None:
    rng = np.random.default_rng(1)
    xi = rng.normal(size=6)
    xi[3:] *= angle / np.linalg.norm(xi[3:])
    np.testing.assert_allclose(se3_exp(xi, 0.7), scipy.linalg.expm(twist_hat(xi * 0.7)), atol=1e-13)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6), st.floats(0.01, 1.0))
def test_log_inverts_exp(values: list[float], dt: float) -> None:
    xi = np.array(values)
    np.testing.assert_allclose(se3_log(se3_exp(xi, dt)) / dt, xi, atol=1e-9)
    np.testing.assert_allclose(body_twist_between(np.eye(4), se3_exp(xi, dt), dt), xi, atol=1e-9)


def test_pose_round_trip_and_inverse() -> None:
    rng = np.random.default_rng(2)
    q = Rotation.random(5, random_state=3).as_quat()
    t = rng.normal(size=(5, 3))
    poses = pose_from_tq(t, q)
    t2, q2 = tq_from_pose(poses)
    np.testing.assert_allclose(t2, t)
    np.testing.assert_allclose(np.abs(np.sum(q2 * q, axis=1)), 1.0, atol=1e-12)  # q and -q are one rotation
    np.testing.assert_allclose(invert_pose(poses) @ poses, np.broadcast_to(np.eye(4), (5, 4, 4)), atol=1e-12)
    assert check_pose(poses[0]).shape == (4, 4)
    with pytest.raises(ValueError, match="expected a rotation"):
        check_pose(np.diag([1.0, 2.0, 1.0, 1.0]))


def test_pose_track_interpolation_is_slerp_and_never_extrapolates() -> None:
    rot = Rotation.random(4, random_state=5)
    stamps = np.array([0, 10, 20, 30], dtype=np.int64) * 1_000_000
    track = PoseTrack(stamps, np.arange(12.0).reshape(4, 3), rot.as_quat())
    query = np.array([-1, 5_000_000, 25_000_000, 30_000_000, 31_000_000], dtype=np.int64)
    poses, inside = track.interpolate(query)
    assert inside.tolist() == [False, True, True, True, False]
    expected = Slerp(stamps.astype(float), rot)(query[1:4].astype(float)).as_matrix()
    np.testing.assert_allclose(poses[1:4, :3, :3], expected, atol=1e-12)
    np.testing.assert_allclose(poses[1, :3, 3], [1.5, 2.5, 3.5])
    assert np.isnan(poses[0]).all() and np.isnan(poses[4]).all()


def test_twist_track_holds_last_sample() -> None:
    track = TwistTrack(np.array([0, 100], dtype=np.int64), np.array([[1.0] * 6, [2.0] * 6]))
    values, covered = track.at(np.array([-5, 0, 50, 100, 150], dtype=np.int64))
    assert covered.tolist() == [False, True, True, True, True]
    np.testing.assert_allclose(values[1:, 0], [1.0, 1.0, 2.0, 2.0])
