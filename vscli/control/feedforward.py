"""Feed-forward twist v_f that reproduces the reference increment, eqs. (25)-(26)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.control.gain import _error_terms_fast
from vscli.model.sampled_data import (
    _coefficient_derivatives,
    _coefficients,
    apply_interaction,
    check_points,
    check_twist,
    interaction_pinv_apply,
    p3,
    step_jacobian_twist,
)

__all__ = ["feedforward", "feedforward_least_squares", "feedforward_residual"]

FloatArray = NDArray[np.float64]

# Gauss-Newton on the 6 unknowns of (26) (see _gauss_newton): done once ‖r‖ <= _RES_TOL ‖Δs*‖ or
# a step is below _STEP_TOL (1 + ‖v‖); give up (SciPy fallback) after _MAX_ITER damped iterations
# or when the damping exceeds _MAX_DAMPING.
_STEP_TOL = 1e-12
_RES_TOL = 1e-14
_MAX_CHORD = 6
_CHORD_RATE = 1e-4  # chord steps must cut the cost ‖r‖² 10⁴-fold (‖r‖ a hundredfold)
_COST_ROUNDOFF = 1.0 + 1e-10  # cost increases below this factor are round-off, not divergence
_MAX_ITER = 30
_MAX_DAMPING = 1e8


def feedforward_residual(s: ArrayLike, delta_s_star: ArrayLike, T: float, v_f: ArrayLike) -> FloatArray:
    """Residual ``P(ω_f) L(s) v_f - Δs*`` of (25), shape (n, 3) in m."""
    pts = check_points(s)
    tw = check_twist(v_f, "v_f")
    return np.asarray(apply_interaction(pts, tw) @ p3(tw[3:], T).T - np.asarray(delta_s_star), dtype=float)


def _residual(pts: FloatArray, target: FloatArray, T: float, v: FloatArray) -> FloatArray:
    """Flat residual (3n,) of (25) at the twist ``v`` (6,)."""
    out: FloatArray = (apply_interaction(pts, v) @ p3(v[3:], T).T).reshape(-1) - target
    return out


def _skew(w: FloatArray) -> FloatArray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


class _Problem:
    """(26) for fixed features and increment: residual and exact Jacobian with shared terms.

    Same closed form (23) as :func:`vscli.model.p3` (``P = T I - a S(ω) + b S(ω)²``, ``a = T² f``,
    ``b = T³ g``) and the same derivative as :func:`vscli.model.step_jacobian_twist`, written out
    per point without the generic (3, 3, 3) tensor (tested against both to 1e-12).
    """

    def __init__(self, pts: FloatArray, target: FloatArray, T: float) -> None:
        self.pts = pts
        self.target = target
        self.T = T
        n = pts.shape[0]
        # S(s_i) stacked (n, 3, 3): ∂(s_i × ω)/∂ω
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        sk = np.zeros((n, 3, 3))
        sk[:, 0, 1], sk[:, 0, 2] = -z, y
        sk[:, 1, 0], sk[:, 1, 2] = z, -x
        sk[:, 2, 0], sk[:, 2, 1] = -y, x
        self.s_skew = sk
        self.jac = np.empty((n, 3, 6))

    def _terms(self, v: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, float]:
        """P (3, 3), ``l_i = L(s_i) v`` (n, 3), S(ω), ω, a, b at the twist ``v``."""
        w = v[3:]
        block, sw, a, b = _p_block(w, self.T)
        lv = self.pts @ sw - v[:3]  # s_i × ω - v_lin (Sᵀ(ω) = -S(ω))
        return block, lv, sw, w, a, b

    def residual(self, v: FloatArray) -> FloatArray:
        block, lv, _, _, _, _ = self._terms(v)
        out: FloatArray = (lv @ block.T).reshape(-1) - self.target
        return out

    def jacobian(self, v: FloatArray) -> FloatArray:
        """∂s_{k+1}/∂v (3n, 6): ``[-P, ∂(P l_i)/∂ω + P S(s_i)]`` with ``l_i = L(s_i) v``."""
        block, lv, sw, w, a, b = self._terms(v)
        T = self.T
        ww = float(w @ w)
        df_x, dg_x = _coefficient_derivatives(math.sqrt(ww) * T)
        da, db = T**4 * df_x, T**5 * dg_x  # ∂a/∂ω = da ω, ∂b/∂ω = db ω
        # ∂(P l)/∂ω for l fixed: ∂a ⊗ (-S(ω) l) + a S(l) + ∂b ⊗ S(ω)² l + b((ω·l) I + ω lᵀ - 2 l ωᵀ)
        coeff = lv @ (db * (sw @ sw) + da * sw) - (2.0 * b) * lv  # (n, 3): times ωᵀ (S(ω)ᵀ = -S(ω))
        d = coeff[:, :, None] * w
        d += (b * w)[:, None] * lv[:, None, :]
        wl = lv @ w
        lx, ly, lz = a * lv[:, 0], a * lv[:, 1], a * lv[:, 2]
        bw = b * wl
        # a S(l) + b (ω·l) I
        d += np.stack([bw, -lz, ly, lz, bw, -lx, -ly, lx, bw], axis=1).reshape(-1, 3, 3)
        jac = self.jac
        jac[:, :, :3] = -block
        jac[:, :, 3:] = d + np.matmul(block, self.s_skew)
        return jac.reshape(-1, 6)


def _gauss_newton(pts: FloatArray, target: FloatArray, T: float, start: FloatArray) -> FloatArray | None:
    """Minimiser of (26) by Gauss-Newton from ``start``, or None if it did not converge.

    First chord steps with the exact Jacobian at ``start`` (one Jacobian, one 6x6 inverse) while
    each step cuts the residual at least a hundredfold, which reaches round-off in 2-3 steps on a
    reachable Δs*; then (unreachable Δs*, or a far start) damped Gauss-Newton with the Jacobian at
    every iterate: ``(JᵀJ + μ diag(JᵀJ)) δ = -Jᵀr``, μ = 0 while the cost decreases, raised tenfold
    on a rejected step. Stops when ``‖r‖ <= 1e-14 ‖Δs*‖`` (exact to round-off) or, in the
    Gauss-Newton phase, when the step is below ``1e-12 (1 + ‖v‖)``.
    """
    prob = _Problem(pts, target, T)
    done = _RES_TOL * float(np.linalg.norm(target))
    x = start.copy()
    r = prob.residual(x)
    cost = float(r @ r)
    if not math.isfinite(cost):
        return None
    if math.sqrt(cost) <= done:
        return x
    jac = prob.jacobian(x)
    jtj = jac.T @ jac
    try:
        inv = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        inv = None
    if inv is not None and np.all(np.isfinite(inv)):
        jt = inv @ jac.T  # (6, 3n) Gauss-Newton map of the frozen Jacobian
        for _ in range(_MAX_CHORD):
            x_new = x - jt @ r
            r_new = prob.residual(x_new)
            cost_new = float(r_new @ r_new)
            if math.sqrt(cost_new) <= done:
                return x_new
            if not cost_new <= _CHORD_RATE * cost:
                break
            x, r, cost = x_new, r_new, cost_new
    mu = 0.0
    for _ in range(_MAX_ITER):
        if math.sqrt(cost) <= done:
            return x
        jac = prob.jacobian(x)
        jtj = jac.T @ jac
        grad = jac.T @ r
        diag = np.diag(np.diag(jtj))
        while True:
            try:
                delta = np.linalg.solve(jtj + mu * diag, -grad)
            except np.linalg.LinAlgError:
                delta = None
            if delta is not None and np.all(np.isfinite(delta)):
                x_new = x + delta
                r_new = prob.residual(x_new)
                cost_new = float(r_new @ r_new)
                if float(np.linalg.norm(delta)) <= _STEP_TOL * (1.0 + float(np.linalg.norm(x))):
                    return x_new if cost_new <= cost * _COST_ROUNDOFF else x
                # near the minimum of an unreachable Δs* a good step changes the cost by round-off
                if cost_new <= cost * _COST_ROUNDOFF:
                    x, r, cost = x_new, r_new, cost_new
                    mu = 0.0 if mu <= 1e-6 else mu * 0.1
                    break
            mu = 1e-6 if mu == 0.0 else mu * 10.0
            if mu > _MAX_DAMPING:
                return None
    return None


# The rigid fit below needs the second singular value of the cross-covariance above this share
# of the first (points not nearly collinear: the rotation about their line is determined) and a
# rotation per period below this angle (rad; the logarithm near π is left to Gauss-Newton).
_MIN_SPREAD = 1e-6
_MAX_FIT_ANGLE = 3.0
_MAX_POLISH_ANGLE = 0.1  # rad per period (3 rad/s at 30 Hz); the correction gains > 20x per step


def _rigid_fit(
    pts: FloatArray, ds: FloatArray, T: float, target: FloatArray | None = None
) -> tuple[FloatArray, float] | None:
    """The minimiser of (26) in closed form and its rotation angle per period (rad), or None
    when the fit is degenerate.

    The exact step (10) is the rigid motion ``s⁺ = Rᵀ(s - p)`` with ``(R, p) = exp(T v^)``
    (MODEL.md section 1), so ``‖P(ω) L(s) v - Δs*‖² = Σ ‖s_i - p - R t_i‖²`` with
    ``t_i = s_i + Δs*_i``: the least-squares rigid registration of t onto s, solved by the SVD of
    the 3x3 cross-covariance (Kabsch/Horn, the reflection excluded), then ``v = log(R, p) / T``.
    As exp covers SE(3) this is the global minimiser over v (Gauss-Newton finds it as the local
    one from ``L^† Δs*/T``: equal to ~1e-13 relative, tests/control/test_feedforward_closed_form.py).
    None for fewer than 3 points, nearly collinear points, or a rotation above 3 rad per period.
    ``target``: ``s + Δs*`` (n, 3) when the caller has it.
    """
    if target is None:
        target = pts + ds
    n = pts.shape[0]
    if n < 3:
        return None
    both = np.concatenate((target, pts), axis=1)  # (n, 6): [t_i, s_i]
    mean = np.add.reduce(both, 0) / n
    centred = both - mean
    cov = centred[:, :3].T @ centred[:, 3:]  # Σ (t_i - t̄)(s_i - s̄)ᵀ
    u, sig, vt = np.linalg.svd(cov)
    if not sig[1] > _MIN_SPREAD * sig[0]:
        return None
    rot = vt.T @ u.T  # maximises tr(R · cov): R t_i ≈ s_i
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rot.tolist()
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if det < 0.0:  # a reflection (±1 up to round-off): flip the least significant direction
        vt[2] = -vt[2]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = (vt.T @ u.T).tolist()
    t0, t1, t2, s0, s1, s2 = mean.tolist()
    theta, *twist = _log_fit(r00, r01, r02, r10, r11, r12, r20, r21, r22, t0, t1, t2, s0, s1, s2, T)
    if theta > _MAX_FIT_ANGLE:
        return None
    return np.array(twist), theta


def _log_fit(
    r00: float,
    r01: float,
    r02: float,
    r10: float,
    r11: float,
    r12: float,
    r20: float,
    r21: float,
    r22: float,
    t0: float,
    t1: float,
    t2: float,
    s0: float,
    s1: float,
    s2: float,
    T: float,
) -> tuple[float, float, float, float, float, float, float]:
    """The rotation angle θ (rad) of the fit and its twist ``log(R, p) / T`` (6 floats) from R
    (row-major) and the means t̄, s̄ (:func:`_rigid_fit`); the twist is zeros when θ exceeds
    ``_MAX_FIT_ANGLE``. Plain float arithmetic, which :mod:`vscli.control._control_kernel`
    compiles as it is (the same source)."""
    # p = s̄ - R t̄
    p0 = s0 - (r00 * t0 + r01 * t1 + r02 * t2)
    p1 = s1 - (r10 * t0 + r11 * t1 + r12 * t2)
    p2 = s2 - (r20 * t0 + r21 * t1 + r22 * t2)
    # log of (R, p): ω θ-scaled from the skew part, v = V⁻¹ p (as vscli.simulation.loop._log_small)
    cos = min(1.0, max(-1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    theta = math.acos(cos)
    if theta > _MAX_FIT_ANGLE:
        return theta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    k0, k1, k2 = r21 - r12, r02 - r20, r10 - r01
    if theta < 1e-5:
        f = 0.5 * (1.0 + theta * theta / 6.0)
        coef = 1.0 / 12.0 + theta * theta / 720.0
    else:
        f = 0.5 * theta / math.sin(theta)
        half = 0.5 * theta
        coef = (1.0 - half * math.cos(half) / math.sin(half)) / (theta * theta)
    w0, w1, w2 = k0 * f, k1 * f, k2 * f
    # W p and W² p with W = S(ω)
    a0, a1, a2 = w1 * p2 - w2 * p1, w2 * p0 - w0 * p2, w0 * p1 - w1 * p0
    b0, b1, b2 = w1 * a2 - w2 * a1, w2 * a0 - w0 * a2, w0 * a1 - w1 * a0
    inv_t = 1.0 / T
    return (
        theta,
        (p0 - 0.5 * a0 + coef * b0) * inv_t,
        (p1 - 0.5 * a1 + coef * b1) * inv_t,
        (p2 - 0.5 * a2 + coef * b2) * inv_t,
        w0 * inv_t,
        w1 * inv_t,
        w2 * inv_t,
    )


def feedforward_least_squares(
    s: ArrayLike, delta_s_star: ArrayLike, T: float, x0: ArrayLike | None = None
) -> FloatArray:
    """v_f (6,) of (26) by SciPy's ``least_squares`` (MINPACK LM, exact Jacobian, tolerances
    1e-15): the reference solver :func:`feedforward` falls back to (and is tested against)."""
    pts, ds = _check(s, delta_s_star)
    if not np.any(ds):
        return np.zeros(6)
    start = interaction_pinv_apply(pts, ds) / T if x0 is None else check_twist(x0, "x0")
    return _scipy_solve(pts, ds.reshape(-1), T, start)


def _scipy_solve(pts: FloatArray, target: FloatArray, T: float, start: FloatArray) -> FloatArray:
    from scipy.optimize import least_squares  # the fallback only: scipy.optimize takes ~0.2 s to import

    def residual(v: FloatArray) -> FloatArray:
        return _residual(pts, target, T, v)

    def jacobian(v: FloatArray) -> FloatArray:
        return step_jacobian_twist(pts, v, T)

    method = "lm" if 3 * pts.shape[0] >= 6 else "trf"
    sol = least_squares(residual, start, jac=jacobian, method=method, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.asarray(sol.x, dtype=float)


def _check(s: ArrayLike, delta_s_star: ArrayLike) -> tuple[FloatArray, FloatArray]:
    pts = check_points(s)
    ds = check_points(delta_s_star, "delta_s_star")
    if ds.shape != pts.shape:
        raise ValueError(f"delta_s_star: expected shape {pts.shape}, got {ds.shape}")
    return pts, ds


def feedforward(s: ArrayLike, delta_s_star: ArrayLike, T: float, x0: ArrayLike | None = None) -> FloatArray:
    """v_f (6,) = argmin ‖P(ω_f) L(s) v_f - Δs*‖² (26).

    ``s`` (n, 3) m: current features (``L_e = L(e_k + s*_k) = L(s_k)``); ``delta_s_star`` (n, 3) m:
    ``s*_{k+1} - s*_k``; ``T`` s. In closed form by the rigid fit of :func:`_rigid_fit` (the exact
    step is a rigid motion); where that is degenerate (n < 3, nearly collinear points, rotations
    near π per period) by damped Gauss-Newton with the exact Jacobian, started from ``x0`` (e.g.
    the previous period's v_f) when given and its residual is lower, else from ``L^† Δs* / T``;
    SciPy's ``least_squares`` (:func:`feedforward_least_squares`) if Gauss-Newton does not
    converge or the problem has fewer equations than unknowns (n < 2).
    """
    pts, ds = _check(s, delta_s_star)
    warm = None if x0 is None else check_twist(x0, "x0")
    if not np.any(ds):
        return np.zeros(6)
    return _feedforward(pts, ds, T, warm)


def _feedforward(pts: FloatArray, ds: FloatArray, T: float, x0: ArrayLike | None = None) -> FloatArray:
    """:func:`feedforward` for validated (n, 3) arrays with ``Δs* != 0``.

    The rigid fit's twist carries the rounding of R (~eps absolute in ωT, ~1e-13 relative for a
    period's small rotation); one correction step polishes it to the model's round-off: with
    the residual ``r = s⁺(v) - (s + Δs*)``, the further camera motion ``δ = -L(s⁺)^† r`` (27)
    cancels its part in Im L, and ``v + δ/T`` composes the two motions to first order in δ (the
    neglected term is ~θ/2 of δ, θ the rotation per period; above ``_MAX_POLISH_ANGLE``, far
    beyond a reference's rotation per period, the iterative solver is used as before).
    """
    target = pts + ds
    fit = _rigid_fit(pts, ds, T, target)
    if fit is None:
        return _feedforward_iterative(pts, ds, T, x0)
    v, theta = fit
    if theta > _MAX_POLISH_ANGLE:
        return _feedforward_iterative(pts, ds, T, x0)
    s_next = _step_points(pts, T, v)
    return v - _error_terms_fast(s_next - target, s_next, 0.0).lpinv_e / T


def _p_block(w: FloatArray, T: float) -> tuple[FloatArray, FloatArray, float, float]:
    """P(ω) of (23) (3, 3) ``= T I - a S(ω) + b S(ω)²`` (as ``b ω ωᵀ - a S(ω) + (T - b|ω|²) I``),
    S(ω), and the coefficients a = T² f(|ω|T), b = T³ g(|ω|T)."""
    ww = float(w @ w)
    _, f, g = _coefficients(math.sqrt(ww) * T)
    a, b = T * T * f, T**3 * g
    sw = _skew(w)
    block = np.outer(w * b, w) - a * sw
    block.flat[::4] += T - b * ww
    return block, sw, a, b


def _step_points(pts: FloatArray, T: float, v: FloatArray) -> FloatArray:
    """The exact step (10) ``s + P(ω) L(s) v`` (n, 3)."""
    block, sw, _, _ = _p_block(v[3:], T)
    out: FloatArray = pts + (pts @ sw - v[:3]) @ block.T
    return out


def _feedforward_iterative(
    pts: FloatArray, ds: FloatArray, T: float, x0: ArrayLike | None = None
) -> FloatArray:
    """(26) by damped Gauss-Newton (:func:`_gauss_newton`), SciPy as the last resort (the
    solver before the closed form, kept for the degenerate fits and as the tests' oracle)."""
    target = ds.reshape(-1)
    start = interaction_pinv_apply(pts, ds) / T
    if x0 is not None:
        warm = check_twist(x0, "x0")
        r_warm, r_start = _residual(pts, target, T, warm), _residual(pts, target, T, start)
        if float(r_warm @ r_warm) < float(r_start @ r_start):
            start = warm
    if 3 * pts.shape[0] >= 6:
        sol = _gauss_newton(pts, target, T, start)
        if sol is not None:
            return sol
    return _scipy_solve(pts, target, T, start)
