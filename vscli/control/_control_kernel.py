"""Compiled (numba) kernels of the proposed controller's two solvers, per vision period:
``L^† e`` with ``‖e‖`` and ``‖e_I‖`` (:func:`vscli.control.gain._error_terms_fast`) and the
feed-forward (26) by the rigid fit and its polishing step
(:func:`vscli.control.feedforward._feedforward`, its closed-form branch).

The float arithmetic is the NumPy path's own functions compiled from their source
(:func:`vscli._compile.same_source`: ``_solve_moments``, ``_log_fit``, the model's
``_coefficients``); what is written here is the array work around them (moments, the 3x3 SVD,
the exact step of the points). Where the NumPy path would leave its closed form (n < 3, nearly
collinear points, a rotation per period above ``_MAX_POLISH_ANGLE``), a kernel says so and the
caller runs the NumPy path. The two agree to round-off (``tests/control/test_control_kernel.py``).

Loaded only where the run asks for it (``controller.compiled``), with ``cache=True``:
docs/simulation.md, "The compiled kernels".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from vscli._compile import same_source
from vscli.control import gain as _gain
from vscli.control.feedforward import _MAX_POLISH_ANGLE, _MIN_SPREAD
from vscli.control.feedforward import _log_fit as _log_fit_source
from vscli.model import sampled_data as _model

__all__ = ["error_terms", "feedforward"]

FloatArray = NDArray[np.float64]

_solve_moments = same_source(_gain._solve_moments)
_log_fit = same_source(_log_fit_source)
_horner = same_source(_model._horner)
_coefficients = same_source(_model._coefficients, _horner=_horner)


@njit(cache=True)
def _means(a: FloatArray, b: FloatArray) -> FloatArray:  # pragma: no cover
    """The column means of ``[a, b]`` (n, 6), as ``np.add.reduce(both, 0) / n`` sums them."""
    n = a.shape[0]
    mean = np.zeros(6)
    for i in range(n):
        for c in range(3):
            mean[c] += a[i, c]
            mean[3 + c] += b[i, c]
    for c in range(6):
        mean[c] /= n
    return mean


@njit(cache=True)
def error_terms(
    err: FloatArray, pts: FloatArray
) -> tuple[bool, FloatArray, float, float]:  # pragma: no cover
    """``ok``, ``L^† e`` (6,), ``‖e‖``, ``‖e_I‖`` of the errors ``err`` (n, 3) at the features
    ``pts`` (n, 3); ``ok`` False where the NumPy path goes to ``lstsq`` (n < 3, C ill-conditioned)."""
    n = pts.shape[0]
    out = np.zeros(6)
    if n < 3:
        return False, out, 0.0, 0.0
    mean = _means(pts, err)  # [s̄, ē]
    mom = np.zeros((6, 6))  # Σ centred centredᵀ of [s_i, e_i]
    d = np.empty(6)
    for i in range(n):
        for c in range(3):
            d[c] = pts[i, c] - mean[c]
            d[3 + c] = err[i, c] - mean[3 + c]
        for a in range(6):
            for b in range(6):
                mom[a, b] += d[a] * d[b]
    ok, l0, l1, l2, l3, l4, l5, e_norm, e_i_norm = _solve_moments(
        n,
        mom[0, 0],
        mom[0, 1],
        mom[0, 2],
        mom[1, 1],
        mom[1, 2],
        mom[2, 2],
        mom[3, 1],
        mom[3, 2],
        mom[4, 0],
        mom[4, 2],
        mom[5, 0],
        mom[5, 1],
        mom[3, 3] + mom[4, 4] + mom[5, 5],
        mean[0],
        mean[1],
        mean[2],
        mean[3],
        mean[4],
        mean[5],
    )
    out[0], out[1], out[2], out[3], out[4], out[5] = l0, l1, l2, l3, l4, l5
    return ok, out, e_norm, e_i_norm


@njit(cache=True)
def _vt_ut(vt: FloatArray, u: FloatArray) -> FloatArray:  # pragma: no cover
    """``vtᵀ uᵀ`` (3, 3) as loops (a matrix product would make numba compile its BLAS call)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = vt[0, i] * u[j, 0] + vt[1, i] * u[j, 1] + vt[2, i] * u[j, 2]
    return out


