"""The convergence basin for large initial errors (Baker-Matthews, sigma = 15-20 px) on real photos:
the retries of the ZNCC aligner (translation search at the coarsest level, from the start and from
the similarity closest to it) converge more often than the plain pyramid, and never lose a trial
the plain pyramid solves, also under a strongly projective true warp."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.tracking.test_alignment_real import _bm_trials, _corner_rms, _gray, _rect
from vscli.tracking.config import TrackConfig
from vscli.tracking.features import map_pixels
from vscli.tracking.zncc_ic import TemplateAligner

NEED_PERSPECTIVE = 28  # measured: 23 of 30 without the retries, 30 with


def _aligner(image: np.ndarray, poly: np.ndarray, search: bool) -> TemplateAligner:
    cfg = TrackConfig()
    return TemplateAligner(
        image,
        poly,
        search_below_zncc=cfg.search_below_zncc if search else 0.0,
        search_radius_px=cfg.search_radius_px,
    )


@pytest.mark.parametrize(
    ("name", "u0", "v0", "sigma", "need"),
    [
        # measured without -> with the retries: graffiti 36 -> 40 of 40 (sigma 15), 35 -> 40
        # (sigma 20); boat 35 -> 40, 36 -> 40
        ("hpatches/v_graffiti/1.png", 300.0, 250.0, 15.0, 39),
        ("hpatches/v_graffiti/1.png", 300.0, 250.0, 20.0, 39),
        ("homography-pairs/boatA.png", 320.0, 260.0, 20.0, 39),
    ],
)
def test_translation_search_widens_the_basin_on_real_photos(
    shared_data: Path, name: str, u0: float, v0: float, sigma: float, need: int
) -> None:
    image = _gray(shared_data / name)
    poly = _rect(u0, v0)
    trials = list(_bm_trials(image, poly, sigma, 40, seed=100 + int(sigma)))
    errors = {}
    for search in (False, True):
        aligner = _aligner(image, poly, search)
        errors[search] = np.array([_corner_rms(aligner.align(f, H0).H, Ht, poly) for f, H0, Ht in trials])
    plain, searched = errors[False] < 1.0, errors[True] < 1.0
    assert searched.sum() >= need, f"{searched.sum()}/40 converged with the search"
    assert searched.sum() >= plain.sum()
    # the retry keeps the better fit: a trial the plain pyramid solved is never lost
    assert np.all(searched[plain])
    # and the converged trials stay as accurate
    assert np.median(errors[True][searched]) < 0.05


def test_retries_keep_every_plain_success_under_a_strong_perspective(shared_data: Path) -> None:
    """A frame seen under a strong perspective (the similarity start is far from the truth there):
    the retries cost time at most, never a converged trial nor accuracy."""
    image = _gray(shared_data / "hpatches/v_graffiti/1.png")
    poly = _rect(300.0, 250.0)
    h, w = image.shape
    H_true = np.array([[0.9, 0.15, 40.0], [-0.05, 1.05, 10.0], [3e-4, 2e-4, 1.0]])
    frame = cv2.warpPerspective(image, H_true, (w, h), flags=cv2.INTER_LINEAR)
    corners = map_pixels(H_true, poly)
    rng = np.random.default_rng(7)
    starts = [
        cv2.getPerspectiveTransform(
            poly.astype(np.float32), (corners + rng.normal(0.0, 15.0, corners.shape)).astype(np.float32)
        )
        for _ in range(30)
    ]
    errors = {}
    for search in (False, True):
        aligner = _aligner(image, poly, search)
        errors[search] = np.array([_corner_rms(aligner.align(frame, H0).H, H_true, poly) for H0 in starts])
    plain, searched = errors[False] < 1.0, errors[True] < 1.0
    assert np.all(searched[plain])
    assert searched.sum() >= NEED_PERSPECTIVE, f"{searched.sum()}/30 (plain {plain.sum()})"
    assert np.median(errors[True][searched]) < 0.05
