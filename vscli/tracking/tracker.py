"""The stateful tracker: keypoint initialisation, template tracking (18), loss detection,
automatic re-initialisation and 3D features (17), one frame at a time."""

from __future__ import annotations

import math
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
from vscli.tracking.features import lift_features, map_pixels, map_points
from vscli.tracking.keypoints import KeypointMatcher, Outline, keypoint_support
from vscli.tracking.zncc_ic import (
    AlignResult,
    TemplateAligner,
    blas_libraries,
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


@dataclass
class _Fit:
    """One candidate homography of a frame: ``problem`` = why it is lost (loss checks), ``doubt``
    = why it cannot verify itself (None: it can); ``cells`` the quadrant ZNCCs."""

    H: FloatArray
    zncc: float
    iterations: int
    problem: str | None
    converged: bool = True
    cells: tuple[float, ...] = ()
    doubt: str | None = None
    from_keypoints: bool = False


def _rank(fit: _Fit) -> tuple[int, float]:
    """Order of candidates: verified > doubted > lost, then by ZNCC."""
    level = 0 if fit.problem is not None else (1 if fit.doubt is not None else 2)
    return level, fit.zncc if np.isfinite(fit.zncc) else -2.0


def _max_motion(a: FloatArray, b: FloatArray) -> float:
    """Largest distance between matching rows of the pixels a, b (M, 2): ``np.max(np.linalg.norm(
    a - b, axis=1))`` on Python floats (the same squares, sum and root; NaN when any is NaN)."""
    norms = [math.sqrt(du * du + dv * dv) for du, dv in (a - b).tolist()]
    return float("nan") if any(map(math.isnan, norms)) else max(norms)


#: What :meth:`Tracker._keypoints` gives: the fit, the matches (target px, frame px), RANSAC inliers.
_Matched = tuple[_Fit, FloatArray, FloatArray, int]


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


# the template is worked on with at most this many times the frame's pixels (a frame cannot show
# finer detail than its own pixels: a target image scanned at 4x what the camera sees of it only
# costs time and memory, and its area ratio to the tracked outline would read as a vanishing target)
MAX_TEMPLATE_TO_FRAME_AREA = 4.0


def working_resolution(
    image: NDArray[Any], polygon: FloatArray, intrinsics: CameraIntrinsics
) -> tuple[FloatArray | None, NDArray[Any], FloatArray]:
    """``(S, image, polygon)`` at the resolution the tracker works at: unchanged (S None) unless
    the template's bounding box holds more than ``MAX_TEMPLATE_TO_FRAME_AREA`` times the frame's
    pixels; then the image is shrunk by s (``cv2.INTER_AREA``) to that area and ``S`` (3x3) maps
    target-image pixels to working pixels (pixel centres: u' = s (u + 0.5) − 0.5), so a working
    homography H_w is ``H_w @ S`` in target pixels."""
    span = np.ptp(polygon, axis=0) + 1.0
    area = float(span[0] * span[1])
    limit = MAX_TEMPLATE_TO_FRAME_AREA * float(intrinsics.width * intrinsics.height)
    if not area > limit:
        return None, image, polygon
    s = math.sqrt(limit / area)
    h, w = image.shape[:2]
    size = (max(1, round(w * s)), max(1, round(h * s)))
    sx, sy = size[0] / w, size[1] / h  # the scale resize really applies on each axis
    S = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])
    small = cv2.resize(np.ascontiguousarray(image), size, interpolation=cv2.INTER_AREA)
    return S, small, map_pixels(S, polygon)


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
        # polygon, features and every H this class returns are in the target image's pixels
        self.polygon = np.asarray(target.template_px, dtype=float)
        self.features = np.asarray(target.features_px, dtype=float).reshape(-1, 2)
        image = np.asarray(target.image)
        # a target image far finer than any frame can show is worked on at a coarser resolution
        self._S, image, work_polygon = working_resolution(image, self.polygon, intrinsics)
        self._work_polygon = work_polygon
        self._outline = Outline(work_polygon)
        gray = _gray(image)
        self._mask = polygon_mask(work_polygon, gray.shape[:2])
        self.matcher = KeypointMatcher(gray, self._mask, cfg.keypoints, work_polygon)
        self.aligner: _Aligner | None = None
        if cfg.method in ("zncc-ic", "ssd-ic"):
            self.aligner = template_aligner(gray, work_polygon, cfg)
        elif cfg.method == "ecc":
            self.aligner = EccAligner(
                gray, work_polygon, iterations=cfg.ecc_iterations, epsilon=cfg.ecc_epsilon
            )
        # fixed sample of template pixels to measure how much of the template is in view
        ys, xs = np.nonzero(self._mask)
        step = max(1, len(xs) // 500)
        self._samples = np.c_[xs[::step], ys[::step]].astype(float)
        self._gray_target = gray
        # lens distortion: every frame is undistorted (to the same K) with maps computed once
        self._undistort: tuple[NDArray[Any], NDArray[Any]] | None = None
        if intrinsics.distorted:
            self._undistort = cv2.initUndistortRectifyMap(
                intrinsics.K,
                np.asarray(intrinsics.distortion, np.float64),
                None,
                intrinsics.K,
                (intrinsics.width, intrinsics.height),
                cv2.CV_32FC1,
            )
        blas_libraries()  # (found here, once per process, rather than on the first frame)
        self.reset()

    def reset(self) -> None:
        """Forget the track: the next frame is initialised through keypoints."""
        self.H: FloatArray | None = None
        self._H_prev: FloatArray | None = None
        self._ever_tracked = False
        self._lost_frames = 0
        self.last_error = ""

    def _check_size(self, rgb: NDArray[Any], stamp_ns: int) -> None:
        K = self.intrinsics
        if rgb.ndim not in (2, 3) or rgb.shape[0] != K.height or rgb.shape[1] != K.width:
            size = f"{rgb.shape[1]}x{rgb.shape[0]}" if rgb.ndim >= 2 else str(rgb.shape)
            raise TrackingError(
                f"frame at {stamp_ns * 1e-9:.6f} s: expected a {K.width}x{K.height} image "
                f"(the camera's), got {size}"
            )

    @property
    def tracking(self) -> bool:
        """True while the template is tracked."""
        return self.H is not None

    def template_in_frame(self) -> list[tuple[float, float]] | None:
        """The template polygon's vertices where the last fit put them in the frame, on Python
        floats (None: not tracking)."""
        return None if self.H is None else map_points(self.H, self._work_polygon.tolist())

    def state(self) -> tuple[Any, ...]:
        """What :meth:`step` changes in the tracker, for :meth:`restore` (the aligners keep only
        value caches, the same whatever the order of the frames)."""
        return (self.H, self._H_prev, self._ever_tracked, self._lost_frames, self.last_error)

    def restore(self, state: tuple[Any, ...]) -> None:
        """Back to a :meth:`state`: the next :meth:`step` is as if the steps since had not run."""
        self.H, self._H_prev, self._ever_tracked, self._lost_frames, self.last_error = state

    # ------------------------------------------------------------------------------------------
    def visible_fraction(self, H: FloatArray) -> float:
        """Fraction of the template's pixels that ``H`` maps inside the image."""
        uv = map_pixels(H, self._samples)
        K = self.intrinsics
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= K.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= K.height - 1)
        return float(np.mean(inside))

    def _problem(self, H: FloatArray, zncc: float, visible: float | None) -> str | None:
        cfg = self.config
        problem = self._outline.problem(
            H, min_area_ratio=cfg.min_area_ratio, max_area_ratio=cfg.max_area_ratio
        )
        if problem is not None:
            return problem
        vis = self.visible_fraction(H) if visible is None else visible
        if vis < cfg.min_visible_fraction:
            return f"only {100 * vis:.0f}% of the template in view"
        if cfg.method != "keypoints" and not zncc >= cfg.zncc_min:
            return f"ZNCC {zncc:.3f} below zncc_min {cfg.zncc_min}"
        return None

    def _doubt(self, fit: _Fit) -> str | None:
        """Why a fit that passed the loss checks cannot verify itself (None: it can): it stopped
        on its iteration cap, ends below ``zncc_confident``, or a textured quadrant of the
        template disagrees (below ``cell_zncc_min``)."""
        cfg = self.config
        if not fit.converged:
            return "the alignment did not converge"
        if not fit.zncc >= cfg.zncc_confident:
            return f"ZNCC {fit.zncc:.3f} below zncc_confident {cfg.zncc_confident}"
        if fit.cells and min(fit.cells) < cfg.cell_zncc_min:
            return (
                f"a template quadrant scores ZNCC {min(fit.cells):.3f} (< cell_zncc_min {cfg.cell_zncc_min})"
            )
        return None

    def _start_level(self, pred: FloatArray) -> int | None:
        """Pyramid level to start from for the predicted motion (None = all levels). Right after
        a keypoint (re-)initialisation there is no motion estimate yet: the whole pyramid."""
        if (
            not isinstance(self.aligner, TemplateAligner)
            or self.H is None
            or self._H_prev is None
            or not self.config.adaptive_levels
        ):
            return None
        moved = _max_motion(map_pixels(pred, self._work_polygon), map_pixels(self.H, self._work_polygon))
        return start_level(moved, self.aligner.n_levels)

    def _refine(self, gray: NDArray[Any], H0: FloatArray, start_level: int | None = None) -> _Fit:
        """Align from H0 and check the result."""
        if self.aligner is None:
            return _Fit(H0, float("nan"), 0, self._problem(H0, float("nan"), None))
        if isinstance(self.aligner, TemplateAligner):
            res = self.aligner.align(gray, H0, start_level=start_level)
        else:
            res = self.aligner.align(gray, H0)
        visible = res.visible_fraction if isinstance(self.aligner, TemplateAligner) else None
        fit = _Fit(
            res.H,
            res.zncc,
            res.iterations,
            self._problem(res.H, res.zncc, visible),
            res.converged,
            res.cells_zncc,
        )
        if fit.problem is None:
            fit.doubt = self._doubt(fit)
        return fit

    def _keypoints(self, gray: NDArray[Any]) -> _Matched:
        """Keypoints matched in this frame: the fit refined from their homography over the whole
        pyramid (or the bare homography for ``keypoints``), the matches (target px, frame px) and
        the RANSAC inlier count. A failed match is a fit with the matcher's message as problem."""
        empty = np.zeros((0, 2))
        try:
            H0, inliers, src, dst = self.matcher.match_points(_gray(gray))
        except TrackingError as err:
            return _Fit(np.full((3, 3), np.nan), float("nan"), 0, str(err)), empty, empty, 0
        if self.config.method == "keypoints" or not self.config.keypoints.refine:
            return _Fit(H0, float("nan"), 0, self._problem(H0, float("nan"), None)), src, dst, inliers
        fit = self._refine(gray, H0)
        fit.from_keypoints = True
        return fit, src, dst, inliers

    def _verified(
        self, gray: NDArray[Any], fits: list[_Fit], matched: _Matched | None = None
    ) -> tuple[_Fit, str | None]:
        """The best verified fit of this frame and None, or the best candidate and why it is lost.

        A fit that verifies itself (:meth:`_doubt`) is kept at once; otherwise keypoints are
        matched in the same frame, the fit refined from them joins the candidates, and a doubted
        candidate is verified when the keypoint matches support it (at least ``min_inliers`` and
        ``min_support_ratio`` of the best support). Among verified fits the highest ZNCC wins.
        ``matched``: what :meth:`_keypoints` already gave for this frame (not matched again)."""
        cfg = self.config
        for fit in fits:
            if fit.problem is None and fit.doubt is None:
                return fit, None
        if cfg.verify == "score":
            for fit in fits:
                if fit.problem is None:
                    return fit, None
            return fits[0], fits[0].problem
        kp_fit, src, dst, inliers = matched if matched is not None else self._keypoints(gray)
        if not any(f.from_keypoints for f in fits):
            fits = [*fits, kp_fit]
        if kp_fit.problem is None and kp_fit.doubt is None:
            return kp_fit, None
        tol = cfg.keypoints.support_tolerance_px
        support = [keypoint_support(f.H, src, dst, tol) for f in fits]
        need = max(cfg.keypoints.min_inliers, cfg.keypoints.min_support_ratio * max([inliers, *support]))
        good = [
            (f.zncc if np.isfinite(f.zncc) else -1.0, -i, f)
            for i, (f, n) in enumerate(zip(fits, support, strict=True))
            if f.problem is None and n >= need
        ]
        if good:
            return max(good, key=lambda g: (g[0], g[1]))[2], None
        first = next((f for f in fits if f.problem is None), fits[0])
        if kp_fit.problem is not None:
            why_kp = (
                f"keypoints: {kp_fit.problem}"
                if not len(src)
                else f"the fit from keypoints: {kp_fit.problem}"
            )
        else:
            why_kp = f"keypoint support {max(support)} of {len(src)} matches, need {need:.0f}"
        if first.problem is not None:
            return first, f"{first.problem}; {why_kp}"
        return first, f"unverified: {first.doubt}; {why_kp}"

    def step(self, frame: Frame) -> FrameTrack:
        """Track the template in ``frame``; returns the homography, score, 3D features."""
        start = time.perf_counter()
        with single_thread_blas():
            return self._step(frame, start)

    def _track(self, gray: NDArray[Any]) -> _Fit:
        """Align from the prediction; on a problem or a doubt, the whole pyramid, then the last
        estimate (the retries that need no keypoints); returns the best fit found."""
        assert self.H is not None
        cfg = self.config
        pred = self.H
        if cfg.motion_model == "constant-velocity" and self._H_prev is not None:
            pred = self.H @ np.linalg.solve(self._H_prev, self.H)
            pred = pred / pred[2, 2]
        first_level = self._start_level(pred)
        fit = self._refine(gray, pred, first_level)
        retries = [(pred, None)] if first_level is not None else []
        if pred is not self.H:
            retries.append((self.H, None))
        for H_start, level in retries:
            if fit.problem is None and fit.doubt is None:
                break
            again = self._refine(gray, H_start, level)
            again.iterations += fit.iterations
            if _rank(again) > _rank(fit):
                fit = again
            else:
                fit.iterations = again.iterations
        return fit

    def _step(self, frame: Frame, started: float) -> FrameTrack:
        cfg = self.config
        rgb = np.asarray(frame.rgb)
        self._check_size(rgb, frame.stamp_ns)
        depth_m = frame.depth_m
        if self._undistort is not None:
            mx, my = self._undistort
            rgb = np.asarray(cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT))
            if depth_m is not None:
                depth_m = np.asarray(
                    cv2.remap(
                        depth_m, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan
                    ),
                    np.float32,
                )
        # the template aligners convert only the region they read; keypoints and ECC need it all
        gray = rgb if isinstance(self.aligner, TemplateAligner) else _gray(rgb)
        reinit = False
        problem: str | None
        fit: _Fit | None = None
        if cfg.method == "keypoints":
            fit = self._keypoints(gray)[0]
            problem = fit.problem
        elif self.H is not None:
            fit, problem = self._verified(gray, [self._track(gray)])
            reinit = problem is None and fit.from_keypoints
        else:
            attempt = not self._ever_tracked or (
                cfg.reinit == "auto" and self._lost_frames % cfg.reinit_interval == 0
            )
            if attempt:
                matched = self._keypoints(gray)
                kp_fit = matched[0]
                fit, problem = (
                    self._verified(gray, [kp_fit], matched)
                    if kp_fit.problem is None
                    else (kp_fit, kp_fit.problem)
                )
                reinit = self._ever_tracked and problem is None
            else:
                problem = "lost"
        H = fit.H if fit is not None else np.full((3, 3), np.nan)
        zncc = fit.zncc if fit is not None else float("nan")
        its = fit.iterations if fit is not None else 0
        from_keypoints = fit is not None and fit.from_keypoints
        ok = problem is None
        if ok:
            self._H_prev = self.H if (self.H is not None and not from_keypoints) else None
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
        if ok and self._S is not None:  # from the working resolution to the target image's pixels
            H = H @ self._S
            H = H / H[2, 2]
        if ok:
            pixels = map_pixels(H, self.features)
            region = map_pixels(H, self.polygon)
            points, valid = lift_features(pixels, depth_m, self.intrinsics, region, cfg.lift)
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
