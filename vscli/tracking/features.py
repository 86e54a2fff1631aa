"""3D features: pixels mapped by H_k (17), lifted to the camera frame with the depth image.

``s_i = z · K⁻¹ [u, v, 1]ᵀ`` (MODEL.md section 3). Real depth has holes and noise, and the target
is planar, so by default a plane is fitted (RANSAC, then least squares on the inliers) to the
valid depth inside the tracked template and each feature's viewing ray is intersected with it.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.recordings.sequence import CameraIntrinsics
from vscli.tracking.config import LiftConfig

__all__ = ["fit_plane", "lift_features", "load_plane_kernel", "map_pixels"]

FloatArray = NDArray[np.float64]

_HYPOTHESES = 24


def map_pixels(H: FloatArray, pixels: FloatArray) -> FloatArray:
    """Target pixels (n, 2) mapped by the homography H (3, 3): ``[μu, μv, μ]ᵀ = H [u, v, 1]ᵀ`` (17)."""
    px = np.asarray(pixels, float).reshape(-1, 2)
    hom = np.ones((len(px), 3))  # [u, v, 1] without np.c_'s index machinery (the same product)
    hom[:, :2] = px
    pts = hom @ np.asarray(H, float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        return pts[:, :2] / pts[:, 2:]


def map_points(H: FloatArray, points: list[list[float]]) -> list[tuple[float, float]]:
    """:func:`map_pixels` of a few points (a polygon's vertices) on Python floats: the same
    projective map, faster than NumPy's calls for a handful (not the same last bits)."""
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(H, dtype=float).tolist()
    out = []
    for u, v in points:
        w = g * u + h * v + i
        out.append(((a * u + b * v + c) / w, (d * u + e * v + f) / w))
    return out


def _rays(pixels: FloatArray, K: CameraIntrinsics) -> FloatArray:
    """Viewing rays (n, 3) ``K⁻¹ [u, v, 1]ᵀ`` (z = 1), camera frame."""
    out = np.empty((len(pixels), 3))
    out[:, 0] = (pixels[:, 0] - K.cx) / K.fx
    out[:, 1] = (pixels[:, 1] - K.cy) / K.fy
    out[:, 2] = 1.0
    return out


_GENERATORS = threading.local()
_MAX_CACHED_SAMPLES = 4096


def _hypothesis_indices(n_points: int, seed: int) -> NDArray[np.int64]:
    """The RANSAC samples (hypotheses, 3) of indices into ``n_points`` points, those of a fresh
    ``np.random.default_rng(seed)``: they depend on (n_points, seed) only, so each pair is drawn
    once per thread (a generator reset to the seed's initial state) and kept, read-only."""
    samples: dict[tuple[int, int], NDArray[np.int64]] | None
    samples = getattr(_GENERATORS, "samples", None)
    if samples is None:
        samples = _GENERATORS.samples = {}
    key = (n_points, seed)
    idx = samples.get(key)
    if idx is not None:
        return idx
    cache: dict[int, tuple[np.random.Generator, Mapping[str, Any]]] | None
    cache = getattr(_GENERATORS, "by_seed", None)
    if cache is None:
        cache = _GENERATORS.by_seed = {}
    entry = cache.get(seed)
    if entry is None:
        fresh = np.random.default_rng(seed)
        entry = cache[seed] = (fresh, fresh.bit_generator.state)
    gen, initial = entry
    gen.bit_generator.state = initial
    idx = gen.integers(0, n_points, size=(_HYPOTHESES, 3))
    idx.setflags(write=False)
    if len(samples) >= _MAX_CACHED_SAMPLES:
        samples.clear()
    samples[key] = idx
    return idx


def _median(values: FloatArray) -> float:
    """``np.median`` of a non-empty 1-D float array without NaN (the same partition and mean of the
    middle pair, so the same value), without its generic wrapper."""
    n = len(values)
    half = n // 2
    if n % 2:
        return float(np.partition(values, half)[half])
    part = np.partition(values, (half - 1, half))
    return float((part[half - 1] + part[half]) / 2.0)


def fit_plane(points: FloatArray, inlier_m: float, *, seed: int = 0) -> tuple[FloatArray, float, int] | None:
    """Plane ``n·X + d = 0`` (unit n (3,), d m) fitted to points (N, 3) m: RANSAC over
    vectorised 3-point hypotheses, then least squares on the inliers, twice (the normal is the
    eigenvector of the smallest eigenvalue of the 3x3 scatter matrix of the centred inliers, i.e.
    the last right singular vector of the centred (N, 3) points, without the N x 3 SVD).
    Returns (n, d, inlier count), or None when no plane is supported by three points."""
    cols = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3).T)
    return _fit_plane_columns(cols, inlier_m, seed)


