"""The rendered frame agrees with its ground truth: homography, plane depth, 3D feature points."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.geometry import invert_pose
from vscli.recordings.sequence import CameraIntrinsics, Target
from vscli.scene.render import Renderer

from .conftest import DOT_SIGMA, camera_looking_at_target, dot_centroids

POSES = [
    (0.30, (0.0, 0.0, 0.0)),  # magnified 1.2x, full-resolution texture
    (0.35, (10.0, 20.0, 5.0)),  # oblique
    (0.50, (25.0, -15.0, 30.0)),  # strongly oblique and rolled, minified (pyramid level)
    (0.80, (10.0, 30.0, 0.0)),  # far: a coarse pyramid level
]


@pytest.mark.parametrize(("distance", "euler"), POSES)
def test_homography_maps_target_dots_onto_the_rendered_frame(
    dot_target: Target, distance: float, euler: tuple[float, float, float]
) -> None:
    renderer = Renderer(CameraIntrinsics.d435i(), dot_target, None, None)
    frame = renderer.render(camera_looking_at_target(distance, euler), np.eye(4))
    h = frame.homography
    assert h[2, 2] == 1.0
    hom = np.c_[dot_target.features_px, np.ones(len(dot_target.features_px))] @ h.T
    predicted = hom[:, :2] / hom[:, 2:]
    # window: 5 dot sigmas at the local scale (frame px per target px between neighbouring dots)
    scale = np.linalg.norm(predicted[1] - predicted[0]) / np.linalg.norm(
        dot_target.features_px[1] - dot_target.features_px[0]
    )
    radius = int(np.ceil(5 * DOT_SIGMA * max(scale, 0.45))) + 1
    found = dot_centroids(frame.rgb[:, :, 1], predicted, radius)
    err = np.linalg.norm(found - predicted, axis=1)
    assert err.max() < 0.05, f"dot off its homography image by {err.max():.3f} px"


def test_homography_follows_from_intrinsics_and_pose(dot_target: Target) -> None:
    renderer = Renderer(CameraIntrinsics.d435i(), dot_target, None, None)
    w_c = camera_looking_at_target(0.45, (12.0, -8.0, 20.0))
    w_o = np.eye(4)
    w_o[:3, 3] = [0.01, -0.02, 0.03]
    pts = renderer.target_points_camera(w_c, w_o, dot_target.features_px)
    proj = pts @ CameraIntrinsics.d435i().K.T
    hom = np.c_[dot_target.features_px, np.ones(30)] @ renderer.homography(w_c, w_o).T
    np.testing.assert_allclose(hom[:, :2] / hom[:, 2:], proj[:, :2] / proj[:, 2:], atol=1e-9)


def _plane_depth(intr: CameraIntrinsics, camera_from_plane: np.ndarray) -> np.ndarray:
    """Depth (480, 640) of each pixel's ray meeting the plane z = 0 of ``camera_from_plane``."""
    px = np.stack(np.meshgrid(np.arange(640.0), np.arange(480.0)), axis=-1).reshape(-1, 2)
    rays = np.c_[px, np.ones(len(px))] @ np.linalg.inv(intr.K).T  # points at z = 1
    n = camera_from_plane[:3, 2]
    return ((n @ camera_from_plane[:3, 3]) / (rays @ n)).reshape(480, 640)


def _target_coords(h: np.ndarray) -> np.ndarray:
    """Target pixel (480, 640, 2) seen at each frame pixel (inverse homography)."""
    px = np.stack(np.meshgrid(np.arange(640.0), np.arange(480.0)), axis=-1).reshape(-1, 2)
    hom = np.c_[px, np.ones(len(px))] @ np.linalg.inv(h).T
    return (hom[:, :2] / hom[:, 2:]).reshape(480, 640, 2)


