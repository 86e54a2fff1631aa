"""The feed-forward's closed form (rigid fit + one correction) against the iterative solvers."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.control import feedforward, feedforward_residual
from vscli.control.feedforward import _feedforward_iterative, _rigid_fit, feedforward_least_squares
from vscli.model import step

T = 1.0 / 30.0


def _case(rng: np.random.Generator, n: int, off_model: float) -> tuple[np.ndarray, np.ndarray]:
    """Features 0.5 m away and a reference increment of a camera twist along a reference (up to
    ~0.3 m/s, ~1 rad/s), pushed ``off_model`` m off the reachable set."""
    s = rng.normal(scale=0.05, size=(n, 3)) + np.array([0.0, 0.0, 0.5])
    twist = np.concatenate([rng.normal(scale=0.1, size=3), rng.normal(scale=0.4, size=3)])
    return s, step(s, twist, T) - s + rng.normal(scale=off_model, size=s.shape)


@pytest.mark.parametrize("off_model", [0.0, 1e-6, 1e-4, 1e-2])
def test_closed_form_equals_gauss_newton_and_reaches_the_minimum(off_model: float) -> None:
    """Same v_f as the damped Gauss-Newton (the previous solver) to 1e-12 absolute, and a cost
    no higher than SciPy's least_squares' (to round-off), reachable or far from it."""
    rng = np.random.default_rng(31)
    for trial in range(60):
        s, delta = _case(rng, 3 + trial % 5, off_model)
        assert _rigid_fit(s, delta, T) is not None  # the closed form ran
        fast = feedforward(s, delta, T)
        slow = _feedforward_iterative(s, delta, T)
        np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
        cost_fast = float(np.sum(feedforward_residual(s, delta, T, fast) ** 2))
        v_ls = feedforward_least_squares(s, delta, T)
        cost_ls = float(np.sum(feedforward_residual(s, delta, T, v_ls) ** 2))
        assert cost_fast <= cost_ls * (1 + 1e-9) + 1e-30


def test_the_correction_step_is_needed() -> None:
    """The rigid fit alone leaves the rounding of R in the residual of a reachable increment
    (~1e-16 m); the corrected twist brings it to the model's round-off (~3e-17 m, as Gauss-Newton)."""
    rng = np.random.default_rng(32)
    raw, fixed = [], []
    for _ in range(40):
        s, delta = _case(rng, 4, 0.0)
        fit = _rigid_fit(s, delta, T)
        assert fit is not None
        raw.append(np.abs(feedforward_residual(s, delta, T, fit[0])).max())
        fixed.append(np.abs(feedforward_residual(s, delta, T, feedforward(s, delta, T))).max())
    assert np.median(fixed) < 0.5 * np.median(raw)


def test_degenerate_fits_use_the_iterative_solver_unchanged() -> None:
    """Collinear points, two points and a rotation of 2 rad per period: the previous solver's
    result bit for bit."""
    rng = np.random.default_rng(33)
    line = np.array([0.0, 0.0, 0.5]) + np.outer(np.linspace(-0.1, 0.1, 4), [1.0, 0.5, 0.0])
    delta_line = step(line, np.array([0.01, 0.02, 0.0, 0.0, 0.0, 0.1]), T) - line
    s2, delta2 = _case(rng, 2, 0.0)
    s_big = rng.normal(scale=0.05, size=(5, 3)) + np.array([0.0, 0.0, 0.5])
    delta_big = step(s_big, np.array([0.1, 0.0, 0.0, 60.0, 0.0, 0.0]), T) - s_big
    for s, delta in ((line, delta_line), (s2, delta2), (s_big, delta_big)):
        fit = _rigid_fit(s, delta, T)
        assert fit is None or fit[1] > 0.1
        np.testing.assert_array_equal(feedforward(s, delta, T), _feedforward_iterative(s, delta, T))
