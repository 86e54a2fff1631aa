"""The scene config (kind ``scene``): camera, target, camera and object motion, defects.

``SceneConfig()`` is the built-in default scene of ``vscli dataset synth``: about 10 s at 30 fps of a
RealSense D435i-class camera held by hand about 0.5 m in front of a 0.20 m wide textured target,
with mild realistic defects. Units are SI (m, s, rad) unless a suffix says otherwise (``_px``,
``_deg``, ``_hz``).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, PositiveFloat, field_validator, model_validator

from vscli.config.base import ConfigModel
from vscli.recordings.camera import DISTORTION_LENGTHS
from vscli.recordings.sequence import CameraIntrinsics

__all__ = [
    "BackgroundConfig",
    "CameraConfig",
    "CameraMotionConfig",
    "DefectsConfig",
    "IlluminationConfig",
    "ObjectMotionConfig",
    "OccluderConfig",
    "SceneConfig",
    "TargetConfig",
]

Vec3 = tuple[float, float, float]
Pixel = tuple[float, float]

_D435I = CameraIntrinsics.d435i()


class CameraConfig(ConfigModel):
    """Pinhole intrinsics of the simulated RGB-D camera (colour and depth registered)."""

    fx: float = Field(default=_D435I.fx, gt=0, description="focal length along u in pixels")
    fy: float = Field(default=_D435I.fy, gt=0, description="focal length along v in pixels")
    cx: float = Field(default=_D435I.cx, description="principal point u in pixels")
    cy: float = Field(default=_D435I.cy, description="principal point v in pixels")
    width: int = Field(default=_D435I.width, gt=0, description="image width in pixels")
    height: int = Field(default=_D435I.height, gt=0, description="image height in pixels")
    depth_scale: float = Field(
        default=_D435I.depth_scale,
        gt=0,
        description="16-bit depth units per metre (5000 = TUM); depths are quantised to it",
    )
    distortion: tuple[float, ...] = Field(
        default=(),
        description="lens distortion the frames are rendered with, OpenCV order k1 k2 p1 p2 [k3 ...]"
        " (4, 5, 8, 12 or 14 values; empty = ideal pinhole); written to camera.yaml",
    )

    @field_validator("distortion")
    @classmethod
    def _check_distortion(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if len(value) not in (0, *DISTORTION_LENGTHS) or not all(math.isfinite(v) for v in value):
            raise ValueError("expected 4, 5, 8, 12 or 14 finite numbers (k1 k2 p1 p2 [k3 ...]) or none")
        return value

    def intrinsics(self) -> CameraIntrinsics:
        """These intrinsics as the :class:`CameraIntrinsics` every sequence carries."""
        return CameraIntrinsics(
            fx=self.fx,
            fy=self.fy,
            cx=self.cx,
            cy=self.cy,
            width=self.width,
            height=self.height,
            distortion=tuple(self.distortion) if self.distortion else (0.0,) * 5,
            depth_scale=self.depth_scale,
        )


class TargetConfig(ConfigModel):
    """The planar textured target: a photograph printed ``width_m`` wide on the object."""

    texture: str = Field(
        default="builtin",
        description="target image: 'builtin' (a real photograph shipped with vscli) or an image path",
    )
    width_m: float = Field(default=0.20, gt=0, description="metric width of the target image in metres")
    template: list[Pixel] | None = Field(
        default=None,
        description="tracked region: polygon [[u, v], ...] in target pixels; null = a quad inset 10% "
        "from the border",
    )
    features: list[Pixel] | None = Field(
        default=None,
        description="target feature pixels [[u, v], ...] inside the template; null = 6 well-spread points",
    )
    n_features: int = Field(
        default=6, ge=1, le=64, description="number of default features when 'features' is null"
    )

    @model_validator(mode="after")
    def _check_polygon(self) -> TargetConfig:
        if self.template is not None and len(self.template) < 3:
            raise ValueError("template: a polygon of at least 3 vertices [[u, v], ...]")
        if self.template is not None:
            from vscli.recordings.target import polygon_problem

            problem = polygon_problem(self.template, check_area=False)  # build_target checks the area
            if problem is not None:
                raise ValueError(f"template: {problem}")
        return self


class CameraMotionConfig(ConfigModel):
    """How the camera moves in the world (``world_from_camera(t)``)."""

    kind: Literal["static", "scripted", "replay", "pendant"] = Field(
        default="scripted",
        description="static; scripted (smooth seeded sinusoids around the start pose, looking at the "
        "target); replay (a TUM pose file, re-centred on the start pose); pendant (teach-pendant "
        "jogging: piecewise-constant twists along one camera axis at a time, each jog undone later)",
    )
    distance_m: float = Field(
        default=0.5, gt=0, description="start distance from the camera to the target centre"
    )
    start_offset_m: Vec3 = Field(
        default=(0.0, 0.0, 0.0),
        description="start position offset [x, y, z] in the target frame (m), added to the standoff",
    )
    amplitude_m: Vec3 = Field(
        default=(0.06, 0.04, 0.08),
        description="scripted: peak translation amplitude per axis [x, y, z] in metres",
    )
    rotation_amplitude_deg: Vec3 = Field(
        default=(3.0, 3.0, 5.0),
        description="scripted: peak rotation jitter about the camera axes [x, y, z] on top of looking "
        "at the target",
    )
    frequency_hz: float = Field(
        default=0.5,
        gt=0,
        description="scripted: highest frequency of the sinusoids (the others are seeded below it)",
    )
    n_harmonics: int = Field(default=3, ge=1, le=16, description="scripted: sinusoids summed per axis")
    trajectory: str = Field(
        default="../shared/data/trajectories/freiburg1_xyz-groundtruth.txt",
        description="replay: TUM pose file 't tx ty tz qx qy qz qw' (relative paths from the working folder)",
    )
    scale: float = Field(default=0.5, gt=0, description="replay: factor applied to the replayed translations")
    rotation_scale: float = Field(
        default=0.2,
        ge=0,
        description="replay: fraction of the recorded rotation kept on top of looking at the target",
    )
    time_offset_s: float = Field(
        default=0.0, ge=0, description="replay: seconds skipped at the start of the file"
    )
    pendant_speed_mps: float = Field(default=0.03, gt=0, description="pendant: linear jog speed (m/s)")
    pendant_rate_deg_s: float = Field(default=5.0, gt=0, description="pendant: angular jog rate (deg/s)")
    pendant_jog_s: float = Field(default=1.5, gt=0, description="pendant: duration of one jog (s)")
    pendant_pause_s: float = Field(default=0.5, ge=0, description="pendant: rest after each jog (s)")
    commanded: bool = Field(
        default=False,
        description="write camera_twist.txt: the camera's per-period body twist as if commanded "
        "(then v_d excludes it); false = open loop (v_c = 0, v_d is the whole relative twist)",
    )


class ObjectMotionConfig(ConfigModel):
    """How the object (and the target on it) moves in the world (``world_from_object(t)``)."""

    kind: Literal["static", "conveyor", "handheld"] = Field(
        default="static",
        description="static; conveyor (constant velocity); handheld (smooth seeded random translation "
        "and rotation)",
    )
    start_s: float = Field(default=0.0, ge=0, description="time at which the object starts moving (s)")
    velocity_mps: Vec3 = Field(
        default=(0.02, 0.0, 0.0), description="conveyor: constant velocity [x, y, z] in the world frame (m/s)"
    )
    amplitude_m: Vec3 = Field(
        default=(0.03, 0.03, 0.02), description="handheld: peak translation amplitude per world axis (m)"
    )
    rotation_amplitude_deg: Vec3 = Field(
        default=(5.0, 5.0, 8.0), description="handheld: peak rotation amplitude about the object axes (deg)"
    )
    frequency_hz: float = Field(
        default=0.4, gt=0, description="handheld: highest frequency of the seeded sinusoids"
    )
    n_harmonics: int = Field(default=3, ge=1, le=16, description="handheld: sinusoids summed per axis")
    ramp_s: float = Field(
        default=1.0,
        ge=0,
        description="handheld: smooth (C2) fade-in after start_s, so the motion starts at rest",
    )


class IlluminationConfig(ConfigModel):
    """Global illumination: ``I' = gain(t) * I + offset(t)`` on every channel, saturated to [0, 255]."""

    gain: float = Field(default=1.0, gt=0, description="mean gain")
    offset: float = Field(default=0.0, description="mean offset in grey levels")
    gain_amplitude: float = Field(default=0.0, ge=0, description="amplitude of a slow sinusoidal gain drift")
    offset_amplitude: float = Field(
        default=0.0, ge=0, description="amplitude of a slow sinusoidal offset drift (grey levels)"
    )
    period_s: float = Field(default=8.0, gt=0, description="period of the drift (s)")

    @model_validator(mode="after")
    def _check_gain_stays_positive(self) -> IlluminationConfig:
        # gain(t) = gain + gain_amplitude sin(...): at 0 the renderer divides by it (a traceback,
        # or, near 0, thresholds beyond int64 that exhausted the memory); below 1/255 every texel
        # maps under one grey level, a black frame (use offset for that)
        if self.gain - self.gain_amplitude < 1.0 / 255.0:
            raise ValueError(
                f"gain - gain_amplitude of at least 1/255 (the smallest gain the drift reaches), got "
                f"{self.gain:g} - {self.gain_amplitude:g}; for black frames use a negative offset"
            )
        return self


