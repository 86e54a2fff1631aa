"""The synthetic target: the shipped photograph, templates of any polygon, default features."""

from __future__ import annotations

from importlib import resources

import cv2
import numpy as np
import pytest

from vscli.errors import TargetError
from vscli.scene.config import TargetConfig
from vscli.scene.target import build_target, default_features, target_points_object

from .conftest import DATA, need


def _inside(poly: np.ndarray, pts: np.ndarray) -> bool:
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    return all(cv2.pointPolygonTest(contour, (float(u), float(v)), False) >= 0 for u, v in pts)


def test_builtin_texture_is_a_small_real_photograph() -> None:
    blob = (resources.files("vscli.scene") / "data" / "graffiti.png").read_bytes()
    assert len(blob) <= 300_000
    target = build_target(TargetConfig())
    assert target.image.shape == (320, 400, 3)
    assert target.image.std() > 40  # textured, not flat
    assert target.size_m == pytest.approx((0.20, 0.16))
    assert _inside(target.template_px, target.features_px)


def test_default_features_are_well_spread_inside_a_concave_template() -> None:
    # an L-shaped (concave) template: no feature may fall in the missing corner
    poly = np.array([[20, 20], [380, 20], [380, 140], [200, 140], [200, 300], [20, 300]], float)
    feats = default_features(poly, 8)
    assert feats.shape == (8, 2)
    assert _inside(poly, feats)
    assert not np.any((feats[:, 0] > 200) & (feats[:, 1] > 140))
    gaps = np.linalg.norm(feats[:, None] - feats[None], axis=2) + np.eye(8) * 1e9
    assert gaps.min() > 50  # spread over the template, not clustered


def test_triangle_template_and_given_features_are_kept() -> None:
    cfg = TargetConfig(template=[(50, 50), (350, 60), (200, 300)], features=[(200, 100), (180, 200)])
    target = build_target(cfg)
    np.testing.assert_allclose(target.features_px, [[200, 100], [180, 200]])
    assert len(target.template_px) == 3


@pytest.mark.parametrize(
    ("cfg", "message"),
    [
        (TargetConfig(template=[(0, 0), (500, 0), (0, 100)]), "target.template"),
        (TargetConfig(template=[(0, 0), (100, 0), (0, 100)], features=[(90, 90)]), "target.features"),
        (TargetConfig(template=[(0, 0), (100, 0), (200, 0)]), "target.template"),
    ],
)
def test_bad_templates_and_features_name_the_field(cfg: TargetConfig, message: str) -> None:
    with pytest.raises(TargetError, match=message):
        build_target(cfg)


def test_target_pixels_lie_on_the_object_plane_at_their_metric_place() -> None:
    target = build_target(TargetConfig(width_m=0.4))
    pts = target_points_object(target, [[200.0, 160.0], [0.0, 0.0], [400.0, 320.0]])
    np.testing.assert_allclose(pts, [[0, 0, 0], [-0.2, -0.16, 0], [0.2, 0.16, 0]], atol=1e-15)


def test_another_real_photograph_as_texture() -> None:
    path = need(DATA / "homography-pairs" / "adamA.png")
    target = build_target(TargetConfig(texture=str(path), width_m=0.3))
    h, w = target.image.shape[:2]
    assert target.size_m == pytest.approx((0.3, 0.3 * h / w))
