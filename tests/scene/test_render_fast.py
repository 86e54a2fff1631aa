"""The renderer's fast paths give what the plain OpenCV calls they replace give (up to round-off)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vscli.recordings.sequence import CameraIntrinsics
from vscli.scene.config import DefectsConfig, IlluminationConfig, OccluderConfig, TargetConfig
from vscli.scene.render import (
    Renderer,
    _apply,
    _draw_over,
    _GreyTexture,
    _output_in_source,
    _wall_border,
    noise_texture,
)
from vscli.scene.target import build_target

from .conftest import camera_looking_at_target


def _draw_over_case(seed: int, grey: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A texture (colour or grey), its coverage source for _draw_over, a background and a
    perspective view of the texture with every edge inside the background (blended edge pixels)."""
    rng = np.random.default_rng(seed)
    tex = noise_texture(200, 160, rng)
    opaque = np.asarray(cv2.cvtColor(tex, cv2.COLOR_RGB2RGBA), np.uint8)
    background = rng.integers(0, 256, (180, 230, 3), dtype=np.uint8)
    if grey:
        tex = np.asarray(cv2.cvtColor(tex, cv2.COLOR_RGB2GRAY), np.uint8)
        opaque = np.full(tex.shape, 255, np.uint8)
        background = np.ascontiguousarray(background[..., 0])
    h = np.array([[0.9, 0.1, 12.0], [-0.05, 0.85, 9.0], [2e-4, -1e-4, 1.0]]) + rng.normal(0, 0.01, (3, 3)) * [
        [1, 1, 100],
        [1, 1, 100],
        [0.01, 0.01, 0],
    ]
    return tex, opaque, background, h


@pytest.mark.parametrize("grey", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drawing_over_matches_a_transparent_border_warp(seed: int, grey: bool) -> None:
    tex, opaque, background, h = _draw_over_case(seed, grey)
    expected = background.copy()
    cv2.warpPerspective(
        tex,
        h,
        (230, 180),
        dst=expected,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_TRANSPARENT,
    )
    frame = np.zeros((200, 260, *background.shape[2:]), np.uint8)
    frame[10:190, 20:250] = background
    _draw_over(tex, opaque, h, frame[10:190, 20:250])
    got = frame[10:190, 20:250]
    diff = np.abs(got.astype(int) - expected)
    assert diff.max() <= 1  # fixed-point round-off of the two OpenCV kernels
    assert np.mean(diff > 0) < 0.01
    # where the bilinear support misses the texture the background is untouched, and nothing
    # outside the view is drawn
    ones = np.full(tex.shape[:2], 255, np.uint8)
    coverage = cv2.warpPerspective(
        ones, h, (230, 180), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )
    untouched = coverage == 0
    assert 0.05 < untouched.mean() < 0.95
    assert np.array_equal(got[untouched], background[untouched])
    assert not frame[:10].any() and not frame[:, :20].any()
    # the texture's pixels (whole support inside it) are the constant-border warp's, in colour and
    # in grey levels alike: a frame drawn over black (the target alone) has them too
    inner = coverage == 255
    plain = cv2.warpPerspective(tex, h, (230, 180), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    assert inner.mean() > 0.3
    np.testing.assert_array_equal(got[inner], plain[inner])


@pytest.mark.parametrize("grey", [False, True])
def test_drawing_over_black_is_the_composite_over_a_black_background(grey: bool) -> None:
    """_draw_over without a coverage source (``dst`` black: the target alone) gives, on every
    pixel, what the composite with the coverage gives over a black background."""
    tex, opaque, background, h = _draw_over_case(4, grey)
    black = np.zeros_like(background)
    composite = black.copy()
    _draw_over(tex, opaque, h, composite)
    alone = np.zeros((200, 260, *background.shape[2:]), np.uint8)
    _draw_over(tex, None, h, alone[10:190, 20:250])
    np.testing.assert_array_equal(alone[10:190, 20:250], composite)
    assert 0.3 < (composite > 0).mean() < 0.95
    assert not alone[:10].any() and not alone[:, :20].any()


def test_the_wall_border_is_constant_only_when_it_is_never_read() -> None:
    rng = np.random.default_rng(3)
    wall = noise_texture(400, 300, rng)
    inside = np.array([[0.5, 0.02, 40.0], [0.01, 0.5, 30.0], [1e-5, 2e-5, 1.0]])  # frame sees 60-370 px
    assert _wall_border(np.linalg.inv(inside), (160, 120), wall.shape) == cv2.BORDER_CONSTANT
    fast = cv2.warpPerspective(
        wall, np.linalg.inv(inside), (160, 120), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
    )
    ref = cv2.warpPerspective(
        wall, np.linalg.inv(inside), (160, 120), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
    assert np.abs(fast.astype(int) - ref).max() <= 1
    beyond = inside.copy()
    beyond[0, 2] = -20.0  # the left of the frame sees beyond the wall's edge
    assert _wall_border(np.linalg.inv(beyond), (160, 120), wall.shape) == cv2.BORDER_REFLECT
    behind = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-0.01, 0.0, 1.0]])  # horizon inside the frame
    assert _wall_border(behind, (160, 120), wall.shape) == cv2.BORDER_REFLECT


