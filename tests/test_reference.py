"""The time-varying reference (13)-(16): rigid fit, quintic profiles, end conditions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vscli.errors import SimulationError
from vscli.reference import ReferenceTrajectory, fit_rigid, quintic

SEED = 1312
T_F = 6.0


def _features(rng: np.random.Generator, n: int = 6) -> NDArray[np.float64]:
    return rng.normal(scale=0.1, size=(n, 3)) + np.array([0.0, 0.0, 0.8])


def _moved(
    s: NDArray[np.float64], rotvec: NDArray[np.float64], p: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.asarray(s @ Rotation.from_rotvec(rotvec).as_matrix().T + p)


def test_quintic_profile_end_conditions() -> None:
    assert quintic(0.0, T_F) == (0.0, 0.0, 0.0)
    assert quintic(T_F, T_F) == (1.0, 0.0, 0.0)
    assert quintic(-1.0, T_F) == (0.0, 0.0, 0.0)
    assert quintic(T_F + 3.0, T_F) == (1.0, 0.0, 0.0)
    sigma, dsigma, _ = quintic(T_F / 2, T_F)
    assert sigma == pytest.approx(0.5)
    assert dsigma == pytest.approx(1.875 / T_F)  # peak velocity of the quintic
    # derivatives agree with finite differences of sigma inside the interval
    h = 1e-5
    for t in (0.3, 1.7, 3.0, 5.2):
        s_m, d_m, _ = quintic(t - h, T_F)
        s_p, d_p, _ = quintic(t + h, T_F)
        _, d, dd = quintic(t, T_F)
        assert (s_p - s_m) / (2 * h) == pytest.approx(d, rel=1e-8)
        assert (d_p - d_m) / (2 * h) == pytest.approx(dd, rel=1e-6, abs=1e-10)
    ts = np.linspace(0, T_F, 200)
    sig = np.array([quintic(t, T_F)[0] for t in ts])
    assert np.all(np.diff(sig) >= 0) and sig.min() >= 0 and sig.max() <= 1


def test_fit_rigid_recovers_a_known_transform_and_is_least_squares() -> None:
    rng = np.random.default_rng(SEED)
    src = _features(rng, 8)
    rot = Rotation.from_rotvec([0.4, -1.2, 0.7]).as_matrix()
    p = np.array([0.1, -0.3, 0.25])
    r_fit, p_fit = fit_rigid(src, src @ rot.T + p)
    np.testing.assert_allclose(r_fit, rot, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_fit, p, rtol=0, atol=1e-12)
    # with noise: the fit beats nearby rotations (it is the least-squares minimiser (16))
    dst = src @ rot.T + p + rng.normal(scale=0.01, size=src.shape)
    r_fit, p_fit = fit_rigid(src, dst)
    cost = np.sum((src @ r_fit.T + p_fit - dst) ** 2)
    for _ in range(20):
        r_alt = Rotation.from_rotvec(rng.normal(scale=1e-3, size=3)).as_matrix() @ r_fit
        p_alt = dst.mean(0) - r_alt @ src.mean(0)
        assert np.sum((src @ r_alt.T + p_alt - dst) ** 2) > cost
    assert np.linalg.det(r_fit) == pytest.approx(1.0)


def test_fit_rigid_never_returns_a_reflection() -> None:
    rng = np.random.default_rng(SEED + 1)
    src = _features(rng, 5)
    mirrored = src * [1.0, 1.0, -1.0]
    r_fit, _ = fit_rigid(src, mirrored)
    assert np.linalg.det(r_fit) == pytest.approx(1.0)


def test_fit_rigid_refuses_degenerate_features() -> None:
    line = np.outer(np.linspace(0, 1, 4), [1.0, 2.0, 3.0])
    with pytest.raises(SimulationError, match="not on one line"):
        fit_rigid(line, line + 0.1)
    with pytest.raises(ValueError, match="dst: expected shape"):
        fit_rigid(np.zeros((4, 3)), np.zeros((5, 3)))


def test_reference_start_end_and_zero_velocity_acceleration_at_both_ends() -> None:
    rng = np.random.default_rng(SEED + 2)
    s0 = _features(rng)
    target = _moved(s0, np.array([0.3, -0.5, 0.9]), np.array([0.05, 0.1, -0.2]))
    target = target + rng.normal(scale=0.003, size=target.shape)  # not exactly rigid
    ref = ReferenceTrajectory.from_features(s0, target, T_F)
    np.testing.assert_array_equal(ref.at(0.0), s0)
    r_fit, p_fit = fit_rigid(s0, target)
    np.testing.assert_allclose(ref.at(T_F), s0 @ r_fit.T + p_fit, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.final(), s0 @ r_fit.T + p_fit, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.at(T_F + 10.0), ref.final(), rtol=0, atol=0)
    h = 1e-4
    for t in (0.0, T_F):
        # finite differences of at(), one-sided across the ends where the profile is constant
        vel_fd = (ref.at(t + h) - ref.at(t - h)) / (2 * h)
        acc_fd = (ref.at(t + h) - 2 * ref.at(t) + ref.at(t - h)) / h**2
        assert np.abs(vel_fd).max() < 1e-8
        assert np.abs(acc_fd).max() < 1e-3  # O(h) of a jerk-continuous profile
        assert np.abs(ref.velocity(t)).max() == 0.0
        assert np.abs(ref.acceleration(t)).max() == 0.0


def test_reference_velocity_and_acceleration_match_finite_differences() -> None:
    rng = np.random.default_rng(SEED + 3)
    s0 = _features(rng)
    ref = ReferenceTrajectory.from_features(
        s0, _moved(s0, np.array([-1.0, 0.4, 2.0]), np.array([0.3, 0, 0.1])), T_F
    )
    h = 1e-4
    for t in (0.4, 2.2, 3.0, 4.9):
        vel_fd = (ref.at(t + h) - ref.at(t - h)) / (2 * h)
        acc_fd = (ref.at(t + h) - 2 * ref.at(t) + ref.at(t - h)) / h**2
        np.testing.assert_allclose(ref.velocity(t), vel_fd, rtol=0, atol=1e-8)
        np.testing.assert_allclose(ref.acceleration(t), acc_fd, rtol=0, atol=1e-5)


def test_pure_translation_target_is_recovered_exactly() -> None:
    rng = np.random.default_rng(SEED + 4)
    s0 = _features(rng)
    p = np.array([0.12, -0.04, 0.3])
    ref = ReferenceTrajectory.from_features(s0, s0 + p, T_F)
    assert np.all(np.isfinite(ref.axis))
    assert ref.theta_f == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(ref.p_f, p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.final(), s0 + p, rtol=0, atol=1e-12)
    # halfway the points have moved half the way along a straight line
    np.testing.assert_allclose(ref.at(T_F / 2), s0 + p / 2, rtol=0, atol=1e-12)
    # exactly identical features: θ_f = 0 exactly, still a unit axis and no NaN anywhere
    still = ReferenceTrajectory.from_features(s0, s0, T_F)
    assert still.theta_f == 0.0 or still.theta_f < 1e-14
    assert np.linalg.norm(still.axis) == pytest.approx(1.0)
    for t in (0.0, 1.0, T_F):
        assert np.all(np.isfinite(still.velocity(t))) and np.all(np.isfinite(still.acceleration(t)))


@pytest.mark.parametrize("angle", [0.2, 1.5, 3.0])
def test_pure_rotation_target_is_recovered_exactly(angle: float) -> None:
    rng = np.random.default_rng(SEED + 5)
    s0 = _features(rng)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    target = _moved(s0, axis * angle, np.zeros(3))
    ref = ReferenceTrajectory.from_features(s0, target, T_F)
    assert ref.theta_f == pytest.approx(angle, abs=1e-12)
    np.testing.assert_allclose(ref.axis, axis, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.p_f, 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.final(), target, rtol=0, atol=1e-12)
    # the rotation is about a fixed axis: the axis component of every point is constant
    for t in (1.0, 3.0, 5.0):
        np.testing.assert_allclose(ref.at(t) @ axis, s0 @ axis, rtol=0, atol=1e-12)


coord = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(
    rotvec=st.tuples(coord, coord, coord).map(lambda v: np.array(v) * 3.0),
    p=st.tuples(coord, coord, coord).map(np.array),
    seed=st.integers(0, 2**31),
)
def test_reference_is_rigid_at_all_times(
    rotvec: NDArray[np.float64], p: NDArray[np.float64], seed: int
) -> None:
    """Invariant: s*(t) is a rigid motion of s(0) for every t, and s*(t_f) hits a rigid target."""
    if np.linalg.norm(rotvec) > np.pi - 1e-3:  # keep away from the axis flip at exactly π
        rotvec = rotvec / np.linalg.norm(rotvec) * (np.pi - 1e-3)
    s0 = _features(np.random.default_rng(seed), 5)
    target = _moved(s0, rotvec, p)
    ref = ReferenceTrajectory.from_features(s0, target, T_F)
    np.testing.assert_allclose(ref.final(), target, rtol=0, atol=1e-10)
    d0 = np.linalg.norm(s0[:, None] - s0[None], axis=-1)
    for t in (0.5, 2.5, 4.5):
        st_ = ref.at(t)
        np.testing.assert_allclose(np.linalg.norm(st_[:, None] - st_[None], axis=-1), d0, rtol=0, atol=1e-12)


def test_direct_construction_converts_integer_arrays_and_checks_fields() -> None:
    ref = ReferenceTrajectory(
        s0=np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]]),
        axis=np.array([0, 0, 1]),
        theta_f=0.5,
        p_f=np.array([0, 0, 0.1]),
        t_f=2,
    )
    assert ref.axis.dtype == np.float64 and isinstance(ref.t_f, float)
    np.testing.assert_allclose(ref.final()[0], [0.0, 0.0, 1.1], atol=1e-15)
    with pytest.raises(ValueError, match="axis: expected a unit vector"):
        ReferenceTrajectory(s0=np.ones((3, 3)), axis=np.array([0, 0, 2]), theta_f=0.5, p_f=np.zeros(3), t_f=2)
    with pytest.raises(ValueError, match="t_f: expected a duration > 0"):
        ReferenceTrajectory.from_features(np.eye(3), np.eye(3), 0.0)
