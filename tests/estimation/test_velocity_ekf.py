"""The velocity EKF on ideal features from exact rigid motion: convergence, exact vs Euler,
consistency, dropped frames, invalid features and restarts."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.stats import chi2

from vscli.estimation.config import EstimateConfig
from vscli.estimation.ekf import EkfStep, VelocityEKF, process_model
from vscli.estimation.synthetic import orbit_twist, rigid_motion_features, square_target

X_STD = np.sqrt(1e-7)  # the paper's measurement noise X = 1e-7 I


def _start_pose(distance: float = 0.6) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, -distance]  # camera on the object's -z side, looking at it
    return pose


def _simulate(
    twist: Callable[[float], np.ndarray], T: float, duration: float, n: int = 6, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Noisy ideal features y (K+1, n, 3) and the true twist per row (row k: period ending at k)."""
    k_max = round(duration / T)
    twists = np.array([twist(k * T) for k in range(k_max)])
    s, _ = rigid_motion_features(square_target(n), _start_pose(), twists, T)
    rng = np.random.default_rng(seed)
    y = s + X_STD * rng.standard_normal(s.shape)
    truth = np.vstack([np.full((1, 6), np.nan), twists])
    return y, truth


def _run(ekf: VelocityEKF, y: np.ndarray, T: float) -> tuple[np.ndarray, list[EkfStep]]:
    steps = [ekf.step(y[k], np.zeros(6), T) for k in range(len(y))]
    return np.array([st.vd_hat for st in steps]), steps


def _rmse(hat: np.ndarray, truth: np.ndarray, start: int) -> tuple[float, float]:
    err = hat[start:] - truth[start:]
    return (
        float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1)))),
        float(np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1)))),
    )


def test_converges_to_the_true_twist_with_ideal_features() -> None:
    """Open loop, object fixed, camera moving with a constant twist: v̂_d → the camera twist."""
    true = np.array([0.05, -0.03, 0.04, 0.10, -0.20, 0.15])
    T = 1 / 30
    y, truth = _simulate(lambda t: true, T, 6.0)
    hat, steps = _run(VelocityEKF(6), y, T)
    lin, ang = _rmse(hat, truth, round(2.0 / T))
    assert lin < 0.005 and ang < 0.015, f"RMSE after 2 s: {lin:.4f} m/s, {ang:.4f} rad/s"
    assert not any(st.reset for st in steps[1:])
    # the velocity variance shrinks from its initial value to a steady level
    assert np.all(steps[-1].vd_var < 0.05 * steps[0].vd_var)


def test_follows_piecewise_constant_motion_with_a_lag() -> None:
    """Teach-pendant-like motion (the paper's experiment 1): a filtered, lagging estimate."""
    T = 1 / 30
    a = np.array([0.06, 0.0, 0.0, 0.0, 0.15, 0.0])
    b = np.array([0.0, -0.05, 0.03, 0.1, 0.0, -0.1])
    y, truth = _simulate(lambda t: a if t < 4.0 - 1e-9 else b, T, 8.0)
    hat, _ = _run(VelocityEKF(6), y, T)
    switch = round(4.0 / T)  # a -> b at 4 s: row switch + 1 is the first to observe b
    # right after the switch the estimate still reads the old twist, 1.5 s later the new one
    assert np.linalg.norm(hat[switch + 1, :3] - a[:3]) < np.linalg.norm(hat[switch + 1, :3] - b[:3])
    lin, ang = _rmse(hat, truth, switch + round(1.5 / T))
    assert lin < 0.006 and ang < 0.03, f"RMSE 1.5 s after a switch: {lin:.4f} m/s, {ang:.4f} rad/s"


def _orbit(t: float) -> np.ndarray:
    # 1.39 rad/s about an axis through the target centre (which stays in view), 0.8 m/s
    return orbit_twist([0.3, 1.1, 0.8], [0.0, 0.0, 0.6])


@pytest.mark.parametrize("fps", [30.0, 10.0])
def test_exact_model_beats_forward_euler_under_fast_rotation(fps: float) -> None:
    T = 1.0 / fps
    y, truth = _simulate(_orbit, T, 6.0)
    no_reset = {"reset": {"consecutive": 0}}  # compare the models, not the restart policy
    exact, _ = _run(VelocityEKF(6, EstimateConfig(model="exact", **no_reset)), y, T)
    euler, _ = _run(VelocityEKF(6, EstimateConfig(model="euler", **no_reset)), y, T)
    start = round(2.0 / T)
    ex, eu = _rmse(exact, truth, start), _rmse(euler, truth, start)
    assert ex[0] < 0.5 * eu[0] and ex[1] < 0.5 * eu[1], f"exact {ex}, euler {eu} at {fps} Hz"


