"""The proposed controller's compiled solvers (vscli/control/_control_kernel.py) against the NumPy
path: ``L^† e`` and its norms, the feed-forward (26), and the cases they leave to NumPy."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.control.controller import ProposedController, load_kernels
from vscli.control.feedforward import _feedforward
from vscli.control.gain import GainParams, VelocityLimits, _error_terms_fast
from vscli.geometry import se3_exp
from vscli.reference import ReferenceTrajectory

kernels, why = load_kernels()
pytestmark = pytest.mark.skipif(kernels is None, reason=f"numba missing ({why})")

T = 1 / 30


def _points(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(-0.08, 0.08, (n, 3)) + np.array([0.0, 0.0, 0.5])


def test_the_compiled_error_terms_are_the_numpy_ones() -> None:
    assert kernels is not None
    error_terms = kernels[0]
    rng = np.random.default_rng(3)
    for n in (3, 4, 9):
        for _ in range(50):
            pts, err = _points(rng, n), rng.normal(0, 0.01, (n, 3))
            want = _error_terms_fast(err, pts, 0.0)
            ok, lpinv_e, e_norm, e_i_norm = error_terms(err, pts)
            assert ok
            np.testing.assert_allclose(lpinv_e, want.lpinv_e, rtol=1e-11, atol=1e-14)
            assert (e_norm, e_i_norm) == pytest.approx((want.e_norm, want.e_I_norm), rel=1e-12)
    # collinear points and two points: NumPy's lstsq, which the kernel leaves to it
    line = np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5], [0.02, 0.0, 0.5]])
    assert not error_terms(np.ones((3, 3)) * 1e-3, line)[0]
    assert not error_terms(np.ones((2, 3)) * 1e-3, line[:2])[0]


def test_the_compiled_feedforward_is_the_numpy_one() -> None:
    """Increments of the features that are rigid motions (the reference's, per period) plus 10 µm
    of noise, rotations below the polishing step's 0.1 rad: v_f agrees to 1e-10."""
    assert kernels is not None
    feedforward = kernels[1]
    rng = np.random.default_rng(5)
    for n in (3, 4, 6):
        for _ in range(50):
            pts = _points(rng, n)
            step = se3_exp(rng.normal(0, 0.02, 6), 1.0)  # s⁺ = Rᵀ (s - p), |θ| < 0.1 rad
            ds = (pts - step[:3, 3]) @ step[:3, :3] - pts + rng.normal(0, 1e-5, (n, 3))
            ok, v_f = feedforward(pts, ds, T)
            assert ok
            np.testing.assert_allclose(v_f, _feedforward(pts, ds, T), rtol=1e-10, atol=1e-12)
    # degenerate: collinear points, a rotation beyond the polishing step's reach: NumPy's solvers
    line = np.array([[0.0, 0.0, 0.5], [0.01, 0.0, 0.5], [0.02, 0.0, 0.5]])
    assert not feedforward(line, np.full((3, 3), 1e-3), T)[0]
    pts = _points(rng, 4)
    big = se3_exp(np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 0.5], 1.0)
    assert not feedforward(pts, (pts - big[:3, 3]) @ big[:3, :3] - pts, T)[0]


def test_a_controller_with_the_kernels_commands_what_the_numpy_one_does() -> None:
    """The whole step, degenerate inputs included (they go to the NumPy solvers)."""
    rng = np.random.default_rng(11)
    s0 = _points(rng, 4)
    ref = ReferenceTrajectory.from_features(s0, s0 + np.array([0.02, -0.01, 0.05]), t_f=2.0)
    limits, params = VelocityLimits(0.5, 1.0), GainParams()
    numpy_ctl = ProposedController(ref, T, limits, params)
    compiled = ProposedController(ref, T, limits, params)
    assert compiled.use_kernel() is None and compiled.kernels is not None
    for k in range(0, 90, 3):
        s = ref.at(k * T) + rng.normal(0, 1e-3, s0.shape)
        vd = rng.normal(0, 0.01, 6)
        a, b = numpy_ctl.step(k, s, vd), compiled.step(k, s, vd)
        np.testing.assert_allclose(b.command, a.command, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(b.v_f, a.v_f, rtol=1e-10, atol=1e-13)
        assert b.gain.x == pytest.approx(a.gain.x, rel=1e-10)
