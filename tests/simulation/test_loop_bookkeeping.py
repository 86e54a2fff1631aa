"""The loop's per-period bookkeeping on floats gives the array versions' answers."""

from __future__ import annotations

import numpy as np

from vscli.recordings.sequence import CameraIntrinsics
from vscli.simulation.loop import _all_finite, _all_in_view
from vscli.simulation.scenario import in_view

K = CameraIntrinsics(fx=600.0, fy=610.0, cx=319.5, cy=239.5, width=640, height=480)


def test_all_in_view_agrees_with_in_view() -> None:
    rng = np.random.default_rng(7)
    for _ in range(2000):
        n = int(rng.integers(1, 9))
        pts = np.c_[rng.uniform(-0.6, 0.6, (n, 2)), rng.uniform(-0.2, 1.5, n)]
        if rng.random() < 0.1:
            pts[rng.integers(n), rng.integers(3)] = rng.choice([np.nan, np.inf, 0.0, 0.05])
        assert _all_in_view(pts, K) == bool(in_view(pts, K).all())


def test_all_in_view_on_the_image_border() -> None:
    # points projecting exactly onto the first/last pixel centre are in view, just outside are not
    z = 1.0
    corner = np.array([[(0 - K.cx) * z / K.fx, (0 - K.cy) * z / K.fy, z]])
    far = np.array([[(K.width - 1 - K.cx) * z / K.fx, (K.height - 1 - K.cy) * z / K.fy, z]])
    for pts in (corner, far, corner * [1.001, 1.0, 1.0], far * [1.0, 1.001, 1.0]):
        assert _all_in_view(pts, K) == bool(in_view(pts, K).all())


def test_all_finite_matches_isfinite() -> None:
    rng = np.random.default_rng(3)
    with np.errstate(over="ignore", invalid="ignore"):  # the sums below overflow / give inf - inf
        assert _all_finite(np.array([1e308, 1e308, -5.0]))  # finite entries whose sum overflows
        assert not _all_finite(np.array([np.inf, -np.inf]))
    for bad in (np.nan, np.inf, -np.inf):
        a = rng.normal(size=(4, 3))
        a[2, 1] = bad
        assert not _all_finite(a)
    assert _all_finite(rng.normal(size=6))


def test_ideal_features_from_exact_is_measure() -> None:
    from vscli.geometry import se3_exp
    from vscli.simulation.loop import IdealFeatures, _relative

    rng = np.random.default_rng(2)
    pts = rng.uniform(-0.1, 0.1, (4, 3))
    cam = se3_exp(rng.normal(size=6), 1.0)
    obj = se3_exp(rng.normal(size=6), 1.0)
    rel = _relative(cam, obj)
    for noise in (0.0, 1e-3):
        a = IdealFeatures(pts, noise, np.random.default_rng(9)).measure(0, 0.0, cam, obj, np.zeros(6))
        b = IdealFeatures(pts, noise, np.random.default_rng(9)).from_exact(pts @ rel[:3, :3].T + rel[:3, 3])
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1] == ""
