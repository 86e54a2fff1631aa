"""Keypoint initialisation of the homography (the paper's H_0) and re-initialisation after a loss.

Keypoints (OpenCV SIFT or ORB) detected inside the template on the target image are matched to
the frame's with Lowe's ratio test; a robust homography (OpenCV USAC/RANSAC) is accepted only with
enough inliers and a plausible, non-flipped template outline.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.errors import TargetError, TrackingError
from vscli.tracking.config import KeypointConfig, TrackConfig

__all__ = ["KeypointMatcher", "Outline", "initial_homography", "keypoint_support", "outline_problem"]

FloatArray = NDArray[np.float64]

_METHODS = {
    "usac-magsac": cv2.USAC_MAGSAC,
    "usac-default": cv2.USAC_DEFAULT,
    "ransac": cv2.RANSAC,
    "lmeds": cv2.LMEDS,
}


def _gray_u8(image: NDArray[Any]) -> NDArray[np.uint8]:
    if image.ndim == 3:
        image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY)
    if image.dtype != np.uint8:
        image = np.clip(image, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(image)


def _signed_area(poly: FloatArray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def outline_problem(
    H: FloatArray, polygon_px: FloatArray, *, min_area_ratio: float = 1e-3, max_area_ratio: float = 1e3
) -> str | None:
    """Why the template outline ``polygon_px`` (M, 2) mapped by ``H`` (3, 3) is implausible, or None.

    Implausible: non-finite, a vertex behind the camera side of the homography (w <= 0, the
    line at infinity crosses the template), orientation flipped, a convex template turned
    non-convex, or the area changed by more than the given ratios. (:class:`Outline` is the same
    check prepared once per polygon, for every frame.)
    """
    if not np.all(np.isfinite(H)):
        return "non-finite homography"
    pts = np.c_[polygon_px, np.ones(len(polygon_px))] @ H.T
    if np.any(pts[:, 2] <= 1e-9 * np.max(np.abs(pts[:, 2]))) or np.any(pts[:, 2] <= 0):
        return "the template crosses the homography's line at infinity"
    mapped = pts[:, :2] / pts[:, 2:]
    a0 = _signed_area(polygon_px)
    a1 = _signed_area(mapped)
    if a0 * a1 <= 0:
        return "the template outline is flipped"
    ratio = a1 / a0
    if not (min_area_ratio <= ratio <= max_area_ratio):
        return f"the template area changed by a factor {ratio:.3g}"
    if len(polygon_px) >= 4 and _is_convex(polygon_px) and not _is_convex(mapped):
        return "the template outline is no longer convex"
    return None


def _is_convex(poly: FloatArray) -> bool:
    d = np.roll(poly, -1, axis=0) - poly
    cross = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    return bool(np.all(cross > 0) or np.all(cross < 0))


def _signed_area_xy(x: list[float], y: list[float]) -> float:
    """:func:`_signed_area` of the vertices (x, y) on Python floats: the same products and, for
    fewer than 8 vertices, the same left-to-right sum as NumPy's (its pairwise sum starts at 8)."""
    m = len(x)
    terms = [x[i] * y[(i + 1) % m] - x[(i + 1) % m] * y[i] for i in range(m)]
    if m >= 8:
        return 0.5 * float(np.sum(np.array(terms)))
    total = 0.0
    for term in terms:
        total += term
    return 0.5 * total


def _is_convex_xy(x: list[float], y: list[float]) -> bool:
    """:func:`_is_convex` of the vertices (x, y) on Python floats (the same arithmetic)."""
    m = len(x)
    dx = [x[(i + 1) % m] - x[i] for i in range(m)]
    dy = [y[(i + 1) % m] - y[i] for i in range(m)]
    cross = [dx[i] * dy[(i + 1) % m] - dy[i] * dx[(i + 1) % m] for i in range(m)]
    return all(c > 0 for c in cross) or all(c < 0 for c in cross)


