"""Each defect changes what it should and nothing else."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vscli.recordings.sequence import CameraIntrinsics, Target
from vscli.scene.config import DefectsConfig, IlluminationConfig, OccluderConfig, TargetConfig
from vscli.scene.render import RenderedFrame, Renderer
from vscli.scene.target import build_target

from .conftest import camera_looking_at_target, dot_centroids, zncc

INTR = CameraIntrinsics.d435i()
POSE = camera_looking_at_target(0.45, (8.0, -12.0, 5.0))
TWIST = np.array([0.10, -0.05, 0.02, 0.3, 0.5, -0.2])  # a brisk hand-held motion


@pytest.fixture(scope="module")
def photo_target() -> Target:
    """The shipped real photograph as the target."""
    return build_target(TargetConfig())


def _render(
    target: Target, defects: DefectsConfig, t: float = 1.0, twist: np.ndarray | None = None
) -> RenderedFrame:
    renderer = Renderer(INTR, target, defects, "noise", seed=11)
    return renderer.render(POSE, np.eye(4), t, twist, rng=np.random.default_rng(5))


def _target_mask(frame_h: np.ndarray, target: Target, erode: int = 3) -> np.ndarray:
    h, w = target.image.shape[:2]
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], float) @ frame_h.T
    mask = np.zeros((480, 640), np.uint8)
    cv2.fillConvexPoly(mask, np.round(corners[:, :2] / corners[:, 2:]).astype(np.int32), 1)
    return cv2.erode(mask, np.ones((2 * erode + 1, 2 * erode + 1), np.uint8)).astype(bool)


def test_no_defects_equals_all_defects_off(photo_target: Target) -> None:
    a = Renderer(INTR, photo_target, None, "noise", seed=11).render(POSE, np.eye(4), 1.0, TWIST)
    b = _render(photo_target, DefectsConfig.off(), twist=TWIST)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.depth_m, b.depth_m)
    assert a.template_visible_fraction == 1.0


def test_illumination_gain_keeps_the_target_pattern(photo_target: Target) -> None:
    clean = _render(photo_target, DefectsConfig.off())
    lit = _render(
        photo_target,
        DefectsConfig.off().model_copy(update={"illumination": IlluminationConfig(gain=0.7, offset=12.0)}),
    )
    mask = _target_mask(clean.homography, photo_target)
    assert zncc(clean.rgb[mask], lit.rgb[mask]) > 0.999
    expected = 0.7 * clean.rgb.astype(float) + 12.0
    assert np.abs(lit.rgb.astype(float) - expected).max() <= 0.5 + 1e-9
    np.testing.assert_array_equal(lit.depth_m, clean.depth_m)


def test_illumination_drift_follows_its_schedule(photo_target: Target) -> None:
    drift = IlluminationConfig(gain_amplitude=0.2, period_s=4.0)
    defects = DefectsConfig.off().model_copy(update={"illumination": drift})
    clean = _render(photo_target, DefectsConfig.off(), t=1.0)
    peak = _render(photo_target, defects, t=1.0)  # sin(2π/4) = 1: gain 1.2
    zero = _render(photo_target, defects, t=2.0)  # sin(π) = 0: gain 1
    unsat = clean.rgb < 200
    ratio = peak.rgb[unsat].astype(float).sum() / clean.rgb[unsat].astype(float).sum()
    assert ratio == pytest.approx(1.2, abs=0.01)
    np.testing.assert_array_equal(zero.rgb, _render(photo_target, DefectsConfig.off(), t=2.0).rgb)


def test_image_noise_has_the_configured_sigma_and_leaves_depth(photo_target: Target) -> None:
    clean = _render(photo_target, DefectsConfig.off())
    noisy = _render(photo_target, DefectsConfig.off().model_copy(update={"noise_sigma": 4.0}))
    mid = (clean.rgb > 20) & (clean.rgb < 235)  # away from saturation
    residual = noisy.rgb.astype(float)[mid] - clean.rgb.astype(float)[mid]
    assert residual.std() == pytest.approx(np.sqrt(4.0**2 + 1 / 12), rel=0.03)  # + rounding
    assert abs(residual.mean()) < 0.05
    np.testing.assert_array_equal(noisy.depth_m, clean.depth_m)
    # a new frame draws new noise: the residuals of two frames are uncorrelated
    other = Renderer(
        INTR, photo_target, DefectsConfig.off().model_copy(update={"noise_sigma": 4.0}), "noise", seed=11
    )
    again = other.render(POSE, np.eye(4), 1.0, rng=np.random.default_rng(6))
    residual2 = again.rgb.astype(float)[mid] - clean.rgb.astype(float)[mid]
    assert abs(np.corrcoef(residual, residual2)[0, 1]) < 0.02


def test_depth_holes_cover_the_configured_fraction_and_leave_colour(photo_target: Target) -> None:
    clean = _render(photo_target, DefectsConfig.off())
    defects = DefectsConfig.off().model_copy(update={"depth_holes_fraction": 0.10})
    renderer = Renderer(INTR, photo_target, defects, "noise", seed=11)
    fractions = []
    for i in range(8):
        frame = renderer.render(POSE, np.eye(4), 1.0, rng=np.random.default_rng(i))
        fractions.append(np.isnan(frame.depth_m).mean())
        np.testing.assert_array_equal(frame.rgb, clean.rgb)
        valid = ~np.isnan(frame.depth_m)
        np.testing.assert_array_equal(frame.depth_m[valid], clean.depth_m[valid])
    assert np.mean(fractions) == pytest.approx(0.10, abs=0.015)
    # holes are blobs, not salt noise: most hole pixels have hole neighbours
    holes = np.isnan(frame.depth_m).astype(np.uint8)
    assert (cv2.erode(holes, np.ones((3, 3), np.uint8)).sum() / holes.sum()) > 0.6


def test_depth_noise_grows_with_the_square_of_the_distance(photo_target: Target) -> None:
    k = 0.004
    defects = DefectsConfig.off().model_copy(update={"depth_noise_k": k})
    stds = []
    for distance in (0.5, 1.0):
        pose = camera_looking_at_target(distance)
        clean = Renderer(INTR, photo_target, None, None).render(pose, np.eye(4))
        noisy = Renderer(INTR, photo_target, defects, None, seed=2).render(
            pose, np.eye(4), rng=np.random.default_rng(1)
        )
        valid = ~np.isnan(clean.depth_m)
        err = (noisy.depth_m[valid] - clean.depth_m[valid]).astype(float)
        stds.append(err.std())
        quantum = 1.0 / INTR.depth_scale
        assert err.std() == pytest.approx(np.sqrt((k * distance**2) ** 2 + quantum**2 / 6), rel=0.05)
        np.testing.assert_array_equal(noisy.rgb, clean.rgb)
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.06)


def test_occluder_covers_its_fraction_of_the_template_in_colour_and_depth(photo_target: Target) -> None:
    occ = OccluderConfig(fraction=0.25, gap_m=0.05)
    defects = DefectsConfig.off().model_copy(update={"occluder": occ})
    frontal = camera_looking_at_target(0.5)
    clean = Renderer(INTR, photo_target, None, "noise", seed=11).render(frontal, np.eye(4), 0.7)
    occluded = Renderer(INTR, photo_target, defects, "noise", seed=11).render(frontal, np.eye(4), 0.7)
    # seen frontally from 0.5 m, the card 5 cm in front hides a little more than its own area
    magnification = 0.5 / 0.45
    assert occluded.template_visible_fraction == pytest.approx(1 - 0.25 * magnification**2, abs=0.02)
    assert clean.template_visible_fraction == 1.0
    changed = np.any(occluded.rgb != clean.rgb, axis=2)
    card = np.all(occluded.rgb == np.array(occ.colour, np.uint8), axis=2)
    assert card.sum() > 0.9 * changed.sum()
    np.testing.assert_allclose(occluded.depth_m[card], 0.45, atol=0.5 / INTR.depth_scale + 1e-6)
    np.testing.assert_array_equal(occluded.depth_m[~changed & ~card], clean.depth_m[~changed & ~card])
    # it moves: later it covers another part of the template
    later = Renderer(INTR, photo_target, defects, "noise", seed=11).render(frontal, np.eye(4), 3.7)
    card_later = np.all(later.rgb == np.array(occ.colour, np.uint8), axis=2)
    assert (card & card_later).sum() < 0.5 * card.sum()


def test_motion_blur_smears_the_target_along_its_motion_only(photo_target: Target) -> None:
    clean = _render(photo_target, DefectsConfig.off(), twist=TWIST)
    defects = DefectsConfig.off().model_copy(update={"motion_blur_exposure_s": 0.02})
    blurred = _render(photo_target, defects, twist=TWIST)
    mask = _target_mask(clean.homography, photo_target, erode=12)

    def sharpness(img: np.ndarray) -> float:
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(float)
        return float(np.abs(cv2.Laplacian(grey, cv2.CV_64F))[mask].mean())

    assert sharpness(blurred.rgb) < 0.8 * sharpness(clean.rgb)
    np.testing.assert_array_equal(blurred.depth_m, clean.depth_m)
    # the blur kernel is centred: the blurred target still lines up with the homography
    assert zncc(blurred.rgb[mask], clean.rgb[mask]) > 0.9
    # no twist, no blur
    np.testing.assert_array_equal(
        _render(photo_target, defects).rgb, _render(photo_target, DefectsConfig.off()).rgb
    )


def test_motion_blur_keeps_the_dots_on_their_homography_image(dot_target: Target) -> None:
    defects = DefectsConfig.off().model_copy(update={"motion_blur_exposure_s": 0.02})
    renderer = Renderer(INTR, dot_target, defects, None)
    pose = camera_looking_at_target(0.35)
    frame = renderer.render(pose, np.eye(4), 0.0, TWIST)
    sharp = Renderer(INTR, dot_target, None, None).render(pose, np.eye(4))
    hom = np.c_[dot_target.features_px, np.ones(30)] @ frame.homography.T
    predicted = hom[:, :2] / hom[:, 2:]
    found = dot_centroids(frame.rgb[:, :, 1], predicted, 16)
    assert frame.rgb[:, :, 1].max() < sharp.rgb[:, :, 1].max() - 10  # the dots are smeared
    assert np.linalg.norm(found - predicted, axis=1).max() < 0.1
