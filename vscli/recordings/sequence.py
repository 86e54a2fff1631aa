"""The sequence abstraction every reader returns and every writer takes.

A sequence is a list of RGB-D frames (time stamps in integer nanoseconds), the camera intrinsics,
ground-truth camera poses, optionally object poses, a commanded camera twist, the target
description and, for synthesised sequences, the ground-truth homographies and relative twist.
Frames are loaded lazily: ``Sequence.frames()`` yields them one at a time (with ``ahead``, the
next ones decoded on worker threads meanwhile: TUM folders, and bags with compressed images).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vscli._threads import Prefetch, usable_cores
from vscli.errors import RecordingError
from vscli.geometry import quat_slerp, quat_to_matrix

__all__ = [
    "CameraIntrinsics",
    "Frame",
    "PoseTrack",
    "Sequence",
    "Target",
    "TwistTrack",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics in pixels; ``depth_scale`` converts 16-bit depth PNG units to metres
    (5000 = 1 m, the TUM convention). ``distortion`` is OpenCV's vector (k1, k2, p1, p2[, k3[, k4,
    k5, k6[, s1..s4[, τx, τy]]]]): 4, 5, 8, 12 or 14 values, all zero for an ideal pinhole."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    depth_scale: float = 5000.0

    @property
    def K(self) -> FloatArray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorted(self) -> bool:
        """True when the distortion vector is not all zero (frames need undistorting)."""
        return any(d != 0.0 for d in self.distortion)

    @classmethod
    def d435i(cls) -> CameraIntrinsics:
        """A RealSense D435i-class colour camera at 640x480."""
        return cls(fx=615.0, fy=615.0, cx=320.0, cy=240.0, width=640, height=480)


@dataclass(frozen=True)
class Frame:
    """One RGB-D frame.

    ``rgb``: (H, W, 3) uint8 in RGB order. ``depth_m``: (H, W) float32 depth along the optical
    axis in metres, NaN where there is no depth, or None for a sequence without depth.
    """

    stamp_ns: int
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32] | None


@dataclass(frozen=True)
class PoseTrack:
    """Time-stamped poses ``<frame>_from_<body>``: stamps (N,) int64 ns, positions (N, 3) m,
    quaternions (N, 4) xyzw. Stamps are strictly increasing."""

    stamps_ns: NDArray[np.int64]
    positions: FloatArray
    quats_xyzw: FloatArray

    def __post_init__(self) -> None:
        n = len(self.stamps_ns)
        if self.positions.shape != (n, 3) or self.quats_xyzw.shape != (n, 4):
            raise ValueError(
                f"PoseTrack: expected positions (N, 3) and quaternions (N, 4) for N={n}, "
                f"got {self.positions.shape} and {self.quats_xyzw.shape}"
            )
        if n > 1 and np.any(np.diff(self.stamps_ns) <= 0):
            raise RecordingError("pose stamps: expected strictly increasing time stamps")

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def matrices(self) -> FloatArray:
        """All poses as (N, 4, 4)."""
        out = np.zeros((len(self), 4, 4))
        out[:, :3, :3] = quat_to_matrix(self.quats_xyzw)
        out[:, :3, 3] = self.positions
        out[:, 3, 3] = 1.0
        return out

    def interpolate(self, stamps_ns: NDArray[np.int64]) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Poses (M, 4, 4) at ``stamps_ns``: linear in position, SLERP in rotation.

        Returns the poses and a mask (M,) of stamps inside the track's coverage; poses outside
        it are NaN (never extrapolated).
        """
        query = np.asarray(stamps_ns, dtype=np.int64)
        out = np.full((len(query), 4, 4), np.nan)
        if len(self) == 0:
            return out, np.zeros(len(query), bool)
        inside = (query >= self.stamps_ns[0]) & (query <= self.stamps_ns[-1])
        if not inside.any():
            return out, inside
        t0 = self.stamps_ns[0]
        times = (self.stamps_ns - t0).astype(float)
        q_times = (query[inside] - t0).astype(float)
        if len(self) == 1:
            rot = quat_to_matrix(np.repeat(self.quats_xyzw, len(q_times), axis=0))
            pos = np.repeat(self.positions, len(q_times), axis=0)
        else:
            rot = quat_to_matrix(quat_slerp(times, self.quats_xyzw, q_times))
            pos = np.stack([np.interp(q_times, times, self.positions[:, i]) for i in range(3)], axis=1)
        sel = np.zeros((len(q_times), 4, 4))
        sel[:, :3, :3] = rot
        sel[:, :3, 3] = pos
        sel[:, 3, 3] = 1.0
        out[inside] = sel
        return out, inside


