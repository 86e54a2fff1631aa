"""Compiled (numba) kernel of the closed loop's check between samples (:meth:`ClosedLoop.apply`).

One call per vision period does what the NumPy path does in ~25 array operations: at each
low-level time τ_j of the period, the true features ``s_i(τ_j)`` (the camera's pose from the
carrier, the object's blended between its knots, or the target points fixed in the world), the
in-period reference ``s*_k`` moved rigidly by the feed-forward twist held over the period
(``exp(τ_j v_f)``, (10) with ``v_f``; constant when ``v_f = 0``), the RMS error between them, and
its largest rise above its running minimum. The arithmetic is the NumPy path's, to round-off
(``tests/simulation/test_check_kernel.py`` holds them equal to 1e-12 on moving and static
objects, with and without feed-forward).

:func:`camera_poses` is the free camera's motion over the period (``FreeCameraPlant.apply``),
which the check reads: the same coefficients (:func:`_exp_rt`) as ``exp_twist_batch``.

Compiled with ``cache=True`` and loaded only where the run already loads numba (another
compiled kernel): docs/simulation.md, "The compiled kernels".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["camera_poses", "period_rise"]

FloatArray = NDArray[np.float64]


@njit(cache=True)
def _exp_rt(  # pragma: no cover
    v: FloatArray,
    rate: float,
    wx: FloatArray,
    wx2: FloatArray,
    wv: FloatArray,
    w2v: FloatArray,
    tau: float,
    series: bool,
    out: FloatArray,
) -> None:
    """``exp(τ [v; ω]^)`` into ``out`` (3, 4) = [R | t], the coefficients of
    :func:`vscli.simulation.plant.exp_twist_batch` (its series where every angle of the period
    is below 1e-4), from what does not depend on τ: ``v`` (3,), ``rate`` = |ω|, ``wx`` = S(ω),
    ``wx2`` = S(ω)², ``wv`` = S(ω) v, ``w2v`` = S(ω)² v."""
    th = rate * tau
    if series:
        a = tau * (1 - th**2 / 6)
        b = tau**2 * (0.5 - th**2 / 24)
        c = tau**3 * (1 / 6 - th**2 / 120)
    else:
        sin, cos = math.sin(th), math.cos(th)
        a = sin / rate
        b = (1 - cos) / rate**2
        c = (th - sin) / rate**3
    for i in range(3):
        for j in range(3):
            out[i, j] = (1.0 if i == j else 0.0) + a * wx[i, j] + b * wx2[i, j]
        out[i, 3] = tau * v[i] + b * wv[i] + c * w2v[i]


@njit(cache=True)
def _skew_parts(
    w0: float, w1: float, w2: float, v: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:  # pragma: no cover
    """S(ω), S(ω)², S(ω) v, S(ω)² v of a twist's parts, as loops (a matrix product would make
    numba compile its BLAS call, seconds of a first compile)."""
    wx = np.array([[0.0, -w2, w1], [w2, 0.0, -w0], [-w1, w0, 0.0]])
    wx2 = np.zeros((3, 3))
    wv = np.zeros(3)
    for i in range(3):
        for j in range(3):
            wx2[i, j] = wx[i, 0] * wx[0, j] + wx[i, 1] * wx[1, j] + wx[i, 2] * wx[2, j]
        wv[i] = wx[i, 0] * v[0] + wx[i, 1] * v[1] + wx[i, 2] * v[2]
    w2v = np.zeros(3)
    for i in range(3):
        w2v[i] = wx2[i, 0] * v[0] + wx2[i, 1] * v[1] + wx2[i, 2] * v[2]
    return wx, wx2, wv, w2v


@njit(cache=True)
def period_rise(  # pragma: no cover (compiled; tested against the NumPy path)
    cam: FloatArray,
    knot_poses: FloatArray,
    seg: NDArray[np.int64],
    blend_w: FloatArray,
    pts: FloatArray,
    pts_world: FloatArray,
    s_ref: FloatArray,
    v_f: FloatArray,
    sub_t: FloatArray,
    rel_last: FloatArray,
) -> float:
    """The rise of the true RMS error above its running minimum over the period's low-level
    times (m,): camera poses ``cam`` (m, 4, 4); the object at the knots ``knot_poses`` (k, 4, 4)
    blended by ``seg`` (m,) and ``blend_w`` (m,) towards the right knot, or, with ``k = 0``, the
    points fixed in the world ``pts_world`` (n, 3); the points ``pts`` (n, 3) in the object frame;
    the reference ``s_ref`` (n, 3) moved by ``exp(sub_t[j] v_f)`` (``v_f`` (6,), all zero: not
    moved). A moving object's ``camera_from_object`` at the last time goes to ``rel_last`` (4, 4)."""
    m, n = cam.shape[0], pts.shape[0]
    moving = knot_poses.shape[0] > 0
    feed = False
    for i in range(6):
        if v_f[i] != 0.0:
            feed = True
    # the feed-forward twist's parts that every low-level time shares
    w0, w1, w2 = v_f[3], v_f[4], v_f[5]
    rate = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    series = rate * sub_t[m - 1] < 1e-4
    v = v_f[:3].copy()
    wx, wx2, wv, w2v = _skew_parts(w0, w1, w2, v)
    ff = np.zeros((3, 4))
    rel = np.zeros((3, 4))
    obj = np.zeros((3, 4))
    s_ref_j = s_ref.copy()
    sqrt_n = math.sqrt(n)
    lowest = math.inf
    rise = 0.0
    for j in range(m):
        if feed:
            _exp_rt(v, rate, wx, wx2, wv, w2v, sub_t[j], series, ff)
            for i in range(n):
                for c in range(3):  # R_fᵀ (s*_i - t_f)
                    s_ref_j[i, c] = (
                        (s_ref[i, 0] - ff[0, 3]) * ff[0, c]
                        + (s_ref[i, 1] - ff[1, 3]) * ff[1, c]
                        + (s_ref[i, 2] - ff[2, 3]) * ff[2, c]
                    )
        if moving:
            a, b, wj = seg[j], seg[j] + 1, blend_w[j]
            for r in range(3):
                for c in range(4):
                    obj[r, c] = (1.0 - wj) * knot_poses[a, r, c] + wj * knot_poses[b, r, c]
            for r in range(3):  # R_cᵀ [R_o | t_o - t_c]
                for c in range(3):
                    rel[r, c] = cam[j, 0, r] * obj[0, c] + cam[j, 1, r] * obj[1, c] + cam[j, 2, r] * obj[2, c]
                rel[r, 3] = (
                    cam[j, 0, r] * (obj[0, 3] - cam[j, 0, 3])
                    + cam[j, 1, r] * (obj[1, 3] - cam[j, 1, 3])
                    + cam[j, 2, r] * (obj[2, 3] - cam[j, 2, 3])
                )
        total = 0.0
        for i in range(n):
            for c in range(3):
                if moving:
                    s = rel[c, 0] * pts[i, 0] + rel[c, 1] * pts[i, 1] + rel[c, 2] * pts[i, 2] + rel[c, 3]
                else:  # R_cᵀ (p_world - t_c)
                    s = (
                        (pts_world[i, 0] - cam[j, 0, 3]) * cam[j, 0, c]
                        + (pts_world[i, 1] - cam[j, 1, 3]) * cam[j, 1, c]
                        + (pts_world[i, 2] - cam[j, 2, 3]) * cam[j, 2, c]
                    )
                d = s - s_ref_j[i, c]
                total += d * d
        e = math.sqrt(total) / sqrt_n
        lowest = min(lowest, e)
        rise = max(rise, e - lowest)
    if moving:
        for r in range(3):
            for c in range(4):
                rel_last[r, c] = rel[r, c]
        rel_last[3, 0], rel_last[3, 1], rel_last[3, 2], rel_last[3, 3] = 0.0, 0.0, 0.0, 1.0
    return rise