@njit(cache=True)
def feedforward(pts: FloatArray, ds: FloatArray, T: float) -> tuple[bool, FloatArray]:  # pragma: no cover
    """``ok`` and v_f (6,) of (26) for the features ``pts`` (n, 3) and the reference's increment
    ``ds`` (n, 3) over ``T``: the rigid fit of ``t_i = s_i + Δs*_i`` onto ``s_i`` (Kabsch, the
    reflection excluded), its twist, and one polishing step ``v - L(s⁺)^† (s⁺ - t) / T``; ``ok``
    False where the NumPy path leaves the closed form (the caller runs it)."""
    n = pts.shape[0]
    v = np.zeros(6)
    if n < 3:
        return False, v
    target = pts + ds
    mean = _means(target, pts)  # [t̄, s̄]
    cov = np.zeros((3, 3))  # Σ (t_i - t̄)(s_i - s̄)ᵀ
    for i in range(n):
        for a in range(3):
            for b in range(3):
                cov[a, b] += (target[i, a] - mean[a]) * (pts[i, b] - mean[3 + b])
    u, sig, vt = np.linalg.svd(cov)
    if not sig[1] > _MIN_SPREAD * sig[0]:
        return False, v
    rot = _vt_ut(vt, u)  # maximises tr(R · cov): R t_i ≈ s_i
    det = (
        rot[0, 0] * (rot[1, 1] * rot[2, 2] - rot[1, 2] * rot[2, 1])
        - rot[0, 1] * (rot[1, 0] * rot[2, 2] - rot[1, 2] * rot[2, 0])
        + rot[0, 2] * (rot[1, 0] * rot[2, 1] - rot[1, 1] * rot[2, 0])
    )
    if det < 0.0:  # a reflection: flip the least significant direction
        vt[2] = -vt[2]
        rot = _vt_ut(vt, u)
    theta, v0, v1, v2, v3, v4, v5 = _log_fit(
        rot[0, 0], rot[0, 1], rot[0, 2], rot[1, 0], rot[1, 1], rot[1, 2], rot[2, 0], rot[2, 1], rot[2, 2],
        mean[0], mean[1], mean[2], mean[3], mean[4], mean[5], T,
    )  # fmt: skip
    if theta > _MAX_POLISH_ANGLE:  # (also beyond _MAX_FIT_ANGLE)
        return False, v
    # the exact step (10) s⁺ = s + P(ω) L(s) v, L(s) v = s × ω - v per point
    w0, w1, w2 = v3, v4, v5
    ww = w0 * w0 + w1 * w1 + w2 * w2
    _, f, g = _coefficients(math.sqrt(ww) * T)
    a, b = T * T * f, T**3 * g
    sw = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    w = np.array([w0, w1, w2])
    block = np.empty((3, 3))  # P(ω) = b ω ωᵀ - a S(ω) + (T - b|ω|²) I
    for r in range(3):
        for c in range(3):
            block[r, c] = w[r] * b * w[c] - a * sw[r, c]
        block[r, r] += T - b * ww
    lin = np.array([v0, v1, v2])
    s_next = np.empty((n, 3))
    lv = np.empty(3)
    for i in range(n):
        for c in range(3):  # (s @ S(ω) - v)_c
            lv[c] = pts[i, 0] * sw[0, c] + pts[i, 1] * sw[1, c] + pts[i, 2] * sw[2, c] - lin[c]
        for c in range(3):
            s_next[i, c] = pts[i, c] + (lv[0] * block[c, 0] + lv[1] * block[c, 1] + lv[2] * block[c, 2])
    ok, corr, _, _ = error_terms(s_next - target, s_next)
    if not ok:
        return False, v
    v[0], v[1], v[2], v[3], v[4], v[5] = v0, v1, v2, v3, v4, v5
    for c in range(6):
        v[c] -= corr[c] / T
    return True, v
