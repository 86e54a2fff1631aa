"""Covariances per second: the same config gives the same filter dynamics at 10 and 30 fps."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.estimation.config import PAPER_PERIOD_S, EstimateConfig
from vscli.estimation.ekf import VelocityEKF
from vscli.estimation.metrics import rise_times
from vscli.estimation.synthetic import rigid_motion_features, square_target
from vscli.simulation.config import EkfConfig


def test_covariances_are_given_per_thirtieth_of_a_second() -> None:
    assert EstimateConfig().reference_period_s == pytest.approx(1 / 30) == PAPER_PERIOD_S
    # the simulator passes the same reference, not its own period
    assert EkfConfig().estimate_config(0.1).reference_period_s == pytest.approx(1 / 30)
    y = square_target(4) + np.array([0.0, 0.0, 0.6])
    steps = {}
    for T in (1 / 30, 0.1):
        ekf = VelocityEKF(4, EstimateConfig())
        ekf.step(y, np.zeros(6), T)
        ekf.step(y, np.zeros(6), T)
        steps[T] = ekf.kf.Q.copy()
    np.testing.assert_allclose(steps[0.1], 3.0 * steps[1 / 30], rtol=1e-12)


def _rise_time(fps: float, config: EkfConfig, seed: int) -> float:
    """90% rise time (s) after the object starts moving sideways at 0.05 m/s (ideal features)."""
    T = 1.0 / fps
    k_max = round(4.5 / T)
    step = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    twists = np.array([np.zeros(6) if k * T < 2.0 - 1e-9 else step for k in range(k_max)])
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, -0.6]
    s, _ = rigid_motion_features(square_target(6), pose, twists, T)
    y = s + np.sqrt(1e-7) * np.random.default_rng(seed).standard_normal(s.shape)
    truth = np.vstack([np.full((1, 6), np.nan), twists])
    ekf = VelocityEKF(6, config.estimate_config(T))
    hat = np.array([ekf.step(y[k], np.zeros(6), T).vd_hat for k in range(len(y))])
    (rise,) = rise_times(np.arange(len(y)) * T, hat, truth)
    return rise


def test_rise_time_after_a_velocity_step_barely_depends_on_the_frame_rate() -> None:
    """Issue 11: the same config at 10 and 30 fps. With Γ, Σ per 1/30 s (scaled with the period)
    the rise times differ by less than 30% (measured 24%: X stays per measurement, so 10 fps
    carries a third of the information per second); with Γ, Σ per own period (the old default)
    the filter at 10 fps is 60% slower in seconds."""
    per_second = EkfConfig()
    ratio = np.mean([_rise_time(10, per_second, s) for s in range(3)]) / np.mean(
        [_rise_time(30, per_second, s) for s in range(3)]
    )
    assert abs(ratio - 1.0) < 0.3, ratio
    old = [EkfConfig(reference_period_s=1 / fps) for fps in (10, 30)]
    ratio_old = np.mean([_rise_time(10, old[0], s) for s in range(3)]) / np.mean(
        [_rise_time(30, old[1], s) for s in range(3)]
    )
    assert ratio_old > 1.3, ratio_old