def test_plane_depth_equals_the_pose_geometry(dot_target: Target) -> None:
    intr = CameraIntrinsics.d435i()
    renderer = Renderer(intr, dot_target, None, "noise", seed=3)
    w_c = camera_looking_at_target(0.5, (15.0, -20.0, 10.0))
    w_o = np.eye(4)
    w_o[:3, 3] = [0.02, 0.01, 0.0]
    frame = renderer.render(w_c, w_o)
    depth = frame.depth_m.astype(float)
    z_target = _plane_depth(intr, invert_pose(w_c) @ w_o)
    z_wall = _plane_depth(intr, invert_pose(w_c) @ renderer.world_from_background)
    uv = _target_coords(frame.homography)
    inside = (uv[..., 0] >= 1) & (uv[..., 0] <= 398) & (uv[..., 1] >= 1) & (uv[..., 1] <= 318)
    # (pixels within 1.5 target px of the border may be either: the edge is rasterised)
    outside = (uv[..., 0] < -1.5) | (uv[..., 0] > 400.5) | (uv[..., 1] < -1.5) | (uv[..., 1] > 320.5)
    assert inside.sum() > 20_000 and outside.sum() > 20_000
    tol = 0.5 / intr.depth_scale + 1e-6  # quantisation to the 16-bit depth unit
    np.testing.assert_array_less(np.abs(depth[inside] - z_target[inside]), tol)
    np.testing.assert_array_less(np.abs(depth[outside] - z_wall[outside]), tol)
    assert not np.isnan(depth).any()
    units = depth * intr.depth_scale
    np.testing.assert_allclose(units, np.round(units), atol=1e-3)


def test_features_back_projected_with_the_depth_are_the_ideal_3d_points(dot_target: Target) -> None:
    intr = CameraIntrinsics.d435i()
    renderer = Renderer(intr, dot_target, None, None)
    w_c = camera_looking_at_target(0.4, (-10.0, 15.0, 0.0))
    frame = renderer.render(w_c, np.eye(4))
    s = renderer.target_points_camera(w_c, np.eye(4), dot_target.features_px)
    hom = np.c_[dot_target.features_px, np.ones(30)] @ frame.homography.T
    px = hom[:, :2] / hom[:, 2:]
    # the depth image is sampled at pixel centres: back-project the nearest pixel and compare it
    # with the ideal point's plane (the pixel is at most half a pixel off the feature)
    ij = np.round(px).astype(int)
    z = frame.depth_m[ij[:, 1], ij[:, 0]].astype(float)
    back = z[:, None] * (np.c_[ij, np.ones(30)] @ np.linalg.inv(intr.K).T)
    normal = (invert_pose(w_c))[:3, 2]
    np.testing.assert_allclose((back - s) @ normal, 0.0, atol=0.5 / intr.depth_scale + 1e-6)
    np.testing.assert_allclose(np.linalg.norm(back - s, axis=1), 0.0, atol=0.5 * 0.4 / intr.fx * 1.5 + 1e-3)
    # and the exact sub-pixel back-projection with the plane depth is the ideal point itself
    exact = s[:, 2:3] * (np.c_[px, np.ones(30)] @ np.linalg.inv(intr.K).T)
    np.testing.assert_allclose(exact, s, atol=1e-12)


def test_visible_fraction_counts_the_template_inside_the_frame(dot_target: Target) -> None:
    intr = CameraIntrinsics.d435i()
    renderer = Renderer(intr, dot_target, None, None)
    w_c = camera_looking_at_target(0.5)
    w_c[0, 3] = 0.25  # slide the camera right: the target's left part leaves the image
    frame = renderer.render(w_c, np.eye(4))
    corners = np.array([[0, 0, 1], [399, 319, 1]], float) @ frame.homography.T
    (x0, y0), (x1, y1) = corners[:, :2] / corners[:, 2:]
    assert x0 < 0 < x1 < 640 and 0 < y0 < y1 < 480
    expected = (x1 - (-0.5)) / (x1 - x0)
    assert frame.template_visible_fraction == pytest.approx(expected, abs=0.01)
    assert not np.isnan(frame.depth_m[int(y0) + 2 : int(y1) - 2, : int(x1) - 2]).any()


def test_target_partly_behind_the_camera_is_drawn_only_in_front(dot_target: Target) -> None:
    intr = CameraIntrinsics.d435i()
    renderer = Renderer(intr, dot_target, None, None)
    # 5 cm from the target centre, turned 80°: part of the plane is behind the camera
    w_c = camera_looking_at_target(0.05, (0.0, 80.0, 0.0))
    corners = renderer.target_points_camera(w_c, np.eye(4), [[0, 0], [399, 0], [399, 319], [0, 319]])
    assert (corners[:, 2] < 0).any() and (corners[:, 2] > 0).any()
    frame = renderer.render(w_c, np.eye(4))
    z = _plane_depth(intr, invert_pose(w_c))
    drawn = ~np.isnan(frame.depth_m)
    assert drawn.sum() > 1000 and np.all(z[drawn] > 0)
    np.testing.assert_array_less(np.abs(frame.depth_m[drawn] - z[drawn]), 0.5 / intr.depth_scale + 1e-6)
    assert np.all(frame.rgb[~drawn] == 0)
    assert 0.0 < frame.template_visible_fraction < 1.0