class Outline:
    """The template polygon (M, 2) prepared once for :meth:`problem` (:func:`outline_problem` of
    every frame's homography: a vertex list, its area and convexity computed once)."""

    def __init__(self, polygon_px: FloatArray) -> None:
        poly = np.asarray(polygon_px, dtype=np.float64).reshape(-1, 2)
        self.polygon_px = poly
        self._homogeneous = np.c_[poly, np.ones(len(poly))]
        x, y = poly[:, 0].tolist(), poly[:, 1].tolist()
        self._area = _signed_area_xy(x, y)
        self._convex = len(poly) >= 4 and _is_convex_xy(x, y)

    def problem(
        self, H: FloatArray, *, min_area_ratio: float = 1e-3, max_area_ratio: float = 1e3
    ) -> str | None:
        """:func:`outline_problem` of ``H`` (3, 3) for this polygon: the same checks and messages
        on Python floats (one product for the mapping, no per-vertex NumPy calls)."""
        H = np.asarray(H, dtype=np.float64)
        if not np.isfinite(H).all():
            return "non-finite homography"
        if self._area == 0.0:  # a degenerate polygon: NumPy's division by zero, as the reference
            return outline_problem(
                H, self.polygon_px, min_area_ratio=min_area_ratio, max_area_ratio=max_area_ratio
            )
        with np.errstate(over="ignore", invalid="ignore"):
            pts = (self._homogeneous @ H.T).tolist()
        w = [p[2] for p in pts]
        # np.max propagates NaN (an overflowing H), Python's max would not
        w_max = math.nan if any(map(math.isnan, w)) else max(abs(v) for v in w)
        if any(v <= 1e-9 * w_max for v in w) or any(v <= 0 for v in w):
            return "the template crosses the homography's line at infinity"
        x = [p[0] / p[2] for p in pts]
        y = [p[1] / p[2] for p in pts]
        a0 = self._area
        a1 = _signed_area_xy(x, y)
        if a0 * a1 <= 0:
            return "the template outline is flipped"
        ratio = a1 / a0
        if not (min_area_ratio <= ratio <= max_area_ratio):
            return f"the template area changed by a factor {ratio:.3g}"
        if self._convex and not _is_convex_xy(x, y):
            return "the template outline is no longer convex"
        return None