class OccluderConfig(ConfigModel):
    """A flat card in front of the target, sliding across the template (also occludes depth)."""

    fraction: float = Field(
        default=0.0, ge=0, lt=1, description="fraction of the template's area the card covers; 0 = off"
    )
    aspect: float = Field(default=0.6, gt=0, description="card width / height")
    period_s: float = Field(default=6.0, gt=0, description="period of the back-and-forth sweep (s)")
    gap_m: float = Field(
        default=0.05, gt=0, description="card distance in front of the target plane (m), for its depth"
    )
    colour: tuple[int, int, int] = Field(
        default=(196, 152, 128), description="card colour RGB (a skin-like tone)"
    )


class DefectsConfig(ConfigModel):
    """Sensor and scene defects; every one can be switched off (0 / off)."""

    noise_sigma: float = Field(
        default=2.0, ge=0, description="Gaussian image noise std in grey levels; 0 = off"
    )
    illumination: IlluminationConfig = Field(
        default=IlluminationConfig(gain_amplitude=0.08, offset_amplitude=4.0),
        description="global illumination change",
    )
    occluder: OccluderConfig = Field(default=OccluderConfig(), description="moving occluder")
    motion_blur_exposure_s: float = Field(
        default=0.006,
        ge=0,
        description="exposure time for motion blur along the relative motion (s); 0 = off",
    )
    depth_noise_k: float = Field(
        default=0.004,
        ge=0,
        description="depth noise std sigma(z) = k z^2 in 1/m (RealSense-like: ~1 mm at 0.5 m); 0 = off",
    )
    depth_holes_fraction: float = Field(
        default=0.02, ge=0, lt=1, description="fraction of depth pixels lost in random blobs; 0 = off"
    )
    depth_hole_size_px: float = Field(
        default=24.0, gt=0, description="typical diameter of a depth hole blob (px)"
    )

    @classmethod
    def off(cls) -> DefectsConfig:
        """Every defect switched off (a clean, ideal sensor)."""
        return cls(
            noise_sigma=0.0,
            illumination=IlluminationConfig(),
            occluder=OccluderConfig(),
            motion_blur_exposure_s=0.0,
            depth_noise_k=0.0,
            depth_holes_fraction=0.0,
        )


