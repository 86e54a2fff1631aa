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
    FP: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """RTS backward pass over one segment of K filtered rows.

    ``x_post`` (K, d), ``P_post`` (K, d, d): filtered (posterior) states and covariances;
    ``x_prior``, ``P_prior``: the predictions into each row (row 0 unused); ``F`` (K, d, d): the
    transition Jacobian into each row (row 0 unused); ``FP`` (K, d, d), optional: the products
    ``F[k] P_post[k-1]`` when the filter kept them (its prediction computes them anyway), else
    they are formed here. Returns the smoothed states (K, d) and
    covariances (K, d, d). The gains ``C_k`` do not depend on the smoothed values, so they are
    solved for all rows at once; only the recursion itself is sequential.
    """
    K, d = x_post.shape
    if K < 2:
        return np.array(x_post, dtype=float, copy=True), np.array(P_post, dtype=float, copy=True)
    # The gains do not depend on the smoothed values: solve them for all rows at once, and fold
    # the terms that do not either, x_k|N = m_k + C_k x_{k+1|N}, P_k|N = M_k + C_k P_{k+1|N} C_kᵀ
    # with m_k = x_k|k - C_k x_{k+1|k}, M_k = P_k|k - C_k P_{k+1|k} C_kᵀ = P_k|k - C_k F_{k+1} P_k|k.
    fp = F[1:] @ P_post[:-1] if FP is None else FP[1:]
    gains_t = np.linalg.solve(P_prior[1:], fp)  # C_kᵀ = P_{k+1|k}⁻¹ F_{k+1} P_k|k (symmetric P)
    # One recursion for both: Z = [[P, x], [xᵀ, 0]] obeys Z_k = A_k + C'_k Z_{k+1} C'_kᵀ with
    # C' = diag(C, 1) and A_k = [[M_k, m_k], [m_kᵀ, 0]] (two small products per row).
    ct = np.zeros((K - 1, d + 1, d + 1))
    ct[:, :d, :d] = gains_t
    ct[:, d, d] = 1.0
    c = np.swapaxes(ct, 1, 2)
    A = np.zeros((K - 1, d + 1, d + 1))
    A[:, :d, :d] = P_post[:-1] - c[:, :d, :d] @ fp
    m = x_post[:-1] - np.einsum("kab,kb->ka", c[:, :d, :d], x_prior[1:])
    A[:, :d, d] = m
    A[:, d, :d] = m
    Z = np.zeros((K, d + 1, d + 1))
    Z[-1, :d, :d] = P_post[-1]
    Z[-1, :d, d] = Z[-1, d, :d] = x_post[-1]
    tmp = np.empty((d + 1, d + 1))
    for k in range(K - 2, -1, -1):
        np.matmul(c[k], Z[k + 1], out=tmp)
        np.matmul(tmp, ct[k], out=Z[k])
        Z[k] += A[k]
    Ps = Z[:, :d, :d]
    return Z[:, :d, d].copy(), 0.5 * (Ps + np.swapaxes(Ps, 1, 2))


def smooth_history(history: EkfHistory) -> tuple[FloatArray, FloatArray]:
    """Smoothed states (N, d) and covariances (N, d, d) for every row of a recorded filter run
    (:class:`~vscli.estimation.ekf.EkfHistory`); NaN on rows before the filter started. Each
    segment between restarts is smoothed on its own."""
    n_rows = history.rows
    active = history.active
    start = history.start
    dim = history.dim
    xs = np.full((n_rows, dim), np.nan)
    Ps = np.full((n_rows, dim, dim), np.nan)
    after_inactive = np.concatenate([[True], ~active[:-1]])
    starts = np.flatnonzero(active & (start | after_inactive)).tolist()
    for i, a in enumerate(starts):
        b = starts[i + 1] if i + 1 < len(starts) else n_rows
        xs[a:b], Ps[a:b] = rts_smooth(
            history.x_post[a:b],
            history.P_post[a:b],
            history.x_prior[a:b],
            history.P_prior[a:b],
            history.F[a:b],
            history.FP[a:b],
        )
    return xs, Ps
