"""Tracker in the loop: RGB-D frames rendered from the true poses, tracked by the ZNCC tracker.

The loop renders what the tracker reads and no more (``Renderer.render_grey``): the grey frame
(the tracker's aligners and keypoints read grey levels only; the rendered grey is the grey of the
colour frame up to each step's round-off, with the same noise, blur, illumination and occluder),
and the depth only over the tracked template, where the 3D features are lifted (17), with the
values the whole frame has there. The lifting is the tracker's own ``lift_features`` with its
own inputs, called here once the homography is known.

While the tracker is locked on the target it reads the target's interior only (its aligners'
samples and their support stay inside the target), so those frames are rendered as the target
alone (``render_grey(..., target_only=True)``: no wall, no margin; ``features.render_target_only``).
A frame on which the tracker searches keypoints over the whole image (a doubted fit's
verification) is tracked again from the same state on the full rendering.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from vscli.recordings.sequence import Frame
from vscli.scene.render import DeferredDepth, Renderer
from vscli.simulation.config import SimulationConfig
from vscli.simulation.scenario import Scenario, compiled_kernels
from vscli.tracking.config import LiftConfig
from vscli.tracking.features import lift_features, load_plane_kernel, map_pixels, map_points, plane_sample_box
from vscli.tracking.tracker import FrameTrack, Tracker
from vscli.tracking.zncc_ic import TemplateAligner

__all__ = ["TrackedFeatures"]

FloatArray = NDArray[np.float64]

_WALL_BEHIND_M = 0.4  # a textured wall this far behind the target plane


@dataclass
class TrackedFeatures:
    """Renders a frame at each vision sample (vscli.scene) and tracks it (vscli.tracking)."""

    renderer: Renderer
    tracker: Tracker
    frames: int = 0
    lost: int = 0
    render_ms: float = 0.0
    track_ms: float = 0.0
    target_only: bool = True  # features.render_target_only
    reach_px: float | None = None  # how far beyond its samples the aligner reads (None: unknown)
    exposure_periods: float = 0.0  # the motion blur's exposure, in vision periods
    compiled_fit: bool = False  # features.compiled_plane_fit, as the run resolves it
    compiled_fit_note: str | None = None  # why the compiled fit asked for does not run
    alone: int = 0  # frames rendered as the target alone
    retracked: int = 0  # ... of which tracked again on the full rendering (keypoints searched)

    @classmethod
    def create(cls, cfg: SimulationConfig, scenario: Scenario, rng: np.random.Generator) -> TrackedFeatures:
        """The renderer and tracker of ``cfg`` for ``scenario``."""
        wall = scenario.world_from_object0.copy()
        wall[:3, 3] += wall[:3, 2] * _WALL_BEHIND_M
        renderer = Renderer(
            scenario.intrinsics,
            scenario.target,
            cfg.features.defects,
            "noise",
            seed=cfg.seed,
            world_from_background=wall,
            roi_margin_px=cfg.features.render_roi_margin_px,
        )
        renderer.prepare_grey(scenario.world_from_camera0, scenario.world_from_object0)  # (set-up work)
        tracker = Tracker(scenario.target, scenario.intrinsics, cfg.features.tracking)
        features = cls(renderer, tracker, target_only=cfg.features.render_target_only)
        if compiled_kernels(cfg)[1]:  # loaded here, at the set-up, not in the first period
            features.compiled_fit_note = load_plane_kernel()
            features.compiled_fit = features.compiled_fit_note is None
        elif cfg.features.compiled_plane_fit is True and tracker.intrinsics.distorted:
            features.compiled_fit_note = (
                "a distorted lens: the tracker undistorts whole frames and lifts them with the NumPy fit"
            )
        aligner = tracker.aligner
        if isinstance(aligner, TemplateAligner):
            # a sample at pyramid level L reads the frame's pixels within 2^L (bilinear at that
            # level) + 2 (2^L - 1) (the 5-tap pyrDown chain) of it, at the finest level within
            # 1 px + its blur's 3 σ; the coarsest level counts (a retry runs the whole pyramid)
            top = 2 ** (aligner.n_levels - 1)
            features.reach_px = max(3 * top - 2, 1 + math.ceil(3 * aligner.blur_sigma_px))
            features.exposure_periods = cfg.features.defects.motion_blur_exposure_s / cfg.period_s
        return features

    def __post_init__(self) -> None:
        h, w = self.renderer.target.image.shape[:2]
        self._template_corners: list[list[float]] = np.asarray(self.tracker.polygon, float).tolist()
        self._target_corners = [[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]]

    def measure(
        self,
        k: int,
        t: float,
        world_from_camera: FloatArray,
        world_from_object: FloatArray,
        twist: FloatArray,
    ) -> tuple[FloatArray, str]:
        tracker = self.tracker
        # locked on the target, the tracker reads its interior only: the target alone is rendered
        # (no wall, no margin); a frame on which it searches keypoints over the whole image (a
        # doubted fit's verification) is tracked again from the same state on the full rendering
        target_only = (
            self.target_only
            and tracker.tracking
            and not tracker.intrinsics.distorted
            and self._reads_inside(world_from_camera, world_from_object)
        )
        before, searched = tracker.state(), tracker.matcher.frames_matched
        track, depth = self._track(t, world_from_camera, world_from_object, twist, target_only)
        self.alone += target_only
        if target_only and tracker.matcher.frames_matched != searched:
            self.retracked += 1
            tracker.restore(before)
            track, depth = self._track(t, world_from_camera, world_from_object, twist, False)
        if track.ok and depth is not None:  # tracked without depth: lift where the fit reads
            track = self._lift(track, depth)
        self.frames += 1
        if not track.ok:
            self.lost += 1
            return np.full((len(track.valid), 3), np.nan), "lost"
        points = np.where(track.valid[:, None], track.points, np.nan)
        return np.asarray(points, dtype=float), ""

    def _reads_inside(self, world_from_camera: FloatArray, world_from_object: FloatArray) -> bool:
        """Whether the aligner, starting from the tracker's last fit, reads only pixels that the
        target alone renders as the full rendering does: the template's inset from the target's
        border (true poses), less twice how far the last fit lies from the true template now
        (``lag``: the aligner starts from the last fit or from its constant-velocity prediction,
        one period's motion further), at least ``reach_px`` beyond the border's blended pixel
        (1 px) and the motion blur's reach (its kernel's radius, for an image motion of about
        ``lag`` per period)."""
        last = self.tracker.template_in_frame()
        if last is None or self.reach_px is None or self.renderer.roi_margin_px is None:
            return False  # (without the ROI mode the renderer draws whole frames)
        h = self.renderer.homography(world_from_camera, world_from_object)
        true_template = map_points(h, self._template_corners)
        target = map_points(h, self._target_corners)
        lag = max(math.hypot(x - u, y - v) for (x, y), (u, v) in zip(last, true_template, strict=True))
        inset = math.inf
        for i in range(len(target)):
            (ax, ay), (bx, by) = target[i], target[(i + 1) % len(target)]
            length = math.hypot(bx - ax, by - ay)
            if not length > 0.0:
                return False
            for px, py in true_template:
                inset = min(inset, abs((bx - ax) * (py - ay) - (by - ay) * (px - ax)) / length)
        if not math.isfinite(lag) or not math.isfinite(inset):
            return False
        blur_px = math.ceil(0.5 * lag * self.exposure_periods) + 1 if self.exposure_periods > 0 else 0
        return inset - 2.0 * lag >= self.reach_px + 1 + blur_px

    def _track(
        self,
        t: float,
        world_from_camera: FloatArray,
        world_from_object: FloatArray,
        twist: FloatArray,
        target_only: bool,
    ) -> tuple[FrameTrack, DeferredDepth | None]:
        """Render and track one frame; the depth to lift from (None: the tracker lifted from the
        whole depth image, with a distorted lens)."""
        start = time.perf_counter()
        grey, depth = self.renderer.render_grey(
            world_from_camera, world_from_object, t, twist, target_only=target_only
        )
        self.render_ms += (time.perf_counter() - start) * 1e3
        frame_depth = None
        if self.tracker.intrinsics.distorted:  # the tracker undistorts the whole depth image
            start = time.perf_counter()
            frame_depth = depth.frame()
            self.render_ms += (time.perf_counter() - start) * 1e3
        track = self.tracker.step(Frame(round(t * 1e9), grey, frame_depth))
        self.track_ms += track.time_ms
        return track, (depth if frame_depth is None else None)

    def _lift(self, track: FrameTrack, depth: DeferredDepth) -> FrameTrack:
        """The tracker's 3D features of ``track`` (tracked without depth): ``lift_features`` on the
        depth made over the pixels it reads, as ``Tracker.step`` lifts them from a whole frame: the
        plane fit's sub-grid of the shrunk template (plane mode), else the template's bounding box
        and the windows around the feature pixels."""
        tracker = self.tracker
        lift = tracker.config.lift
        region = map_pixels(track.H, tracker.polygon)
        start = time.perf_counter()
        grid = _plane_grid(region, lift, self.renderer.size) if lift.mode == "plane" else None
        if grid is not None:
            frame_depth = depth.frame(*grid)
        else:
            reads = _reads(region, track.pixels, lift.window_px, self.renderer.size)
            frame_depth = depth.frame(reads if reads is not None else (0, 0, 0, 0))
        self.render_ms += (time.perf_counter() - start) * 1e3
        start = time.perf_counter()
        points, valid = lift_features(
            track.pixels, frame_depth, tracker.intrinsics, region, lift, compiled=self.compiled_fit
        )
        self.track_ms += (time.perf_counter() - start) * 1e3
        return replace(track, points=points, valid=valid)

    def timing_ms(self) -> dict[str, float]:
        """Mean render and track time per frame (ms)."""
        frames = max(self.frames, 1)
        return {"render": round(self.render_ms / frames, 4), "track": round(self.track_ms / frames, 4)}


def _reads(
    region_px: FloatArray, pixels: FloatArray, window_px: int, size: tuple[int, int]
) -> tuple[int, int, int, int] | None:
    """The frame window ``(x0, y0, x1, y1)`` (end exclusive) holding every depth pixel that
    ``lift_features`` reads for this region polygon (M, 2) and these feature pixels (n, 2): the
    plane fit samples inside the region shrunk towards its centre (inside its bounding box), the
    pixel mode a ``window_px`` window around each feature; 2 px of slack. None when not finite."""
    pts = np.concatenate([np.asarray(region_px, float), np.asarray(pixels, float)])
    if not np.all(np.isfinite(pts)):
        finite = pts[np.all(np.isfinite(pts), axis=1)]
        if len(finite) == 0:
            return None
        pts = finite
    pad = window_px // 2 + 2
    w, h = size
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    x0, y0 = max(math.floor(lo[0]) - pad, 0), max(math.floor(lo[1]) - pad, 0)
    x1, y1 = min(math.ceil(hi[0]) + pad + 1, w), min(math.ceil(hi[1]) + pad + 1, h)
    return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None


def _plane_grid(
    region_px: FloatArray, lift: LiftConfig, size: tuple[int, int]
) -> tuple[tuple[int, int, int, int], int] | None:
    """The pixels the plane fit of ``lift_features`` samples for this region polygon (M, 2): the
    window ``(x0, y0, x1, y1)`` (end exclusive) and the step of its regular sub-grid
    (:func:`vscli.tracking.features.plane_sample_box`), or None."""
    poly = np.asarray(region_px, float)
    if not np.all(np.isfinite(poly)):
        return None
    box = plane_sample_box(poly, size, lift)
    if box is None:
        return None
    _, lo, hi, step = box
    return (lo[0], lo[1], hi[0] + 1, hi[1] + 1), step
