"""The proposed controller (24) and the classic baseline in closed loop with the exact model (10)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from vscli.control import ClassicController, GainParams, ProposedController, VelocityLimits, lyapunov_change
from vscli.geometry import se3_exp
from vscli.model import step
from vscli.reference import ReferenceTrajectory

T = 1.0 / 30.0
PARAMS = GainParams(beta=0.2, e_L=0.002, e_H=0.02, noise_level=0.0005)


def _task() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A target view of 5 points and the features seen from a displaced start (rigid)."""
    target = np.array(
        [[-0.05, -0.05, 0.40], [0.05, -0.05, 0.40], [0.05, 0.05, 0.41], [-0.05, 0.06, 0.40], [0.0, 0.0, 0.43]]
    )
    g = se3_exp([0.08, -0.05, 0.15, 0.2, -0.3, 0.4], 1.0)
    return target, (target - g[:3, 3]) @ g[:3, :3]


def _rmse(e: NDArray[np.float64]) -> float:
    return float(np.linalg.norm(e) / np.sqrt(e.shape[0]))


def test_proposed_controller_follows_the_reference_to_the_target() -> None:
    target, s = _task()
    ref = ReferenceTrajectory.from_features(s, target, t_f=1.5)
    ctrl = ProposedController(ref, T, VelocityLimits(v_max=1.0, w_max=2.0), PARAMS)
    worst = 0.0
    for k in range(60):
        out = ctrl.step(k, s, np.zeros(6))
        assert out.gain.x <= out.gain.x_star < out.gain.x_max
        worst = max(worst, _rmse(out.e))
        s = step(s, out.command, T)
    assert worst < 1e-9  # the feed-forward (26) reproduces the reference exactly in the model
    np.testing.assert_allclose(s, target, rtol=0, atol=1e-9)


def test_proposed_controller_recovers_from_an_offset_and_lyapunov_decreases() -> None:
    target, s0 = _task()
    ref = ReferenceTrajectory.from_features(s0, target, t_f=0.5)
    ctrl = ProposedController(ref, T, VelocityLimits(v_max=1.0, w_max=2.0), PARAMS)
    s = step(s0, np.array([0.3, -0.2, 0.1, 0.5, 0.2, -0.4]), T)  # knocked off the reference
    e_prev = None
    for k in range(200):
        out = ctrl.step(k, s, np.zeros(6))
        # reference at rest: V must decrease every step (until round-off)
        if e_prev is not None and k > 16 and np.linalg.norm(e_prev) > 1e-10:
            assert lyapunov_change(e_prev, out.e) < 0
        e_prev = out.e
        s = step(s, out.command, T)
    assert _rmse(s - target) < 2e-4


def test_ekf_estimate_cancels_object_motion() -> None:
    """With a moving object, feeding v̂_d = v_d keeps the error at zero; without it the error grows."""
    target, s_start = _task()
    vd = np.array([0.02, 0.0, -0.01, 0.0, 0.05, 0.0])  # relative twist due to the object
    results = {}
    for use_ekf in (True, False):
        s = s_start.copy()
        ref = ReferenceTrajectory.from_features(s, target, t_f=1.0)
        ctrl = ProposedController(ref, T, VelocityLimits(v_max=1.0, w_max=2.0), PARAMS, use_ekf=use_ekf)
        errs = []
        for k in range(90):
            out = ctrl.step(k, s, vd)
            errs.append(_rmse(out.e))
            s = step(s, out.command + vd, T)
        results[use_ekf] = max(errs)
    # v_c + v_d = v_f exactly, so the reference is followed to round-off; without v̂_d the error
    # settles at the offset where the closed loop balances v_d (about 6 mm here), bounded
    assert results[True] < 1e-12
    assert 1e-3 < results[False] < 2e-2


def test_proposed_controller_respects_velocity_limits() -> None:
    target, s = _task()
    ref = ReferenceTrajectory.from_features(s, target, t_f=0.3)  # far too fast for the limits
    limits = VelocityLimits(v_max=0.2, w_max=0.5)
    ctrl = ProposedController(ref, T, limits, PARAMS)
    saturated = 0
    for k in range(30):
        out = ctrl.step(k, s, np.zeros(6))
        assert np.linalg.norm(out.command[:3]) <= limits.v_max * (1 + 1e-12)
        assert np.linalg.norm(out.command[3:]) <= limits.w_max * (1 + 1e-12)
        saturated += out.gain.saturated
        s = step(s, out.command, T)
    assert saturated > 0


def test_classic_controller_converges_exponentially_and_saturates() -> None:
    target, s = _task()
    lam = 3.0
    limits = VelocityLimits(v_max=0.05, w_max=0.2)
    ctrl = ClassicController(target, lam, limits, T=T)
    first = ctrl.step(0, s, np.zeros(6))
    assert first.gain.saturated and first.gain.x == pytest.approx(lam * T)
    assert (
        np.linalg.norm(first.command[:3]) <= 0.05 + 1e-12 and np.linalg.norm(first.command[3:]) <= 0.2 + 1e-12
    )
    ratios = []
    for k in range(600):
        out = ctrl.step(k, s, np.zeros(6))
        s_next = step(s, out.command, T)
        if not out.gain.saturated and 1e-3 > _rmse(s - target) > 1e-8:
            ratios.append(np.linalg.norm(s_next - target) / np.linalg.norm(s - target))
        s = s_next
    assert _rmse(s - target) < 1e-8
    # unsaturated near the goal the error shrinks by (1 - λT) per step (decoupled, exponential)
    assert len(ratios) > 10
    np.testing.assert_allclose(ratios, 1 - lam * T, rtol=1e-3)


def test_lyapunov_change() -> None:
    assert lyapunov_change(np.ones((2, 3)), np.zeros((2, 3))) == -6.0
