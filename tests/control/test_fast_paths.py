"""The controllers' fast paths equal the reference computations: the closed-form ``L^† e`` against
``np.linalg.lstsq``, the float gain step against ``select_gain``, the controller against both."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.control import GainParams, ProposedController, VelocityLimits, error_terms, select_gain
from vscli.control.feedforward import feedforward
from vscli.control.gain import _error_terms_fast, _select_gain
from vscli.geometry import se3_exp
from vscli.model import step
from vscli.reference import ReferenceTrajectory

T = 1.0 / 30.0
PARAMS = GainParams(beta=0.2, e_L=0.005, e_H=0.05, noise_level=0.001)


def _points(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.normal(scale=0.1, size=(n, 3)) + np.array([0.0, 0.0, 0.8])


def _assert_terms_equal(e: np.ndarray, s: np.ndarray, noise: float = 0.0) -> None:
    ref = error_terms(e, s, noise)
    fast = _error_terms_fast(e, s, noise)
    scale = float(np.linalg.norm(ref.lpinv_e)) or 1.0
    np.testing.assert_allclose(fast.lpinv_e, ref.lpinv_e, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(fast.omega1, ref.omega1, rtol=0, atol=1e-10 * scale)
    assert fast.e_norm == pytest.approx(ref.e_norm, rel=1e-12)
    assert fast.e_I_norm == pytest.approx(ref.e_I_norm, rel=1e-10, abs=1e-300)
    assert fast.alpha == pytest.approx(ref.alpha, rel=1e-10)
    assert fast.e_M == pytest.approx(ref.e_M, rel=1e-12)


@pytest.mark.parametrize("n", [3, 4, 5, 8, 16])
def test_closed_form_pinv_equals_lstsq_on_random_problems(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(200):
        s = _points(rng, n)
        e = rng.normal(scale=10.0 ** rng.uniform(-6, -1), size=(n, 3))
        _assert_terms_equal(e, s, noise=0.001)


def test_closed_form_pinv_in_the_image_of_l_and_far_from_the_origin() -> None:
    """e = L v exactly: L^† e = v; and points 5 m away from a 1 cm wide target."""
    rng = np.random.default_rng(7)
    for offset, spread in [(0.8, 0.1), (5.0, 0.01), (0.3, 0.3)]:
        s = rng.normal(scale=spread, size=(6, 3)) + np.array([0.1, -0.2, offset])
        v = rng.normal(size=6)
        e = -v[:3] + np.cross(s, v[3:])
        _assert_terms_equal(e, s)
        assert _error_terms_fast(e, s, 0.0).alpha == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("n", [1, 2])
def test_rank_deficient_l_falls_back_to_the_minimum_norm_solution(n: int) -> None:
    rng = np.random.default_rng(11)
    s, e = _points(rng, n), rng.normal(scale=0.01, size=(n, 3))
    _assert_terms_equal(e, s)


def test_collinear_and_nearly_collinear_points_match_lstsq() -> None:
    rng = np.random.default_rng(3)
    direction = np.array([0.3, -0.2, 0.9])
    for jitter in [0.0, 1e-9, 1e-6, 1e-4, 1e-3, 1e-2]:
        t = rng.uniform(-0.2, 0.2, size=(5, 1))
        s = np.array([0.0, 0.0, 0.8]) + t * direction + jitter * rng.normal(size=(5, 3))
        e = rng.normal(scale=0.01, size=(5, 3))
        if jitter == 0.0 or jitter == 1e-9:
            # L has rank 5: lstsq's minimum-norm solution, taken over unchanged
            ref, fast = error_terms(e, s), _error_terms_fast(e, s, 0.0)
            np.testing.assert_array_equal(fast.lpinv_e, ref.lpinv_e)
        else:
            _assert_terms_equal(e, s)


def test_zero_error_gives_zero_and_alpha_one() -> None:
    s = _points(np.random.default_rng(5), 4)
    terms = _error_terms_fast(np.zeros((4, 3)), s, 0.0)
    np.testing.assert_array_equal(terms.lpinv_e, np.zeros(6))
    assert terms.alpha == 1.0 and terms.e_I_norm == 0.0


def test_fast_gain_step_equals_select_gain() -> None:
    rng = np.random.default_rng(21)
    for k in range(100):
        n = 4 + k % 5
        s = _points(rng, n)
        e = rng.normal(scale=0.03, size=(n, 3))
        v_open = rng.normal(scale=0.05, size=6)
        limits = VelocityLimits(v_max=float(rng.uniform(0.05, 1.0)), w_max=float(rng.uniform(0.1, 2.0)))
        ref = select_gain(e, s, v_open, T, limits, PARAMS)
        fast = _select_gain(_error_terms_fast(e, s, PARAMS.noise_level), v_open, T, limits, PARAMS)
        assert fast.saturated == ref.saturated and fast.limited == ref.limited
        for name in ("x", "x_star", "x_max", "alpha", "omega1_norm", "landing", "pi", "dV_bound", "scale"):
            assert getattr(fast, name) == pytest.approx(getattr(ref, name), rel=1e-10, abs=1e-14), name
        np.testing.assert_allclose(fast.command, ref.command, rtol=1e-10, atol=1e-14)


def test_controller_equals_feedforward_and_select_gain_along_a_run() -> None:
    """ProposedController.step (closed-form L^† e, float gain step) against feedforward and
    select_gain (lstsq) on the same inputs, along a closed-loop run with an offset and an
    estimate, under velocity limits."""
    target = np.array(
        [[-0.05, -0.05, 0.40], [0.05, -0.05, 0.40], [0.05, 0.05, 0.41], [-0.05, 0.06, 0.40], [0.0, 0.0, 0.43]]
    )
    g = se3_exp([0.08, -0.05, 0.15, 0.2, -0.3, 0.4], 1.0)
    s = (target - g[:3, 3]) @ g[:3, :3]
    ref = ReferenceTrajectory.from_features(s, target, t_f=1.5)
    limits = VelocityLimits(v_max=0.2, w_max=0.5)
    ctrl = ProposedController(ref, T, limits, PARAMS)
    rng = np.random.default_rng(2)
    s = s + rng.normal(scale=0.002, size=s.shape)
    for k in range(70):
        vd_hat = rng.normal(scale=0.01, size=6)
        out = ctrl.step(k, s, vd_hat)
        delta = ref.at((k + 1) * T) - ref.at(k * T)
        v_f = feedforward(s, delta, T)
        np.testing.assert_allclose(out.v_f, v_f, rtol=0, atol=1e-10 * (1.0 + float(np.abs(v_f).max())))
        cold = select_gain(out.e, s, v_f - vd_hat, T, limits, PARAMS)
        np.testing.assert_allclose(out.command, cold.command, rtol=0, atol=1e-10)
        assert out.gain.x == pytest.approx(cold.x, rel=1e-10)
        assert out.gain.saturated == cold.saturated
        s = step(s, out.command, T)
