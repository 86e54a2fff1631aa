"""Landing function l(e) of the gain law, eq. (30)."""

from __future__ import annotations

__all__ = ["landing", "quintic_step"]


def quintic_step(x: float) -> float:
    """q(x) = 10x³ - 15x⁴ + 6x⁵ on x clipped to [0, 1]: q(0) = 0, q(1) = 1, q', q'' = 0 at both ends."""
    x = min(max(float(x), 0.0), 1.0)
    return x**3 * (10.0 - 15.0 * x + 6.0 * x * x)


def landing(e_M: float, beta: float, e_L: float, e_H: float) -> float:
    """Landing function (30) of the feature RMSE ``e_M = ‖e‖/√n`` (m): β below e_L, 1 above e_H.

    In between ``β + (1-β) q((e_M - e_L)/(e_H - e_L))``; requires ``0 < β <= 1`` and ``e_L < e_H``.
    """
    if not 0.0 < beta <= 1.0:
        raise ValueError(f"beta: expected 0 < beta <= 1, got {beta}")
    if not e_L < e_H:
        raise ValueError(f"e_L, e_H: expected e_L < e_H, got {e_L} and {e_H}")
    if e_M <= e_L:
        return float(beta)
    if e_M >= e_H:
        return 1.0
    return float(beta + (1.0 - beta) * quintic_step((e_M - e_L) / (e_H - e_L)))
