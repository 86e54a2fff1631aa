"""The EKF's compiled step (vscli/estimation/_ekf_kernel.py) against the NumPy path: the same
filter, step by step, every attribute the update sets; the branches it leaves to NumPy."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.estimation.config import EstimateConfig
from vscli.estimation.ekf import VelocityEKF, load_kernel

kernel, why = load_kernel()
pytestmark = pytest.mark.skipif(kernel is None, reason=f"numba missing ({why})")

T = 1 / 30
ATTRIBUTES = ("x", "P", "x_prior", "P_prior", "x_post", "P_post", "S", "y", "z", "K", "SI", "FP", "F")


def _pair(n: int = 4, **config: object) -> tuple[VelocityEKF, VelocityEKF]:
    numpy_ekf = VelocityEKF(n, EstimateConfig(**config))
    compiled = VelocityEKF(n, EstimateConfig(**config))
    assert compiled.use_kernel() is None and compiled.kernel is not None
    return numpy_ekf, compiled


def _same(a: VelocityEKF, b: VelocityEKF, rtol: float = 1e-11) -> None:
    for name in ATTRIBUTES:
        want, got = np.asarray(getattr(a.kf, name)), np.asarray(getattr(b.kf, name))
        scale = float(np.nanmax(np.abs(want), initial=0.0))
        np.testing.assert_allclose(got, want, rtol=0, atol=rtol * scale, err_msg=name)
    assert b.kf.nis() == pytest.approx(a.kf.nis(), rel=rtol, nan_ok=True)


def test_the_compiled_step_is_the_numpy_step() -> None:
    """200 frames of a moving object under random camera twists, big rotations included (the
    closed forms above x = 0.5, the series below): states, covariances, gains, NIS and the
    Jacobian agree to 1e-11, and the compiled update ran (not the NumPy fallback)."""
    rng = np.random.default_rng(7)
    a, b = _pair()
    s = np.array([[0.05, 0.04, 0.5], [-0.05, 0.04, 0.52], [-0.05, -0.04, 0.5], [0.05, -0.04, 0.48]])
    for k in range(200):
        vc = rng.normal(0, 0.2, 6) * ([1, 1, 1, 20, 20, 20] if k % 50 == 7 else 1)  # ωT > 0.5 at times
        y = s + rng.normal(0, 3e-4, s.shape)
        ra, rb = a.step(y, vc, T), b.step(y, vc, T)
        assert (ra.reset, ra.reason, ra.n_measured) == (rb.reset, rb.reason, rb.n_measured)
        np.testing.assert_allclose(rb.vd_hat, ra.vd_hat, rtol=1e-10, atol=1e-15)
        if k:
            _same(a, b)
        s = s + rng.normal(0, 1e-3, s.shape)
    assert b.kf._nis == pytest.approx(a.kf.nis(), rel=1e-11)  # set by the kernel's update


def test_what_the_kernel_leaves_to_numpy_is_the_numpy_paths() -> None:
    """A feature not measured (NaN), a wide prior (the Joseph branch: S far above R) and a
    non-finite command (the restart): the same results and reasons as the NumPy filter."""
    a, b = _pair(initial_velocity_std=(3.0, 3.0))  # a feature's prior std ~10 cm after a period
    s = np.array([[0.05, 0.04, 0.5], [-0.05, 0.04, 0.52], [-0.05, -0.04, 0.5], [0.05, -0.04, 0.48]])
    vc = np.array([0.01, 0.0, -0.02, 0.1, 0.0, 0.05])
    joseph = []
    for y in (s, s, np.where(np.arange(4)[:, None] == 2, np.nan, s), s, s):
        ra, rb = a.step(y, vc, T), b.step(y, vc, T)
        assert (ra.reset, ra.reason, ra.n_measured) == (rb.reset, rb.reason, rb.n_measured)
        joseph.append(bool(np.isnan(b.kf._nis)))  # the Joseph branch leaves the NIS to nis()
        # a prior 1e5 times wider than the noise: the update amplifies the prediction's rounding
        _same(a, b, rtol=1e-9)
    assert joseph[1], "the wide prior did not reach the Joseph branch"
    bad = np.array([np.inf, 0, 0, 0, 0, 0])
    ra, rb = a.step(s, bad, T), b.step(s, bad, T)
    assert rb.reset and (ra.reset, ra.reason) == (rb.reset, rb.reason)
    assert rb.reason == "non-finite state after the prediction"


def test_the_euler_model_stays_on_numpy_and_says_why() -> None:
    ekf = VelocityEKF(4, EstimateConfig(model="euler"))
    assert "exact model" in (ekf.use_kernel() or "") and ekf.kernel is None


def test_strided_inputs_call_the_layout_the_warm_up_loaded() -> None:
    """A strided twist or measurement (a column of a larger array) runs the machine code loaded
    at the warm-up, not a second specialisation compiled inside the caller's loop."""
    assert kernel is not None
    _, b = _pair()
    before = list(kernel.signatures)
    s = np.array([[0.05, 0.04, 0.5], [-0.05, 0.04, 0.52], [-0.05, -0.04, 0.5], [0.05, -0.04, 0.48]])
    twists = np.zeros((6, 3))
    wide = np.zeros((4, 6))
    wide[:, ::2] = s
    for _ in range(3):
        b.step(wide[:, ::2], twists[:, 1], T)
    assert b.kf._nis == b.kf._nis  # the kernel's update ran (a number, not NaN)
    assert list(kernel.signatures) == before and len(before) == 1
