"""Baseline: OpenCV ``findTransformECC`` (forward-additive ECC = ZNCC maximisation), homography.

OpenCV treats the whole ``templateImage`` as the template, so the template's bounding box is cut
from the target image and the polygon passed as the template mask; its warp maps template-crop
coordinates to frame coordinates. It raises ``cv2.error`` when it does not converge, which is
reported here as a failed alignment (zncc = -1).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.tracking.zncc_ic import AlignResult, FloatArray, polygon_mask, to_gray_float

__all__ = ["EccAligner"]


class EccAligner:
    """``align(frame_gray, H_init) -> AlignResult`` through OpenCV's ECC (single or multi-scale)."""

    def __init__(
        self,
        target_gray: NDArray[Any],
        polygon_px: FloatArray,
        *,
        iterations: int = 50,
        epsilon: float = 1e-4,
        gauss_filt_size: int = 5,
        multiscale: bool = False,
        levels: int = 3,
    ) -> None:
        gray = to_gray_float(np.asarray(target_gray))
        poly = np.asarray(polygon_px, float).reshape(-1, 2)
        h, w = gray.shape
        lo = np.maximum(np.floor(poly.min(axis=0)), 0).astype(int)
        hi = np.minimum(np.ceil(poly.max(axis=0)), [w - 1, h - 1]).astype(int)
        self.polygon_px = poly
        self.template = np.ascontiguousarray(gray[lo[1] : hi[1] + 1, lo[0] : hi[0] + 1])
        self.mask = polygon_mask(poly, self.template.shape, (lo[0], lo[1])).astype(np.uint8) * 255
        self.offset = np.array([[1.0, 0, lo[0]], [0, 1.0, lo[1]], [0, 0, 1.0]])
        # the template's centre in crop pixels: the quadrants of the consistency check split there
        self.centre = (float(np.mean(poly[:, 0]) - lo[0]), float(np.mean(poly[:, 1]) - lo[1]))
        self.criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(iterations), float(epsilon))
        self.gauss_filt_size = int(gauss_filt_size)
        self.multiscale = multiscale and hasattr(cv2, "findTransformECCMultiScale")
        self.levels = int(levels)

    def align(self, frame_gray: NDArray[Any], H_init: FloatArray) -> AlignResult:
        """Refine ``H_init`` (3, 3) target px -> frame px on ``frame_gray`` (H, W)."""
        frame = to_gray_float(np.asarray(frame_gray))
        warp = (np.asarray(H_init, float) @ self.offset).astype(np.float32)
        warp /= warp[2, 2]
        try:
            if self.multiscale:
                params = cv2.ECCParameters()
                params.motionType = cv2.MOTION_HOMOGRAPHY
                params.criteria = self.criteria
                params.gaussFiltSize = self.gauss_filt_size
                params.nlevels = self.levels
                rho, warp = cv2.findTransformECCMultiScale(self.template, frame, warp, params, self.mask)
            else:
                full = np.full(frame.shape, 255, np.uint8)
                rho, warp = cv2.findTransformECCWithMask(
                    self.template,
                    frame,
                    self.mask,
                    full,
                    warp,
                    cv2.MOTION_HOMOGRAPHY,
                    self.criteria,
                    self.gauss_filt_size,
                )
        except cv2.error:
            return AlignResult(np.full((3, 3), np.nan), -1.0, self.criteria[1], 0.0, False)
        H = warp.astype(np.float64) @ np.linalg.inv(self.offset)
        H /= H[2, 2]
        return AlignResult(H, float(rho), -1, 1.0, True, self._cells_zncc(frame, warp))

    def _cells_zncc(self, frame: NDArray[np.float32], warp: NDArray[Any]) -> tuple[float, ...]:
        """ZNCC of each textured template quadrant at the final warp (as the template aligner's
        :attr:`AlignResult.cells_zncc`), on a sub-sample of the template crop."""
        h, w = self.template.shape
        seen = cv2.warpPerspective(
            frame, warp, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=float("nan")
        )
        step = max(1, int(np.sqrt(h * w / 4096)))
        t = self.template[::step, ::step]
        i = np.asarray(seen, np.float32)[::step, ::step]
        inside = (self.mask[::step, ::step] > 0) & np.isfinite(i)
        ys, xs = np.nonzero(inside)
        if len(xs) < 64:
            return ()
        cu, cv = self.centre
        label = (xs * step > cu).astype(int) + 2 * (ys * step > cv)
        tv, iv = t[ys, xs].astype(np.float64), i[ys, xs].astype(np.float64)
        var_all = float(np.var(tv))
        out = []
        for k in range(4):
            sel = label == k
            if sel.sum() < 32:
                continue
            a, b = tv[sel] - tv[sel].mean(), iv[sel] - iv[sel].mean()
            va, vb = float(a @ a), float(b @ b)
            if va / sel.sum() < 0.25 * var_all or vb <= 0 or va <= 0:  # as the template aligner's
                continue
            out.append(float(a @ b) / float(np.sqrt(va * vb)))
        return tuple(out)
