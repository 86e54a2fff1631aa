"""Compiled (numba) kernel of one step of the velocity EKF with the exact model (20), every
feature measured: the prediction (19)-(20) with its Jacobian (22), ``P = F P Fᵀ + Q``, and the
update for (21) by the Cholesky factor of ``S`` (:meth:`vscli.estimation.ekf._SampledDataEKF.update_features`,
its usual branch), then ``P`` symmetrised as :meth:`vscli.estimation.ekf.VelocityEKF.step` does.

The model's 3x3 blocks are :func:`vscli.estimation.ekf._exact_blocks` compiled from its own
source (with the helpers it calls, likewise), so the model is written once; what is written
here is the array work that NumPy and LAPACK do on the NumPy path, in loops that use F's
structure (identity rows for v_d, one 3x3 block per feature on the diagonal). The two paths
agree to round-off (``tests/estimation/test_ekf_kernel.py``: one step to 1e-12, whole closed
loops to the summary's figures).

Loaded only where the run asks for it (``controller.ekf.compiled``), with ``cache=True``:
docs/simulation.md, "The compiled kernels".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from vscli._compile import same_source
from vscli.estimation import ekf as _ekf

__all__ = ["exact_step"]

FloatArray = NDArray[np.float64]


_horner9 = same_source(_ekf._horner9)
_zoh_scalars = same_source(_ekf._zoh_scalars, _horner9=_horner9)
_exact_blocks = same_source(_ekf._exact_blocks, _zoh_scalars=_zoh_scalars)

# what exact_step reports (vscli.estimation.ekf's names): predicted and updated; predicted, the
# state not finite (the caller restarts); predicted, the update left to the NumPy path
UPDATED = _ekf._KERNEL_UPDATED
NOT_FINITE = _ekf._KERNEL_NOT_FINITE
UPDATE_IN_NUMPY = _ekf._KERNEL_UPDATE_IN_NUMPY


@njit(cache=True)
def exact_step(  # pragma: no cover (compiled; tested against the NumPy path)
    x: FloatArray,
    P: FloatArray,
    v_c: FloatArray,
    T: float,
    Q: FloatArray,
    z: FloatArray,
    R: FloatArray,
    joseph_above: float,
    F: FloatArray,
) -> tuple[
    int, float, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray
]:
    """One step from the posterior ``x`` (6+3n,), ``P``: the prediction with ``v_c`` (6,) over
    ``T`` and noise ``Q``, its Jacobian's blocks written into ``F`` (rows 6 on; the rest stays the
    identity and zeros), then the update with ``z`` (3n,) and noise ``R`` (3n, 3n) unless an
    innovation variance exceeds ``joseph_above`` (the NumPy path's Joseph branch) or ``S`` is not
    positive definite. Returns the code (:data:`UPDATED`, :data:`NOT_FINITE`,
    :data:`UPDATE_IN_NUMPY`), the NIS, the predicted ``x`` and ``P``, ``F P``, the posterior
    ``x`` and symmetrised ``P`` (copies of the predicted ones unless updated), ``S``, the
    innovation ``y`` and the upper Cholesky factor ``U`` of ``S`` (``S = Uᵀ U``)."""
    dim = x.shape[0]
    n = (dim - 6) // 3
    m = 3 * n
    b = _exact_blocks(
        v_c[0] + x[0], v_c[1] + x[1], v_c[2] + x[2], v_c[3] + x[3], v_c[4] + x[4], v_c[5] + x[5], T
    )
    # the prediction: v_d kept, s_i+ = E s_i - P t, the blocks of F
    xp = x.copy()
    es = np.empty(3)
    for i in range(n):
        o = 6 + 3 * i
        for a in range(3):  # (E s_i)_a = Σ_j s_j Eᵀ[j, a]
            es[a] = x[o] * b[a] + x[o + 1] * b[3 + a] + x[o + 2] * b[6 + a]
            xp[o + a] = es[a] - b[18 + a]
        for a in range(3):
            for j in range(3):
                F[o + a, j] = b[9 + 3 * a + j]  # -P
                F[o + a, 6 + 3 * i + j] = b[3 * j + a]  # E
                # ∂f_i/∂ζ = S(E s_i) E Pᵀ - D
                F[o + a, 3 + j] = (
                    es[0] * b[30 + 3 * a + j] + es[1] * b[39 + 3 * a + j] + es[2] * b[48 + 3 * a + j]
                ) - b[21 + 3 * a + j]
    # F P: rows 0-5 are P's; a feature's rows take F's first six columns and its own block
    FP = np.empty((dim, dim))
    FP[:6] = P[:6]
    for r in range(6, dim):
        blk = 6 + 3 * ((r - 6) // 3)
        for c in range(dim):
            acc = 0.0
            for k in range(6):
                acc += F[r, k] * P[k, c]
            for k in range(blk, blk + 3):
                acc += F[r, k] * P[k, c]
            FP[r, c] = acc
    Pp = np.empty((dim, dim))
    for r in range(dim):
        for c in range(dim):
            if c < 6:
                acc = FP[r, c]
            else:
                blk = 6 + 3 * ((c - 6) // 3)
                acc = 0.0
                for k in range(6):
                    acc += FP[r, k] * F[c, k]
                for k in range(blk, blk + 3):
                    acc += FP[r, k] * F[c, k]
            Pp[r, c] = acc + Q[r, c]
    y = np.empty(m)
    U = np.zeros((m, m))
    S = np.empty((m, m))
    sum_x = 0.0  # the NumPy path's test (VelocityEKF._finite): a NaN or inf makes a sum one
    for v in xp:
        sum_x += v
    sum_p = 0.0
    for r in range(dim):
        for c in range(dim):
            sum_p += Pp[r, c]
    if not (math.isfinite(sum_x) and math.isfinite(sum_p)):
        return NOT_FINITE, math.nan, xp, Pp, FP, xp.copy(), Pp.copy(), S, y, U
    # the update: S = P[s, s] + R, S = Uᵀ U, W = U⁻ᵀ H P, u = U⁻ᵀ y; x += Wᵀ u, P -= Wᵀ W
    r_min = math.inf
    for i in range(m):
        r_min = min(r_min, R[i, i])
    largest = -math.inf
    for i in range(m):
        for j in range(m):
            S[i, j] = Pp[6 + i, 6 + j] + R[i, j]
        largest = max(largest, S[i, i])
    if largest > joseph_above * r_min:
        return UPDATE_IN_NUMPY, math.nan, xp, Pp, FP, xp.copy(), Pp.copy(), S, y, U
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= U[k, j] * U[k, j]
        if not d > 0.0:
            return UPDATE_IN_NUMPY, math.nan, xp, Pp, FP, xp.copy(), Pp.copy(), S, y, U
        U[j, j] = math.sqrt(d)
        for i in range(j + 1, m):
            acc = S[j, i]
            for k in range(j):
                acc -= U[k, j] * U[k, i]
            U[j, i] = acc / U[j, j]
    for i in range(m):
        y[i] = z[i] - xp[6 + i]
    W = np.empty((m, dim))
    u = np.empty(m)
    for r in range(m):  # forward substitution with Uᵀ (lower triangular)
        for c in range(dim):
            acc = Pp[6 + r, c]
            for k in range(r):
                acc -= U[k, r] * W[k, c]
            W[r, c] = acc / U[r, r]
        acc = y[r]
        for k in range(r):
            acc -= U[k, r] * u[k]
        u[r] = acc / U[r, r]
    nis = 0.0
    for r in range(m):
        nis += u[r] * u[r]
    xu = xp.copy()
    for c in range(dim):
        acc = 0.0
        for r in range(m):
            acc += W[r, c] * u[r]
        xu[c] += acc
    Pu = np.empty((dim, dim))
    for a in range(dim):
        for c in range(a, dim):
            acc = 0.0
            for r in range(m):
                acc += W[r, a] * W[r, c]
            Pu[a, c] = Pp[a, c] - acc
            Pu[c, a] = Pp[c, a] - acc
    for a in range(dim):  # (P + Pᵀ) / 2
        for c in range(a + 1, dim):
            mean = (Pu[a, c] + Pu[c, a]) * 0.5
            Pu[a, c] = mean
            Pu[c, a] = mean
    return UPDATED, nis, xp, Pp, FP, xu, Pu, S, y, U