@dataclass(frozen=True)
class TwistTrack:
    """Time-stamped body twists: stamps (N,) int64 ns, twists (N, 6) ``[vx vy vz wx wy wz]``
    (m/s, rad/s) in the camera frame."""

    stamps_ns: NDArray[np.int64]
    twists: FloatArray

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def at(self, stamps_ns: NDArray[np.int64]) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Twists (M, 6) held (zero-order) from the latest sample at or before each stamp,
        and a mask of stamps covered. Uncovered rows are NaN."""
        query = np.asarray(stamps_ns, dtype=np.int64)
        idx = np.searchsorted(self.stamps_ns, query, side="right") - 1
        covered = idx >= 0
        out = np.full((len(query), 6), np.nan)
        out[covered] = self.twists[idx[covered]]
        return out, covered


@dataclass(frozen=True)
class Target:
    """The planar target: ``image`` (H, W, 3) uint8 RGB acquired beforehand, ``template_px``
    (M, 2) polygon vertices ``[u, v]`` on it (the tracked region), ``features_px`` (n, 2) the
    target feature pixels inside the template. ``size_m`` is the metric width and height of the
    target image when known (synthesised scenes)."""

    image: NDArray[np.uint8]
    template_px: FloatArray
    features_px: FloatArray
    source: Path | None = None
    size_m: tuple[float, float] | None = None


@dataclass
class Sequence:
    """An RGB-D sequence with ground truth.

    ``camera_poses`` are ``world_from_camera``; ``object_poses`` are ``world_from_object``.
    ``homographies`` (N, 3, 3) map target-image pixels to frame pixels (synthesised sequences);
    ``vd_true`` is the true relative twist ``v_d`` (MODEL.md section 4).
    ``metadata`` holds what the reader found (format, streams, topics, association statistics)
    for ``vscli dataset info``.
    """

    name: str
    intrinsics: CameraIntrinsics
    stamps_ns: NDArray[np.int64]
    load_frame: Callable[[int], Frame] = field(repr=False)
    camera_poses: PoseTrack | None = None
    object_poses: PoseTrack | None = None
    camera_twist: TwistTrack | None = None
    target: Target | None = None
    homographies: FloatArray | None = None
    vd_true: TwistTrack | None = None
    source: Path | None = None
    unmatched_frames: int = 0
    has_depth: bool = True
    metadata: dict[str, Any] = field(default_factory=dict, repr=False)
    # load_frame may run for several frames at once on threads (each frame its own files: TUM);
    # False for readers that share one open file (bags, MCAP, video)
    parallel_loads: bool = False
    # a shared-file reader split in two (bags, MCAP): read_raw(i) reads frame i's messages on the
    # caller's thread, decode_raw(i, raw) makes the frame from them on any thread; load_frame(i) is
    # decode_raw(i, read_raw(i))
    read_raw: Callable[[int], Any] | None = None
    decode_raw: Callable[[int, Any], Frame] | None = None

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def frame(self, index: int) -> Frame:
        """Frame ``index`` (0-based), loaded now."""
        return self.load_frame(index)

    def frames(self, ahead: int = 0) -> Iterator[Frame]:
        """All frames in time order.

        ``ahead`` > 0, for a sequence whose frames can be loaded concurrently (``parallel_loads``):
        up to ``ahead`` frames beyond the current one are decoded on worker threads (one per core,
        at most ``ahead``) while the caller works on the current one; OpenCV's decoders release
        the GIL, so the decoding of compressed PNGs, the largest cost of reading, overlaps. The
        same frames in the same order, and an unreadable file raises the same error at the same
        frame. A reader of one shared file split in two (``read_raw``, ``decode_raw``: bags, MCAP)
        reads each frame's messages on the caller's thread, in order, and decodes them (the
        images' deserialisation, JPEG and PNG decoding of compressed images) ahead on the workers.
        Otherwise (videos, and within :func:`one_thread_loads`) the frames are loaded one at a
        time on the caller's thread."""
        n = len(self)
        # what the workers run: the whole load, or the decoding of what this thread reads
        source: Callable[..., Frame] | None = None
        read = None
        if self.parallel_loads:
            source = self.load_frame
        elif self.read_raw is not None and self.decode_raw is not None:
            source, read = self.decode_raw, self.read_raw
        if ahead <= 0 or source is None or n < 2 or _ONE_THREAD_LOADS:
            for i in range(n):
                yield self.load_frame(i)
            return
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(
            max_workers=min(ahead, usable_cores()), thread_name_prefix="vscli-read"
        ) as pool:
            fetch = Prefetch(source, n, pool, ahead, read=read)
            try:
                for i in range(n):
                    yield fetch(i)
            finally:  # also when the caller stops early: no decoding left running
                fetch.cancel()


_ONE_THREAD_LOADS = 0  # > 0 within one_thread_loads()


@contextlib.contextmanager
def one_thread_loads() -> Iterator[None]:
    """Within this context :meth:`Sequence.frames` loads every frame on the caller's thread, even
    with ``ahead``: a batch job shares the cores with the other jobs (one thread per job, as for
    BLAS and OpenCV)."""
    global _ONE_THREAD_LOADS
    _ONE_THREAD_LOADS += 1
    try:
        yield
    finally:
        _ONE_THREAD_LOADS -= 1
