"""Metrics of a velocity estimate: lag by cross-correlation, settling, chi-square consistency."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from vscli.estimation.metrics import (
    chi2_fraction_inside,
    cross_correlation_lag,
    estimation_metrics,
    settling_index,
)


@pytest.mark.parametrize("delay_s", [0.0, 0.1, 0.25, -0.05])
def test_lag_of_a_delayed_signal_is_recovered(delay_s: float) -> None:
    T = 1 / 30
    t = np.arange(600) * T
    truth = np.stack([np.sin(2 * np.pi * 0.3 * t), np.cos(2 * np.pi * 0.45 * t + 0.3)], axis=1)
    estimate = np.stack(
        [np.sin(2 * np.pi * 0.3 * (t - delay_s)), np.cos(2 * np.pi * 0.45 * (t - delay_s) + 0.3)], axis=1
    )
    rng = np.random.default_rng(1)
    estimate += 0.02 * rng.standard_normal(estimate.shape)
    truth[:5] = np.nan  # rows without ground truth are ignored
    assert cross_correlation_lag(estimate, truth, T, 1.0) == pytest.approx(delay_s, abs=0.004)
    assert cross_correlation_lag(estimate[:, 0], truth[:, 0], T, 1.0) == pytest.approx(delay_s, abs=0.006)


def test_lag_is_undefined_for_a_constant_truth() -> None:
    T = 1 / 30
    assert np.isnan(cross_correlation_lag(np.random.default_rng(0).normal(size=100), np.ones(100), T, 1.0))


def test_settling_is_the_end_of_the_initial_transient() -> None:
    t = np.arange(300) / 30.0
    err = 0.2 * np.exp(-t / 0.5) + 0.005  # first-order convergence
    err[0] = np.nan
    k = settling_index(t, err, 2 * err, linear_tol=0.02, angular_tol=0.04, window_s=0.5)
    assert k is not None
    # the RMS over the window starting there is within tolerance, one frame earlier it is not
    window = (t >= t[k]) & (t < t[k] + 0.5)
    assert np.sqrt(np.mean(err[window] ** 2)) <= 0.02
    before = (t >= t[k - 1]) & (t < t[k - 1] + 0.5)
    assert np.sqrt(np.mean(err[before] ** 2)) > 0.02
    assert settling_index(t, err + 1.0, err, 0.02, 0.04, 0.5) is None


def test_chi2_fraction_of_true_chi2_samples_is_95_percent() -> None:
    rng = np.random.default_rng(3)
    dof = rng.integers(3, 19, size=20_000)
    values = chi2.rvs(dof, random_state=rng)
    out = chi2_fraction_inside(values, dof)
    assert out["inside"] == pytest.approx(0.95, abs=0.005)
    assert out["below"] == pytest.approx(0.025, abs=0.004) and out["above"] == pytest.approx(0.025, abs=0.004)
    assert out["mean_per_dof"] == pytest.approx(1.0, abs=0.02)
    assert np.isnan(chi2_fraction_inside([np.nan], [3])["inside"])


def test_estimation_metrics_block() -> None:
    T = 1 / 30
    n = 300
    stamps = np.round(np.arange(n) * T * 1e9).astype(np.int64)
    t = stamps / 1e9
    truth = np.zeros((n, 6))
    truth[:, 0] = 0.1 * np.sin(2 * np.pi * 0.5 * t)
    truth[:, 4] = 0.2 * np.cos(2 * np.pi * 0.4 * t)
    truth[0] = np.nan
    hat = np.zeros((n, 6))
    hat[:, 0] = 0.1 * np.sin(2 * np.pi * 0.5 * (t - 0.1))
    hat[:, 4] = 0.2 * np.cos(2 * np.pi * 0.4 * (t - 0.1))
    m = estimation_metrics(
        stamps,
        hat,
        truth,
        np.full(n, 12.0),
        np.full(n, 4),
        np.full(n, 6.0),
        linear_tol=0.05,
        angular_tol=0.1,
        window_s=0.5,
        max_lag_s=1.0,
    )
    err = hat[1:] - truth[1:]
    assert m["error"]["vx"]["rmse"] == pytest.approx(np.sqrt(np.mean(err[:, 0] ** 2)))
    assert m["error"]["linear_norm"]["count"] == n - 1
    assert m["lag_ms"]["linear"] == pytest.approx(100.0, abs=3.0)
    assert m["lag_ms"]["angular"] == pytest.approx(100.0, abs=3.0)
    assert np.isnan(m["lag_ms"]["vy"])  # that component never moves
    assert m["lag_peak_correlation"]["linear"] > 0.99
    assert m["settling"]["settled"] and m["settling"]["time_s"] == pytest.approx(t[1])
    assert m["consistency"]["nis"]["count"] == n and m["consistency"]["nees"]["count"] == n
    assert m["period_s"] == pytest.approx(T, rel=1e-6)
    no_truth = estimation_metrics(
        stamps,
        hat,
        None,
        np.full(n, 12.0),
        np.full(n, 4),
        None,
        linear_tol=0.05,
        angular_tol=0.1,
        window_s=0.5,
        max_lag_s=1.0,
    )
    assert no_truth["ground_truth"] is False and "error" not in no_truth


def test_lag_is_not_reported_when_the_estimate_does_not_follow() -> None:
    T = 1 / 30
    n = 300
    stamps = np.round(np.arange(n) * T * 1e9).astype(np.int64)
    rng = np.random.default_rng(4)
    truth = np.zeros((n, 6))
    truth[:, 0] = 0.1 * np.sin(2 * np.pi * 0.5 * stamps / 1e9)
    hat = 0.05 * rng.standard_normal((n, 6))  # unrelated to the truth
    m = estimation_metrics(
        stamps, hat, truth, np.full(n, 12.0), np.full(n, 4), None,
        linear_tol=0.05, angular_tol=0.1, window_s=0.5, max_lag_s=1.0,
    )  # fmt: skip
    assert np.isnan(m["lag_ms"]["vx"]) and m["lag_peak_correlation"]["vx"] < 0.5
