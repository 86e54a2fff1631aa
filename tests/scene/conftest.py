"""Shared pieces of the scene tests: a dot-grid target, camera poses looking at the target."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vscli.recordings.sequence import Target

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
DOT_SIGMA = 3.0
DOT_BACKGROUND = 60


def need(path: Path) -> Path:
    """Skip the test with a clear reason when a shared-data file is absent."""
    if not path.exists():
        pytest.skip(f"shared data not available: {path}")
    return path


def camera_looking_at_target(
    distance_m: float, euler_xyz_deg: tuple[float, float, float] = (0, 0, 0)
) -> NDArray:
    """``world_from_camera`` of a camera ``distance_m`` from the target centre (world origin), its
    optical axis through the centre, rotated by ``euler_xyz_deg`` about the centre."""
    rot = Rotation.from_euler("xyz", euler_xyz_deg, degrees=True).as_matrix()
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = rot @ np.array([0.0, 0.0, -distance_m])
    return pose


@pytest.fixture(scope="session")
def dot_target() -> Target:
    """A 400x320 grey target with 30 Gaussian dots (σ = 3 px) at known sub-pixel positions."""
    w, h = 400, 320
    rng = np.random.default_rng(0)
    uu, vv = np.meshgrid(np.linspace(40, 360, 6), np.linspace(40, 280, 5))
    dots = np.stack([uu.ravel(), vv.ravel()], axis=1) + rng.uniform(-0.5, 0.5, (30, 2))
    ys, xs = np.mgrid[0:h, 0:w].astype(float)
    img = np.full((h, w), float(DOT_BACKGROUND))
    for u, v in dots:
        img += 180.0 * np.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * DOT_SIGMA**2))
    grey = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return Target(
        image=np.repeat(grey[:, :, None], 3, axis=2),
        template_px=np.array([[0.0, 0.0], [399.0, 0.0], [399.0, 319.0], [0.0, 319.0]]),
        features_px=dots,
        size_m=(0.20, 0.16),
    )


def zncc(a: NDArray, b: NDArray) -> float:
    """Zero-mean normalised cross-correlation of two equally shaped arrays."""
    x = a.astype(float).ravel() - a.mean()
    y = b.astype(float).ravel() - b.mean()
    return float(x @ y / np.sqrt((x @ x) * (y @ y)))


def dot_centroids(grey: np.ndarray, predicted: np.ndarray, radius: int) -> np.ndarray:
    """Intensity-weighted centroids (n, 2) of the background-subtracted dots around ``predicted``."""
    g = grey.astype(float) - DOT_BACKGROUND
    out = []
    for x, y in predicted:
        x0, y0 = round(x), round(y)
        win = g[y0 - radius : y0 + radius + 1, x0 - radius : x0 + radius + 1]
        yy, xx = np.mgrid[y0 - radius : y0 + radius + 1, x0 - radius : x0 + radius + 1]
        out.append([(win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()])
    return np.array(out)
