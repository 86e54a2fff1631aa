"""The compiled plane fit (``vscli.tracking._plane_kernel``) against the NumPy fit and the plain SVD
oracle: the same sampled points to the bit, the same plane to round-off, the same inliers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.tracking.test_plane_fit_fast import assert_equals_the_svd_fit
from vscli.recordings.sequence import CameraIntrinsics
from vscli.tracking.config import LiftConfig
from vscli.tracking.features import _plane_in_region, lift_features, load_plane_kernel

pytest.importorskip("numba")
kernel = pytest.importorskip("vscli.tracking._plane_kernel")

K = CameraIntrinsics(width=640, height=480, fx=615.0, fy=615.0, cx=320.0, cy=240.0)


def test_the_compiled_fit_equals_the_svd_fit() -> None:
    assert_equals_the_svd_fit(
        lambda pts, inlier_m: kernel.fit_plane_columns(np.ascontiguousarray(pts.T), inlier_m, 0)
    )


def test_no_plane_without_three_points_or_with_collinear_ones() -> None:
    two = np.array([[0.0, 1.0], [0.0, 0.0], [1.0, 1.0]])
    assert kernel.fit_plane_columns(two, 0.01, 0) is None
    line = np.stack([np.linspace(0, 1, 30), np.zeros(30), np.full(30, 1.0)])
    assert kernel.fit_plane_columns(line, 0.01, 0) is None


def _tilted_depth(rng: np.random.Generator) -> np.ndarray:
    """A depth image (480, 640) float32 of a tilted plane with noise, holes (0 and NaN), out of
    range values and pixels exactly at the range's float32 bounds."""
    v, u = np.mgrid[0:480, 0:640].astype(float)
    x, y = (u - K.cx) / K.fx, (v - K.cy) / K.fy
    n, d = np.array([0.2, -0.1, 1.0]) / np.linalg.norm([0.2, -0.1, 1.0]), -0.8
    z = -d / (n[0] * x + n[1] * y + n[2])
    depth = (z + rng.normal(0.0, 0.002, z.shape)).astype(np.float32)
    holes = rng.random(depth.shape)
    depth[holes < 0.05] = 0.0
    depth[(holes >= 0.05) & (holes < 0.08)] = np.nan
    depth[(holes >= 0.08) & (holes < 0.09)] = 25.0  # beyond max_depth_m
    # exactly at the bounds, in float32: a usable pixel only if compared in float32 (as NumPy
    # compares a float32 array with a Python float), not in float64
    depth[(holes >= 0.09) & (holes < 0.10)] = np.float32(0.05)
    depth[(holes >= 0.10) & (holes < 0.11)] = np.float32(20.0)
    return depth


def _polygon(rng: np.random.Generator) -> np.ndarray:
    centre = rng.uniform([150, 120], [490, 360])
    half = rng.uniform(30, 140, 2)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half + centre
    return corners + rng.normal(0.0, 8.0, corners.shape)


def test_the_sampled_points_are_the_numpy_fits_to_the_bit() -> None:
    """The kernel samples the same pixels in the same order with the same arithmetic: points
    equal to the bit, including pixels at the depth range's float32 bounds."""
    rng = np.random.default_rng(3)
    cfg = LiftConfig()
    for _ in range(20):
        depth, poly = _tilted_depth(rng), _polygon(rng)
        lo = np.floor(poly.min(axis=0)).astype(int)
        hi = np.ceil(poly.max(axis=0)).astype(int)
        step = int(rng.integers(1, 5))
        mask = np.zeros((hi[1] - lo[1] + 1, hi[0] - lo[0] + 1), np.uint8)
        cv2.fillPoly(mask, [np.round((poly - lo) * 16).astype(np.int32).reshape(-1, 1, 2)], 1, shift=4)
        sub = depth[lo[1] : hi[1] + 1 : step, lo[0] : hi[0] + 1 : step]
        with np.errstate(invalid="ignore"):
            sel = mask[::step, ::step].astype(bool) & (sub > cfg.min_depth_m) & (sub < cfg.max_depth_m)
        vs, us = np.nonzero(sel)
        z = sub[sel].astype(np.float64)
        want = np.stack([(us * step + lo[0] - K.cx) / K.fx * z, (vs * step + lo[1] - K.cy) / K.fy * z, z])
        z_range = (cfg.min_depth_m, cfg.max_depth_m)
        got = kernel.grid_points(sub, mask, step, (lo[0], lo[1]), (K.fx, K.fy, K.cx, K.cy), z_range)
        np.testing.assert_array_equal(got, want)


def test_the_lifted_features_are_the_numpy_fits_to_round_off() -> None:
    rng = np.random.default_rng(8)
    cfg = LiftConfig()
    fitted = 0
    for _ in range(30):
        depth, poly = _tilted_depth(rng), _polygon(rng)
        a = _plane_in_region(depth, K, poly, cfg, False)
        b = _plane_in_region(depth, K, poly, cfg, True)
        assert (a is None) == (b is None)
        if a is not None and b is not None:
            fitted += 1
            np.testing.assert_allclose(b[0], a[0], rtol=0, atol=1e-12)
            assert abs(b[1] - a[1]) < 1e-12
        pixels = poly.mean(axis=0) + rng.normal(0.0, 10.0, (4, 2))
        pa, va = lift_features(pixels, depth, K, poly, cfg)
        pb, vb = lift_features(pixels, depth, K, poly, cfg, compiled=True)
        np.testing.assert_array_equal(va, vb)
        np.testing.assert_allclose(pb, pa, rtol=0, atol=1e-12)
    assert fitted >= 20


def test_the_kernel_loads_and_says_nothing_is_wrong() -> None:
    assert load_plane_kernel() is None


def test_the_sample_box_is_the_numpy_shrink_to_the_bit() -> None:
    """``plane_sample_box`` shrinks the polygon on Python floats: the values of NumPy's
    ``c + 0.9 (p - c)`` with ``c = polygon.mean(axis=0)``, to the bit."""
    from vscli.tracking.features import plane_sample_box

    rng = np.random.default_rng(21)
    cfg = LiftConfig()
    for _ in range(300):
        poly = _polygon(rng)[: int(rng.integers(3, 5))] * rng.uniform(0.5, 1.5)
        box = plane_sample_box(poly, (640, 480), cfg)
        centre = poly.mean(axis=0)
        want = centre + 0.9 * (poly - centre)
        if box is None:
            assert want[:, 0].max() < 1.0 or want[:, 1].max() < 1.0 or want.min() > 478
            continue
        shrunk, lo, hi, step = box
        np.testing.assert_array_equal(shrunk, want)
        assert lo == (max(int(np.floor(want[:, 0].min())), 0), max(int(np.floor(want[:, 1].min())), 0))
        assert hi == (min(int(np.ceil(want[:, 0].max())), 639), min(int(np.ceil(want[:, 1].max())), 479))
        n = (hi[1] - lo[1] + 1) * (hi[0] - lo[0] + 1)
        assert step == max(1, int(np.sqrt(n / (1.5 * cfg.max_depth_points))))
