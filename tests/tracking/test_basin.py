"""The convergence basin for large initial errors (Baker-Matthews, sigma = 15-20 px) on real photos:
the translation-search retry of the ZNCC aligner converges more often than the plain pyramid."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.tracking.test_alignment_real import _bm_trials, _corner_rms, _gray, _rect
from vscli.tracking.config import TrackConfig
from vscli.tracking.zncc_ic import TemplateAligner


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
        # measured: graffiti 35 -> 39 of 40, boat 36 -> 38 of 40
        ("hpatches/v_graffiti/1.png", 300.0, 250.0, 20.0, 38),
        ("homography-pairs/boatA.png", 320.0, 260.0, 20.0, 37),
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
