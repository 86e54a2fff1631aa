"""Shared fixtures: a small real-image Sequence and the location of the shared data."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vscli.recordings import CameraIntrinsics, Frame, PoseTrack, Sequence, Target, TwistTrack

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
# a real photograph: the HPatches original when the shared data is here, else the 400x320 copy
# that ships with vscli as the default scene texture (the same image, resized)
_SHIPPED = Path(__file__).resolve().parents[2] / "vscli" / "scene" / "data" / "graffiti.png"
_ORIGINAL = DATA / "hpatches" / "v_graffiti" / "1.png"
GRAFFITI = _ORIGINAL if _ORIGINAL.exists() else _SHIPPED


def need(path: Path) -> Path:
    """Skip the test with a clear reason when a shared-data file is absent."""
    if not path.exists():
        pytest.skip(f"shared data not available: {path}")
    return path


def make_sequence(
    n: int = 5, width: int = 64, height: int = 48, *, depth: bool = True, seed: int = 0
) -> Sequence:
    """``n`` real-image frames (crops of HPatches graffiti), depth quantised to 1/5000 m with holes,
    camera/object poses, twists, homographies and a target; stamps with odd nanoseconds."""
    image = cv2.cvtColor(cv2.imread(str(need(GRAFFITI)), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    rng = np.random.default_rng(seed)
    stamps = 1_700_000_000_123_456_789 + np.arange(n, dtype=np.int64) * 33_333_333 + rng.integers(0, 7, n)
    rgbs, depths = [], []
    for i in range(n):
        y, x = 10 + 7 * i, 20 + 11 * i
        rgbs.append(np.ascontiguousarray(image[y : y + height, x : x + width]))
        d = np.round(rng.uniform(0.3, 4.0, (height, width)) * 5000) / 5000
        d[rng.random((height, width)) < 0.1] = np.nan
        depths.append(d.astype(np.float32))
    frames = [
        Frame(int(t), rgb, d if depth else None) for t, rgb, d in zip(stamps, rgbs, depths, strict=True)
    ]
    gt_stamps = stamps[0] - 5_000_000 + np.arange(3 * n, dtype=np.int64) * 11_111_111
    m = len(gt_stamps)
    camera = PoseTrack(gt_stamps, rng.normal(size=(m, 3)), Rotation.random(m, random_state=1).as_quat())
    obj = PoseTrack(gt_stamps + 3, rng.normal(size=(m, 3)), Rotation.random(m, random_state=2).as_quat())
    twist = TwistTrack(stamps.copy(), rng.normal(size=(n, 6)))
    vd = TwistTrack(stamps.copy(), rng.normal(size=(n, 6)))
    hom = np.eye(3)[None].repeat(n, axis=0) + rng.normal(scale=1e-3, size=(n, 3, 3))
    hom /= hom[:, 2:3, 2:3]
    target = Target(
        image=np.ascontiguousarray(image[100:200, 100:260]),
        template_px=np.array([[10.0, 10.0], [150.0, 10.0], [150.0, 90.0], [10.0, 90.0]]),
        features_px=np.array([[20.0, 20.0], [140.0, 20.0], [80.0, 50.0], [140.0, 80.0], [20.0, 80.0]]),
        size_m=(0.16, 0.1),
    )
    intr = CameraIntrinsics(
        fx=60.0,
        fy=61.0,
        cx=31.5,
        cy=23.5,
        width=width,
        height=height,
        distortion=(0.01, -0.02, 0.0, 0.0, 0.001),
    )
    return Sequence(
        name="small",
        intrinsics=intr,
        stamps_ns=stamps,
        load_frame=lambda i: frames[i],
        camera_poses=camera,
        object_poses=obj,
        camera_twist=twist,
        target=target,
        homographies=hom,
        vd_true=vd,
        has_depth=depth,
    )


@pytest.fixture
def small_sequence() -> Sequence:
    return make_sequence()
