"""The sampled-data model (10), (23) against independent oracles: SciPy expm, quadrature, FD."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from vscli.geometry import se3_exp
from vscli.model import (
    P_matrix,
    apply_interaction,
    dp3_domega,
    exp_neg_skew,
    interaction_matrix,
    p3,
    skew,
    skew_bar,
    step,
    step_euler,
    step_jacobian_twist,
)

T = 1.0 / 30.0
RNG_SEED = 20261212


def _unit(rng: np.random.Generator) -> NDArray[np.float64]:
    u = rng.normal(size=3)
    return u / np.linalg.norm(u)


def _twist_hat(twist: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.zeros((4, 4))
    out[:3, :3] = skew(twist[3:])
    out[:3, 3] = twist[:3]
    return out


# ‖ω‖T from exactly 0 through the series branch, its switch-over and up to π (and a bit beyond)
ANGLES = [0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.1, 0.49999, 0.5, 0.50001, 1.0, 2.0, 3.0, np.pi, 4.0]


def test_skew_is_the_cross_product() -> None:
    rng = np.random.default_rng(RNG_SEED)
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(skew(a).T, -skew(a))


def test_skew_bar_is_block_diagonal() -> None:
    w = np.array([0.3, -1.0, 2.0])
    bar = skew_bar(w, 3)
    assert bar.shape == (9, 9)
    for i in range(3):
        np.testing.assert_array_equal(bar[3 * i : 3 * i + 3, 3 * i : 3 * i + 3], skew(w))
    np.testing.assert_array_equal(bar[0:3, 3:6], np.zeros((3, 3)))


@pytest.mark.parametrize("x", ANGLES)
def test_P_equals_integral_of_expm(x: float) -> None:
    """P(ω) = ∫_0^T expm(-S̄(ω)σ) dσ to 1e-12 (quadrature of SciPy's expm, 2 points: 6x6 S̄)."""
    rng = np.random.default_rng(RNG_SEED + int(1e6 * x))
    w = _unit(rng) * x / T
    n = 2
    sbar = skew_bar(w, n)
    numeric, err = quad_vec(lambda sg: expm(-sbar * sg), 0.0, T, epsabs=1e-16, epsrel=1e-14)
    assert err < 1e-14
    np.testing.assert_allclose(P_matrix(w, T, n), numeric, rtol=0, atol=1e-12)
    # relative to its size (T ≈ 0.033) as well: the 1e-12 is not trivial
    assert np.abs(p3(w, T) - numeric[:3, :3]).max() <= 1e-12 * T


@pytest.mark.parametrize("x", ANGLES)
def test_exp_neg_skew_equals_expm(x: float) -> None:
    rng = np.random.default_rng(RNG_SEED + 1 + int(1e6 * x))
    w = _unit(rng) * x / T
    # SciPy's expm itself is off by ~3e-14 at ‖ω‖T = 4 (checked against mpmath at 40 digits)
    np.testing.assert_allclose(exp_neg_skew(w, T), expm(-skew(w) * T), rtol=0, atol=1e-13)
    rot = Rotation.from_rotvec(w * T).as_matrix()
    np.testing.assert_allclose(exp_neg_skew(w, T), rot.T, rtol=0, atol=1e-15)


def test_P_tends_to_T_identity_without_nan() -> None:
    for w in (np.zeros(3), np.array([1e-300, 0.0, 0.0]), np.array([0.0, 5e-324, 0.0])):
        block = p3(w, T)
        assert np.all(np.isfinite(block))
        np.testing.assert_allclose(block, T * np.eye(3), rtol=0, atol=1e-18)
        assert np.all(np.isfinite(dp3_domega(w, T)))


@pytest.mark.parametrize("x", [0.0, 1e-9, 1e-4, 0.3, 0.5, 0.7, 1.5, 3.0, np.pi])
def test_dp3_matches_central_differences(x: float) -> None:
    """∂P/∂ω_j from the closed form (23) vs central FD of p3, relative 1e-6 (also near ω = 0)."""
    rng = np.random.default_rng(RNG_SEED + 2 + int(1e6 * x))
    w = _unit(rng) * x / T
    h = 1e-4 * max(1.0, float(np.linalg.norm(w)))
    fd = np.stack([(p3(w + h * e, T) - p3(w - h * e, T)) / (2 * h) for e in np.eye(3)], axis=-1)
    analytic = dp3_domega(w, T)
    assert np.abs(analytic - fd).max() <= 1e-6 * np.abs(fd).max()


def test_dp3_at_zero_is_minus_half_T_squared_skew() -> None:
    # P ≈ T I - T²/2 S(ω) (33), so ∂P/∂ω_j at 0 = -T²/2 S(e_j)
    d = dp3_domega(np.zeros(3), T)
    for j in range(3):
        np.testing.assert_allclose(d[:, :, j], -0.5 * T * T * skew(np.eye(3)[j]), rtol=0, atol=1e-18)


@pytest.mark.parametrize("x", [0.0, 1e-9, 1e-3, 0.5, 1.0, 2.5, np.pi])
def test_one_step_equals_exact_rigid_motion(x: float) -> None:
    """s_{k+1} = s + P L(s) v equals R^T (s - p), (R, p) = expm(T twist^) (SciPy), to 1e-12."""
    rng = np.random.default_rng(RNG_SEED + 3 + int(1e6 * x))
    s = rng.normal(size=(7, 3)) + np.array([0.0, 0.0, 1.0])
    twist = np.concatenate([rng.normal(size=3) * 0.5, _unit(rng) * x / T])
    motion = expm(_twist_hat(twist) * T)
    rot, p = motion[:3, :3], motion[:3, 3]
    expected = (s - p) @ rot  # row form of R^T (s_i - p)
    np.testing.assert_allclose(step(s, twist, T), expected, rtol=0, atol=1e-12)
    # and the project's own se3_exp agrees with it
    np.testing.assert_allclose(se3_exp(twist, T), motion, rtol=0, atol=1e-12)


def test_euler_step_is_first_order_only() -> None:
    """Forward Euler is off by O(T²) for a rotating camera; the exact step is not."""
    rng = np.random.default_rng(RNG_SEED + 4)
    s = rng.normal(size=(5, 3)) + np.array([0.0, 0.0, 1.0])
    twist = np.array([0.1, -0.2, 0.3, 1.0, -2.0, 1.5])
    motion = expm(_twist_hat(twist) * T)
    exact = (s - motion[:3, 3]) @ motion[:3, :3]
    euler_err = np.abs(step_euler(s, twist, T) - exact).max()
    assert euler_err > 1e-4
    assert np.abs(step(s, twist, T) - exact).max() < 1e-14
    # pure translation: Euler is exact too
    np.testing.assert_allclose(
        step_euler(s, [0.3, 0.1, -0.2, 0, 0, 0], T), s - T * np.array([0.3, 0.1, -0.2])
    )


def test_interaction_matrix_matches_rigid_motion_derivative() -> None:
    """L(s) v equals the central FD of the rigid motion s(t) = exp(-t twist^) s at t = 0."""
    rng = np.random.default_rng(RNG_SEED + 5)
    s = rng.normal(size=(6, 3)) + np.array([0.0, 0.0, 1.0])
    lmat = interaction_matrix(s)
    assert lmat.shape == (18, 6)
    for j in range(6):
        twist = np.eye(6)[j]
        h = 1e-6

        def moved(t: float, twist: NDArray[np.float64] = twist) -> NDArray[np.float64]:
            g = expm(_twist_hat(twist) * t)
            return (s - g[:3, 3]) @ g[:3, :3]

        fd = (moved(h) - moved(-h)) / (2 * h)
        np.testing.assert_allclose(lmat[:, j], fd.reshape(-1), rtol=0, atol=1e-9)
    # the blocks are [-I3, S(s_i)], not the S^T(s_i) printed in eq. (2)
    np.testing.assert_array_equal(lmat[3:6, 3:], skew(s[1]))
    np.testing.assert_array_equal(lmat[3:6, :3], -np.eye(3))
    twist = rng.normal(size=6)
    np.testing.assert_allclose(apply_interaction(s, twist).reshape(-1), lmat @ twist, rtol=0, atol=1e-15)


def test_shapes_are_checked() -> None:
    with pytest.raises(ValueError, match=r"s: expected shape \(n, 3\)"):
        step(np.zeros((4, 2)), np.zeros(6), T)
    with pytest.raises(ValueError, match=r"twist: expected shape \(6,\)"):
        step(np.zeros((4, 3)), np.zeros(5), T)


finite = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)


