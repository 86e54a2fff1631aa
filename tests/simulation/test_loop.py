"""The closed loop against the sampled-data model and the gain law's guarantees."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from vscli.config import load_config
from vscli.model import interaction_matrix
from vscli.simulation import SimulationConfig, simulate_loop, summarise

from .simhelpers import features, hat, rigid_step, twists

FREE = ["robot.kind=free_camera", "features.source=ideal", "object.motion=static"]


def _run(overrides: list[str]) -> tuple[SimulationConfig, object, dict]:
    cfg = load_config(SimulationConfig, None, overrides)
    result = simulate_loop(cfg)
    return cfg, result, summarise(cfg, result)


def test_free_camera_features_obey_the_exact_sampled_data_model() -> None:
    cfg, result, summary = _run([*FREE, "duration_s=3", "controller.t_f=2"])
    tab = result.table
    s = features(tab, "s")
    vc = twists(tab, "vc")
    T = cfg.period_s
    assert summary["status"] == "completed"
    assert np.abs(vc).max() > 0.01  # the camera really moved
    # the free camera holds the commanded twist exactly over each period
    np.testing.assert_allclose(twists(tab, "vcam"), vc, atol=1e-9)
    residual = max(np.abs(rigid_step(s[k], vc[k], T) - s[k + 1]).max() for k in range(len(tab) - 1))
    assert residual < 1e-9
    # a static object adds no relative twist
    assert np.abs(twists(tab, "vd_true")).max() < 1e-9


@pytest.mark.slow
def test_classic_error_follows_the_closed_loop_model_28() -> None:
    # the classic law has no feed-forward: e_{k+1} = (I - x_k P_k/T L L^†) e_k exactly when unsaturated
    cfg, result, _ = _run(
        [*FREE, "controller.kind=classic", "duration_s=1", "robot.v_max=5", "robot.w_max=5"]
    )
    tab = result.table
    s = features(tab, "s")
    s_ref = features(tab, "sref")
    vc = twists(tab, "vc")
    x = tab["lambda_T"].to_numpy()
    T = cfg.period_s
    assert not tab["saturated"].any()
    for k in range(0, len(tab) - 1, 5):
        e = (s[k] - s_ref[k]).reshape(-1)
        e_next = (s[k + 1] - s_ref[k + 1]).reshape(-1)
        w = vc[k, 3:]
        # P(ω) = ∫_0^T expm(-S̄(ω) σ) dσ, by quadrature
        skew_w = hat(np.r_[0, 0, 0, w])[:3, :3]
        p3 = quad_vec(lambda sig, sw=skew_w: expm(-sw * sig), 0.0, T)[0]
        big_p = np.kron(np.eye(len(s[k])), p3)
        lmat = interaction_matrix(s[k])
        proj = lmat @ np.linalg.pinv(lmat)
        predicted = e - x[k] / T * big_p @ proj @ e
        assert np.abs(predicted - e_next).max() < 1e-9 * max(1.0, np.abs(e).max())
        assert np.linalg.norm(e_next) < np.linalg.norm(e)


def test_proposed_error_follows_12_and_stays_at_the_reference() -> None:
    # with ideal features the reference starts at s(0) and the feed-forward keeps e ≈ 0
    cfg, result, summary = _run([*FREE, "duration_s=3", "controller.t_f=2"])
    tab = result.table
    s = features(tab, "s")
    s_ref = features(tab, "sref")
    vc = twists(tab, "vc")
    T = cfg.period_s
    for k in range(len(tab) - 1):
        e_next = s[k + 1] - s_ref[k + 1]
        # (12): e_{k+1} = e_k + P L v - Δs*: the logged error equals the model's prediction
        model = rigid_step(s[k], vc[k], T) - s_ref[k + 1]
        assert np.abs(model - e_next).max() < 1e-9
    assert summary["rmse_max"] < 1e-6
    assert summary["rmse"] < 1e-9  # converged onto s*_f
    assert np.abs(s_ref[-1] - features(tab, "strue")[-1]).max() < 1e-9


@pytest.mark.parametrize(
    "overrides",
    [
        ["duration_s=2"],  # iiwa 7, lag, EKF
        [
            *FREE,
            "object.motion=conveyor",
            "object.velocity_mps=[0.01,0,0]",
            "features.noise_m=0.001",
            "duration_s=2",
        ],
        ["controller.kind=classic", "robot.v_max=0.03", "duration_s=1.5"],  # saturating
        ["object.motion=handheld", "object.start_s=2", "controller.t_f=3", "duration_s=3.5"],
    ],
)
def test_every_step_respects_the_gain_law_bounds_and_the_velocity_limits(overrides: list[str]) -> None:
    _, result, summary = _run(overrides)
    tab = result.table
    assert summary["status"] == "completed"
    x, x_star, x_max = (tab[c].to_numpy() for c in ("lambda_T", "lambda_T_star", "lambda_T_max"))
    assert np.all(x > 0) and np.all(x < x_max) and np.all(x <= x_star * (1 + 1e-12))
    assert summary["margin_min"] > 0
    vc = twists(tab, "vc")
    sat = tab["saturated"].to_numpy() > 0
    v_ok = np.linalg.norm(vc[:, :3], axis=1) <= tab["v_max"].to_numpy() * (1 + 1e-9)
    w_ok = np.linalg.norm(vc[:, 3:], axis=1) <= tab["w_max"].to_numpy() * (1 + 1e-9)
    assert np.all(v_ok & w_ok), "a saturated command is scaled into the limits too"
    assert np.all(sat | (v_ok & w_ok))
    checks = summary["checks"]
    # (34) assumes the feed-forward and -v̂_d cancel Δs* and the object motion exactly: the arm's
    # velocity lag from rest (first step) and an object pushed by hand break it, and the check
    # says so; the gain law and the executed twist hold whatever happens
    assert all(v for k, v in checks.items() if k != "dV_within_bound"), checks


def test_saturated_steps_are_flagged_when_the_limits_bind() -> None:
    _, result, summary = _run(["controller.kind=classic", "robot.v_max=0.03", "duration_s=1.5"])
    speed = np.linalg.norm(twists(result.table, "vc")[:, :3], axis=1)
    assert summary["saturated_steps"] > 10
    flagged = result.table["saturated"].to_numpy() > 0
    np.testing.assert_allclose(speed[flagged].max(), 0.03, rtol=1e-6)


def test_iiwa_joint_limits_are_enforced_and_counted() -> None:
    # joint 7 starts 1 deg below its +175 deg limit; turning the camera about its axis drives it there
    q0 = [0.0, 0.55, 0.0, -1.45, 0.0, 1.15, float(np.radians(174.0))]
    _, result, summary = _run(
        [f"robot.q0={q0}", "controller.kind=classic", "task.start.rotation_deg=[0,0,40]", "duration_s=1"]
    )
    q7 = result.table["q7"].to_numpy()
    assert summary["joint_limit_contacts"] > 0 and summary["status"] == "completed"
    assert q7.max() <= np.radians(175.0) + 1e-12
    qd = result.table[[f"qd{j}" for j in range(1, 8)]].to_numpy()
    assert np.all(np.abs(qd) <= np.radians([98, 98, 100, 130, 140, 180, 180]) + 1e-12)


def test_joint_velocity_lag_shows_up_as_a_small_spurious_object_velocity() -> None:
    # MODEL.md section 6: the arm is not a perfect velocity generator, so during the approach the
    # EKF sees a small v_d although the object is static
    def linear_vd(lag: float) -> tuple[float, float]:
        _, result, _ = _run([f"robot.velocity_lag_s={lag}", "controller.t_f=3", "duration_s=1.5"])
        tab = result.table
        true = np.abs(twists(tab, "vd_true")[:, :3]).max()
        est = np.abs(twists(tab, "vd_hat")[:, :3]).max()
        return true, est

    perfect_true, perfect_est = linear_vd(0.0)
    lag_true, lag_est = linear_vd(0.02)
    assert perfect_true < 1e-4 and perfect_est < 1e-4
    assert 1e-3 < lag_true < 1e-2  # mm/s while the camera moves at ~0.1 m/s
    np.testing.assert_allclose(lag_est, lag_true, rtol=0.3)
