"""The stateful tracker: keypoint initialisation, template tracking (18), loss detection,
automatic re-initialisation and 3D features (17), one frame at a time."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.errors import TargetError, TrackingError
from vscli.recordings.sequence import CameraIntrinsics, Frame, Target
from vscli.tracking.config import TrackConfig
from vscli.tracking.ecc import EccAligner
from vscli.tracking.features import lift_features, map_pixels
from vscli.tracking.keypoints import KeypointMatcher, outline_problem
from vscli.tracking.zncc_ic import (
    AlignResult,
    TemplateAligner,
    polygon_mask,
    single_thread_blas,
    start_level,
)

__all__ = ["FrameTrack", "Tracker", "check_target"]

FloatArray = NDArray[np.float64]

_MIN_TEMPLATE_AREA_PX = 100.0
_MIN_TEXTURE_STD = 2.0


@dataclass(frozen=True)
class FrameTrack:
    """Tracking result of one frame.

    ``H`` (3, 3): target-image pixels -> frame pixels, h22 = 1, all NaN when lost; ``ok``: tracked;
    ``zncc``: final score (NaN when lost before alignment); ``iterations``: alignment iterations;
    ``time_ms``: wall time of :meth:`Tracker.step`; ``reinitialised``: the pose came from keypoints
    after a loss; ``pixels`` (n, 2) current feature pixels (17); ``points`` (n, 3) 3D features in
    the camera frame, m, NaN where invalid; ``valid`` (n,) bool.
    """

    stamp_ns: int
    H: FloatArray
    ok: bool
    zncc: float
    iterations: int
    time_ms: float
    reinitialised: bool
    pixels: FloatArray
    points: FloatArray
    valid: NDArray[np.bool_]
    message: str = ""


def _gray(image: NDArray[Any]) -> NDArray[Any]:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image


def template_aligner(gray: NDArray[Any], polygon: NDArray[np.float64], cfg: TrackConfig) -> TemplateAligner:
    """The ZNCC (``zncc-ic``) or SSD (``ssd-ic``) inverse-compositional aligner ``cfg`` describes,
    for the grey target image (H, W) and the template polygon (M, 2) in target pixels."""
    return TemplateAligner(
        gray,
        polygon,
        residual="ssd" if cfg.method == "ssd-ic" else "zncc",
        levels=cfg.pyramid_levels,
        sampling=cfg.sampling,
        blur_sigma_px=cfg.blur_sigma_px,
        min_level_size_px=cfg.min_level_size_px,
        damping=cfg.damping,
        tolerance_px=cfg.tolerance_px,
        max_iterations=cfg.max_iterations,
        robust=cfg.robust,
        robust_below_zncc=cfg.robust_below_zncc,
        search_below_zncc=cfg.search_below_zncc,
        search_radius_px=cfg.search_radius_px,
    )


class _Aligner(Protocol):
    def align(self, frame_gray: NDArray[np.generic], H_init: FloatArray) -> AlignResult: ...


def check_target(target: Target) -> None:
    """Raise TargetError when the target cannot be tracked: missing image, a template polygon
    that is degenerate or outside the image, features outside the template, no texture."""
    where = str(target.source) if target.source is not None else "target"
    image = np.asarray(target.image)
    if image.ndim not in (2, 3) or image.size == 0:
        raise TargetError(f"{where}: image: expected an (H, W, 3) RGB image")
    h, w = image.shape[:2]
    poly = np.asarray(target.template_px, dtype=float)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3 or not np.all(np.isfinite(poly)):
        raise TargetError(f"{where}: template: expected a polygon of at least 3 finite [u, v] vertices")
    if np.any(poly < -0.5) or np.any(poly[:, 0] > w - 0.5) or np.any(poly[:, 1] > h - 0.5):
        raise TargetError(f"{where}: template: expected vertices inside the {w}x{h} target image")
    area = abs(float(cv2.contourArea(poly.astype(np.float32))))
    if area < _MIN_TEMPLATE_AREA_PX:
        raise TargetError(
            f"{where}: template: the polygon is degenerate "
            f"(area {area:.1f} px², need >= {_MIN_TEMPLATE_AREA_PX:.0f})"
        )
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    for i, (u, v) in enumerate(np.asarray(target.features_px, float).reshape(-1, 2)):
        if (
            not (np.isfinite(u) and np.isfinite(v))
            or cv2.pointPolygonTest(contour, (float(u), float(v)), False) < 0
        ):
            raise TargetError(f"{where}: features[{i}]: expected a pixel inside the template, got [{u}, {v}]")
    gray = _gray(image)
    mask = polygon_mask(poly, (h, w))
    std = float(np.std(gray[mask])) if mask.any() else 0.0
    if std < _MIN_TEXTURE_STD:
        raise TargetError(
            f"{where}: image: the template has no texture "
            f"(grey-level std {std:.2f}, need >= {_MIN_TEXTURE_STD})"
        )


class Tracker:
    """Tracks ``target`` frame by frame with ``config.method``; loss is detected and reported
    (ok = False, H NaN), then the tracker re-initialises through keypoints on later frames."""

    def __init__(
        self, target: Target, intrinsics: CameraIntrinsics, config: TrackConfig | None = None
    ) -> None:
        self.config = config or TrackConfig()
        check_target(target)
        self.target = target
        self.intrinsics = intrinsics
        cfg = self.config
        self.polygon = np.asarray(target.template_px, dtype=float)
        self.features = np.asarray(target.features_px, dtype=float).reshape(-1, 2)
        image = np.asarray(target.image)
        gray = _gray(image)
        self._mask = polygon_mask(self.polygon, gray.shape[:2])
        self.matcher = KeypointMatcher(gray, self._mask, cfg.keypoints, self.polygon)
        self.aligner: _Aligner | None = None
        if cfg.method in ("zncc-ic", "ssd-ic"):
            self.aligner = template_aligner(gray, self.polygon, cfg)
        elif cfg.method == "ecc":
            self.aligner = EccAligner(
                gray, self.polygon, iterations=cfg.ecc_iterations, epsilon=cfg.ecc_epsilon
            )
        # fixed sample of template pixels to measure how much of the template is in view
        ys, xs = np.nonzero(self._mask)
        step = max(1, len(xs) // 500)
        self._samples = np.c_[xs[::step], ys[::step]].astype(float)
        self._gray_target = gray
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next frame is initialised through keypoints."""
        self.H: FloatArray | None = None
        self._H_prev: FloatArray | None = None
        self._ever_tracked = False
        self._lost_frames = 0
        self.last_error = ""

    @property
    def tracking(self) -> bool:
        """True while the template is tracked."""
        return self.H is not None

    # ------------------------------------------------------------------------------------------
    def visible_fraction(self, H: FloatArray) -> float:
        """Fraction of the template's pixels that ``H`` maps inside the image."""
        uv = map_pixels(H, self._samples)
        K = self.intrinsics
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= K.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= K.height - 1)
        return float(np.mean(inside))

    def _problem(self, H: FloatArray, zncc: float, visible: float | None) -> str | None:
        cfg = self.config
        problem = outline_problem(
            H, self.polygon, min_area_ratio=cfg.min_area_ratio, max_area_ratio=cfg.max_area_ratio
        )
        if problem is not None:
            return problem
        vis = self.visible_fraction(H) if visible is None else visible
        if vis < cfg.min_visible_fraction:
            return f"only {100 * vis:.0f}% of the template in view"
        if cfg.method != "keypoints" and not zncc >= cfg.zncc_min:
            return f"ZNCC {zncc:.3f} below zncc_min {cfg.zncc_min}"
        return None

    def _start_level(self, pred: FloatArray) -> int | None:
        """Pyramid level to start from for the predicted motion (None = all levels)."""
        if not isinstance(self.aligner, TemplateAligner) or self.H is None or not self.config.adaptive_levels:
            return None
        moved = map_pixels(pred, self.polygon) - map_pixels(self.H, self.polygon)
        return start_level(float(np.max(np.linalg.norm(moved, axis=1))), self.aligner.n_levels)

    def _refine(
        self, gray: NDArray[Any], H0: FloatArray, start_level: int | None = None
    ) -> tuple[FloatArray, float, int, str | None]:
        """Align from H0 and check the result: (H, zncc, iterations, problem or None)."""
        if self.aligner is None:
            return H0, float("nan"), 0, self._problem(H0, float("nan"), None)
        if isinstance(self.aligner, TemplateAligner):
            res = self.aligner.align(gray, H0, start_level=start_level)
        else:
            res = self.aligner.align(gray, H0)
        visible = res.visible_fraction if isinstance(self.aligner, TemplateAligner) else None
        return res.H, res.zncc, res.iterations, self._problem(res.H, res.zncc, visible)

    def _initialise(self, gray: NDArray[Any]) -> tuple[FloatArray, float, int, str | None]:
        try:
            H0, _ = self.matcher.match(_gray(gray))
        except TrackingError as err:
            return np.full((3, 3), np.nan), float("nan"), 0, str(err)
        if self.config.method == "keypoints" or not self.config.keypoints.refine:
            return H0, float("nan"), 0, self._problem(H0, float("nan"), None)
        return self._refine(gray, H0)

    def step(self, frame: Frame) -> FrameTrack:
        """Track the template in ``frame``; returns the homography, score, 3D features."""
        start = time.perf_counter()
        with single_thread_blas():
            return self._step(frame, start)

    def _step(self, frame: Frame, started: float) -> FrameTrack:
        cfg = self.config
        rgb = np.asarray(frame.rgb)
        # the template aligners convert only the region they read; keypoints and ECC need it all
        gray = rgb if isinstance(self.aligner, TemplateAligner) else _gray(rgb)
        reinit = False
        problem: str | None
        if cfg.method == "keypoints":
            H, zncc, its, problem = self._initialise(gray)
        elif self.H is not None:
            pred = self.H
            if cfg.motion_model == "constant-velocity" and self._H_prev is not None:
                pred = self.H @ np.linalg.solve(self._H_prev, self.H)
                pred = pred / pred[2, 2]
            first_level = self._start_level(pred)
            H, zncc, its, problem = self._refine(gray, pred, first_level)
            # fall back to the whole pyramid, then to the last estimate, before declaring a loss
            retries = [(pred, None)] if first_level is not None else []
            if pred is not self.H:
                retries.append((self.H, None))
            for H_start, level in retries:
                if problem is None:
                    break
                H2, zncc2, its2, problem2 = self._refine(gray, H_start, level)
                its += its2
                if problem2 is None:
                    H, zncc, problem = H2, zncc2, None
        else:
            attempt = not self._ever_tracked or (
                cfg.reinit == "auto" and self._lost_frames % cfg.reinit_interval == 0
            )
            if attempt:
                H, zncc, its, problem = self._initialise(gray)
                reinit = self._ever_tracked and problem is None
            else:
                H, zncc, its, problem = np.full((3, 3), np.nan), float("nan"), 0, "lost"
        ok = problem is None
        if ok:
            self._H_prev = self.H if (self.H is not None and not reinit) else None
            self.H = H
            self._ever_tracked = True
            self._lost_frames = 0
            self.last_error = ""
        else:
            self.H = None
            self._H_prev = None
            self._lost_frames += 1
            self.last_error = problem or ""
            H = np.full((3, 3), np.nan)
        n = len(self.features)
        if ok:
            pixels = map_pixels(H, self.features)
            region = map_pixels(H, self.polygon)
            points, valid = lift_features(pixels, frame.depth_m, self.intrinsics, region, cfg.lift)
        else:
            pixels = np.full((n, 2), np.nan)
            points = np.full((n, 3), np.nan)
            valid = np.zeros(n, dtype=bool)
        elapsed = (time.perf_counter() - started) * 1e3
        return FrameTrack(
            stamp_ns=int(frame.stamp_ns),
            H=H,
            ok=ok,
            zncc=float(zncc),
            iterations=int(its),
            time_ms=elapsed,
            reinitialised=reinit,
            pixels=pixels,
            points=points,
            valid=valid,
            message="" if ok else (problem or ""),
        )
