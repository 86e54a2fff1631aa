"""The Rauch-Tung-Striebel smoother against filterpy's ``rts_smoother``, and what it buys offline."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter, rts_smoother

from vscli.estimation.config import EstimateConfig
from vscli.estimation.ekf import VelocityEKF
from vscli.estimation.metrics import cross_correlation_lag, rmse_block
from vscli.estimation.smoother import rts_smooth, smooth_history
from vscli.estimation.synthetic import rigid_motion_features, square_target


def test_rts_equals_filterpy_on_a_linear_gaussian_model() -> None:
    """A constant-velocity model in 2D with position measurements (linear, Gaussian)."""
    rng = np.random.default_rng(7)
    dt = 0.1
    F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    Q = 1e-3 * np.diag([dt**3 / 3, dt**3 / 3, dt, dt])
    H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
    R = 0.05 * np.eye(2)
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
    kf.x = np.zeros(4)
    kf.P = np.eye(4)
    x_true = np.array([0.0, 0.0, 1.0, -0.5])
    post_x, post_P, prior_x, prior_P = [], [], [], []
    for k in range(200):
        if k:
            x_true = F @ x_true + rng.multivariate_normal(np.zeros(4), Q)
            kf.predict()
        prior_x.append(kf.x.copy())
        prior_P.append(kf.P.copy())
        kf.update(H @ x_true + rng.multivariate_normal(np.zeros(2), R))
        post_x.append(kf.x.copy())
        post_P.append(kf.P.copy())
    xs_ref, ps_ref, _, _ = rts_smoother(
        np.array(post_x), np.array(post_P), np.array([F] * 200), np.array([Q] * 200)
    )
    xs, ps, _ = rts_smooth(
        np.array(post_x), np.array(post_P), np.array(prior_x), np.array(prior_P), np.array([F] * 200)
    )
    assert np.max(np.abs(xs - xs_ref)) < 1e-9
    assert np.max(np.abs(ps - ps_ref)) < 1e-9


def _piecewise(T: float, duration: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([0.06, 0.0, 0.02, 0.0, 0.15, 0.0])
    b = np.array([-0.03, 0.04, 0.0, 0.1, 0.0, -0.1])
    k_max = round(duration / T)
    twists = np.array([a if (k * T) % 4.0 < 2.0 - 1e-9 else b for k in range(k_max)])
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, -0.6]
    s, _ = rigid_motion_features(square_target(6), pose, twists, T)
    rng = np.random.default_rng(seed)
    y = s + np.sqrt(1e-7) * rng.standard_normal(s.shape)
    truth = np.vstack([np.full((1, 6), np.nan), twists])
    return y, truth


def test_ekf_history_smooths_like_filterpy_given_the_same_jacobians() -> None:
    """The EKF's stored posteriors and Jacobians through filterpy's own RTS recursion: the same
    smoothed covariances (filterpy rebuilds the priors as ``F P Fᵀ + Q``; its mean uses the
    linear prediction ``F x``, the EKF's the nonlinear model (20), so only P is compared)."""
    T = 1 / 30
    y, _ = _piecewise(T, 3.0)
    ekf = VelocityEKF(6, EstimateConfig(), record=True)
    for k in range(len(y)):
        ekf.step(y[k], np.zeros(6), T)
    hist = ekf.history
    assert hist is not None
    xs, ps = smooth_history(hist)
    Fs = np.array([*hist.F[1:], np.eye(24)])  # filterpy: Fs[k] takes row k to row k+1
    Qs = np.array([ekf.kf.Q] * len(y))  # constant period: the same Q every step
    _, ps_ref, _, _ = rts_smoother(np.array(hist.x_post), np.array(hist.P_post), Fs, Qs)
    assert np.max(np.abs(ps - ps_ref)) < 1e-7 * np.max(np.abs(ps_ref))  # filterpy inverts, we solve
    assert np.all(np.isfinite(xs))
    # the smoothed velocity variance is below the filtered one (it uses the later frames too)
    assert np.all(
        ps[5:-5, :6, :6].diagonal(axis1=1, axis2=2)
        < np.array(hist.P_post)[5:-5, :6, :6].diagonal(axis1=1, axis2=2)
    )


def test_smoother_removes_the_lag_of_the_causal_filter() -> None:
    T = 1 / 30
    y, truth = _piecewise(T, 8.0)
    # the covariances --tune chooses on this sequence (paper Γ x 82 linear, x 152 angular, X x 1)
    cfg = EstimateConfig(gamma=[4.1e-5] * 3 + [3.0e-4] * 3)
    ekf = VelocityEKF(6, cfg, record=True)
    hat = np.array([ekf.step(y[k], np.zeros(6), T).vd_hat for k in range(len(y))])
    assert ekf.history is not None
    smooth = np.full((len(y), 6), np.nan)
    smooth[1:] = smooth_history(ekf.history)[0][:-1, :6]  # v_d,k-1 moves frame k-1 to k (row k)
    t = np.arange(len(y)) * T
    causal = rmse_block(t, hat, truth, T, {}, 2.0)["unshifted"]
    smoothed = rmse_block(t, smooth, truth, T, {}, 2.0)["unshifted"]
    # measured: 0.128 / 0.105 smoothed against 0.201 / 0.174 causal (linear / angular); a random
    # walk spreads each step over both sides, so steps keep the smoother above half the filter's
    for part in ("relative_linear", "relative_angular"):
        assert smoothed[part] <= 0.7 * causal[part], (part, smoothed[part], causal[part])
    assert abs(cross_correlation_lag(smooth[:, :3], truth[:, :3], T, 1.0)) <= T
    assert cross_correlation_lag(hat[:, :3], truth[:, :3], T, 1.0) > 0.0  # the causal one lags


def test_smoother_does_not_carry_information_across_a_restart() -> None:
    """Rows before the first measurement stay NaN; a restart of the filter begins a new segment,
    so the rows before it are smoothed exactly as if the recording ended there."""
    T = 1 / 30
    y, _ = _piecewise(T, 2.0)
    y[30:36] += 0.3  # six frames far off: the filter restarts after five outliers
    runs = []
    for rows in (len(y), None):
        ekf = VelocityEKF(6, EstimateConfig(), record=True)
        ekf.step(None, np.zeros(6), T)  # waiting for a first measurement
        restart = None
        for k in range(len(y)):
            out = ekf.step(y[k], np.zeros(6), T)
            if out.reset and k > 0 and restart is None:
                restart = k + 1  # history row (row 0 is the lost frame)
                if rows is None:
                    break
        assert ekf.history is not None and restart is not None
        runs.append((smooth_history(ekf.history)[0], restart))
    (full, restart), (prefix, _) = runs
    assert np.all(np.isnan(full[0])) and np.all(np.isfinite(full[1:]))
    assert np.array_equal(full[1:restart], prefix[1:restart])