@settings(max_examples=60, deadline=None)
@given(w=vec3, pts=st.lists(vec3, min_size=2, max_size=5), v=vec3)
def test_step_preserves_distances_and_P_keeps_axis(
    w: NDArray[np.float64], pts: list[NDArray[np.float64]], v: NDArray[np.float64]
) -> None:
    """Invariants: one step is a rigid motion (pairwise distances kept), P(ω) ω = T ω,
    and e^{-S(ω)T} is a proper rotation."""
    s = np.stack(pts)
    twist = np.concatenate([v, w * 30.0])  # ‖ω‖T up to ~5 rad
    moved = step(s, twist, T)
    d0 = np.linalg.norm(s[:, None] - s[None], axis=-1)
    d1 = np.linalg.norm(moved[:, None] - moved[None], axis=-1)
    np.testing.assert_allclose(d1, d0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p3(twist[3:], T) @ twist[3:], T * twist[3:], rtol=0, atol=1e-13)
    rot = exp_neg_skew(twist[3:], T)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), rtol=0, atol=1e-14)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-14)


@settings(max_examples=60, deadline=None)
@given(w=vec3)
def test_P_norm_and_small_angle_bound(w: NDArray[np.float64]) -> None:
    """‖Pᵀ P‖ <= T² and ‖P - T I‖ <= ‖ω‖ T²/2 (used in the proof of Proposition 1, (33))."""
    omega = w * 30.0
    block = p3(omega, T)
    assert np.linalg.norm(block.T @ block, 2) <= T * T * (1 + 1e-12)
    assert np.linalg.norm(block - T * np.eye(3), 2) <= np.linalg.norm(omega) * T * T / 2 * (1 + 1e-9) + 1e-18


