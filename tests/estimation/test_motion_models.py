"""The optional constant-acceleration motion model: its Jacobian against central finite
differences (as (22) is tested), and what it buys on an accelerating object."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.errors import EstimationError
from vscli.estimation.config import EstimateConfig
from vscli.estimation.ekf import VelocityEKF, process_jacobian, process_model
from vscli.estimation.run import run_estimation
from vscli.estimation.synthetic import rigid_motion_features, square_target

CA = "constant_acceleration"


def _ca_state(rng: np.random.Generator, n: int, omega_scale: float) -> tuple[np.ndarray, np.ndarray]:
    s = rng.normal(size=(n, 3)) * 0.2 + [0.0, 0.0, 0.8]
    vd = np.concatenate([rng.normal(size=3) * 0.2, rng.normal(size=3) * omega_scale])
    ad = rng.normal(size=6) * 0.5
    v_c = np.concatenate([rng.normal(size=3) * 0.2, rng.normal(size=3) * omega_scale])
    return np.concatenate([vd, ad, s.ravel()]), v_c


@pytest.mark.parametrize("model", ["exact", "euler"])
@pytest.mark.parametrize("omega_scale", [2.0, 1e-3, 0.0])
def test_constant_acceleration_jacobian_matches_central_differences(model: str, omega_scale: float) -> None:
    rng = np.random.default_rng([5, int(omega_scale * 1e3)])
    T, h = 1 / 30, 1e-6
    for n in (1, 4):
        x, v_c = _ca_state(rng, n, omega_scale)
        analytic = process_jacobian(x, v_c, T, model, CA)  # type: ignore[arg-type]
        numeric = np.empty_like(analytic)
        for i in range(x.size):
            e = np.zeros(x.size)
            e[i] = h
            plus = process_model(x + e, v_c, T, model, CA)  # type: ignore[arg-type]
            minus = process_model(x - e, v_c, T, model, CA)  # type: ignore[arg-type]
            numeric[:, i] = (plus - minus) / (2 * h)
        assert np.abs(analytic - numeric).max() <= 1e-6 * np.abs(analytic).max(), (model, n)
        # the kinematics of the motion model itself: v += T a, a kept, features as in (20)
        nxt = process_model(x, v_c, T, model, CA)  # type: ignore[arg-type]
        np.testing.assert_allclose(nxt[:6], x[:6] + T * x[6:12], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(nxt[6:12], x[6:12])
        rw = process_model(np.concatenate([x[:6], x[12:]]), v_c, T, model)  # type: ignore[arg-type]
        np.testing.assert_allclose(nxt[12:], rw[6:], rtol=0, atol=1e-15)


def test_constant_acceleration_lags_less_on_an_accelerating_object() -> None:
    """A velocity ramp (0.05 m/s² sideways, 0.15 rad/s² about y): the random walk lags behind a
    ramp by a constant offset, the constant-acceleration model follows it (measured: RMS error
    0.013 / 0.041 against 0.0034 / 0.011, linear / angular)."""
    T = 1 / 30
    k_max = round(5.0 / T)
    twists = np.array([[0.05 * k * T, 0, 0, 0, 0.15 * k * T, 0] for k in range(k_max)])
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, -0.6]
    s, _ = rigid_motion_features(square_target(6), pose, twists, T)
    y = s + np.sqrt(1e-7) * np.random.default_rng(2).standard_normal(s.shape)
    errors = {}
    for motion in ("random_walk", CA):
        ekf = VelocityEKF(6, EstimateConfig(motion_model=motion))  # type: ignore[arg-type]
        hat = np.array([ekf.step(y[k], np.zeros(6), T).vd_hat for k in range(len(y))])
        err = hat[round(2.5 / T) :] - twists[round(2.5 / T) - 1 :]
        errors[motion] = (float(np.sqrt(np.mean(err[:, :3] ** 2))), float(np.sqrt(np.mean(err[:, 3:] ** 2))))
        assert ekf.dim == (12 if motion == CA else 6) + 18
    assert (
        errors[CA][0] < 0.5 * errors["random_walk"][0] and errors[CA][1] < 0.5 * errors["random_walk"][1]
    ), errors


def test_tuning_refuses_the_constant_acceleration_model(tmp_path: object) -> None:
    cfg = EstimateConfig(scene={"duration_s": 1.0}, features="ideal", motion_model=CA, tune={"enabled": True})
    with pytest.raises(EstimationError, match="tune: supports motion_model random_walk only"):
        run_estimation(cfg, tmp_path / "run")  # type: ignore[operator]
