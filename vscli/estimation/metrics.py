"""Metrics of a velocity estimate against ground truth: errors, lag, settling, consistency.

Alignment (see ``docs/estimation.md``): row k holds the estimate after the update with frame k and
the true relative twist of the period ``(t_{k-1}, t_k]`` that frame k observed, so the errors
measure the filter, not a one-period prediction.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from vscli.evaluation.stats import stats_block
from vscli.geometry import TWIST_COMPONENTS

__all__ = [
    "COMPONENTS",
    "chi2_fraction_inside",
    "cross_correlation_lag",
    "cross_correlation_peak",
    "estimation_metrics",
    "settling_index",
]

FloatArray = NDArray[np.float64]
COMPONENTS = TWIST_COMPONENTS
#: Below this peak cross-correlation the lag of a component is reported as NaN (no clear relation).
MIN_LAG_CORRELATION = 0.5


def cross_correlation_lag(estimate: ArrayLike, truth: ArrayLike, period_s: float, max_lag_s: float) -> float:
    """Lag (s) of ``estimate`` behind ``truth`` maximising their cross-correlation (see
    :func:`cross_correlation_peak`)."""
    return cross_correlation_peak(estimate, truth, period_s, max_lag_s)[0]


def cross_correlation_peak(
    estimate: ArrayLike, truth: ArrayLike, period_s: float, max_lag_s: float
) -> tuple[float, float]:
    """Lag (s) of ``estimate`` behind ``truth`` maximising their cross-correlation, and that peak
    correlation (-1..1).

    ``estimate`` and ``truth`` are (N,) or (N, m) uniformly sampled every ``period_s`` (rows with a
    NaN are left out); with m columns the covariances are summed over the columns before
    normalising. The peak is refined by a parabola through its neighbours. Positive: the
    estimate lags. NaN when the truth does not vary or there are too few samples.
    """
    a = np.asarray(estimate, dtype=float)
    b = np.asarray(truth, dtype=float)
    if a.ndim == 1:
        a, b = a[:, None], b[:, None]
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    n = a.shape[0]
    max_lag = min(round(max_lag_s / period_s), n // 3)
    if ok.sum() < 10 or max_lag < 1:
        return math.nan, math.nan
    if float(np.var(b[ok], axis=0).sum()) <= 1e-24 or float(np.var(a[ok], axis=0).sum()) <= 1e-24:
        return math.nan, math.nan
    lags = np.arange(-max_lag, max_lag + 1)
    score = np.full(len(lags), -np.inf)
    for i, lag in enumerate(lags):
        # estimate at t + lag against truth at t: correlation over the overlapping valid rows, the
        # means and scales taken over that overlap (no bias from the partial periods at the ends)
        ea, tb = (a[lag:], b[: n - lag]) if lag >= 0 else (a[: n + lag], b[-lag:])
        w = (ok[lag:] & ok[: n - lag]) if lag >= 0 else (ok[: n + lag] & ok[-lag:])
        if w.sum() < 10:
            continue
        x = ea[w] - ea[w].mean(axis=0)
        y = tb[w] - tb[w].mean(axis=0)
        denom = math.sqrt(float(np.sum(x * x)) * float(np.sum(y * y)))
        if denom > 0.0:
            score[i] = float(np.sum(x * y)) / denom
    best = int(np.argmax(score))
    if not math.isfinite(score[best]):
        return math.nan, math.nan
    shift = 0.0
    if 0 < best < len(lags) - 1:
        left, mid, right = score[best - 1], score[best], score[best + 1]
        denom = left - 2.0 * mid + right
        if denom < 0.0:
            shift = 0.5 * (left - right) / denom
    return float((lags[best] + shift) * period_s), float(score[best])


def settling_index(
    t_s: ArrayLike,
    err_linear: ArrayLike,
    err_angular: ArrayLike,
    linear_tol: float,
    angular_tol: float,
    window_s: float,
) -> int | None:
    """First row k whose forward window ``[t_k, t_k + window_s]`` has the RMS of both error norms
    within tolerance (the end of the initial transient); rows without ground truth are skipped.
    None when no full window qualifies."""
    t = np.asarray(t_s, dtype=float)
    el = np.asarray(err_linear, dtype=float)
    ea = np.asarray(err_angular, dtype=float)
    known = np.isfinite(el) & np.isfinite(ea)
    if not known.any():
        return None
    sq_l = np.concatenate([[0.0], np.cumsum(np.where(known, el, 0.0) ** 2)])
    sq_a = np.concatenate([[0.0], np.cumsum(np.where(known, ea, 0.0) ** 2)])
    count = np.concatenate([[0], np.cumsum(known)])
    ends = np.searchsorted(t, t + window_s - 1e-9, side="right")  # window rows [k, end)
    full = t + window_s <= t[-1] + 0.5 * _median_step(t)  # the window fits in the data
    for k in np.flatnonzero(known & full):
        end = ends[k]
        m = count[end] - count[k]
        if m == 0:
            continue
        if (sq_l[end] - sq_l[k]) / m <= linear_tol**2 and (sq_a[end] - sq_a[k]) / m <= angular_tol**2:
            return int(k)
    return None


def _median_step(t: FloatArray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else 0.0


def chi2_fraction_inside(values: ArrayLike, dof: ArrayLike, level: float = 0.95) -> dict[str, float]:
    """Fraction of the finite ``values`` inside their two-sided ``level`` chi-square interval
    (dof per value), the fractions below and above it, and the mean of value/dof."""
    v = np.asarray(values, dtype=float)
    d = np.broadcast_to(np.asarray(dof, dtype=float), v.shape)
    ok = np.isfinite(v) & (d > 0)
    if not ok.any():
        return {
            "inside": math.nan,
            "below": math.nan,
            "above": math.nan,
            "mean_per_dof": math.nan,
            "count": 0,
        }
    v, d = v[ok], d[ok]
    tail = (1.0 - level) / 2.0
    lo, hi = chi2.ppf(tail, d), chi2.ppf(1.0 - tail, d)
    return {
        "inside": float(np.mean((v >= lo) & (v <= hi))),
        "below": float(np.mean(v < lo)),
        "above": float(np.mean(v > hi)),
        "mean_per_dof": float(np.mean(v / d)),
        "count": int(v.size),
    }


def _error_block(err: FloatArray) -> dict[str, Any]:
    out: dict[str, Any] = {c: stats_block(err[:, i]) for i, c in enumerate(COMPONENTS)}
    out["linear_norm"] = stats_block(np.linalg.norm(err[:, :3], axis=1))
    out["angular_norm"] = stats_block(np.linalg.norm(err[:, 3:], axis=1))
    return out


def estimation_metrics(
    stamps_ns: ArrayLike,
    vd_hat: ArrayLike,
    vd_true: ArrayLike | None,
    nis: ArrayLike,
    n_measured: ArrayLike,
    nees: ArrayLike | None,
    *,
    linear_tol: float,
    angular_tol: float,
    window_s: float,
    max_lag_s: float,
) -> dict[str, Any]:
    """metrics.json of ``vscli estimate``.

    ``vd_hat``, ``vd_true`` (N, 6) (NaN rows: unknown), ``nis`` (N,) with ``3 n_measured`` dof,
    ``nees`` (N,) with 6 dof. Errors are ``vd_hat - vd_true`` per component and as linear (m/s)
    and angular (rad/s) norms, over all rows and after settling.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    t = (stamps - stamps[0]) / 1e9 if stamps.size else np.zeros(0)
    hat = np.asarray(vd_hat, dtype=float)
    period = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    out: dict[str, Any] = {
        "frames": int(stamps.size),
        "period_s": period,
        "consistency": {
            "nis": chi2_fraction_inside(nis, 3 * np.asarray(n_measured, dtype=float)),
        },
    }
    if vd_true is None or not np.isfinite(np.asarray(vd_true, dtype=float)).any():
        out["ground_truth"] = False
        return out
    true = np.asarray(vd_true, dtype=float)
    err = hat - true
    out["ground_truth"] = True
    out["error"] = _error_block(err)
    el = np.linalg.norm(err[:, :3], axis=1)
    ea = np.linalg.norm(err[:, 3:], axis=1)
    k_settle = settling_index(t, el, ea, linear_tol, angular_tol, window_s)
    out["settling"] = {
        "settled": k_settle is not None,
        "time_s": math.nan if k_settle is None else float(t[k_settle]),
        "linear_tol": linear_tol,
        "angular_tol": angular_tol,
        "window_s": window_s,
    }
    out["error_after_settling"] = _error_block(err[k_settle:]) if k_settle is not None else None
    lag: dict[str, float] = {}
    peak: dict[str, float] = {}
    if math.isfinite(period) and period > 0:
        parts = {c: slice(i, i + 1) for i, c in enumerate(COMPONENTS)}
        parts.update(linear=slice(0, 3), angular=slice(3, 6))
        for name, cols in parts.items():
            lag_s, corr = cross_correlation_peak(hat[:, cols], true[:, cols], period, max_lag_s)
            # a lag means something only where the estimate clearly follows the truth
            lag[name] = 1e3 * lag_s if corr >= MIN_LAG_CORRELATION else math.nan
            peak[name] = corr
    out["lag_ms"] = lag
    out["lag_peak_correlation"] = peak
    if nees is not None:
        out["consistency"]["nees"] = chi2_fraction_inside(nees, 6.0)
    return out
