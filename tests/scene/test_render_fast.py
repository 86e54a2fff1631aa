"""The renderer's fast paths give what the plain OpenCV calls they replace give (up to round-off)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from vscli.scene.render import _draw_over, _wall_border, noise_texture


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drawing_over_matches_a_transparent_border_warp(seed: int) -> None:
    rng = np.random.default_rng(seed)
    tex = noise_texture(200, 160, rng)
    tex_rgba = np.asarray(cv2.cvtColor(tex, cv2.COLOR_RGB2RGBA), np.uint8)
    background = rng.integers(0, 256, (180, 230, 3), dtype=np.uint8)
    # a perspective view of the texture with every edge inside the window (blended edge pixels)
    h = np.array([[0.9, 0.1, 12.0], [-0.05, 0.85, 9.0], [2e-4, -1e-4, 1.0]]) + rng.normal(0, 0.01, (3, 3)) * [
        [1, 1, 100],
        [1, 1, 100],
        [0.01, 0.01, 0],
    ]
    expected = background.copy()
    cv2.warpPerspective(
        tex,
        h,
        (230, 180),
        dst=expected,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_TRANSPARENT,
    )
    frame = np.zeros((200, 260, 3), np.uint8)
    frame[10:190, 20:250] = background
    _draw_over(tex, tex_rgba, h, frame[10:190, 20:250])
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