class KeypointMatcher:
    """Keypoints of the target template, detected once, matched against frames.

    ``target_image``: (H, W) or (H, W, 3) RGB uint8; ``template_mask``: (H, W) bool, the pixels of
    the template. Raises TargetError when the template has too few keypoints (no texture).
    """

    def __init__(
        self,
        target_image: NDArray[Any],
        template_mask: NDArray[np.bool_],
        config: KeypointConfig | None = None,
        polygon_px: FloatArray | None = None,
    ) -> None:
        self.config = config or KeypointConfig()
        self.polygon_px = polygon_px
        self.frames_matched = 0  # calls of match_points: the frames searched for keypoints
        gray = _gray_u8(np.asarray(target_image))
        self._detector = self._make_detector()
        mask = np.asarray(template_mask, dtype=np.uint8) * 255
        kps, desc = self._detector.detectAndCompute(gray, mask)
        self.target_points = np.array([k.pt for k in kps], dtype=np.float32).reshape(-1, 2)
        self.target_descriptors = desc
        if desc is None or len(kps) < self.config.min_inliers:
            raise TargetError(
                f"target image: the template has too little texture for keypoint initialisation: "
                f"{len(kps)} {self.config.detector} keypoints, need at least {self.config.min_inliers}"
            )
        norm = cv2.NORM_L2 if self.config.detector == "sift" else cv2.NORM_HAMMING
        self._matcher = cv2.BFMatcher(norm)

    def _make_detector(self) -> Any:
        if self.config.detector == "sift":
            return cv2.SIFT_create(nfeatures=self.config.max_features)  # type: ignore[attr-defined]
        return cv2.ORB_create(nfeatures=self.config.max_features)  # type: ignore[attr-defined]

    def match(self, frame_image: NDArray[Any]) -> tuple[FloatArray, int]:
        """Homography (3, 3) target px -> frame px and its inlier count, from ``frame_image``
        (H, W) grey or (H, W, 3) RGB. Raises TrackingError when it cannot be found."""
        H, inliers, _, _ = self.match_points(frame_image)
        return H, inliers

    def match_points(self, frame_image: NDArray[Any]) -> tuple[FloatArray, int, FloatArray, FloatArray]:
        """As :meth:`match`, plus every ratio-test match: target px (m, 2) and frame px (m, 2),
        with which a fit can be checked independently of RANSAC (:func:`keypoint_support`)."""
        cfg = self.config
        self.frames_matched += 1
        gray = _gray_u8(np.asarray(frame_image))
        kps, desc = self._detector.detectAndCompute(gray, None)
        if desc is None or len(kps) < cfg.min_inliers:
            raise TrackingError(
                "keypoint initialisation: too few keypoints in the frame: "
                f"got {len(kps)}, need {cfg.min_inliers}"
            )
        pairs = self._matcher.knnMatch(self.target_descriptors, desc, k=2)
        good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < cfg.ratio * m[1].distance]
        if len(good) < cfg.min_inliers:
            raise TrackingError(
                f"keypoint initialisation: too few matches after the ratio test {cfg.ratio}: "
                f"got {len(good)}, need {cfg.min_inliers}"
            )
        src = self.target_points[[m.queryIdx for m in good]]
        dst = np.array([kps[m.trainIdx].pt for m in good], dtype=np.float32)
        H, inl = cv2.findHomography(
            src, dst, _METHODS[cfg.ransac], cfg.ransac_threshold_px, maxIters=5000, confidence=0.999
        )
        inliers = int(inl.sum()) if inl is not None else 0
        if H is None or inliers < cfg.min_inliers:
            raise TrackingError(
                f"keypoint initialisation: too few inliers: got {inliers}, need {cfg.min_inliers}"
            )
        H = H / H[2, 2]
        if self.polygon_px is not None:
            problem = outline_problem(H, self.polygon_px)
            if problem is not None:
                raise TrackingError(f"keypoint initialisation: implausible homography: {problem}")
        return H.astype(np.float64), inliers, src.astype(np.float64), dst.astype(np.float64)


def keypoint_support(H: FloatArray, src: FloatArray, dst: FloatArray, tolerance_px: float) -> int:
    """How many keypoint matches (target px ``src`` (m, 2) -> frame px ``dst`` (m, 2)) the
    homography ``H`` (3, 3) maps within ``tolerance_px``: independent evidence for a fit."""
    if len(src) == 0 or not np.all(np.isfinite(H)):
        return 0
    pts = np.c_[src, np.ones(len(src))] @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = pts[:, :2] / pts[:, 2:]
    d = np.linalg.norm(uv - dst, axis=1)
    return int(np.sum((pts[:, 2] > 0) & (d <= tolerance_px)))


def initial_homography(
    target_gray: NDArray[Any],
    frame_gray: NDArray[Any],
    template_mask: NDArray[np.bool_],
    config: TrackConfig | KeypointConfig | None = None,
) -> FloatArray:
    """H_0 (3, 3), target px -> frame px (h22 = 1), from keypoints inside ``template_mask`` (H, W)
    bool of the target image. Raises TrackingError (e.g. "too few inliers: got k, need m")."""
    kcfg = config.keypoints if isinstance(config, TrackConfig) else config
    mask = np.asarray(template_mask, dtype=bool)
    ys, xs = np.nonzero(mask)
    poly = None
    if len(xs):
        poly = np.array(
            [[xs.min(), ys.min()], [xs.max(), ys.min()], [xs.max(), ys.max()], [xs.min(), ys.max()]], float
        )
    try:
        matcher = KeypointMatcher(target_gray, mask, kcfg, poly)
    except TargetError as err:
        raise TrackingError(str(err)) from err
    return matcher.match(frame_gray)[0]
