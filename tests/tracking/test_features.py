"""3D feature lifting against exact plane geometry: ray-plane intersection as the oracle."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vscli.recordings.sequence import CameraIntrinsics
from vscli.tracking.config import LiftConfig
from vscli.tracking.features import fit_plane, lift_features, map_pixels

K = CameraIntrinsics.d435i()


def _plane_depth(normal: np.ndarray, d: float) -> np.ndarray:
    """Exact depth (H, W) of the plane n·X + d = 0 for every pixel: z = -d / (n · K⁻¹[u, v, 1])."""
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, dtype=float)], axis=-1)
    return (-d / (rays @ normal)).astype(np.float32)


def _truth(pixels: np.ndarray, normal: np.ndarray, d: float) -> np.ndarray:
    rays = np.c_[(pixels[:, 0] - K.cx) / K.fx, (pixels[:, 1] - K.cy) / K.fy, np.ones(len(pixels))]
    return rays * (-d / (rays @ normal))[:, None]


def _tilted_plane(distance: float = 0.5) -> tuple[np.ndarray, float]:
    normal = Rotation.from_euler("xy", [20.0, -15.0], degrees=True).apply([0.0, 0.0, -1.0])
    point = np.array([0.01, -0.02, distance])
    return normal, -float(normal @ point)


REGION = np.array([[200.0, 140.0], [460.0, 150.0], [450.0, 350.0], [190.0, 330.0]])
PIXELS = np.array([[250.0, 200.0], [400.0, 180.0], [320.5, 240.25], [300.0, 300.0]])


def test_plane_lifting_is_exact_on_noise_free_depth() -> None:
    normal, d = _tilted_plane()
    points, valid = lift_features(PIXELS, _plane_depth(normal, d), K, REGION)
    assert valid.all()
    assert np.abs(points - _truth(PIXELS, normal, d)).max() < 1e-5


def test_plane_lifting_with_noise_holes_and_outliers_within_a_millimetre() -> None:
    rng = np.random.default_rng(4)
    normal, d = _tilted_plane()
    depth = _plane_depth(normal, d)
    depth += rng.normal(0.0, 0.004 * depth**2 * 2, depth.shape).astype(np.float32)  # ~2 mm at 0.5 m
    depth[rng.random(depth.shape) < 0.1] = np.nan  # 10% holes
    depth[150:200, 210:260] = 0.3  # a foreign object in front of part of the template
    depth[300:320, 300:400] = 0.0  # zero = no depth, as in 16-bit PNGs
    points, valid = lift_features(PIXELS, depth, K, REGION)
    assert valid.all()
    assert np.linalg.norm(points - _truth(PIXELS, normal, d), axis=1).max() < 1e-3


def test_feature_in_a_depth_hole_still_gets_its_point_from_the_plane() -> None:
    normal, d = _tilted_plane()
    depth = _plane_depth(normal, d)
    depth[230:250, 310:330] = np.nan  # hole right under feature 2
    points, valid = lift_features(PIXELS, depth, K, REGION)
    assert valid[2]
    assert np.abs(points[2] - _truth(PIXELS[2:3], normal, d)[0]).max() < 1e-5


def test_pixel_mode_takes_the_local_median_depth() -> None:
    normal, d = _tilted_plane()
    depth = _plane_depth(normal, d)
    points, valid = lift_features(PIXELS, depth, K, None, LiftConfig(mode="pixel", window_px=1))
    assert valid.all()
    rounded = np.round(PIXELS)
    z = depth[rounded[:, 1].astype(int), rounded[:, 0].astype(int)]
    expected = np.c_[(PIXELS[:, 0] - K.cx) / K.fx, (PIXELS[:, 1] - K.cy) / K.fy, np.ones(4)] * z[:, None]
    assert np.allclose(points, expected, atol=1e-6)


def test_features_outside_the_image_without_depth_or_plane_are_invalid_and_nan() -> None:
    normal, d = _tilted_plane()
    depth = _plane_depth(normal, d)
    outside = np.array([[-5.0, 10.0], [K.width + 3.0, 100.0], [np.nan, 1.0], [100.0, 100.0]])
    points, valid = lift_features(outside, depth, K, REGION)
    assert valid.tolist() == [False, False, False, True]
    assert np.isnan(points[:3]).all()
    no_depth_points, no_depth_valid = lift_features(PIXELS, None, K, REGION)
    assert not no_depth_valid.any() and np.isnan(no_depth_points).all()
    empty = np.full_like(depth, np.nan)
    assert not lift_features(PIXELS, empty, K, REGION)[1].any()


def test_plane_fit_recovers_the_plane_among_gross_outliers() -> None:
    rng = np.random.default_rng(0)
    normal, d = _tilted_plane()
    basis = np.linalg.svd(normal[None])[2][1:]
    inliers = rng.normal(size=(700, 2)) @ basis * 0.1 - d * normal
    outliers = rng.uniform(-0.3, 0.3, size=(300, 3)) + np.array([0.0, 0.0, 0.5])
    fit = fit_plane(np.vstack([inliers, outliers]), 0.005)
    assert fit is not None
    n_fit, d_fit, count = fit
    assert count >= 700
    assert abs(abs(float(n_fit @ normal)) - 1.0) < 1e-9
    assert float(n_fit @ normal) * d_fit == pytest.approx(d, abs=1e-9)


def test_map_pixels_applies_the_homography_eq_17() -> None:
    H = np.array([[1.1, 0.02, 5.0], [-0.01, 0.95, -3.0], [1e-4, 2e-4, 1.0]])
    px = np.array([[10.0, 20.0], [300.0, 200.0]])
    hom = np.c_[px, np.ones(2)] @ H.T
    assert np.allclose(map_pixels(H, px), hom[:, :2] / hom[:, 2:])


@pytest.mark.parametrize(
    ("frame", "polygon"),
    [
        (0, [[20.0, 340.0], [220.0, 340.0], [220.0, 460.0], [20.0, 460.0]]),  # floor
        (0, [[340.0, 180.0], [460.0, 180.0], [450.0, 320.0], [335.0, 320.0]]),  # cabinet face
        (10, [[20.0, 340.0], [220.0, 340.0], [220.0, 460.0], [20.0, 460.0]]),
    ],
)
def test_plane_lifting_on_real_kinect_depth_agrees_with_the_local_depth(shared_data, frame, polygon) -> None:
    """TUM fr3 cabinet: real depth noise and ~13% holes on planar faces; the plane-lifted points agree
    with the median of the measured depth around each feature, and fill the holes."""
    import cv2

    raw = cv2.imread(
        str(shared_data / f"tum-fr3-cabinet/depth_imgs/{frame:04d}_depth_raw.png"), cv2.IMREAD_UNCHANGED
    )
    depth = raw.astype(np.float32) / 5000.0
    depth[raw == 0] = np.nan
    fr3 = CameraIntrinsics(fx=535.4, fy=539.2, cx=320.1, cy=247.6, width=640, height=480)
    poly = np.array(polygon)
    rng = np.random.default_rng(0)
    pixels = poly.mean(axis=0) + rng.uniform(-0.35, 0.35, (12, 2)) * (poly.max(axis=0) - poly.min(axis=0))
    points, valid = lift_features(pixels, depth, fr3, poly)
    local, local_valid = lift_features(pixels, depth, fr3, None, LiftConfig(mode="pixel", window_px=7))
    assert valid.all()
    both = valid & local_valid
    assert both.sum() >= 10
    dz = np.abs(points[both, 2] - local[both, 2])
    assert dz.max() < 0.01 and np.median(dz) < 0.004
    # a hole right under a feature: the plane still gives its point
    u, v = np.round(pixels[0]).astype(int)
    depth[v - 8 : v + 9, u - 8 : u + 9] = np.nan
    filled, filled_valid = lift_features(pixels, depth, fr3, poly)
    assert filled_valid[0] and np.abs(filled[0] - points[0]).max() < 1e-3
