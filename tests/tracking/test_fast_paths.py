"""The tracker's per-frame fast paths equal the straightforward computations they replace
(the plain NumPy formulas, kept here or in the package as oracles), bit for bit where the fast
path claims the same arithmetic."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.tracking.features import _hypothesis_indices, map_pixels
from vscli.tracking.keypoints import Outline, _signed_area, _signed_area_xy, outline_problem


def _polygons(rng: np.random.Generator) -> list[np.ndarray]:
    """Rectangles, convex polygons of 3-12 vertices, and concave ones (a star)."""
    out = [np.array([[40.0, 32.0], [359.0, 32.0], [359.0, 287.0], [40.0, 287.0]])]
    for m in range(3, 13):
        angles = np.sort(rng.uniform(0, 2 * np.pi, m))
        out.append(np.c_[200 + 120 * np.cos(angles), 150 + 90 * np.sin(angles)])
    star = np.arange(10) * np.pi / 5
    radius = np.where(np.arange(10) % 2 == 0, 100.0, 40.0)
    out.append(np.c_[200 + radius * np.cos(star), 150 + radius * np.sin(star)])
    # convex by 1e-13 px at (1, 0): a shift of 1e4 px rounds it straight (lost convexity)
    out.append(np.array([[0.0, 0.0], [1.0, -1e-13], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]))
    out.append(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]))  # degenerate: zero area
    return out


def _homographies(rng: np.random.Generator) -> list[np.ndarray]:
    """Mild and wild homographies: every branch of the outline check is taken (flips, the line
    at infinity through the template, area ratios beyond the bounds, lost convexity, NaN)."""
    out = []
    for scale in (0.01, 0.3, 1.0, 3.0):
        for _ in range(20):
            H = np.eye(3) + scale * rng.normal(size=(3, 3)) * [[1, 1, 100], [1, 1, 100], [2e-3, 2e-3, 0.3]]
            out.append(H)
    out += [np.diag([-1.0, 1.0, 1.0]), np.diag([1e-3, 1e-3, 1.0]), np.diag([1e3, 1e3, 1.0])]
    out += [np.full((3, 3), np.nan), np.array([[1, 0, 0], [0, 1, 0], [-0.01, 0, 1.0]])]
    out += [np.array([[1.0, 0, 0], [0, 1, 1e4], [0, 0, 1]])]
    out += [np.array([[1e307, 0, 0], [0, 1e307, 0], [1e306, 1e306, 1.0]])]  # overflows to inf/NaN
    return out


def test_outline_matches_outline_problem_for_every_branch() -> None:
    rng = np.random.default_rng(3)
    seen: set[str] = set()
    for poly in _polygons(rng):
        outline = Outline(poly)
        for H in _homographies(rng):
            for bounds in ((1e-3, 1e3), (0.5, 2.0)):
                with np.errstate(all="ignore"):
                    want = outline_problem(H, poly, min_area_ratio=bounds[0], max_area_ratio=bounds[1])
                got = outline.problem(H, min_area_ratio=bounds[0], max_area_ratio=bounds[1])
                assert got == want, (poly.tolist(), H.tolist(), bounds)
                kinds = ("non-finite", "infinity", "flipped", "area changed", "convex")
                seen.add("ok" if want is None else next(k for k in kinds if k in want))
    # every kind of verdict was compared, so a check the fast path dropped would fail here
    assert seen == {"ok", "non-finite", "infinity", "flipped", "area changed", "convex"}, seen


@pytest.mark.parametrize("m", range(3, 13))
def test_signed_area_on_floats_is_numpys_to_the_bit(m: int) -> None:
    rng = np.random.default_rng(m)
    for _ in range(300):
        poly = rng.normal(size=(m, 2)) * 10.0 ** rng.integers(-2, 4, (m, 1))
        assert _signed_area_xy(poly[:, 0].tolist(), poly[:, 1].tolist()) == _signed_area(poly)


def test_map_pixels_is_the_homogeneous_product_to_the_bit() -> None:
    rng = np.random.default_rng(0)
    for n in (1, 4, 6, 500):
        px = rng.uniform(-10, 650, (n, 2))
        H = np.eye(3) + 0.1 * rng.normal(size=(3, 3)) * [[1, 1, 50], [1, 1, 50], [1e-3, 1e-3, 0.1]]
        pts = np.c_[px, np.ones(n)] @ H.T  # the straightforward formula (17)
        np.testing.assert_array_equal(map_pixels(H, px), pts[:, :2] / pts[:, 2:])


def test_ransac_samples_are_those_of_a_fresh_generator_in_any_order() -> None:
    sizes = [1006, 3, 554, 1006, 20, 554, 7, 1006]
    for seed in (0, 5, 0):
        for n in sizes:
            want = np.random.default_rng(seed).integers(0, n, size=(24, 3))
            got = _hypothesis_indices(n, seed)
            np.testing.assert_array_equal(got, want)
            assert not got.flags.writeable  # kept samples cannot be changed by a caller


@pytest.mark.parametrize(
    "polygon", [[[40, 32], [359, 32], [359, 287], [40, 287]], [[60, 40], [340, 70], [300, 280], [50, 250]]]
)
def test_aligner_warp_samples_the_template_pixels_as_the_plain_gather(polygon: list[list[float]]) -> None:
    """A template filling its grid skips the gather (the cells are all in use): the samples are
    those of warpPerspective then the template's flat indices, also for a polygon that does not."""
    import cv2

    from vscli.tracking.zncc_ic import TemplateAligner

    rng = np.random.default_rng(2)
    target = cv2.GaussianBlur(rng.integers(0, 256, (320, 400)).astype(np.uint8), (0, 0), 2.0)
    aligner = TemplateAligner(target, np.asarray(polygon, float))
    frame = cv2.GaussianBlur(rng.integers(0, 256, (200, 260)).astype(np.float32), (0, 0), 1.5)
    for level in aligner.levels:
        A = np.array([[0.6, 0.02, 0.3], [-0.01, 0.55, 0.2], [1e-3, 2e-3, 1.0]]) * [[level.scale], [1], [1]]
        cols, rows = level.grid_size
        plain = cv2.warpPerspective(
            frame,
            A @ level.norm @ level.grid,
            (cols, rows),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        ).ravel()[level.index]
        np.testing.assert_array_equal(aligner._warp(level, frame, A), plain)


def test_largest_vertex_motion_is_numpys_norm_and_max_to_the_bit() -> None:
    from vscli.tracking.tracker import _max_motion

    rng = np.random.default_rng(8)
    for _ in range(500):
        a, b = rng.normal(0, 100, (4, 2)), rng.normal(0, 100, (4, 2))
        assert _max_motion(a, b) == float(np.max(np.linalg.norm(a - b, axis=1)))
    a = np.zeros((4, 2))
    for bad in (np.nan, np.inf):
        b = np.zeros((4, 2))
        b[2, 1] = bad
        want = float(np.max(np.linalg.norm(a - b, axis=1)))
        got = _max_motion(a, b)
        assert got == want or (np.isnan(got) and np.isnan(want))
