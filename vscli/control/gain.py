"""Gain selection of the proposed controller, eqs. (27)-(31) and the bounds (34)-(35).

The command is affine in ``x = λT``: ``v(x) = v_open - (x / T) L^† e`` with ``v_open = -v̂_d + v_f``
the λ-independent part of (24). The cost π(x) (29) is an upward parabola through 0 and ``x_max``
minimal at ``x*``; (31) takes ``x*`` unless the velocity limits (31c) bind, in which case it takes
the largest feasible ``x <= x*``, found in closed form from two quadratics in x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.control.landing import landing
from vscli.errors import ConfigError
from vscli.model.sampled_data import check_points, check_twist, interaction_matrix

__all__ = [
    "ErrorTerms",
    "GainParams",
    "GainStep",
    "VelocityLimits",
    "cost_pi",
    "dv_bound",
    "error_terms",
    "feasible_interval",
    "saturate",
    "select_gain",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class VelocityLimits:
    """Camera velocity limits (31c): ``‖v‖ <= v_max`` (m/s), ``‖ω‖ <= w_max`` (rad/s); inf = none."""

    v_max: float = math.inf
    w_max: float = math.inf

    def __post_init__(self) -> None:
        for name in ("v_max", "w_max"):
            value = getattr(self, name)
            if not value > 0:
                raise ConfigError(f"limits.{name}: expected a number > 0, got {value}")


@dataclass(frozen=True)
class GainParams:
    """Parameters of the landing function (30) and of α (metres of feature RMSE).

    ``beta`` in (0, 1]: the gain scale once the error is below ``e_L``; ``e_L < e_H`` (m);
    ``noise_level`` (m): below this RMSE α is set to 1, as in the authors' lab library (the error
    is then mostly measurement noise outside Im(L) and would inflate α = ‖e‖/‖e_I‖).
    """

    beta: float = 0.1
    e_L: float = 0.005  # noqa: N815 (paper symbol)
    e_H: float = 0.05  # noqa: N815 (paper symbol)
    noise_level: float = 0.002

    def __post_init__(self) -> None:
        if not 0.0 < self.beta <= 1.0:
            raise ConfigError(f"gain.beta: expected a number in (0, 1], got {self.beta}")
        if not 0.0 <= self.e_L < self.e_H:
            raise ConfigError(f"gain.e_L, gain.e_H: expected 0 <= e_L < e_H, got {self.e_L}, {self.e_H}")
        if not self.noise_level >= 0.0:
            raise ConfigError(f"gain.noise_level: expected a number >= 0, got {self.noise_level}")


@dataclass(frozen=True, eq=False)  # arrays inside: compare fields explicitly
class GainStep:
    """One step of the gain law: the chosen ``x = λT`` and its stability quantities.

    ``x_star = l/(1+α‖ω1‖)``, ``x_max = 2 x_star`` (31b), ``pi = π(x)`` (29),
    ``dV_bound`` = the right side of (34), ``-x(2 - α‖ω1‖x - x)‖e_I‖²`` (m²), which is <= (35)
    ``π(x)‖e_I‖²``. ``command`` (6,) is the twist to send (m/s, rad/s); ``v_cl = -(x/T) L^† e``
    (27); ``saturated``: no x in [0, x*] met (31c), so the whole twist was scaled by ``scale`` < 1
    (direction kept, like ViSP ``saturateVelocities``); ``limited``: (31c) lowered x below x*.
    """

    x: float
    x_star: float
    x_max: float
    alpha: float
    omega1_norm: float
    landing: float
    pi: float
    saturated: bool
    command: FloatArray
    v_cl: FloatArray
    dV_bound: float  # noqa: N815 (paper symbol)
    e_norm: float = 0.0
    e_I_norm: float = 0.0  # noqa: N815 (paper symbol)
    limited: bool = False
    scale: float = 1.0


@dataclass(frozen=True, eq=False)
class ErrorTerms:
    """Error terms of (28)-(29): ``L^† e`` (6,) (m, rad), ``ω1 = -[0 I3] L^† e`` (3,) rad,
    ``‖e‖``, ``‖e_I‖ = ‖L L^† e‖`` and the RMSE ``e_M = ‖e‖/√n`` (m), ``α = ‖e‖/‖e_I‖`` (>= 1)."""

    lpinv_e: FloatArray
    omega1: FloatArray
    e_norm: float
    e_I_norm: float  # noqa: N815 (paper symbol)
    alpha: float
    e_M: float  # noqa: N815 (paper symbol)


def error_terms(e: ArrayLike, s: ArrayLike, noise_level: float = 0.0) -> ErrorTerms:
    """``L^† e``, ``ω1``, ``e_I = L L^† e`` and ``α = ‖e‖/‖e_I‖`` of (28)-(29) for e, s (n, 3) m.

    α = 1 when ``e_M = ‖e‖/√n`` is below ``noise_level`` or when e is 0 or orthogonal to Im(L)
    (then ``L^† e = 0`` and α multiplies a zero ‖ω1‖): never NaN. ``L^† e`` by
    ``np.linalg.lstsq`` (the reference; the controllers use :func:`_error_terms_fast`).
    """
    pts = check_points(s)
    err = check_points(e, "e")
    if err.shape != pts.shape:
        raise ValueError(f"e: expected shape {pts.shape}, got {err.shape}")
    return _error_terms_lstsq(err, pts, noise_level)


def _error_terms_lstsq(err: FloatArray, pts: FloatArray, noise_level: float) -> ErrorTerms:
    lmat = interaction_matrix(pts)
    flat = err.reshape(-1)
    sol, *_ = np.linalg.lstsq(lmat, flat, rcond=None)
    lpinv_e = np.asarray(sol, dtype=float)
    e_norm = float(np.linalg.norm(flat))
    e_I_norm = float(np.linalg.norm(lmat @ lpinv_e))
    return _terms(lpinv_e, e_norm, e_I_norm, pts.shape[0], noise_level)


def _terms(lpinv_e: FloatArray, e_norm: float, e_I_norm: float, n: int, noise_level: float) -> ErrorTerms:
    e_M = e_norm / math.sqrt(n)
    if e_M <= noise_level or e_I_norm <= 1e-12 * e_norm or e_I_norm == 0.0:
        alpha = 1.0
    else:
        alpha = max(e_norm / e_I_norm, 1.0)  # >= 1 up to round-off
    return ErrorTerms(lpinv_e, -lpinv_e[3:], e_norm, e_I_norm, alpha, e_M)


# The closed form below is used while the bound tr(C)³ / (4 det C) on cond(C) is under this;
# its error grows like cond(C) eps (< 1e-12 relative here), else np.linalg.lstsq is used.
_MAX_COND_BOUND = 1e4


def _error_terms_fast(err: FloatArray, pts: FloatArray, noise_level: float) -> ErrorTerms:
    """:func:`error_terms` for validated (n, 3) arrays, ``L^† e`` from the normal equations in
    closed form (tested against ``lstsq`` to 1e-10 relative).

    With ``L_i = [-I, S(s_i)]``, ``LᵀL = [[n I, -S(Σs)], [S(Σs), Σ(|s_i|² I - s_i s_iᵀ)]]``;
    eliminating the translation (Schur complement of ``n I``) leaves, with ``d_i = s_i - s̄``,
    ``C ω = Σ e_i × d_i``, ``C = Σ (|d_i|² I - d_i d_iᵀ)`` (3x3, positive definite iff the points
    are not collinear), and ``v = -ē + s̄ × ω``; ``L L^† e`` is ``ē + d_i × ω`` per point, so
    ``‖e_I‖² = n |ē|² + ωᵀ C ω``. C is solved by a 3x3 Cholesky factorisation; n <= 2,
    collinear or nearly collinear points (the bound on cond(C) above ``_MAX_COND_BOUND``) go to
    ``np.linalg.lstsq``.
    """
    n = pts.shape[0]
    if n < 3:
        return _error_terms_lstsq(err, pts, noise_level)
    both = np.concatenate((pts, err), axis=1)  # (n, 6): [s_i, e_i]
    mean = np.add.reduce(both, 0) / n
    centred = both - mean
    # [[Σ d dᵀ, ·], [Σ (e - ē) dᵀ, Σ (e - ē)(e - ē)ᵀ]] (6, 6): moments of the centred features and
    # errors; Σ (e_i - ē) d_iᵀ = Σ e_i d_iᵀ, better rounded, gives Σ e_i × d_i
    moments = (centred.T @ centred).tolist()
    (c00, c01, c02, *_), (_, c11, c12, *_), (_, _, c22, *_) = moments[:3]
    (_, b01, b02, *_), (b10, _, b12, *_), (b20, b21, _, *_) = moments[3:]
    m0, m1, m2, e0, e1, e2 = mean.tolist()
    e_var = moments[3][3] + moments[4][4] + moments[5][5]  # Σ |e_i - ē|²
    ok, l0, l1, l2, l3, l4, l5, e_norm, e_I_norm = _solve_moments(
        n, c00, c01, c02, c11, c12, c22, b01, b02, b10, b12, b20, b21, e_var, m0, m1, m2, e0, e1, e2
    )
    if not ok:
        return _error_terms_lstsq(err, pts, noise_level)
    return _terms(np.array([l0, l1, l2, l3, l4, l5]), e_norm, e_I_norm, n, noise_level)


def _solve_moments(
    n: int,
    c00: float,
    c01: float,
    c02: float,
    c11: float,
    c12: float,
    c22: float,
    b01: float,
    b02: float,
    b10: float,
    b12: float,
    b20: float,
    b21: float,
    e_var: float,
    m0: float,
    m1: float,
    m2: float,
    e0: float,
    e1: float,
    e2: float,
) -> tuple[bool, float, float, float, float, float, float, float, float]:
    """``L^† e`` (6 floats), ``‖e‖`` and ``‖e_I‖`` of :func:`_error_terms_fast` from the moments:
    ``c`` of the centred features, ``b`` between the centred errors and features, ``e_var`` the
    errors' spread, ``m`` and ``e`` the means; ``ok`` False (and zeros) when C is not well enough
    conditioned for the closed form. Plain float arithmetic, which
    :mod:`vscli.control._control_kernel` compiles as it is (the same source)."""
    tr = c00 + c11 + c22
    # C = tr(dd) I - dd
    a00, a11, a22 = tr - c00, tr - c11, tr - c22
    a01, a02, a12 = -c01, -c02, -c12
    det = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02) + a02 * (a01 * a12 - a11 * a02)
    trace_c = 2.0 * tr
    if not det > 0.0 or trace_c**3 > 4.0 * _MAX_COND_BOUND * det:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r0, r1, r2 = b12 - b21, b20 - b02, b01 - b10
    # Cholesky C = U^T U, then U^T z = r, U w = z
    u00 = math.sqrt(a00)
    u01, u02 = a01 / u00, a02 / u00
    u11 = math.sqrt(a11 - u01 * u01)
    u12 = (a12 - u01 * u02) / u11
    u22 = math.sqrt(a22 - u02 * u02 - u12 * u12)
    z0 = r0 / u00
    z1 = (r1 - u01 * z0) / u11
    z2 = (r2 - u02 * z0 - u12 * z1) / u22
    w2 = z2 / u22
    w1 = (z1 - u12 * w2) / u11
    w0 = (z0 - u01 * w1 - u02 * w2) / u00
    e_mean2 = e0 * e0 + e1 * e1 + e2 * e2
    e_norm = math.sqrt(e_var + n * e_mean2)  # ‖e‖² = Σ |e_i - ē|² + n |ē|²
    # ωᵀ C ω = |U ω|²
    q0 = u00 * w0 + u01 * w1 + u02 * w2
    q1 = u11 * w1 + u12 * w2
    q2 = u22 * w2
    e_I_norm = math.sqrt(n * e_mean2 + q0 * q0 + q1 * q1 + q2 * q2)
    return (
        True,
        m1 * w2 - m2 * w1 - e0,
        m2 * w0 - m0 * w2 - e1,
        m0 * w1 - m1 * w0 - e2,
        w0,
        w1,
        w2,
        e_norm,
        e_I_norm,
    )


def cost_pi(x: float, land: float, alpha: float, omega1_norm: float) -> float:
    """π(x) = -x (2l - α‖ω1‖x - x), eq. (29), with ``land`` = l(e) of (30)."""
    return -x * (2.0 * land - alpha * omega1_norm * x - x)


def dv_bound(x: float, alpha: float, omega1_norm: float, e_I_norm: float) -> float:
    """The right side of (34), ``-x (2 - α‖ω1‖x - x) ‖e_I‖²`` (m²), at the gain ``x = λT``."""
    return float(-x * (2.0 - alpha * omega1_norm * x - x) * e_I_norm**2)


def feasible_interval(a: FloatArray, b: FloatArray, limit: float) -> tuple[float, float] | None:
    """The x with ``‖a + x b‖ <= limit`` as a closed interval ``(lo, hi)`` (maybe unbounded), or None."""
    if math.isinf(limit):
        return -math.inf, math.inf
    return _quadratic_interval(float(a @ a) - limit * limit, float(a @ b), float(b @ b))


def _quadratic_interval(aa: float, ab: float, bb: float) -> tuple[float, float] | None:
    """The x with ``bb x² + 2 ab x + aa <= 0`` (``bb >= 0``) as ``(lo, hi)``, or None."""
    if bb <= 1e-300:
        return (-math.inf, math.inf) if aa <= 0.0 else None
    disc = ab * ab - bb * aa
    if disc < 0.0:
        return None
    root = math.sqrt(disc)
    # numerically stable pair of roots of bb x² + 2 ab x + aa = 0
    q = -(ab + math.copysign(root, ab)) if ab != 0.0 else root
    if q == 0.0:
        return 0.0, 0.0
    r1, r2 = q / bb, aa / q
    return min(r1, r2), max(r1, r2)


def saturate(twist: ArrayLike, limits: VelocityLimits) -> tuple[FloatArray, float]:
    """Scale the whole twist (6,) by one factor <= 1 to meet both norm limits (ViSP-style)."""
    tw = check_twist(twist)
    vn, wn = float(np.linalg.norm(tw[:3])), float(np.linalg.norm(tw[3:]))
    scale = 1.0
    if vn > limits.v_max:
        scale = min(scale, limits.v_max / vn)
    if wn > limits.w_max:
        scale = min(scale, limits.w_max / wn)
    return tw * scale, scale


def select_gain(
    e: ArrayLike,
    s: ArrayLike,
    v_open: ArrayLike,
    T: float,
    limits: VelocityLimits,
    params: GainParams,
) -> GainStep:
    """Gain law (31): ``x = λT`` minimising π (29) subject to (31b) and the velocity limits (31c).

    ``e`` (n, 3) m: ``s_k - s*_k``; ``s`` (n, 3) m: current features; ``v_open`` (6,): ``-v̂_d + v_f``;
    ``T`` s. Returns the command ``v_open - (x/T) L^† e`` and the per-step stability quantities.
    """
    if not T > 0:
        raise ValueError(f"T: expected a period > 0 s, got {T}")
    vo = check_twist(v_open, "v_open")
    return _select_gain(error_terms(e, s, params.noise_level), vo, T, limits, params)


def _select_gain(
    terms: ErrorTerms, vo: FloatArray, T: float, limits: VelocityLimits, params: GainParams
) -> GainStep:
    """:func:`select_gain` from the error terms, for validated inputs (the controllers' hot path):
    the same computation on Python floats (3-vectors), without re-validating."""
    l0, l1, l2, l3, l4, l5 = terms.lpinv_e.tolist()
    w1 = math.sqrt(l3 * l3 + l4 * l4 + l5 * l5)  # ‖ω1‖, ω1 = -[0 I] L^† e
    land = landing(terms.e_M, params.beta, params.e_L, params.e_H)
    alpha = terms.alpha
    x_star = land / (1.0 + alpha * w1)
    x_max = 2.0 * x_star
    k = -1.0 / T
    d = (l0 * k, l1 * k, l2 * k, l3 * k, l4 * k, l5 * k)  # d v / d x = -L^† e / T
    v = vo.tolist()

    lo, hi = 0.0, x_star
    feasible = True
    for first, limit in ((0, limits.v_max), (3, limits.w_max)):
        interval = _interval3(v[first : first + 3], d[first : first + 3], limit)
        if interval is None:
            feasible = False
            break
        lo, hi = max(lo, interval[0]), min(hi, interval[1])
    feasible = feasible and lo <= hi

    x = hi if feasible else x_star
    v_cl = np.array(d) * x
    command = vo + v_cl
    scale = 1.0
    if not feasible:
        command, scale = saturate(command, limits)
    return GainStep(
        x=float(x),
        x_star=float(x_star),
        x_max=float(x_max),
        alpha=float(alpha),
        omega1_norm=w1,
        landing=float(land),
        pi=cost_pi(x, land, alpha, w1),
        saturated=not feasible,
        command=command,
        v_cl=v_cl,
        dV_bound=dv_bound(x, alpha, w1, terms.e_I_norm),
        e_norm=terms.e_norm,
        e_I_norm=terms.e_I_norm,
        limited=bool(feasible and x < x_star),
        scale=float(scale),
    )


def _interval3(a: list[float], b: tuple[float, ...], limit: float) -> tuple[float, float] | None:
    """:func:`feasible_interval` for 3-vectors given as Python floats (same formulas)."""
    if math.isinf(limit):
        return -math.inf, math.inf
    a0, a1, a2 = a
    b0, b1, b2 = b
    return _quadratic_interval(
        a0 * a0 + a1 * a1 + a2 * a2 - limit * limit,
        a0 * b0 + a1 * b1 + a2 * b2,
        b0 * b0 + b1 * b1 + b2 * b2,
    )
