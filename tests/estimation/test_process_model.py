"""The EKF's process model (19)-(20) and its Jacobian (22), against independent oracles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vscli.estimation.ekf import process_jacobian, process_model
from vscli.estimation.synthetic import rigid_motion_features, square_target
from vscli.model import dp3_domega, exp_neg_skew, p3, step, step_euler, step_jacobian_twist


def _random_state(rng: np.random.Generator, n: int, omega_scale: float) -> tuple[np.ndarray, np.ndarray]:
    s = rng.normal(size=(n, 3)) * 0.2 + [0.0, 0.0, 0.8]
    vd = np.concatenate([rng.normal(size=3) * 0.2, rng.normal(size=3) * omega_scale])
    v_c = np.concatenate([rng.normal(size=3) * 0.2, rng.normal(size=3) * omega_scale])
    return np.concatenate([vd, s.ravel()]), v_c


def _central_differences(x: np.ndarray, v_c: np.ndarray, T: float, model: str, h: float = 1e-6) -> np.ndarray:
    jac = np.empty((x.size, x.size))
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        jac[:, i] = (process_model(x + e, v_c, T, model) - process_model(x - e, v_c, T, model)) / (2 * h)
    return jac


@pytest.mark.parametrize("model", ["exact", "euler"])
@pytest.mark.parametrize("omega_scale", [2.0, 0.3, 1e-3, 1e-9, 0.0])
@pytest.mark.parametrize("T", [1 / 30, 0.1])
def test_jacobian_matches_central_differences(model: str, omega_scale: float, T: float) -> None:
    rng = np.random.default_rng([7, int(omega_scale * 1e9) % 1000, int(T * 1000)])
    for n in (1, 4):
        x, v_c = _random_state(rng, n, omega_scale)
        analytic = process_jacobian(x, v_c, T, model)
        numeric = _central_differences(x, v_c, T, model)
        scale = np.abs(analytic).max()
        assert np.abs(analytic - numeric).max() <= 1e-6 * scale, (model, omega_scale, T, n)


@pytest.mark.parametrize("model", ["exact", "euler"])
def test_jacobian_when_object_cancels_camera_rotation(model: str) -> None:
    """ω = ω_c + ζ exactly 0 while each part is not: the series branch of (23) and its derivative."""
    rng = np.random.default_rng(3)
    x, v_c = _random_state(rng, 3, 1.0)
    x[3:6] = -v_c[3:]
    analytic = process_jacobian(x, v_c, 1 / 30, model)
    numeric = _central_differences(x, v_c, 1 / 30, model)
    assert np.abs(analytic - numeric).max() <= 1e-6 * np.abs(analytic).max()


def test_jacobian_structure_of_eq_22() -> None:
    """Identity rows for v_d, ∂f/∂η = -P(ω)(1_n ⊗ I3), ∂f/∂s = e^{-S̄(ω)T} with ω = ω_c + ζ."""
    rng = np.random.default_rng(11)
    n, T = 3, 1 / 30
    x, v_c = _random_state(rng, n, 1.5)
    jac = process_jacobian(x, v_c, T)
    omega = v_c[3:] + x[3:6]
    assert np.array_equal(jac[:6], np.eye(6 + 3 * n)[:6])
    np.testing.assert_allclose(jac[6:, :3], np.tile(-p3(omega, T), (n, 1)), atol=1e-15)
    np.testing.assert_allclose(jac[6:, 6:], np.kron(np.eye(n), exp_neg_skew(omega, T)), atol=1e-15)
    twist_block = step_jacobian_twist(x[6:].reshape(n, 3), v_c + x[:6], T)
    np.testing.assert_allclose(jac[6:, :6], twist_block, atol=1e-14)


def test_jacobian_blocks_equal_the_model_functions_at_every_rotation_speed() -> None:
    """The filter's closed-form blocks of (22), -P and e^{-S(ω)T}, equal the model's p3 and
    exp_neg_skew on both branches of (23) and around the series switch (|ω|T = 0.5 at 15 rad/s
    for T = 1/30), and the ζ block the ∂P/∂ω route of dp3_domega."""
    rng = np.random.default_rng(5)
    for magnitude in (0.0, 1e-12, 1e-4, 0.1, 3.0, 14.9, 15.1, 40.0):
        omega = rng.normal(size=3)
        omega *= magnitude / max(np.linalg.norm(omega), 1e-300)
        for T in (1 / 30, 0.1):
            x, v_c = _random_state(rng, 1, 0.0)
            x[3:6] = omega - v_c[3:]  # the relative twist's ω is exactly ``omega``
            jac = process_jacobian(x, v_c, T)
            w = v_c[3:] + x[3:6]
            np.testing.assert_allclose(-jac[6:, :3], p3(w, T), rtol=0, atol=1e-14)
            np.testing.assert_allclose(jac[6:, 6:], exp_neg_skew(w, T), rtol=0, atol=1e-14)
            want = _jacobian_via_dp3(x, v_c, T)[6:, 3:6]
            assert np.abs(jac[6:, 3:6] - want).max() <= 1e-13 * max(np.abs(want).max(), 1.0)


def test_process_model_moves_features_like_rigid_motion() -> None:
    """The exact model (20) reproduces exact rigid motion; forward Euler does not at 1.5 rad/s."""
    rng = np.random.default_rng(2)
    pts = square_target(6)
    start = np.eye(4)
    start[:3, 3] = [0.0, 0.0, -0.7]
    vd = np.array([0.1, -0.05, 0.2, 0.9, -1.0, 0.6])
    v_c = np.concatenate([rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.5])
    T = 0.1
    s, _ = rigid_motion_features(pts, start, [v_c + vd], [T])
    x = np.concatenate([vd, s[0].ravel()])
    exact = process_model(x, v_c, T)
    np.testing.assert_allclose(exact[6:].reshape(-1, 3), s[1], atol=1e-13)
    np.testing.assert_allclose(exact[:6], vd)
    np.testing.assert_allclose(exact[6:], step(s[0], v_c + vd, T).ravel(), atol=1e-15)
    euler = process_model(x, v_c, T, "euler")
    np.testing.assert_allclose(euler[6:], step_euler(s[0], v_c + vd, T).ravel(), atol=1e-15)
    assert np.abs(euler[6:].reshape(-1, 3) - s[1]).max() > 1e-3


def test_bad_state_shapes_raise() -> None:
    with pytest.raises(ValueError, match="6 \\+ 3n"):
        process_model(np.zeros(7), np.zeros(6), 0.1)
    with pytest.raises(ValueError, match="v_c"):
        process_jacobian(np.zeros(9), np.zeros(5), 0.1)


@settings(max_examples=40, deadline=None)
@given(
    omega=arrays(np.float64, 3, elements=st.floats(-3.0, 3.0)),
    scale=st.sampled_from([1.0, 1e-3, 1e-8, 0.0]),
    twist=arrays(np.float64, 6, elements=st.floats(-0.5, 0.5)),
    points=arrays(np.float64, (2, 3), elements=st.floats(-0.3, 0.3)),
    T=st.floats(0.01, 0.2),
)
def test_jacobian_property_over_random_states(
    omega: np.ndarray, scale: float, twist: np.ndarray, points: np.ndarray, T: float
) -> None:
    """Any state, any period, rotation rates down to exactly zero: (22) = central differences."""
    x = np.concatenate([twist[:3], omega * scale, (points + np.array([0.0, 0.0, 0.8])).ravel()])
    v_c = np.concatenate([twist[3:], -0.5 * omega * scale])
    analytic = process_jacobian(x, v_c, T)
    numeric = _central_differences(x, v_c, T, "exact")
    assert np.abs(analytic - numeric).max() <= 1e-6 * max(np.abs(analytic).max(), 1.0)


def _jacobian_via_dp3(x: np.ndarray, v_c: np.ndarray, T: float) -> np.ndarray:
    """The Jacobian (22) by the route the filter used before its closed forms: ∂f/∂ζ_j =
    ∂P/∂ω_j L(s) v + P L(s) [0; e_j] with ∂P/∂ω from the model's ``dp3_domega``."""
    n = (x.size - 6) // 3
    s = x[6:].reshape(n, 3)
    tw = v_c + x[:6]
    w = tw[3:]
    p, e = p3(w, T), exp_neg_skew(w, T)
    dp = dp3_domega(w, T)  # [a, b, j] = ∂P_ab/∂ω_j
    lv = np.cross(s, w) - tw[:3]  # L(s) v per point
    jac = np.eye(x.size)
    for i in range(n):
        rows = slice(6 + 3 * i, 9 + 3 * i)
        skew_s = np.array([[0, -s[i, 2], s[i, 1]], [s[i, 2], 0, -s[i, 0]], [-s[i, 1], s[i, 0], 0]])
        jac[rows, :3] = -p
        jac[rows, 3:6] = np.einsum("abj,b->aj", dp, lv[i]) + p @ skew_s
        jac[rows, rows] = e
    return jac


def test_closed_form_jacobian_equals_the_dp3_route_to_rounding() -> None:
    """The filter's closed forms (∂(E s)/∂ω = E S(s) Pᵀ, ∂(P t)/∂ω from (23)) against the ∂P/∂ω
    route, on both branches of (23) (series below |ω| T = 0.5, closed form above)."""
    rng = np.random.default_rng(21)
    for trial in range(200):
        n = int(rng.integers(1, 7))
        omega_scale = [0.0, 1e-9, 1e-3, 0.3, 3.0, 20.0][trial % 6]
        T = [1 / 30, 0.1][trial % 2]
        x, v_c = _random_state(rng, n, omega_scale)
        got = process_jacobian(x, v_c, T)
        want = _jacobian_via_dp3(x, v_c, T)
        assert np.abs(got - want).max() <= 1e-13 * np.abs(want).max(), (trial, omega_scale, T)