@njit(cache=True)
def camera_poses(pose: FloatArray, twist: FloatArray, taus: FloatArray) -> FloatArray:  # pragma: no cover
    """``pose · exp(τ_j [v; ω]^)`` (m, 4, 4) at the durations ``taus`` (m,), the first the pose
    itself (:meth:`vscli.simulation.plant.FreeCameraPlant.apply` with
    :func:`~vscli.simulation.plant.exp_twist_batch`, its series where every angle is below 1e-4)."""
    m = taus.shape[0]
    w0, w1, w2 = twist[3], twist[4], twist[5]
    rate = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    largest = 0.0
    for j in range(m):
        largest = max(largest, taus[j])
    series = rate * largest < 1e-4
    v = twist[:3].copy()
    wx, wx2, wv, w2v = _skew_parts(w0, w1, w2, v)
    step = np.zeros((3, 4))
    out = np.zeros((m, 4, 4))
    for j in range(m):
        if j == 0:
            out[0] = pose
            continue
        _exp_rt(v, rate, wx, wx2, wv, w2v, taus[j], series, step)
        for r in range(3):
            for c in range(4):
                acc = pose[r, 0] * step[0, c] + pose[r, 1] * step[1, c] + pose[r, 2] * step[2, c]
                out[j, r, c] = acc + pose[r, 3] if c == 3 else acc
        out[j, 3, 3] = 1.0
    return out
