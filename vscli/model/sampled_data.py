"""Sampled-data model of 3D point features, eqs. (1)-(12) and the closed form (23).

Conventions (``docs/conventions.md``): feature points ``s`` are (n, 3) arrays in metres in the
camera optical frame; a twist is the camera body twist ``[vx, vy, vz, wx, wy, wz]`` (m/s, rad/s)
in the camera frame; ``T`` is the sampling period in seconds. The stacked 3n vectors of the paper
are the row-major flattening ``s.reshape(-1)``. All block-diagonal matrices are ``I_n ⊗ (3x3)``,
so the hot paths apply the 3x3 block per point instead of building 3n x 3n matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "P_matrix",
    "apply_interaction",
    "check_points",
    "check_twist",
    "dp3_domega",
    "exp_neg_skew",
    "interaction_matrix",
    "interaction_pinv_apply",
    "p3",
    "skew",
    "skew_bar",
    "step",
    "step_euler",
    "step_jacobian_twist",
]

FloatArray = NDArray[np.float64]

# Below this x = |ω| T the even functions of x are evaluated by their Taylor series (eq. (9)):
# the closed forms lose about eps / x^4 relative accuracy, the 9-term series truncates at x^18.
_SERIES_BELOW = 0.5
_SERIES_TERMS = 9


def check_points(s: ArrayLike, name: str = "s") -> FloatArray:
    """Return ``s`` as an (n, 3) float array, or raise ``ValueError`` naming the shape."""
    arr = np.asarray(s, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
        raise ValueError(f"{name}: expected shape (n, 3) with n >= 1, got {arr.shape}")
    return arr


def check_twist(twist: ArrayLike, name: str = "twist") -> FloatArray:
    """Return ``twist`` as a (6,) float array ``[v; ω]``, or raise ``ValueError``."""
    arr = np.asarray(twist, dtype=float)
    if arr.shape != (6,):
        raise ValueError(f"{name}: expected shape (6,), got {arr.shape}")
    return arr


def _check_vec3(a: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(a, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected shape (3,), got {arr.shape}")
    return arr


def skew(a: ArrayLike) -> FloatArray:
    """Skew matrix S(a) (3, 3) with ``S(a) b = a × b``."""
    x, y, z = _check_vec3(a, "a")
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def skew_bar(omega: ArrayLike, n: int) -> FloatArray:
    """S̄(ω) = I_n ⊗ S(ω), shape (3n, 3n)."""
    return np.asarray(np.kron(np.eye(n), skew(omega)), dtype=float)


def interaction_matrix(s: ArrayLike) -> FloatArray:
    """Interaction matrix L(s) (3n, 6) of 3D points, blocks ``L_i = [-I3, S(s_i)]`` (eqs. (2), (5)).

    ``ṡ_i = -v - ω × s_i``. The paper's eq. (2) prints ``S^T(s_i)``; that contradicts eq. (5)
    and rigid motion (MODEL.md section 1).
    """
    pts = check_points(s)
    n = pts.shape[0]
    out = np.zeros((n, 3, 6))
    out[:, :, :3] = -np.eye(3)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    out[:, 0, 4], out[:, 0, 5] = -z, y
    out[:, 1, 3], out[:, 1, 5] = z, -x
    out[:, 2, 3], out[:, 2, 4] = -y, x
    return out.reshape(3 * n, 6)


def apply_interaction(s: ArrayLike, twist: ArrayLike) -> FloatArray:
    """``L(s) v`` as (n, 3) without building L: ``-v + s_i × ω`` per point (m/s)."""
    pts = check_points(s)
    tw = check_twist(twist)
    return _cross(pts, tw[3:]) - tw[:3]


def _cross(pts: FloatArray, w: FloatArray) -> FloatArray:
    """Row-wise ``pts_i × w`` (n, 3); np.cross costs ~20 us per call on small arrays."""
    out = np.empty_like(pts)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    out[:, 0] = y * w[2] - z * w[1]
    out[:, 1] = z * w[0] - x * w[2]
    out[:, 2] = x * w[1] - y * w[0]
    return out


def interaction_pinv_apply(s: ArrayLike, e: ArrayLike) -> FloatArray:
    """Least-squares minimum-norm ``L(s)^† e`` (6,) for e (n, 3) (used by (27)-(29))."""
    pts = check_points(s)
    err = check_points(e, "e")
    if err.shape != pts.shape:
        raise ValueError(f"e: expected shape {pts.shape}, got {err.shape}")
    sol, *_ = np.linalg.lstsq(interaction_matrix(pts), err.reshape(-1), rcond=None)
    return np.asarray(sol, dtype=float)


def _series_coefficients(offset: int) -> tuple[float, ...]:
    """Coefficients in x² of Σ_k (-1)^k x^{2k} / (2k + offset)!, lowest order first."""
    return tuple((-1) ** k / math.factorial(2 * k + offset) for k in range(_SERIES_TERMS))


def _derivative_coefficients(offset: int) -> tuple[float, ...]:
    """Coefficients in x² of (d/dx Σ_k (-1)^k x^{2k}/(2k+offset)!) / x, lowest order first:
    Σ_{k>=1} (-1)^k 2k x^{2k-2} / (2k+offset)!."""
    return tuple((-1) ** k * 2 * k / math.factorial(2 * k + offset) for k in range(1, _SERIES_TERMS + 1))


_SINC = _series_coefficients(1)  # sin(x)/x
_F = _series_coefficients(2)  # (1 - cos x)/x²
_G = _series_coefficients(3)  # (x - sin x)/x³
_DF = _derivative_coefficients(2)  # f'(x)/x
_DG = _derivative_coefficients(3)  # g'(x)/x


def _horner(coefficients: tuple[float, ...], x2: float) -> float:
    total = 0.0
    for i in range(len(coefficients) - 1, -1, -1):  # indexed, so that numba compiles it too
        total = total * x2 + coefficients[i]
    return total


def _coefficients(x: float) -> tuple[float, float, float]:
    """sin(x)/x, f(x) = (1 - cos x)/x², g(x) = (x - sin x)/x³."""
    if x < _SERIES_BELOW:
        x2 = x * x
        return _horner(_SINC, x2), _horner(_F, x2), _horner(_G, x2)
    sx, cx = math.sin(x), math.cos(x)
    return sx / x, (1.0 - cx) / x**2, (x - sx) / x**3


def _coefficient_derivatives(x: float) -> tuple[float, float]:
    """f'(x)/x and g'(x)/x for f, g of :func:`_coefficients`."""
    if x < _SERIES_BELOW:
        return _horner(_DF, x * x), _horner(_DG, x * x)
    sx, cx = math.sin(x), math.cos(x)
    df = (x * sx - 2.0 * (1.0 - cx)) / x**4
    dg = (1.0 - cx) / x**4 - 3.0 * (x - sx) / x**5
    return df, dg


def p3(omega: ArrayLike, T: float) -> FloatArray:
    """Per-point block of P(ω) = ∫_0^T e^{-S(ω)σ} dσ (3, 3) in s, closed form (23).

    ``P(ω) = T [I + (1-cos x)/x S^T(u) + (x - sin x)/x S²(u)]`` with ``x = |ω| T``; written in S(ω)
    as ``T I - T² f(x) S(ω) + T³ g(x) S(ω)²``, which is the series (9) near ω = 0 (no division by
    a small |ω|). The full 3n x 3n matrix is ``I_n ⊗ p3``.
    """
    w = _check_vec3(omega, "omega")
    x = float(np.linalg.norm(w)) * T
    _, f, g = _coefficients(x)
    sw = skew(w)
    b = T**3 * g
    # S(ω)² = ωωᵀ - |ω|² I
    out = np.outer(w * b, w) - (T * T * f) * sw
    out.flat[::4] += T - b * float(w @ w)
    return out


def dp3_domega(omega: ArrayLike, T: float) -> FloatArray:
    """Derivatives of :func:`p3` w.r.t. ω, shape (3, 3, 3), ``out[:, :, j] = ∂p3/∂ω_j`` (s²/rad).

    Differentiated from the closed form (23) (MODEL.md: the printed series φ1, φ2 of (22) carry
    error-prone signs). With ``a = T² f(x)``, ``b = T³ g(x)``: ``∂a/∂ω_j = T⁴ (f'(x)/x) ω_j``.
    """
    w = _check_vec3(omega, "omega")
    x = float(np.linalg.norm(w)) * T
    _, f, g = _coefficients(x)
    df_x, dg_x = _coefficient_derivatives(x)
    a, b = T * T * f, T**3 * g
    da, db = T**4 * df_x, T**5 * dg_x  # times ω_j
    sw = skew(w)
    sw2 = sw @ sw
    out = np.empty((3, 3, 3))
    for j in range(3):
        ej = skew(np.eye(3)[j])
        out[:, :, j] = -a * ej - (da * w[j]) * sw + (db * w[j]) * sw2 + b * (ej @ sw + sw @ ej)
    return out


def P_matrix(omega: ArrayLike, T: float, n: int) -> FloatArray:
    """P(ω) = I_n ⊗ p3(ω, T), shape (3n, 3n) (eq. (23)); for tests and small problems only."""
    return np.asarray(np.kron(np.eye(n), p3(omega, T)), dtype=float)


def exp_neg_skew(omega: ArrayLike, T: float) -> FloatArray:
    """e^{-S(ω)T} (3, 3) = R^T of the rotation by ω T; e^{-S̄(ω)T} = I_n ⊗ this (∂f/∂s in (22))."""
    w = _check_vec3(omega, "omega")
    x = float(np.linalg.norm(w)) * T
    sinc, f, _ = _coefficients(x)
    sw = skew(w)
    b = T * T * f
    out = np.outer(w * b, w) - (T * sinc) * sw
    out.flat[::4] += 1.0 - b * float(w @ w)
    return out


def step(s: ArrayLike, twist: ArrayLike, T: float) -> FloatArray:
    """Exact zero-order-hold step (10): ``s_{k+1} = s_k + P(ω) L(s_k) v`` for s (n, 3) in m.

    Equals the rigid motion ``R^T (s - p)`` with ``(R, p) = se3_exp(twist, T)``: points fixed in
    the world seen from a camera moving with the constant body twist over one period.
    """
    pts = check_points(s)
    tw = check_twist(twist)
    return pts + (_cross(pts, tw[3:]) - tw[:3]) @ p3(tw[3:], T).T


def step_jacobian_twist(s: ArrayLike, twist: ArrayLike, T: float) -> FloatArray:
    """∂s_{k+1}/∂twist (3n, 6) of the exact step (10) (s, and m·s per rad).

    Linear part ``-P(ω)`` per point; angular part ``∂P/∂ω_j L(s) v + P(ω) S(s_i)`` (the ∂f/∂ζ
    column block of (22) when twist = v_c + v_d). ``∂s_{k+1}/∂s_k = e^{-S̄(ω)T}`` (see
    :func:`exp_neg_skew`).
    """
    pts = check_points(s)
    tw = check_twist(twist)
    n = pts.shape[0]
    block = p3(tw[3:], T)
    dblock = dp3_domega(tw[3:], T)
    lv = _cross(pts, tw[3:]) - tw[:3]
    jac = np.empty((n, 3, 6))
    jac[:, :, :3] = -block
    s_skew = interaction_matrix(pts).reshape(n, 3, 6)[:, :, 3:]
    jac[:, :, 3:] = np.einsum("abj,nb->naj", dblock, lv) + np.einsum("ab,nbj->naj", block, s_skew)
    return jac.reshape(3 * n, 6)


def step_euler(s: ArrayLike, twist: ArrayLike, T: float) -> FloatArray:
    """Forward-Euler step ``s + T L(s) v`` (the baseline the paper's exact model replaces)."""
    pts = check_points(s)
    return pts + T * apply_interaction(pts, twist)
