"""Bad input is refused with one clear line naming what is wrong."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vscli.errors import TargetError, TrackingError
from vscli.recordings.sequence import CameraIntrinsics, Frame, Target
from vscli.tracking.config import TrackConfig
from vscli.tracking.keypoints import initial_homography
from vscli.tracking.tracker import Tracker, check_target
from vscli.tracking.zncc_ic import polygon_mask

K = CameraIntrinsics.d435i()
QUAD = np.array([[60.0, 50.0], [300.0, 50.0], [300.0, 230.0], [60.0, 230.0]])


@pytest.fixture(scope="module")
def photo(shared_data: Path) -> np.ndarray:
    bgr = cv2.imread(str(shared_data / "hpatches/v_graffiti/1.png"))
    return cv2.cvtColor(cv2.resize(bgr, (400, 320), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)


def _target(image: np.ndarray, template=QUAD, features=None) -> Target:
    feats = np.array([[100.0, 100.0], [250.0, 200.0]]) if features is None else np.asarray(features, float)
    return Target(image=image, template_px=np.asarray(template, float), features_px=feats)


def test_good_target_is_accepted(photo: np.ndarray) -> None:
    check_target(_target(photo))
    Tracker(_target(photo), K)


def test_textureless_target_is_refused(photo: np.ndarray) -> None:
    flat = np.full_like(photo, 128)
    with pytest.raises(TargetError, match="no texture"):
        Tracker(_target(flat), K)


def test_template_outside_the_image_is_refused(photo: np.ndarray) -> None:
    outside = QUAD + np.array([250.0, 0.0])
    with pytest.raises(TargetError, match=r"template: expected vertices inside the 400x320"):
        check_target(_target(photo, outside, [[350.0, 100.0]]))


@pytest.mark.parametrize(
    "polygon",
    [
        [[10.0, 10.0], [200.0, 10.0], [390.0, 10.0]],  # collinear
        [[10.0, 10.0], [12.0, 10.0], [12.0, 12.0], [10.0, 12.0]],  # a few pixels
        [[10.0, 10.0], [200.0, 10.0]],  # not a polygon
    ],
)
def test_degenerate_template_is_refused(photo: np.ndarray, polygon) -> None:
    with pytest.raises(TargetError, match="template"):
        check_target(_target(photo, polygon, []))


def test_features_outside_the_template_are_named(photo: np.ndarray) -> None:
    with pytest.raises(TargetError, match=r"features\[1\]: expected a pixel inside the template"):
        check_target(_target(photo, QUAD, [[100.0, 100.0], [350.0, 300.0]]))


def test_missing_target_image_is_refused(tmp_path: Path) -> None:
    from vscli.recordings import load_target

    (tmp_path / "target.yaml").write_text("image: missing.png\ntemplate: [[0, 0], [10, 0], [10, 10]]\n")
    with pytest.raises(TargetError, match=r"missing\.png"):
        load_target(tmp_path / "target.yaml")


def test_initial_homography_on_a_frame_without_the_target(photo: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, size=(480, 640), dtype=np.uint8)
    gray = cv2.cvtColor(photo, cv2.COLOR_RGB2GRAY)
    with pytest.raises(TrackingError, match=r"keypoint initialisation: too few .*got \d+, need 12"):
        initial_homography(gray, noise, polygon_mask(QUAD, gray.shape), TrackConfig())


def test_frame_without_the_target_is_lost_not_guessed(photo: np.ndarray) -> None:
    tracker = Tracker(_target(photo), K)
    blank = Frame(stamp_ns=0, rgb=np.full((480, 640, 3), 90, np.uint8), depth_m=None)
    tr = tracker.step(blank)
    assert not tr.ok and np.isnan(tr.H).all() and np.isnan(tr.pixels).all()
    assert "keypoint initialisation" in tr.message