def test_nees_and_nis_are_consistent_when_the_noise_matches_the_covariances() -> None:
    """Data drawn from the filter's own model (19)-(21) with Γ, Σ, X: both statistics fall inside
    their two-sided 95% chi-square intervals at about the nominal rate."""
    rng = np.random.default_rng(42)
    n, T, k_max = 4, 1 / 30, 400
    cfg = EstimateConfig(reference_period_s=T)
    gamma, sigma, chi = cfg.gamma_matrix(), cfg.sigma_block(), cfg.chi_block()
    p0 = cfg.initial_velocity_cov()
    vd = rng.multivariate_normal(np.zeros(6), p0)
    s = square_target(n) + np.array([0.0, 0.0, 0.6])
    v_c = np.array([0.02, 0.0, -0.01, 0.0, 0.3, 0.1])
    ekf = VelocityEKF(n, cfg)
    ekf.initialise(s + rng.multivariate_normal(np.zeros(3), chi, size=n))
    nees, nis = [], []
    for _ in range(k_max):
        x = process_model(np.concatenate([vd, s.ravel()]), v_c, T)
        s = x[6:].reshape(n, 3) + rng.multivariate_normal(np.zeros(3), sigma, size=n)
        vd = vd + rng.multivariate_normal(np.zeros(6), gamma)
        y = s + rng.multivariate_normal(np.zeros(3), chi, size=n)
        out = ekf.step(y, v_c, T)
        e = out.vd_hat - vd
        nees.append(float(e @ np.linalg.solve(out.vd_cov, e)))
        nis.append(out.nis)
    nees_lo, nees_hi = chi2.ppf([0.025, 0.975], 6)
    nis_lo, nis_hi = chi2.ppf([0.025, 0.975], 3 * n)
    nees_in = np.mean((np.array(nees) >= nees_lo) & (np.array(nees) <= nees_hi))
    nis_in = np.mean((np.array(nis) >= nis_lo) & (np.array(nis) <= nis_hi))
    assert nees_in >= 0.85 and nis_in >= 0.85, f"NEES inside {nees_in:.3f}, NIS inside {nis_in:.3f}"
    # and neither is biased: the mean per degree of freedom is near 1
    assert 0.8 < np.mean(nees) / 6 < 1.25 and 0.8 < np.mean(nis) / (3 * n) < 1.25


def test_lost_frames_and_dropped_periods_are_predicted_through() -> None:
    true = np.array([0.04, 0.02, -0.03, -0.1, 0.2, 0.05])
    T = 1 / 30
    y, _ = _simulate(lambda t: true, T, 6.0)
    ekf = VelocityEKF(6)
    hats, predicted_only = [], []
    last = -1
    for k in range(len(y)):
        if k % 7 == 6:  # a frame never arrives: the next one sees a period of 2 T
            continue
        gap = (k - last) * T if last >= 0 else T
        last = k
        if k % 5 == 3:  # a frame arrives without features: predict only
            out = ekf.step(None, np.zeros(6), gap)
            predicted_only.append(out)
        else:
            out = ekf.step(y[k], np.zeros(6), gap)
        hats.append((k, out.vd_hat))
    assert all(np.isnan(st.nis) and st.n_measured == 0 and not st.reset for st in predicted_only)
    late = np.array([h for k, h in hats if k * T >= 2.0])
    err = late - true
    assert np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1))) < 0.006
    assert np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1))) < 0.02