@pytest.mark.parametrize("x", [0.0, 1e-7, 0.3, 2.0])
def test_step_jacobians_match_central_differences(x: float) -> None:
    """∂s_{k+1}/∂twist (the ∂f/∂η, ∂f/∂ζ blocks of (22)) and ∂s_{k+1}/∂s = e^{-S̄T} vs central FD."""
    rng = np.random.default_rng(RNG_SEED + 6 + int(1e6 * x))
    s = rng.normal(size=(4, 3)) + np.array([0.0, 0.0, 1.0])
    twist = np.concatenate([rng.normal(size=3) * 0.3, _unit(rng) * x / T])
    jac = step_jacobian_twist(s, twist, T)
    h = 1e-6
    fd = np.stack(
        [(step(s, twist + h * e, T) - step(s, twist - h * e, T)).reshape(-1) / (2 * h) for e in np.eye(6)], -1
    )
    assert np.abs(jac - fd).max() <= 1e-6 * np.abs(fd).max()
    np.testing.assert_allclose(
        jac[:, :3], -P_matrix(twist[3:], T, 4) @ np.kron(np.ones((4, 1)), np.eye(3)), atol=1e-15
    )
    fd_s = np.stack(
        [
            (step(s + h * d.reshape(4, 3), twist, T) - step(s - h * d.reshape(4, 3), twist, T)).reshape(-1)
            / (2 * h)
            for d in np.eye(12)
        ],
        -1,
    )
    np.testing.assert_allclose(fd_s, np.kron(np.eye(4), exp_neg_skew(twist[3:], T)), rtol=0, atol=1e-9)
