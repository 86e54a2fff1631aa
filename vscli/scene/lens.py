"""Lens distortion of the simulated camera (OpenCV's plumb-bob / Brown-Conrady model).

The renderer draws ideal pinhole frames; a camera with a distortion vector sees, at each of its
(distorted) pixels ``u_d``, the ideal image at ``u = K · undistort(K⁻¹ u_d)``. The map from every
distorted pixel to its ideal pixel is computed once (``cv2.undistortPoints`` iterated to 1e-10)
and applied with ``cv2.remap``: the inverse of what ``cv2.initUndistortRectifyMap`` gives
the tracker, so rendering then undistorting is a round trip.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from vscli.recordings.sequence import CameraIntrinsics

__all__ = ["Lens"]


class Lens:
    """Distorts ideal frames of ``intrinsics`` (its ``distortion`` vector, OpenCV order)."""

    def __init__(self, intrinsics: CameraIntrinsics) -> None:
        w, h = intrinsics.width, intrinsics.height
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
        dist = np.asarray(intrinsics.distortion, np.float64)
        ideal = cv2.undistortPoints(pixels, intrinsics.K, dist, None, None, intrinsics.K, criteria).reshape(
            h, w, 2
        )
        self.map_u = np.ascontiguousarray(ideal[..., 0], np.float32)  # (H, W) ideal u of each pixel
        self.map_v = np.ascontiguousarray(ideal[..., 1], np.float32)

    def rgb(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """The distorted colour frame (H, W, 3) of an ideal one (black outside the ideal view)."""
        out = cv2.remap(image, self.map_u, self.map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return np.asarray(out, np.uint8)

    def depth(self, depth_m: NDArray[np.float32]) -> NDArray[np.float32]:
        """The distorted depth (H, W) m, nearest neighbour (no mixing across edges), NaN outside."""
        out = cv2.remap(
            depth_m,
            self.map_u,
            self.map_v,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        )
        return np.asarray(out, np.float32)