def test_the_output_corners_in_the_source_are_those_of_the_inverse_warp() -> None:
    """The wall's crop and border decisions map the output's corners through the warp's
    adjugate on Python floats; the oracle is NumPy's inverse, and a horizon in the output (z of
    both signs at the corners, or 0) gives None."""
    rng = np.random.default_rng(11)
    corners = np.array([[0.0, 0.0, 1.0], [159.0, 0.0, 1.0], [159.0, 119.0, 1.0], [0.0, 119.0, 1.0]])
    seen = {True: 0, False: 0}
    for _ in range(400):
        M = np.eye(3) + rng.normal(0.0, 0.3, (3, 3)) * [[1, 1, 100], [1, 1, 100], [0.01, 0.01, 0.3]]
        src = corners @ np.linalg.inv(M).T
        z = src[:, 2]
        got = _output_in_source(M, (160, 120))
        one_sign = bool(np.all(z > 0) or np.all(z < 0))
        seen[one_sign] += 1
        if not one_sign:
            assert got is None
            continue
        assert got is not None
        np.testing.assert_allclose(got[0], src[:, 0] / z, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got[1], src[:, 1] / z, rtol=1e-9, atol=1e-9)
    assert min(seen.values()) > 20  # both kinds were drawn
    to_source = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0 / 119.0, 1.0]])
    # the output's bottom corners map to z = 0: to infinity in the source
    assert _output_in_source(np.linalg.inv(to_source), (160, 120)) is None


def _scene_renderer(defects: DefectsConfig) -> Renderer:
    return Renderer(CameraIntrinsics.d435i(), build_target(TargetConfig()), defects, "noise", seed=4)


def test_a_static_camera_reuses_the_wall_and_renders_the_same_frames() -> None:
    cam = camera_looking_at_target(0.5, (4.0, -6.0, 3.0))
    objects = [np.eye(4) for _ in range(4)]
    for k, obj in enumerate(objects):  # the object slides (a conveyor) in front of the static camera
        obj[0, 3] = 0.01 * k
    kept = _scene_renderer(DefectsConfig())
    for k, obj in enumerate(objects):
        got = kept.render(cam, obj, k / 30.0)
        fresh = _scene_renderer(DefectsConfig()).render(cam, obj, k / 30.0)
        np.testing.assert_array_equal(got.rgb, fresh.rgb)
        np.testing.assert_array_equal(got.depth_m, fresh.depth_m)
    assert kept._wall_kept is not None  # the camera stayed put: the wall was kept
    moved = camera_looking_at_target(0.52, (4.0, -6.0, 3.0))
    got = kept.render(moved, objects[0], 0.0)
    fresh = _scene_renderer(DefectsConfig()).render(moved, objects[0], 0.0)
    np.testing.assert_array_equal(got.rgb, fresh.rgb)
    np.testing.assert_array_equal(got.depth_m, fresh.depth_m)


@pytest.mark.parametrize(
    "distance_m, euler_deg, visible",
    [
        (0.5, (0.0, 0.0, 0.0), 1.0),
        (0.25, (20.0, 30.0, 10.0), 1.0),
        (0.15, (0.0, 25.0, 0.0), None),
        (0.12, (0.0, 0.0, 0.0), None),
    ],
)
def test_the_visible_fraction_shortcut_agrees_with_counting_samples(
    distance_m: float, euler_deg: tuple[float, float, float], visible: float | None
) -> None:
    renderer = _scene_renderer(DefectsConfig.off())
    cam = camera_looking_at_target(distance_m, euler_deg)
    frame = renderer.render(cam, np.eye(4))
    # count the samples directly (the general path)
    px, w = _apply(frame.homography, renderer._template_samples)
    inside = (w > 0) & (px[:, 0] >= -0.5) & (px[:, 0] <= 639.5) & (px[:, 1] >= -0.5) & (px[:, 1] <= 479.5)
    assert frame.template_visible_fraction == pytest.approx(float(inside.mean()), abs=0.0)
    if visible is not None:
        assert frame.template_visible_fraction == visible
    else:
        assert frame.template_visible_fraction < 1.0


