"""Gain law (29)-(31): x = λT within (0, x*], velocity limits (31c), π(x) < 0, ΔV and its bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vscli.control import (
    GainParams,
    VelocityLimits,
    error_terms,
    feasible_interval,
    lyapunov_change,
    saturate,
    select_gain,
)
from vscli.errors import ConfigError
from vscli.model import interaction_matrix, interaction_pinv_apply, step

T = 1.0 / 30.0
PARAMS = GainParams(beta=0.2, e_L=0.005, e_H=0.05, noise_level=0.001)
NO_LIMITS = VelocityLimits()


def _scene(rng: np.random.Generator, n: int = 5, err_scale: float = 0.05) -> tuple[NDArray, NDArray, NDArray]:
    """Target features, current features (a rigid displacement of them plus a bit of noise), error."""
    target = rng.normal(scale=0.1, size=(n, 3)) + np.array([0.0, 0.0, 0.8])
    rot = Rotation.from_rotvec(rng.normal(scale=4 * err_scale, size=3)).as_matrix()
    s = target @ rot.T + rng.normal(scale=err_scale, size=3) + rng.normal(scale=1e-3, size=(n, 3))
    return target, s, s - target


def _norms(v: NDArray) -> tuple[float, float]:
    return float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:]))


def _largest_feasible_by_bisection(v_open: NDArray, d: NDArray, limits: VelocityLimits, x_hi: float) -> float:
    """Oracle: the largest x in [0, x_hi] with both limits met, by a dense grid then bisection."""

    def ok(x: float) -> bool:
        vn, wn = _norms(v_open + x * d)
        return vn <= limits.v_max and wn <= limits.w_max

    grid = np.linspace(0.0, x_hi, 2001)
    feasible = [x for x in grid if ok(float(x))]
    if not feasible:
        return math.nan
    best = float(max(feasible))
    if best == x_hi:
        return best
    lo, hi = best, best + x_hi / 2000
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def test_without_limits_x_is_x_star_and_the_command_is_affine() -> None:
    rng = np.random.default_rng(1)
    _, s, e = _scene(rng)
    v_open = rng.normal(scale=0.05, size=6)
    g = select_gain(e, s, v_open, T, NO_LIMITS, PARAMS)
    assert not g.saturated and not g.limited
    assert g.x == g.x_star and g.x_star == pytest.approx(g.landing / (1 + g.alpha * g.omega1_norm))
    assert g.x_max == pytest.approx(2 * g.x_star) and g.x < g.x_max
    assert g.pi < 0 and g.pi == pytest.approx(-g.x * (2 * g.landing - g.alpha * g.omega1_norm * g.x - g.x))
    expected = v_open - g.x / T * interaction_pinv_apply(s, e)
    np.testing.assert_allclose(g.command, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.v_cl, expected - v_open, rtol=0, atol=1e-15)
    assert g.alpha >= 1.0


@pytest.mark.parametrize("seed", range(40))
def test_limits_honoured_x_largest_feasible_and_never_above_x_star(seed: int) -> None:
    """(31c) in closed form vs a bisection oracle over x ∈ [0, x*]."""
    rng = np.random.default_rng(1000 + seed)
    _, s, e = _scene(rng, err_scale=float(rng.uniform(0.01, 0.2)))
    v_open = rng.normal(scale=0.1, size=6) * rng.uniform(0, 2)
    d = -interaction_pinv_apply(s, e) / T
    unconstrained = select_gain(e, s, v_open, T, NO_LIMITS, PARAMS)
    # limits somewhere between "never binds" and "binds even at x = 0"
    # every third case: limits below the open-loop part, so x = 0 is infeasible
    vn, wn = _norms(v_open * 0.5 if seed % 3 == 0 else v_open + unconstrained.x_star * d)
    limits = VelocityLimits(v_max=float(vn * rng.uniform(0.3, 1.3)), w_max=float(wn * rng.uniform(0.3, 1.3)))
    g = select_gain(e, s, v_open, T, limits, PARAMS)
    assert g.x <= g.x_star < g.x_max
    assert g.x_star == unconstrained.x_star
    cvn, cwn = _norms(g.command)
    assert cvn <= limits.v_max * (1 + 1e-12) + 1e-12
    assert cwn <= limits.w_max * (1 + 1e-12) + 1e-12
    oracle = _largest_feasible_by_bisection(v_open, d, limits, g.x_star)
    if math.isnan(oracle):
        assert g.saturated and g.scale < 1.0
        # direction kept: the command is a positive multiple of the unsaturated twist
        raw = v_open + g.x * d
        np.testing.assert_allclose(g.command, g.scale * raw, rtol=0, atol=1e-15)
        assert max(cvn / limits.v_max, cwn / limits.w_max) == pytest.approx(1.0, abs=1e-9)
    else:
        assert not g.saturated
        assert g.x == pytest.approx(oracle, abs=1e-9 * max(g.x_star, 1e-12))
        assert g.x >= 0.0 and g.pi <= 0.0
        if g.x > 0:
            assert g.pi < 0
        np.testing.assert_allclose(g.command, v_open + g.x * d, rtol=0, atol=1e-14)
        if g.limited:  # a limit binds: the command sits on it to 1e-9
            assert g.x < g.x_star
            gap = min(abs(cvn - limits.v_max) / limits.v_max, abs(cwn - limits.w_max) / limits.w_max)
            assert gap < 1e-9


def test_limits_binding_on_the_closed_loop_term_alone() -> None:
    """v_open = 0: the limit scales x down, the direction of the closed-loop twist stays."""
    rng = np.random.default_rng(5)
    _, s, e = _scene(rng, err_scale=0.2)
    free = select_gain(e, s, np.zeros(6), T, NO_LIMITS, PARAMS)
    vn, _ = _norms(free.command)
    limits = VelocityLimits(v_max=vn / 4, w_max=10.0)
    g = select_gain(e, s, np.zeros(6), T, limits, PARAMS)
    assert g.limited and not g.saturated
    assert g.x == pytest.approx(free.x / 4, rel=1e-12)
    assert _norms(g.command)[0] == pytest.approx(limits.v_max, rel=1e-12)


def test_infeasible_even_at_zero_gain_is_saturated_and_logged() -> None:
    rng = np.random.default_rng(6)
    _, s, e = _scene(rng)
    v_open = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 3.0])
    limits = VelocityLimits(v_max=0.5, w_max=1.0)
    g = select_gain(e, s, v_open, T, limits, PARAMS)
    assert g.saturated and 0 < g.scale < 1
    cvn, cwn = _norms(g.command)
    assert cvn <= 0.5 + 1e-12 and cwn <= 1.0 + 1e-12
    assert max(cvn / 0.5, cwn / 1.0) == pytest.approx(1.0)
    assert g.x <= g.x_star < g.x_max


def test_zero_error_and_error_outside_the_image_of_L_give_no_nan() -> None:
    rng = np.random.default_rng(7)
    _, s, _ = _scene(rng)
    g = select_gain(np.zeros_like(s), s, np.zeros(6), T, VelocityLimits(0.5, 1.0), PARAMS)
    assert g.alpha == 1.0 and g.omega1_norm == 0.0 and g.landing == PARAMS.beta
    assert g.x == g.x_star == PARAMS.beta and g.pi < 0
    np.testing.assert_array_equal(g.command, np.zeros(6))
    assert g.dV_bound == 0.0
    # e orthogonal to Im(L): L^† e = 0, e_I = 0
    lmat = interaction_matrix(s)
    raw = rng.normal(size=lmat.shape[0])
    q, _ = np.linalg.qr(lmat)
    e_perp = (raw - q @ (q.T @ raw)).reshape(s.shape) * 0.1
    g = select_gain(e_perp, s, np.zeros(6), T, VelocityLimits(0.5, 1.0), PARAMS)
    values = [g.x, g.x_star, g.x_max, g.alpha, g.omega1_norm, g.pi, g.dV_bound, *g.command]
    assert np.all(np.isfinite(values))
    assert np.abs(g.command).max() < 1e-12


def test_alpha_is_one_below_the_noise_level() -> None:
    rng = np.random.default_rng(8)
    _, s, _ = _scene(rng)
    noise = rng.normal(scale=3e-4, size=s.shape)  # RMSE ≈ 0.5 mm, partly outside Im(L)
    terms = error_terms(noise, s)
    assert terms.e_M < 0.001 and terms.alpha > 1.2
    assert error_terms(noise, s, noise_level=0.001).alpha == 1.0
    assert error_terms(noise, s, noise_level=0.0001).alpha == terms.alpha


def test_pure_translation_error_meets_the_bound_34_with_equality() -> None:
    """ω1 = 0 and P = T I: ΔV = -x(2 - x)‖e_I‖², the right side of (34), exactly."""
    rng = np.random.default_rng(9)
    target = rng.normal(scale=0.1, size=(6, 3)) + np.array([0.0, 0.0, 0.8])
    s = target + np.array([0.03, -0.02, 0.05])
    e = s - target
    g = select_gain(e, s, np.zeros(6), T, NO_LIMITS, PARAMS)
    assert g.omega1_norm < 1e-12 and g.alpha == pytest.approx(1.0)
    e_next = step(s, g.command, T) - target
    assert lyapunov_change(e, e_next) == pytest.approx(g.dV_bound, rel=1e-9)
    np.testing.assert_allclose(e_next, (1 - g.x) * e, rtol=0, atol=1e-15)  # reference model (1 - λT)
    assert g.dV_bound <= g.pi * g.e_I_norm**2 < 0  # (34) <= (35)


@pytest.mark.parametrize("seed", range(15))
def test_closed_loop_step_decreases_the_error_without_hidden_oscillation(seed: int) -> None:
    """With the chosen x, ‖e(kT + τ)‖ decreases monotonically over τ ∈ [0, T] (Proposition 1)."""
    rng = np.random.default_rng(2000 + seed)
    target, s, e = _scene(rng, err_scale=float(rng.uniform(0.02, 0.3)))
    g = select_gain(e, s, np.zeros(6), T, NO_LIMITS, PARAMS)
    norms = [np.linalg.norm(step(s, g.command, tau) - target) for tau in np.linspace(0.0, T, 40)]
    assert np.all(np.diff(norms) < 0)
    e_next = step(s, g.command, T) - target
    dv = lyapunov_change(e, e_next)
    assert dv < 0
    assert dv <= g.pi * g.e_I_norm**2 + 1e-3 * g.e_I_norm**2  # (35), up to the neglected O(T³) terms


def test_feasible_interval_solves_the_quadratic() -> None:
    a, b = np.array([1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    assert feasible_interval(a, b, 0.5) == pytest.approx((0.5, 1.5))  # |1 - x| <= 0.5
    assert feasible_interval(np.array([0.0, 2.0, 0.0]), b, 1.0) is None  # |(−x, 2, 0)| >= 2
    assert feasible_interval(a, np.zeros(3), 2.0) == (-math.inf, math.inf)
    assert feasible_interval(a, np.zeros(3), 0.5) is None
    twist, scale = saturate(np.array([3.0, 4.0, 0.0, 0.0, 0.0, 0.1]), VelocityLimits(v_max=1.0, w_max=1.0))
    assert scale == pytest.approx(0.2) and np.linalg.norm(twist[:3]) == pytest.approx(1.0)


def test_params_and_limits_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"gain\.beta"):
        GainParams(beta=1.5)
    with pytest.raises(ConfigError, match=r"e_L < e_H"):
        GainParams(e_L=0.1, e_H=0.01)
    with pytest.raises(ConfigError, match=r"limits\.v_max"):
        VelocityLimits(v_max=0.0)
