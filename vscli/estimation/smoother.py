"""Rauch-Tung-Striebel smoother over the stored EKF passes (``vscli estimate --smooth``).

The causal filter (eqs. (19)-(22)) estimates ``v_d`` at frame k from frames up to k, so it lags.
Offline the whole recording is there: the RTS backward pass combines each filtered estimate with
the later ones, using the same Jacobians (22) the filter linearised with,

    C_k = P_k|k F_{k+1}ᵀ P_{k+1|k}⁻¹,
    x_k|N = x_k|k + C_k (x_{k+1|N} - x_{k+1|k}),
    P_k|N = P_k|k + C_k (P_{k+1|N} - P_{k+1|k}) C_kᵀ,

started from the last filtered row of each segment. A restart of the filter (``start``) begins a
new segment: the smoother does not carry information across it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from vscli.estimation.ekf import EkfHistory

__all__ = ["rts_smooth", "smooth_history"]

FloatArray = NDArray[np.float64]


def rts_smooth(
    x_post: FloatArray,
    P_post: FloatArray,
    x_prior: FloatArray,
    P_prior: FloatArray,
    F: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """RTS backward pass over one segment of K filtered rows.

    ``x_post`` (K, d), ``P_post`` (K, d, d): filtered (posterior) states and covariances;
    ``x_prior``, ``P_prior``: the predictions into each row (row 0 unused); ``F`` (K, d, d): the
    transition Jacobian into each row (row 0 unused). Returns the smoothed states (K, d) and
    covariances (K, d, d). The gains ``C_k`` do not depend on the smoothed values, so they are
    solved for all rows at once; only the recursion itself is sequential.
    """
    K = len(x_post)
    xs = np.array(x_post, dtype=float, copy=True)
    Ps = np.array(P_post, dtype=float, copy=True)
    if K < 2:
        return xs, Ps
    # C_kᵀ = P_{k+1|k}⁻¹ F_{k+1} P_k|k (covariances symmetric), for k = 0 .. K-2
    gains_t = np.linalg.solve(P_prior[1:], F[1:] @ P_post[:-1])
    gains = np.swapaxes(gains_t, 1, 2)
    dx_prior = x_prior[1:]
    for k in range(K - 2, -1, -1):
        c = gains[k]
        xs[k] += c @ (xs[k + 1] - dx_prior[k])
        Ps[k] += c @ (Ps[k + 1] - P_prior[k + 1]) @ gains_t[k]
    Ps = 0.5 * (Ps + np.swapaxes(Ps, 1, 2))
    return xs, Ps


def smooth_history(history: EkfHistory) -> tuple[FloatArray, FloatArray]:
    """Smoothed states (N, d) and covariances (N, d, d) for every row of a recorded filter run
    (:class:`~vscli.estimation.ekf.EkfHistory`); NaN on rows before the filter started. Each
    segment between restarts is smoothed on its own."""
    n_rows = len(history.x_post)
    active = np.asarray(history.active, bool)
    dim = next((x.size for x, a in zip(history.x_post, active, strict=True) if a), 0)
    xs = np.full((n_rows, dim), np.nan)
    Ps = np.full((n_rows, dim, dim), np.nan)
    if dim == 0:
        return xs, Ps
    starts = [k for k in range(n_rows) if active[k] and (history.start[k] or k == 0 or not active[k - 1])]
    for i, a in enumerate(starts):
        b = starts[i + 1] if i + 1 < len(starts) else n_rows
        rows = range(a, b)
        x_post = np.stack([history.x_post[k] for k in rows])
        P_post = np.stack([history.P_post[k] for k in rows])
        x_prior = np.stack([history.x_prior[k] for k in rows])
        P_prior = np.stack([history.P_prior[k] for k in rows])
        F = np.stack([np.eye(dim), *[history.F[k] for k in rows][1:]])
        xs[a:b], Ps[a:b] = rts_smooth(x_post, P_post, x_prior, P_prior, F)
    return xs, Ps
