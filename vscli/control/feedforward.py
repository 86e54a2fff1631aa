"""Feed-forward twist v_f that reproduces the reference increment, eqs. (25)-(26)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
        T = self.T
        ww = float(w @ w)
        _, f, g = _coefficients(math.sqrt(ww) * T)
        a, b = T * T * f, T**3 * g
        sw = _skew(w)
        block = np.outer(w * b, w) - a * sw
        block.flat[::4] += T - b * ww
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
    """v_f (6,) = argmin ‖P(ω_f) L(s) v_f - Δs*‖² (26) by damped Gauss-Newton with the exact Jacobian.

    ``s`` (n, 3) m: current features (``L_e = L(e_k + s*_k) = L(s_k)``); ``delta_s_star`` (n, 3) m:
    ``s*_{k+1} - s*_k``; ``T`` s. Starts from ``x0`` (e.g. the previous period's v_f) when given
    and its residual is lower, else from ``L^† Δs* / T``. Converges in 2-3 iterations on a
    reachable Δs* (residual at round-off); falls back to SciPy's ``least_squares``
    (:func:`feedforward_least_squares`) if Gauss-Newton does not converge or the problem has
    fewer equations than unknowns (n < 2).
    """
    pts, ds = _check(s, delta_s_star)
    if not np.any(ds):
        return np.zeros(6)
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
