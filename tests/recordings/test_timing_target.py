"""Stamps, association and the target description."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vscli.recordings import (
    Target,
    associate,
    default_features,
    format_stamp,
    load_target,
    parse_stamp,
    write_target,
)

from .conftest import GRAFFITI, need


@given(st.integers(min_value=0, max_value=4_000_000_000_000_000_000))
def test_stamp_text_round_trips_exactly(ns: int) -> None:
    assert parse_stamp(format_stamp(ns)) == ns


def test_parse_stamp_has_no_float_error() -> None:
    assert parse_stamp("1305031102.175304") == 1_305_031_102_175_304_000
    assert parse_stamp("1341841278.8427") == 1_341_841_278_842_700_000
    assert float("1305031102.175304") * 1e9 != 1_305_031_102_175_304_000  # what a float would give


def brute_force(a: np.ndarray, b: np.ndarray, tol: int) -> tuple[list[int], list[int]]:
    """TUM associate.py: all pairs within tol, taken by increasing |dt|, each used once."""
    pairs = sorted(
        (abs(int(x) - int(y)), i, j)
        for i, x in enumerate(a)
        for j, y in enumerate(b)
        if abs(int(x) - int(y)) <= tol
    )
    used_a: set[int] = set()
    used_b: set[int] = set()
    out = []
    for _, i, j in pairs:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            out.append((i, j))
    out.sort()
    return [i for i, _ in out], [j for _, j in out]


def test_association_matches_brute_force() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        a = np.sort(rng.choice(10**9, 40, replace=False)).astype(np.int64)
        b = np.sort(rng.choice(10**9, 35, replace=False)).astype(np.int64)
        tol = int(rng.integers(1, 5 * 10**7))
        ia, ib, unmatched = associate(a, b, tol)
        ea, eb = brute_force(a, b, tol)
        assert ia.tolist() == ea and ib.tolist() == eb
        assert sorted(set(range(len(a))) - set(ea)) == unmatched.tolist()


def test_association_tolerance_and_unmatched() -> None:
    rgb = np.array([0, 33, 66, 100, 133], dtype=np.int64) * 1_000_000
    depth = np.array([1, 40, 95, 180], dtype=np.int64) * 1_000_000  # 66 ms has no depth within 20 ms
    ia, ib, unmatched = associate(rgb, depth, 20_000_000)
    assert ia.tolist() == [0, 1, 3] and ib.tolist() == [0, 1, 2]
    assert unmatched.tolist() == [2, 4]
    # one-to-one: two colour frames near one depth image get only one match
    ia, ib, unmatched = associate(np.array([0, 10]), np.array([6]), 20)
    assert ia.tolist() == [1] and ib.tolist() == [0] and unmatched.tolist() == [0]


def test_default_features_inside_and_spread() -> None:
    square = np.array([[10.0, 10.0], [110.0, 10.0], [110.0, 90.0], [10.0, 90.0]])
    feats = default_features(square)
    assert feats.shape == (9, 2)
    contour = square.astype(np.float32).reshape(-1, 1, 2)
    assert all(cv2.pointPolygonTest(contour, (float(u), float(v)), True) >= 8.0 for u, v in feats)
    d = np.linalg.norm(feats[:, None] - feats[None], axis=2) + np.eye(len(feats)) * 1e9
    assert d.min() > 25.0  # well spread: no two closer than a quarter of the side
    # a non-convex template (two triangles touching at a vertex, as in the paper)
    bowtie = np.array([[0.0, 0.0], [100.0, 100.0], [100.0, 0.0], [0.0, 100.0]])
    feats = default_features(bowtie)
    contour = bowtie.astype(np.float32).reshape(-1, 1, 2)
    assert all(cv2.pointPolygonTest(contour, (float(u), float(v)), False) > 0 for u, v in feats)


def test_target_round_trip_and_default_features(tmp_path: Path) -> None:
    image = cv2.cvtColor(cv2.imread(str(need(GRAFFITI))), cv2.COLOR_BGR2RGB)[:200, :300].copy()
    target = Target(
        image=image,
        template_px=np.array([[20.0, 30.0], [280.0, 25.0], [270.0, 180.0], [30.0, 170.0]]),
        features_px=np.array([[100.0, 100.0]]),
    )
    path = write_target(target, tmp_path)
    back = load_target(path)
    np.testing.assert_array_equal(back.image, image)
    np.testing.assert_array_equal(back.features_px, [[100.0, 100.0]])
    text = path.read_text()
    path.write_text(text[: text.index("features:")])  # no features: the default set
    back = load_target(tmp_path)  # the folder works too
    np.testing.assert_allclose(back.features_px, default_features(target.template_px))