@pytest.mark.parametrize("gain, offset", [(1.08, 4.0), (0.92, -4.0), (1.0, -0.4), (0.7, 12.0), (1.3, 0.0)])
def test_illumination_maps_every_level_as_the_rounded_affine_law(gain: float, offset: float) -> None:
    defects = DefectsConfig.off().model_copy(
        update={"illumination": IlluminationConfig(gain=gain, offset=offset)}
    )
    renderer = _scene_renderer(defects)
    clean = _scene_renderer(DefectsConfig.off()).render(camera_looking_at_target(0.5), np.eye(4))
    lit = renderer.render(camera_looking_at_target(0.5), np.eye(4))
    expected = np.clip(np.round(clean.rgb.astype(float) * gain + offset), 0, 255)
    np.testing.assert_array_equal(lit.rgb, expected.astype(np.uint8))


def test_roi_mode_renders_the_whole_frames_pixels_around_the_target_only() -> None:
    every = DefectsConfig().model_copy(
        update={"occluder": OccluderConfig(fraction=0.15), "motion_blur_exposure_s": 0.01}
    )
    full = _scene_renderer(every)
    roi = Renderer(
        CameraIntrinsics.d435i(), build_target(TargetConfig()), every, "noise", seed=4, roi_margin_px=24
    )
    twist = np.array([0.05, -0.02, 0.01, 0.2, 0.3, -0.1])
    for k, (distance, euler) in enumerate([(0.5, (4.0, -6.0, 3.0)), (0.32, (10.0, 15.0, -20.0))]):
        cam = camera_looking_at_target(distance, euler)
        a = full.render(cam, np.eye(4), 0.5 + k, twist, rng=np.random.default_rng(k))
        b = roi.render(cam, np.eye(4), 0.5 + k, twist, rng=np.random.default_rng(k))
        np.testing.assert_array_equal(a.homography, b.homography)
        assert a.template_visible_fraction == b.template_visible_fraction
        # the rendered region: the target's bounding box grown by the margin (even bounds)
        h, w = 320, 400
        corners = (
            np.array([[0, 0, 1], [w - 1, 0, 1], [w - 1, h - 1, 1], [0, h - 1, 1]], float) @ a.homography.T
        )
        px = corners[:, :2] / corners[:, 2:]
        x0, y0 = np.floor(px.min(axis=0)).astype(int) - 24
        x1, y1 = np.ceil(px.max(axis=0)).astype(int) + 25
        x0, y0, x1, y1 = (
            max(x0 - x0 % 2, 0),
            max(y0 - y0 % 2, 0),
            min(x1 + x1 % 2, 640),
            min(y1 + y1 % 2, 480),
        )
        region = np.zeros((480, 640), bool)
        region[y0:y1, x0:x1] = True
        assert 0.1 < region.mean() < 0.9
        assert np.abs(a.rgb[region].astype(int) - b.rgb[region]).max() <= 1  # the wall warp's round-off
        np.testing.assert_array_equal(a.depth_m[region], b.depth_m[region])
        assert not b.rgb[~region].any() and np.isnan(b.depth_m[~region]).all()


def test_roi_margin_must_not_be_negative() -> None:
    with pytest.raises(ValueError, match="roi_margin_px"):
        Renderer(CameraIntrinsics.d435i(), build_target(TargetConfig()), roi_margin_px=-1)


def test_template_samples_match_matplotlibs_point_in_polygon() -> None:
    from matplotlib.path import Path as MplPath

    from vscli.scene.render import _inside_polygon

    rng = np.random.default_rng(4)
    # a concave (L-shaped) polygon and a rotated quadrilateral, points spread around both
    shapes = [
        np.array([[10.0, 10.0], [90.0, 10.0], [90.0, 40.0], [40.0, 40.0], [40.0, 90.0], [10.0, 90.0]]),
        np.array([[50.0, 5.0], [95.0, 50.0], [50.0, 95.0], [5.0, 50.0]]),
    ]
    for poly in shapes:
        pts = rng.uniform(0.0, 100.0, (5000, 2))
        np.testing.assert_array_equal(_inside_polygon(poly, pts), MplPath(poly).contains_points(pts))
        samples = Renderer._sample_template(poly)
        assert len(samples) > 3000 and np.all(MplPath(poly).contains_points(samples))


