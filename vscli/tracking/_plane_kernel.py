"""Compiled (numba) kernel of the plane fit of :func:`vscli.tracking.features.lift_features`.

The same algorithm as :func:`vscli.tracking.features._grid_points` (the sampling) and
:func:`vscli.tracking.features._fit_plane_columns` (the fit), with the same signatures, as loops
over the sampled depth pixels instead of some forty NumPy calls per frame:

1. the depth sub-grid inside the shrunk template becomes points ``z · K⁻¹ [u, v, 1]ᵀ``, in the
   same row-major order and with the same arithmetic (so the same points, to the bit);
2. RANSAC over the same 3-point hypotheses (drawn by NumPy from the same seed,
   ``_hypothesis_indices``): the plane of each sample, its inliers within ``inlier_m``, the
   first hypothesis with the most;
3. twice, least squares on the inliers (the eigenvector of the smallest eigenvalue of the 3x3
   scatter matrix of the centred inliers) and new inliers within ``min(inlier_m, 3 MAD)``;
4. the normal oriented towards the camera.

Round-off differs from the NumPy fit (BLAS sums in another order, sequential sums instead of
NumPy's pairwise ones, LAPACK's 3x3 ``syevd`` through SciPy's instead of NumPy's build): the
same plane to ~1e-15, tested in ``tests/tracking/test_plane_kernel.py``. An inlier test on a
point within round-off of the threshold may therefore differ, which changes the plane by far
less than the depth noise.

Compiled with ``cache=True`` (the first call after an install compiles, ~5 s once). Importing
this module imports numba: only the closed loop does, when its compiled kernels pay
(``vscli.simulation.scenario.compiled_kernels``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

from vscli._lapack import cython_tables_for_numba
from vscli.tracking.features import _hypothesis_indices

__all__ = ["fit_plane_columns", "grid_points"]

FloatArray = NDArray[np.float64]

# before numba loads this module's first kernel: its BLAS check without all of scipy.linalg
cython_tables_for_numba()


@njit(cache=True)
def _grid_points(  # pragma: no cover - compiled; tested through grid_points
    sub: NDArray[np.float32],
    mask: NDArray[np.uint8],
    step: int,
    lo_u: int,
    lo_v: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    z_min: np.float32,
    z_max: np.float32,
) -> FloatArray:
    """The sampled points (3, n) of the sub-grid ``sub`` (the depth at every ``step``-th pixel
    from ``(lo_u, lo_v)``) where ``mask`` (the template, full-resolution box) is set and the
    depth is usable, in row-major order: ``[(u - cx) / fx · z, (v - cy) / fy · z, z]``."""
    rows, cols = sub.shape
    n = 0
    for r in range(rows):
        for c in range(cols):
            z = sub[r, c]
            if mask[r * step, c * step] != 0 and z > z_min and z < z_max:
                n += 1
    out = np.empty((3, n))
    k = 0
    for r in range(rows):
        v = r * step + lo_v
        for c in range(cols):
            z32 = sub[r, c]
            if mask[r * step, c * step] != 0 and z32 > z_min and z32 < z_max:
                z = np.float64(z32)
                u = c * step + lo_u
                out[0, k] = (u - cx) / fx * z
                out[1, k] = (v - cy) / fy * z
                out[2, k] = z
                k += 1
    return out


@njit(cache=True)
def _fit(  # pragma: no cover - compiled; tested through fit_plane_columns
    P: FloatArray, idx: NDArray[np.int64], inlier_m: float
) -> tuple[FloatArray, float, int]:
    """:func:`vscli.tracking.features._fit_plane_columns` of the points P (3, N) with the RANSAC
    samples ``idx`` (hypotheses, 3): (unit normal, d, inlier count); count -1 when no plane."""
    N = P.shape[1]
    H = idx.shape[0]
    none = (np.zeros(3), 0.0, -1)
    best, best_count = -1, -1
    best_n = np.zeros(3)
    best_d = 0.0
    for h in range(H):
        i0, i1, i2 = idx[h, 0], idx[h, 1], idx[h, 2]
        ax, ay, az = P[0, i1] - P[0, i0], P[1, i1] - P[1, i0], P[2, i1] - P[2, i0]
        bx, by, bz = P[0, i2] - P[0, i0], P[1, i2] - P[1, i0], P[2, i2] - P[2, i0]
        nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if not norm > 1e-12:
            continue
        ux, uy, uz = nx / norm, ny / norm, nz / norm
        d = -(ux * P[0, i0] + uy * P[1, i0] + uz * P[2, i0])
        count = 0
        for j in range(N):
            if abs(P[0, j] * ux + P[1, j] * uy + P[2, j] * uz + d) < inlier_m:
                count += 1
        if count > best_count:
            best, best_count = h, count
            best_n[0], best_n[1], best_n[2] = ux, uy, uz
            best_d = d
    if best < 0:
        return none
    inliers = np.empty(N, dtype=np.bool_)
    for j in range(N):
        inliers[j] = abs(P[0, j] * best_n[0] + P[1, j] * best_n[1] + P[2, j] * best_n[2] + best_d) < inlier_m
    n_vec = best_n
    d0 = best_d
    res = np.empty(N)
    for _ in range(2):
        m = 0
        cx = cy = cz = 0.0
        for j in range(N):
            if inliers[j]:
                m += 1
                cx += P[0, j]
                cy += P[1, j]
                cz += P[2, j]
        if m < 3:
            return none
        cx, cy, cz = cx / m, cy / m, cz / m
        S = np.zeros((3, 3))
        for j in range(N):
            if inliers[j]:
                x, y, z = P[0, j] - cx, P[1, j] - cy, P[2, j] - cz
                S[0, 0] += x * x
                S[0, 1] += x * y
                S[0, 2] += x * z
                S[1, 1] += y * y
                S[1, 2] += y * z
                S[2, 2] += z * z
        S[1, 0], S[2, 0], S[2, 1] = S[0, 1], S[0, 2], S[1, 2]
        _, vecs = np.linalg.eigh(S)  # ascending eigenvalues
        n_vec = vecs[:, 0].copy()
        d0 = -(n_vec[0] * cx + n_vec[1] * cy + n_vec[2] * cz)
        kept = np.empty(m)
        k = 0
        for j in range(N):
            res[j] = abs(n_vec[0] * P[0, j] + n_vec[1] * P[1, j] + n_vec[2] * P[2, j] + d0)
            if inliers[j]:
                kept[k] = res[j]
                k += 1
        mad = 1.4826 * np.median(kept)
        bound = min(inlier_m, max(3.0 * mad, 1e-4))
        for j in range(N):
            inliers[j] = res[j] < bound
    if d0 > 0:  # the normal towards the camera: n·X + d = 0 with d < 0 for z > 0 points
        n_vec = -n_vec
        d0 = -d0
    count = 0
    for j in range(N):
        count += inliers[j]
    return n_vec, d0, count


def grid_points(
    sub: NDArray[np.float32],
    mask: NDArray[np.uint8],
    step: int,
    lo: tuple[int, int],
    K: tuple[float, float, float, float],
    z_range: tuple[float, float],
) -> FloatArray:
    """:func:`vscli.tracking.features._grid_points`, compiled (the kernel :func:`_grid_points`):
    the same points to the bit; the depth is usable strictly inside ``z_range``, compared in
    float32 as NumPy compares the float32 depth with Python floats."""
    fx, fy, cx, cy = K
    return _grid_points(
        np.ascontiguousarray(sub, dtype=np.float32),
        np.ascontiguousarray(mask, dtype=np.uint8),
        int(step),
        int(lo[0]),
        int(lo[1]),
        float(fx),
        float(fy),
        float(cx),
        float(cy),
        np.float32(z_range[0]),
        np.float32(z_range[1]),
    )


def fit_plane_columns(P: FloatArray, inlier_m: float, seed: int) -> tuple[FloatArray, float, int] | None:
    """:func:`vscli.tracking.features._fit_plane_columns`, compiled: the plane (unit n (3,), d,
    inlier count) of the points P (3, N) m, with the same RANSAC samples of ``seed``; None when no
    plane is supported by three points."""
    if P.shape[1] < 3:
        return None
    idx = _hypothesis_indices(P.shape[1], seed)
    n_vec, d0, count = _fit(np.ascontiguousarray(P, dtype=np.float64), idx, float(inlier_m))
    return None if count < 0 else (n_vec, float(d0), int(count))