def test_invalid_features_are_left_out_of_the_update() -> None:
    true = np.array([0.03, -0.04, 0.02, 0.15, 0.0, -0.1])
    T = 1 / 30
    y, truth = _simulate(lambda t: true, T, 6.0)
    y_bad = y.copy()
    y_bad[60:120, 1] = np.nan  # a feature without depth for 2 s
    y_bad[90:150, 4, 2] = -0.5  # a feature with a negative depth
    y_bad[100:110, 2:] = np.nan  # only 2 valid features: below min_features (3), predicted only
    ekf = VelocityEKF(6)
    steps = [ekf.step(y_bad[k], np.zeros(6), T) for k in range(len(y))]
    assert steps[70].n_measured == 5 and steps[95].n_measured == 4 and steps[105].n_measured == 0
    assert not any(st.reset for st in steps[1:])
    hat = np.array([st.vd_hat for st in steps])
    lin, ang = _rmse(hat, truth, round(2.0 / T))
    assert lin < 0.006 and ang < 0.02, f"RMSE {lin:.4f} m/s, {ang:.4f} rad/s"
    # the filtered features of a feature that was never updated keep moving with the model
    assert np.all(np.isfinite(steps[110].s_hat))


def test_divergence_and_non_finite_states_restart_the_filter() -> None:
    true = np.array([0.04, 0.0, 0.0, 0.0, 0.1, 0.0])
    T = 1 / 30
    y, _ = _simulate(lambda t: true, T, 4.0)
    y_glitch = y.copy()
    y_glitch[60:] += [0.0, 0.25, 0.1]  # the tracker jumps onto something else and stays there
    ekf = VelocityEKF(6)
    steps = [ekf.step(y_glitch[k], np.zeros(6), T) for k in range(len(y))]
    resets = [k for k, st in enumerate(steps) if st.reset]
    assert resets[0] == 0 and steps[0].reason == "initialised"
    assert len(resets) >= 2 and 60 < resets[1] <= 60 + ekf.config.reset.consecutive
    assert "NIS" in steps[resets[1]].reason
    np.testing.assert_allclose(steps[resets[1]].s_hat, y_glitch[resets[1]])
    assert np.isfinite(steps[-1].vd_hat).all()

    nan_twist = np.full(6, np.nan)
    out = ekf.step(y_glitch[-1], nan_twist, T)
    assert out.reset and "non-finite" in out.reason and np.isfinite(out.vd_hat).all()


def test_first_steps_and_api_shapes() -> None:
    ekf = VelocityEKF(3, EstimateConfig(initial_velocity=[0.1, 0, 0, 0, 0, 0]))
    waiting = ekf.step(None, np.zeros(6), 1 / 30)
    assert not ekf.initialised and np.isnan(waiting.vd_hat).all() and not waiting.reset
    s0 = square_target(3) + np.array([0.0, 0.0, 0.5])
    first = ekf.step(s0, np.zeros(6), 1 / 30)
    assert first.reset and first.reason == "initialised" and first.n_measured == 3
    np.testing.assert_allclose(first.vd_hat, [0.1, 0, 0, 0, 0, 0])
    assert first.s_hat.shape == (3, 3) and first.vd_var.shape == (6,) and first.vd_cov.shape == (6, 6)
    second = ekf.step(s0, np.zeros(6), 1 / 30)
    assert np.isfinite(second.nis) and second.innovation_norm >= 0 and not second.reset
    assert ekf.x.shape == (15,) and ekf.P.shape == (15, 15)
    with pytest.raises(ValueError, match="y: expected shape"):
        ekf.step(np.zeros((2, 3)), np.zeros(6), 1 / 30)
    with pytest.raises(ValueError, match="T: expected"):
        ekf.step(s0, np.zeros(6), 0.0)
    ekf.initialise(s0, vd0=np.ones(6))
    np.testing.assert_allclose(ekf.x[:6], 1.0)


def test_a_feature_missing_at_start_is_picked_up_when_it_appears() -> None:
    true = np.array([0.03, 0.0, 0.02, 0.0, -0.1, 0.05])
    T = 1 / 30
    y, truth = _simulate(lambda t: true, T, 5.0)
    y_late = y.copy()
    y_late[:15, 0] = np.nan  # feature 0 without depth for the first half second
    ekf = VelocityEKF(6)
    steps = [ekf.step(y_late[k], np.zeros(6), T) for k in range(len(y))]
    assert steps[0].reset and steps[0].n_measured == 5
    # one update later the unknown feature sits on its measurement (its prior was 1 m²)
    assert np.abs(steps[15].s_hat[0] - y[15, 0]).max() < 1e-3
    hat = np.array([st.vd_hat for st in steps])
    lin, ang = _rmse(hat, truth, round(2.0 / T))
    assert lin < 0.006 and ang < 0.02 and not any(st.reset for st in steps[1:])