def test_pyramid_levels_are_built_when_first_used_and_are_the_same_in_any_order() -> None:
    from vscli.scene.render import _Pyramid

    target = build_target(TargetConfig())
    renderer = Renderer(CameraIntrinsics.d435i(), target, DefectsConfig.off())
    assert len(renderer._tex_levels._levels) == 1, "only level 0 before the first frame"
    fine_first, coarse_first = _Pyramid(target.image), _Pyramid(target.image)
    order = list(range(len(fine_first)))
    forward = [fine_first.level(i) for i in order]
    backward = [coarse_first.level(i) for i in reversed(order)][::-1]
    assert len(forward) >= 8
    for (a, to_a), (b, to_b) in zip(forward, backward, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(to_a, to_b)
    # a distant target is drawn from a coarse level, as a renderer that built every level draws it
    far = camera_looking_at_target(2.5)
    eager = Renderer(CameraIntrinsics.d435i(), target, DefectsConfig.off())
    for i in order:
        eager._tex_levels.level(i)
        eager._tex_levels.opaque(i, False)
    lazy_frame = renderer.render(far, np.eye(4))
    np.testing.assert_array_equal(lazy_frame.rgb, eager.render(far, np.eye(4)).rgb)
    assert len(renderer._tex_levels._levels) == 2


def _paper_exp2_like(occluder: bool = True) -> tuple[Renderer, Renderer]:
    """A whole-frame renderer and the closed loop's (ROI) renderer with every defect on (the
    occluder card optional)."""
    every = DefectsConfig().model_copy(
        update={
            "occluder": OccluderConfig(fraction=0.15 if occluder else 0.0),
            "motion_blur_exposure_s": 0.01,
        }
    )
    target = build_target(TargetConfig())
    full = Renderer(CameraIntrinsics.d435i(), target, every, "noise", seed=4)
    loop = Renderer(CameraIntrinsics.d435i(), target, every, "noise", seed=4, roi_margin_px=32)
    return full, loop


@pytest.mark.parametrize("k, occluder", [(0, True), (1, True), (0, False), (2, False)])
def test_the_loops_grey_frame_is_the_grey_of_the_colour_frame(k: int, occluder: bool) -> None:
    """render_grey: the grey of render()'s colour frame up to each step's round-off (no bias), and
    the same depth, bit for bit, over the rendered region and over any window of it."""
    full, loop = _paper_exp2_like(occluder)
    twist = np.array([0.05, -0.02, 0.01, 0.2, 0.3, -0.1])
    distance, euler = [(0.5, (4.0, -6.0, 3.0)), (0.32, (10.0, 15.0, -20.0)), (0.4, (0.0, 0.0, 40.0))][k]
    cam = camera_looking_at_target(distance, euler)
    ref = full.render(cam, np.eye(4), 0.5 + k, twist, rng=np.random.default_rng(k))
    grey, depth = loop.render_grey(cam, np.eye(4), 0.5 + k, twist, rng=np.random.default_rng(k))
    x0, y0, x1, y1 = depth.view
    assert (x1 - x0) * (y1 - y0) < 0.9 * 640 * 480
    expected = cv2.cvtColor(ref.rgb, cv2.COLOR_RGB2GRAY)[y0:y1, x0:x1].astype(int)
    diff = grey[y0:y1, x0:x1] - expected
    # a blurred, lit, noisy pixel is a few roundings apart; where a highlight saturates a channel,
    # the grey pipeline saturates the texels before the bilinear warp and the colour pipeline the
    # interpolated pixels: up to the largest correction (255 - (255 - o) / g ≈ 21 levels here) on
    # the edges of saturated highlights only
    assert np.abs(diff).max() <= 24
    assert np.mean(np.abs(diff) > 1) < 0.03
    assert np.mean(np.abs(diff) > 4) < 0.005
    # no bias, but for the card: its flat grey is drawn rounded (162 for 162.4 in colour)
    assert abs(diff.mean()) < (0.1 if occluder else 0.02)
    outside = np.ones(grey.shape, bool)
    outside[y0:y1, x0:x1] = False
    assert not grey[outside].any()
    whole = depth.frame()
    np.testing.assert_array_equal(whole[y0:y1, x0:x1], ref.depth_m[y0:y1, x0:x1])
    assert np.isnan(whole[outside]).all()
    window = (x0 + 37, y0 + 21, x1 - 50, y1 - 9)
    part = depth.frame(window)
    inside = np.zeros(grey.shape, bool)
    inside[window[1] : window[3], window[0] : window[2]] = True
    np.testing.assert_array_equal(part[inside], ref.depth_m[inside])
    assert np.isnan(part[~inside]).all()
    # every 7th pixel of a window (the plane fit's sub-grid): those pixels of the whole frame only
    sparse = depth.frame(window, step=7).copy()
    grid = np.zeros(grey.shape, bool)
    grid[window[1] : window[3] : 7, window[0] : window[2] : 7] = True
    np.testing.assert_array_equal(sparse[grid], ref.depth_m[grid])
    assert np.isnan(sparse[~grid]).all()
    np.testing.assert_array_equal(depth.frame(window)[inside], ref.depth_m[inside])  # cleared again


@pytest.mark.parametrize("gain, offset", [(1.08, 4.0), (0.92, -4.0), (1.3, 0.0)])
def test_grey_textures_saturate_as_the_colour_channels_do(gain: float, offset: float) -> None:
    """The illumination on the corrected grey texture is the grey of the illumination on each
    colour channel (saturated), to the roundings, on every texel, bright and dark ones included."""
    rng = np.random.default_rng(11)
    rgb = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    rgb[:10] = 255  # white: every channel saturates
    rgb[10:20] = 0
    rgb[20:30, :, 0] = 250
    lut = np.clip(np.round(np.arange(256) * gain + offset), 0, 255).astype(np.uint8)
    expected = cv2.cvtColor(cv2.LUT(rgb, lut), cv2.COLOR_RGB2GRAY).astype(int)
    texture = _GreyTexture(rgb)
    got = cv2.LUT(texture.lit(gain, offset), lut).astype(int)
    assert np.abs(got - expected).max() <= 2  # the grey texel's rounding, times the gain, and the LUT's
    assert np.mean(np.abs(got - expected)) < 0.5
    plain = cv2.LUT(texture.grey, lut).astype(int)  # without the correction: highlights too bright
    assert np.abs(plain - expected).max() >= 2
    np.testing.assert_array_equal(texture.lit(1.0, 0.0), texture.grey)
    window = (7, 5, 61, 40)  # a window of it is that window of the whole
    np.testing.assert_array_equal(texture.lit(gain, offset, window), texture.lit(gain, offset)[5:40, 7:61])


def test_the_loops_grey_noise_is_the_grey_projection_of_the_colour_noise() -> None:
    """Same noise model: the grey frame's noise has the spread of the colour noise seen in grey."""
    noisy = DefectsConfig.off().model_copy(update={"noise_sigma": 2.0})
    target = build_target(TargetConfig())
    cam = camera_looking_at_target(0.45)
    clean = Renderer(CameraIntrinsics.d435i(), target, DefectsConfig.off(), "noise", seed=5)
    colour = Renderer(CameraIntrinsics.d435i(), target, noisy, "noise", seed=5)
    grey_clean = cv2.cvtColor(clean.render(cam, np.eye(4)).rgb, cv2.COLOR_RGB2GRAY).astype(float)
    spreads = []
    for r in (colour.render(cam, np.eye(4), 0.1).rgb, None):
        if r is None:
            image = colour.render_grey(cam, np.eye(4), 0.1)[0].astype(float)
            base = clean.render_grey(cam, np.eye(4))[0].astype(float)
        else:
            image, base = cv2.cvtColor(r, cv2.COLOR_RGB2GRAY).astype(float), grey_clean
        spreads.append(np.std(image - base))
    expected = 2.0 * np.sqrt(0.299**2 + 0.587**2 + 0.114**2)  # σ of the grey of independent channels
    assert spreads[0] == pytest.approx(expected, rel=0.06)
    assert spreads[1] == pytest.approx(spreads[0], rel=0.03)


def test_the_loops_buffers_keep_nothing_of_the_last_frame_outside_the_region() -> None:
    _, loop = _paper_exp2_like()
    _, depth = loop.render_grey(camera_looking_at_target(0.3), np.eye(4), 0.0)
    depth.frame()
    grey, depth = loop.render_grey(camera_looking_at_target(0.6, (0.0, 10.0, 0.0)), np.eye(4), 0.1)
    x0, y0, x1, y1 = depth.view
    outside = np.ones(grey.shape, bool)
    outside[y0:y1, x0:x1] = False
    assert outside.mean() > 0.3
    assert not grey[outside].any()
    assert np.isnan(depth.frame()[outside]).all()


def test_the_blur_shortcut_only_skips_frames_the_exact_motion_would_not_blur() -> None:
    """_blur_below (first-order image motion < 0.2 px) implies the exact exposure ends are < 0.25
    px apart, over twists from still to fast hand motion; and it does skip the slow ones."""
    from vscli.geometry import invert_pose, se3_exp
    from vscli.scene.render import _normalised, plane_homography

    renderer = _scene_renderer(DefectsConfig())
    exposure = 0.006
    rng = np.random.default_rng(8)
    skipped = 0
    for _ in range(200):
        cam = camera_looking_at_target(rng.uniform(0.25, 0.8), tuple(rng.uniform(-25, 25, 3)))
        twist = rng.normal(0.0, 1.0, 6) * [0.05, 0.05, 0.05, 0.3, 0.3, 0.3] * 10 ** rng.uniform(-2, 0.5)
        ends = []
        for s in (-exposure / 2, exposure / 2):
            cam_from_obj = invert_pose(cam @ se3_exp(twist, s))
            h = _normalised(plane_homography(renderer.K, cam_from_obj, renderer._obj_from_px))
            ends.append(_apply(h, renderer._template_centre[None, :])[0][0])
        exact = float(np.linalg.norm(ends[1] - ends[0]))
        if renderer._blur_below(invert_pose(cam), twist, exposure, 0.2):
            skipped += 1
            assert exact < 0.25
    assert 20 < skipped < 180


@pytest.mark.parametrize("k", [0, 1, 2])
def test_the_target_alone_is_the_full_rendering_inside_the_target(k: int) -> None:
    """render_grey(target_only=True): the full rendering's grey levels and depth on the target's
    interior (beyond the motion blur's reach of the border), no wall and nothing outside the
    target's bounding box; the depth job's planes without the wall's."""
    _, loop = _paper_exp2_like(occluder=k == 1)
    poses = [(0.5, (4.0, -6.0, 3.0)), (0.35, (10.0, 15.0, -20.0)), (0.3, (-8.0, 5.0, 30.0))]
    cam = camera_looking_at_target(*poses[k])
    twist = np.array([0.05, -0.02, 0.01, 0.2, 0.3, -0.1])
    grey, depth = loop.render_grey(cam, np.eye(4), 0.5 + k, twist, rng=np.random.default_rng(k))
    full_grey, full_depth = grey.copy(), depth.frame().copy()
    alone, alone_depth = loop.render_grey(
        cam, np.eye(4), 0.5 + k, twist, rng=np.random.default_rng(k), target_only=True
    )
    h = loop.homography(cam, np.eye(4))
    th, tw = loop.target.image.shape[:2]
    quad = np.array([[0, 0, 1], [tw - 1, 0, 1], [tw - 1, th - 1, 1], [0, th - 1, 1]], float) @ h.T
    quad = (quad[:, :2] / quad[:, 2:]).astype(np.float32)
    inside = np.zeros(grey.shape, np.uint8)
    cv2.fillConvexPoly(inside, np.round(quad).astype(np.int32), 1)
    interior = cv2.erode(inside, np.ones((15, 15), np.uint8)).astype(bool)  # blur reach + 2 px
    assert interior.mean() > 0.1
    np.testing.assert_array_equal(alone[interior], full_grey[interior])
    whole_depth = alone_depth.frame()
    np.testing.assert_array_equal(whole_depth[interior], full_depth[interior])
    x0, y0, x1, y1 = alone_depth.view
    box = np.zeros(grey.shape, bool)
    box[y0:y1, x0:x1] = True
    fx0, fy0, fx1, fy1 = depth.view  # the full rendering's region: the margin around the box
    assert fx0 <= x0 and fy0 <= y0 and x1 <= fx1 and y1 <= fy1
    assert (x1 - x0) * (y1 - y0) < (fx1 - fx0) * (fy1 - fy0)
    assert not alone[~box].any() and np.isnan(whole_depth[~box]).all()
    if k != 1:  # (the occluder card floats in front of the target: seen beside it at an angle)
        # no wall: outside the target the region holds only noise on black, and no depth
        around = box & ~cv2.dilate(inside, np.ones((5, 5), np.uint8)).astype(bool)
        assert around.any() and np.isnan(whole_depth[around]).all()
        assert alone[around].mean() < 5.0 < full_grey[around].mean()
