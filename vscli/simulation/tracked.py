"""Tracker in the loop: RGB-D frames rendered from the true poses, tracked by the ZNCC tracker."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vscli.recordings.sequence import Frame
from vscli.scene.render import Renderer
from vscli.simulation.config import SimulationConfig
from vscli.simulation.scenario import Scenario
from vscli.tracking.tracker import Tracker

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
        tracker = Tracker(scenario.target, scenario.intrinsics, cfg.features.tracking)
        return cls(renderer, tracker)

    def measure(
        self,
        k: int,
        t: float,
        world_from_camera: FloatArray,
        world_from_object: FloatArray,
        twist: FloatArray,
    ) -> tuple[FloatArray, str]:
        start = time.perf_counter()
        frame = self.renderer.render(world_from_camera, world_from_object, t, twist)
        self.render_ms += (time.perf_counter() - start) * 1e3
        track = self.tracker.step(Frame(round(t * 1e9), frame.rgb, frame.depth_m))
        self.frames += 1
        self.track_ms += track.time_ms
        if not track.ok:
            self.lost += 1
            return np.full((len(track.valid), 3), np.nan), "lost"
        points = np.where(track.valid[:, None], track.points, np.nan)
        return np.asarray(points, dtype=float), ""

    def timing_ms(self) -> dict[str, float]:
        """Mean render and track time per frame (ms)."""
        frames = max(self.frames, 1)
        return {"render": round(self.render_ms / frames, 4), "track": round(self.track_ms / frames, 4)}