def _fit_plane_columns(P: FloatArray, inlier_m: float, seed: int) -> tuple[FloatArray, float, int] | None:
    """:func:`fit_plane` of the points as contiguous columns P (3, N) m: every pass over the N
    points runs along a contiguous row (sums, products, inlier tests), about half the time of
    the (N, 3) layout; the same fit to round-off (tests/tracking/test_plane_fit_fast.py)."""
    N = P.shape[1]
    if N < 3:
        return None
    idx = _hypothesis_indices(N, seed)
    sample = P[:, idx]  # (xyz, hypotheses, 3 points)
    p0 = sample[:, :, 0]
    a = sample[:, :, 1] - p0
    b = sample[:, :, 2] - p0
    normals = np.empty_like(a)  # (xyz, hypotheses): a × b, written out
    normals[0] = a[1] * b[2] - a[2] * b[1]
    normals[1] = a[2] * b[0] - a[0] * b[2]
    normals[2] = a[0] * b[1] - a[1] * b[0]
    norm = np.sqrt(normals[0] * normals[0] + normals[1] * normals[1] + normals[2] * normals[2])
    ok = norm > 1e-12
    if not ok.any():
        return None
    unit = normals[:, ok] / norm[ok]  # (xyz, hypotheses)
    p0 = p0[:, ok]
    d = -(unit[0] * p0[0] + unit[1] * p0[1] + unit[2] * p0[2])
    # (N, hypotheses): OpenBLAS takes ~3x longer for the same product as (hypotheses, N); the
    # inlier counts as one product with ones (integers, exact in float32 below 2^24 points)
    dist = P.T @ unit
    dist += d
    np.abs(dist, out=dist)
    close = dist < inlier_m
    exact = np.float32 if N < 2**24 else np.float64
    best = int(np.argmax(np.ones(N, exact) @ close.astype(exact)))
    inliers = close[:, best]
    n_vec, d0 = unit[:, best], float(d[best])
    for _ in range(2):
        m = np.count_nonzero(inliers)
        if m < 3:
            return None
        sel = P.compress(inliers, axis=1)
        centre = sel.sum(axis=1) / m
        centred = sel - centre[:, None]
        _, vecs = np.linalg.eigh(centred @ centred.T)  # ascending eigenvalues
        n_vec = vecs[:, 0]
        d0 = -float(n_vec @ centre)
        res = n_vec @ P
        res += d0
        np.abs(res, out=res)
        mad = 1.4826 * _median(res.compress(inliers))
        inliers = res < min(inlier_m, max(3.0 * mad, 1e-4))
    if d0 > 0:  # orient the normal towards the camera: n·X + d = 0 with d < 0 for z > 0 points
        n_vec, d0 = -n_vec, -d0
    return n_vec, d0, int(np.count_nonzero(inliers))


def load_plane_kernel() -> str | None:
    """Load the compiled plane fit (:mod:`vscli.tracking._plane_kernel`: numba's import and the
    kernels' cached machine code, compiled the first time after an install) and run it once on
    a small plane, so that a caller's first frame does not pay for it. None when it runs, else
    why not (numba missing, a compile that fails): ``lift_features(..., compiled=True)`` would
    fail the same way, so the caller keeps the NumPy fit."""
    try:
        from vscli.tracking import _plane_kernel as kernel

        u, v = np.meshgrid(np.arange(4.0), np.arange(4.0))
        points = np.stack([u.ravel(), v.ravel(), np.full(16, 1.0)])
        kernel.grid_points(
            np.ones((2, 2), np.float32),
            np.ones((2, 2), np.uint8),
            1,
            (0, 0),
            (1.0, 1.0, 0.0, 0.0),
            (0.0, 2.0),
        )
        kernel.fit_plane_columns(points, 0.01, 0)
    except Exception as err:  # ImportError, numba's errors: keep the NumPy fit
        return f"{type(err).__name__}: {err}".splitlines()[0]
    return None


