"""fit_plane's fast path (3x3 scatter eigh, column layout, kept samples) equals the plain SVD fit."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from vscli.tracking.features import fit_plane


def _fit_plane_svd(
    points: np.ndarray, inlier_m: float, seed: int = 0
) -> tuple[np.ndarray, float, int] | None:
    """Oracle: the same RANSAC + two least-squares rounds written plainly (fresh generator,
    np.cross, SVD of the centred N x 3 inliers, np.median)."""
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(points), size=(24, 3))
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-12
    normals = normals[ok] / norm[ok, None]
    d = -np.einsum("ij,ij->i", normals, p0[ok])
    dist = np.abs(points @ normals.T + d)
    best = int(np.argmax((dist < inlier_m).sum(axis=0)))
    inliers = dist[:, best] < inlier_m
    n_vec, d0 = normals[best], float(d[best])
    for _ in range(2):
        if inliers.sum() < 3:
            return None
        sel = points[inliers]
        centre = sel.mean(axis=0)
        n_vec = np.linalg.svd(sel - centre, full_matrices=False)[2][2]
        d0 = -float(n_vec @ centre)
        res = np.abs(points @ n_vec + d0)
        mad = 1.4826 * float(np.median(res[inliers]))
        inliers = res < min(inlier_m, max(3.0 * mad, 1e-4))
    if d0 > 0:
        n_vec, d0 = -n_vec, -d0
    return n_vec, d0, int(inliers.sum())


def _noisy_plane(rng: np.random.Generator) -> np.ndarray:
    n_pts = int(rng.integers(20, 800))
    normal = rng.normal(size=3)
    normal *= np.sign(normal[2]) / np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    uv = rng.uniform(-0.3, 0.3, (n_pts, 2))
    offset = rng.uniform(0.4, 2.0) + rng.normal(0.0, rng.uniform(0.0, 0.004), (n_pts, 1))
    pts = uv[:, :1] * u + uv[:, 1:] * v + offset * normal
    k = int(rng.integers(0, n_pts // 3))
    pts[:k] += rng.normal(0.0, 0.1, (k, 3))  # outliers
    return np.asarray(pts)


def assert_equals_the_svd_fit(
    fit: Callable[[np.ndarray, float], tuple[np.ndarray, float, int] | None],
) -> None:
    """``fit(points (N, 3), inlier_m)`` gives the oracle's plane to 1e-12 and its inlier count on
    200 noisy planes with outliers."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        pts = _noisy_plane(rng)
        got, want = fit(pts, 0.01), _fit_plane_svd(pts, 0.01)
        assert (got is None) == (want is None)
        if got is not None and want is not None:
            assert got[2] == want[2]  # the same inliers
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
            assert abs(got[1] - want[1]) < 1e-12


def test_fit_plane_equals_the_svd_fit() -> None:
    assert_equals_the_svd_fit(fit_plane)


def test_fit_plane_is_the_same_from_any_thread_and_call_order() -> None:
    rng = np.random.default_rng(5)
    clouds = [_noisy_plane(rng) for _ in range(16)]
    serial = [fit_plane(p, 0.01, seed=s % 3) for s, p in enumerate(clouds)]
    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(lambda a: fit_plane(a[1], 0.01, seed=a[0] % 3), enumerate(clouds)))
    for a, b in zip(serial, threaded, strict=True):
        assert a is not None and b is not None
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:] == b[1:]