class BackgroundConfig(ConfigModel):
    """A textured wall behind the target, fixed in the world."""

    texture: str = Field(
        default="noise",
        description="'noise' (seeded smooth colour noise), 'none' (black, no depth) or an image path",
    )
    distance_m: float = Field(
        default=1.0, gt=0, description="distance of the wall behind the target plane (m)"
    )
    size_m: tuple[PositiveFloat, PositiveFloat] = Field(
        default=(4.0, 3.0), description="wall width and height (m)"
    )


class SceneConfig(ConfigModel):
    """A synthetic RGB-D scene: a planar textured target seen by a moving RGB-D camera."""

    name: str = Field(default="synth", description="sequence name")
    seed: int = Field(
        default=0, ge=0, description="seed of every random choice (motions, noise); same seed = same frames"
    )
    fps: float = Field(default=30.0, gt=0, description="frame rate (Hz); the sampling period T = 1/fps")
    duration_s: float = Field(default=10.0, gt=0, description="sequence duration (s)")
    start_time_s: float = Field(
        default=0.0,
        ge=0,
        description="time stamp of the first frame (s), e.g. an epoch time for ROS tools that read 0 as "
        "'latest'; motions and defects run on the time since this first frame",
    )
    camera: CameraConfig = Field(default=CameraConfig(), description="camera intrinsics")
    target: TargetConfig = Field(default=TargetConfig(), description="the planar target")
    background: BackgroundConfig = Field(default=BackgroundConfig(), description="the background wall")
    camera_motion: CameraMotionConfig = Field(default=CameraMotionConfig(), description="camera motion")
    object_motion: ObjectMotionConfig = Field(default=ObjectMotionConfig(), description="object motion")
    defects: DefectsConfig = Field(default=DefectsConfig(), description="sensor and scene defects")
    png_compression: int = Field(
        default=1,
        ge=0,
        le=9,
        description="PNG compression of a TUM folder's PNG frames (the depth; the colour too with "
        "jpeg_quality null): 0 = stored (fastest to read, 1.8x larger), 1 = zlib run-length (the "
        "default: smallest measured and fastest compressed), 2-9 = zlib levels (slower, barely "
        "smaller); lossless at every level",
    )
    jpeg_quality: int | None = Field(
        default=95,
        ge=50,
        le=100,
        description="a TUM folder's colour frames as JPEG at this quality (lossy; the default 95 is the "
        "highest quality that keeps the default sequence within 150 MB: 146 MB, read ~1.5x faster than "
        "PNG, tracking figures within 0.2 % of PNG's, docs/scene.md); null = lossless PNG (266 MB); "
        "depth stays 16-bit PNG; bags and MCAP files store raw images (setting it for them is refused)",
    )

    @property
    def n_frames(self) -> int:
        """Number of frames, ``round(duration_s * fps)`` (at least 1)."""
        return max(1, round(self.duration_s * self.fps))