def lift_features(
    pixels: FloatArray,
    depth_m: NDArray[np.floating] | None,
    intrinsics: CameraIntrinsics,
    region_polygon_px: FloatArray | None = None,
    config: LiftConfig | None = None,
    *,
    compiled: bool = False,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """3D features (n, 3) in the camera frame, m, and their validity (n,).

    ``pixels`` (n, 2) current feature pixels; ``depth_m`` (H, W) depth along z, m, NaN or 0 = hole
    (None: no depth, every feature invalid); ``region_polygon_px`` (M, 2) the tracked template in
    the frame. With a region and ``config.mode == "plane"`` the rays are intersected with the plane
    fitted to the valid depth inside it (shrunk by 10% to keep clear of the target's border);
    otherwise each feature takes the median valid depth in a small window around it.
    Invalid features (pixel outside the image or not finite, no depth, no plane) are NaN.
    ``compiled``: fit the plane with the compiled kernel (:mod:`vscli.tracking._plane_kernel`,
    numba; the same fit to round-off, ~3x faster per frame; importing numba costs ~0.4 s once per
    process).
    """
    cfg = config or LiftConfig()
    px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(px)
    points = np.full((n, 3), np.nan)
    valid = np.zeros(n, dtype=bool)
    if depth_m is None or n == 0:
        return points, valid
    depth = np.asarray(depth_m, dtype=np.float32)
    h, w = depth.shape
    inside = np.all(np.isfinite(px), axis=1)
    inside &= (px[:, 0] >= -0.5) & (px[:, 0] <= w - 0.5) & (px[:, 1] >= -0.5) & (px[:, 1] <= h - 0.5)
    if not inside.any():
        return points, valid
    rays = _rays(px, intrinsics)
    if cfg.mode == "plane" and region_polygon_px is not None and np.all(np.isfinite(region_polygon_px)):
        plane = _plane_in_region(depth, intrinsics, np.asarray(region_polygon_px, float), cfg, compiled)
        if plane is None:
            return points, valid
        n_vec, d0 = plane
        denom = rays @ n_vec
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -d0 / denom
        ok = inside & np.isfinite(t) & (t > 0)
        points[ok] = rays[ok] * t[ok, None]
        valid[ok] = True
        return points, valid
    half = cfg.window_px // 2
    for i in np.flatnonzero(inside):  # one small window per feature (n is a handful), not per pixel
        u, v = round(px[i, 0]), round(px[i, 1])
        win = depth[max(0, v - half) : v + half + 1, max(0, u - half) : u + half + 1]
        ok_win = _good(win, (cfg.min_depth_m, cfg.max_depth_m))
        if ok_win.any():
            z = float(np.median(win[ok_win]))
            points[i] = rays[i] * z
            valid[i] = True
    return points, valid


def _good(depth: NDArray[np.float32], z_range: tuple[float, float]) -> NDArray[np.bool_]:
    """Usable depth: finite and strictly inside ``z_range`` (``min_depth_m``, ``max_depth_m``; 0
    and NaN are holes), compared in float32 (NumPy casts the Python floats to the depth's dtype).
    NaN and ±inf fail one of the two comparisons (min_depth_m >= 0 is finite), so no isfinite
    pass."""
    with np.errstate(invalid="ignore"):
        return (depth > z_range[0]) & (depth < z_range[1])


def plane_sample_box(
    polygon: FloatArray, size: tuple[int, int], cfg: LiftConfig
) -> tuple[FloatArray, tuple[int, int], tuple[int, int], int] | None:
    """Where the plane fit of :func:`lift_features` samples depth for a region polygon (M, 2) in
    an image of ``size`` (w, h): the polygon shrunk by 10 % towards its centre, its pixel box
    ``lo``, ``hi`` (integer corners, inclusive, clipped to the image) and the step of the regular
    sub-grid of about 1.5 ``max_depth_points`` pixels; None when the box is empty. The closed loop
    renders depth only there (``vscli.simulation.tracked``)."""
    w, h = size
    # the polygon shrunk by 10 % towards its centre, c + 0.9 (p - c) with c the mean vertex, on
    # Python floats (the NumPy expressions' values to the bit: NumPy's mean over the rows adds
    # them in order)
    rows = np.asarray(polygon, dtype=float).tolist()
    cx, cy = sum(x for x, _ in rows) / len(rows), sum(y for _, y in rows) / len(rows)
    shrunk = [[cx + 0.9 * (x - cx), cy + 0.9 * (y - cy)] for x, y in rows]
    poly = np.array(shrunk)
    xs, ys = [x for x, _ in shrunk], [y for _, y in shrunk]
    x0, y0, x1, y1 = min(xs), min(ys), max(xs), max(ys)
    # the pixel box (integer corners, clipped to the image), on Python ints
    lo = (min(max(math.floor(x0), 0), w - 1), min(max(math.floor(y0), 0), h - 1))
    hi = (min(max(math.ceil(x1), 0), w - 1), min(max(math.ceil(y1), 0), h - 1))
    if hi[0] <= lo[0] or hi[1] <= lo[1]:
        return None
    # a regular sub-grid of about max_depth_points pixels: plenty for 3 plane parameters
    n = (hi[1] - lo[1] + 1) * (hi[0] - lo[0] + 1)
    step = max(1, int(math.sqrt(n / (1.5 * cfg.max_depth_points))))
    return poly, lo, hi, step


def _plane_in_region(
    depth: NDArray[np.float32],
    K: CameraIntrinsics,
    polygon: FloatArray,
    cfg: LiftConfig,
    compiled: bool = False,
) -> tuple[FloatArray, float] | None:
    h, w = depth.shape
    box = plane_sample_box(polygon, (w, h), cfg)
    if box is None:
        return None
    poly, lo, hi, step = box
    mask = np.zeros((hi[1] - lo[1] + 1, hi[0] - lo[0] + 1), np.uint8)
    pts = np.round((poly - np.array(lo, float)) * 16.0).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(mask, [pts], 1, shift=4)
    sub = depth[lo[1] : hi[1] + 1 : step, lo[0] : hi[0] + 1 : step]
    sample, fit_columns = _grid_points, _fit_plane_columns
    if compiled:  # the same two steps, compiled
        from vscli.tracking import _plane_kernel as kernel

        sample, fit_columns = kernel.grid_points, kernel.fit_plane_columns
    xyz = sample(sub, mask, step, lo, (K.fx, K.fy, K.cx, K.cy), (cfg.min_depth_m, cfg.max_depth_m))
    if xyz.shape[1] * step**2 < cfg.min_depth_points or xyz.shape[1] < 10:
        return None
    fit = fit_columns(xyz, cfg.plane_inlier_m, 0)
    if fit is None or fit[2] * step**2 < cfg.min_depth_points:
        return None
    return fit[0], fit[1]


def _grid_points(
    sub: NDArray[np.float32],
    mask: NDArray[np.uint8],
    step: int,
    lo: tuple[int, int],
    K: tuple[float, float, float, float],
    z_range: tuple[float, float],
) -> FloatArray:
    """The points (3, n) m the plane fit samples, as columns: the rays ``K⁻¹ [u, v, 1]ᵀ`` scaled by
    the depth of the sub-grid ``sub`` (every ``step``-th pixel from ``lo``) where ``mask`` (the
    shrunk template over the full-resolution box) is set and the depth is usable (:func:`_good`),
    in row-major order; ``K`` (fx, fy, cx, cy)."""
    fx, fy, cx, cy = K
    sel = mask[::step, ::step].astype(bool) & _good(sub, z_range)
    vs, us = np.nonzero(sel)
    us, vs = us * step + lo[0], vs * step + lo[1]
    z = sub[sel].astype(np.float64)  # = depth[vs, us], in the same (row-major) order
    xyz = np.empty((3, len(z)))
    xyz[0] = (us - cx) / fx * z
    xyz[1] = (vs - cy) / fy * z
    xyz[2] = z
    return xyz
