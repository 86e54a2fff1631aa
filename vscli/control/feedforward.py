"""Feed-forward twist v_f that reproduces the reference increment, eqs. (25)-(26)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from vscli.model.sampled_data import (
    apply_interaction,
    check_points,
    check_twist,
    interaction_pinv_apply,
    p3,
    step_jacobian_twist,
)

__all__ = ["feedforward", "feedforward_residual"]

FloatArray = NDArray[np.float64]


def feedforward_residual(s: ArrayLike, delta_s_star: ArrayLike, T: float, v_f: ArrayLike) -> FloatArray:
    """Residual ``P(ω_f) L(s) v_f - Δs*`` of (25), shape (n, 3) in m."""
    pts = check_points(s)
    tw = check_twist(v_f, "v_f")
    return np.asarray(apply_interaction(pts, tw) @ p3(tw[3:], T).T - np.asarray(delta_s_star), dtype=float)


def feedforward(s: ArrayLike, delta_s_star: ArrayLike, T: float, x0: ArrayLike | None = None) -> FloatArray:
    """v_f (6,) = argmin ‖P(ω_f) L(s) v_f - Δs*‖² (26) by SciPy least squares with the exact Jacobian.

    ``s`` (n, 3) m: current features (``L_e = L(e_k + s*_k) = L(s_k)``); ``delta_s_star`` (n, 3) m:
    ``s*_{k+1} - s*_k``; ``T`` s. Starts from ``x0`` or ``L^† Δs* / T``.
    """
    pts = check_points(s)
    ds = check_points(delta_s_star, "delta_s_star")
    if ds.shape != pts.shape:
        raise ValueError(f"delta_s_star: expected shape {pts.shape}, got {ds.shape}")
    if not np.any(ds):
        return np.zeros(6)
    start = interaction_pinv_apply(pts, ds) / T if x0 is None else check_twist(x0, "x0")
    target = ds.reshape(-1)
    n = pts.shape[0]

    def residual(v: FloatArray) -> FloatArray:
        out: FloatArray = (apply_interaction(pts, v) @ p3(v[3:], T).T).reshape(-1) - target
        return out

    def jacobian(v: FloatArray) -> FloatArray:
        return step_jacobian_twist(pts, v, T)

    method = "lm" if 3 * n >= 6 else "trf"
    sol = least_squares(residual, start, jac=jacobian, method=method, xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.asarray(sol.x, dtype=float)
