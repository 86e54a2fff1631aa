"""The simulation config (kind ``simulate``): robot, scene, feature source, controller, EKF.

``SimulationConfig()`` is the built-in default task of ``vscli simulate``: the iiwa 7 with an
eye-in-hand D435i-class camera approaches a static planar target along the reference trajectory
(t_f = 6 s), ideal features, the proposed controller with the EKF. SI units (m, s, rad) unless a
suffix says otherwise (``_deg``, ``_hz``, ``_px``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BeforeValidator, Field, field_validator, model_validator

from vscli.config.base import ConfigModel
from vscli.estimation.config import (
    PAPER_CHI,
    PAPER_GAMMA,
    PAPER_PERIOD_S,
    PAPER_SIGMA,
    Covariance,
    EstimateConfig,
    covariance_block,
)
from vscli.geometry import rotvec_to_matrix
from vscli.scene.config import CameraConfig, DefectsConfig, ObjectMotionConfig, TargetConfig
from vscli.tracking.config import TrackConfig

__all__ = [
    "ControllerConfig",
    "EkfConfig",
    "FeaturesConfig",
    "GainConfig",
    "ObjectConfig",
    "OutcomeConfig",
    "PoseConfig",
    "RobotConfig",
    "SimulationConfig",
    "TaskConfig",
]

Vec3 = tuple[float, float, float]
FloatArray = NDArray[np.float64]

# The camera sits 4 cm ahead of the flange, 6 cm off its axis, looking along the flange's z axis,
# its image rows along the flange's x axis (a RealSense on a side bracket).
DEFAULT_HAND_EYE: list[list[float]] = [
    [0.0, 1.0, 0.0, 0.0],
    [-1.0, 0.0, 0.0, 0.06],
    [0.0, 0.0, 1.0, 0.04],
    [0.0, 0.0, 0.0, 1.0],
]
# Elbow up, flange pointing down at a table in front of the robot.
DEFAULT_Q0: list[float] = [0.0, 0.55, 0.0, -1.45, 0.0, 1.15, 0.0]


# ``auto`` for the compiled kernels (``robot.compiled_joint_loop``, ``features.compiled_plane_fit``,
# ``controller.compiled``): compiled when what they save over the run's vision periods pays for
# loading them, once per process (numba's import and the kernels' cached machine code). Measured
# on the 2-core VM of docs/performance.md (2026-12-18, "The compiled kernels' choice" and "Round
# 10"), in loop wall time: the load 0.41-0.42 s, plus ~0.045 s of CPU for the EKF's and the
# controller's kernels; the iiwa 7's 1 kHz joint loop 0.6 ms per period faster (0.7 with the
# tracker in the loop), the tracker's plane fit 0.3 ms, the EKF's step and the controller's
# solvers 0.12 ms; any kernel brings the compiled check between samples (and, on the free
# camera, its motion): 0.14 ms.
COMPILED_LOAD_S = 0.47
COMPILED_JOINT_LOOP_SAVES_S = 0.6e-3
COMPILED_PLANE_FIT_SAVES_S = 0.3e-3
COMPILED_CONTROL_SAVES_S = 0.12e-3
COMPILED_CHECK_SAVES_S = 0.14e-3


def break_even_periods(saves_s: float) -> int:
    """The fewest vision periods over which kernels saving ``saves_s`` per period pay for their
    load (:data:`COMPILED_LOAD_S`): where ``auto`` compiles them."""
    return math.ceil(COMPILED_LOAD_S / saves_s)


# with every kernel on auto (the defaults), compiled from this many vision periods on: the arm
# with ideal features, the arm with the tracker, the free camera with the tracker and with ideal
# features (vscli.simulation.scenario.compiled_kernels)
_SHARED_SAVES_S = COMPILED_CHECK_SAVES_S + COMPILED_CONTROL_SAVES_S
COMPILED_LOOP_MIN_PERIODS = break_even_periods(_SHARED_SAVES_S + COMPILED_JOINT_LOOP_SAVES_S)
_BOTH_MIN_PERIODS = break_even_periods(
    _SHARED_SAVES_S + COMPILED_JOINT_LOOP_SAVES_S + COMPILED_PLANE_FIT_SAVES_S
)
_FIT_MIN_PERIODS = break_even_periods(_SHARED_SAVES_S + COMPILED_PLANE_FIT_SAVES_S)
COMPILED_CONTROL_MIN_PERIODS = break_even_periods(_SHARED_SAVES_S)


def auto_choice(value: Any) -> bool | str:
    """A ``bool | "auto"`` config value: one message for the union (pydantic would report each
    member)."""
    if isinstance(value, bool):
        return value
    text = value.strip().lower() if isinstance(value, str) else None
    if text in ("true", "false", "auto"):
        return {"true": True, "false": False}.get(text, "auto")
    raise ValueError("expected true, false or auto")


# a compiled kernel's key: true, false or auto, in one message (auto_choice)
AutoChoice = Annotated[bool | Literal["auto"], BeforeValidator(auto_choice)]


class RobotConfig(ConfigModel):
    """The robot carrying the camera and its low-level joint-velocity loop."""

    kind: Literal["iiwa7", "free_camera"] = Field(
        "iiwa7",
        description="iiwa7: KUKA LBR iiwa 7 R800 (or robot.urdf) with joint limits and velocity lag; "
        "free_camera: a perfect velocity generator holding the camera twist exactly over each period",
    )
    urdf: Path | None = Field(None, description="another robot's URDF; null = the shipped iiwa 7 R800")
    flange_frame: str | None = Field(
        None, description="URDF frame the camera is mounted on; null = the last frame of the URDF"
    )
    hand_eye: list[list[float]] = Field(
        DEFAULT_HAND_EYE, description="flange_from_camera: 4x4 rigid transform (rows, metres)"
    )
    q0: list[float] = Field(DEFAULT_Q0, description="initial joint positions (rad)")
    velocity_lag_s: float = Field(
        0.01, ge=0, description="time constant of the first-order joint velocity tracking (s); 0 = perfect"
    )
    control_rate_hz: float = Field(
        1000.0,
        gt=0,
        description="rate of the low-level joint velocity loop (Hz), rounded to a whole "
        "number of steps per vision period",
    )
    dls_damping: float = Field(
        0.05, ge=0, description="largest damping μ of the damped least squares (m, rad scale)"
    )
    dls_threshold: float = Field(
        0.05, gt=0, description="smallest singular value of J below which the damping sets in"
    )
    speed_fraction: float = Field(
        0.8, gt=0, le=1, description="fraction of each joint's speed limit the camera limits may use"
    )
    linear_share: float = Field(
        0.5, gt=0, lt=1, description="share of the joint speed budget given to ‖v‖ (the rest to ‖ω‖)"
    )
    v_max: float = Field(
        0.25, gt=0, description="task cap on the camera's linear speed ‖v‖ (m/s), on top of the joint limits"
    )
    w_max: float = Field(
        0.8,
        gt=0,
        description="task cap on the camera's angular speed ‖ω‖ (rad/s), on top of joint limits",
    )
    compiled_joint_loop: AutoChoice = Field(
        "auto",
        description="run the low-level joint loop through the compiled kernel (numba; same arithmetic to "
        "round-off, ~8x faster per period; loading numba costs ~0.4 s of CPU once per process); false = "
        "pinocchio per substep; auto = compiled when the run's compiled kernels save more than their "
        f"load: with ideal features from {COMPILED_LOOP_MIN_PERIODS} vision periods, with the tracker's "
        f"compiled plane fit from {_BOTH_MIN_PERIODS} "
        "(docs/simulation.md)",
    )
    check_path: bool = Field(
        True,
        description="before the run, follow the reference's camera path by inverse kinematics from q0 "
        "and refuse the task at the first point beyond a joint limit or out of reach",
    )

    @field_validator("hand_eye")
    @classmethod
    def _check_shape(cls, value: list[list[float]]) -> list[list[float]]:
        if len(value) != 4 or any(len(row) != 4 for row in value):
            raise ValueError("a 4x4 matrix (4 rows of 4 numbers)")
        return value


class PoseConfig(ConfigModel):
    """A pose ``camera_from_object``: the object (target) frame seen from the camera."""

    position_m: Vec3 = Field((0.0, 0.0, 0.4), description="target centre in the camera frame (m)")
    rotation_deg: Vec3 = Field(
        (0.0, 0.0, 0.0),
        description="target rotation w.r.t. the camera as a rotation vector (deg); 0 = fronto-parallel",
    )

    def matrix(self) -> FloatArray:
        """The pose (4, 4)."""
        out = np.eye(4)
        out[:3, :3] = rotvec_to_matrix(np.deg2rad(self.rotation_deg))
        out[:3, 3] = self.position_m
        return out


class TaskConfig(ConfigModel):
    """Start and goal of the task: where the target is seen at t = 0 and where it must be seen."""

    start: PoseConfig = Field(
        default_factory=lambda: PoseConfig(position_m=(0.06, -0.04, 0.55), rotation_deg=(8.0, -6.0, 25.0)),
        description="camera_from_object at t = 0 (places the object in the world)",
    )
    goal: PoseConfig = Field(
        default_factory=lambda: PoseConfig(position_m=(0.0, 0.0, 0.35), rotation_deg=(0.0, 0.0, 0.0)),
        description="desired camera_from_object: the target features s*_f",
    )


class ObjectConfig(ConfigModel):
    """How the object moves (``world_from_object(t)``); the vscli.scene motions."""

    motion: Literal["static", "conveyor", "handheld"] = Field(
        "static",
        description="static; conveyor (constant velocity); handheld (smooth seeded translation and "
        "rotation, like a person moving the object)",
    )
    start_s: float = Field(0.0, ge=0, description="time at which the object starts moving (s)")
    velocity_mps: Vec3 = Field(
        (0.02, 0.0, 0.0), description="conveyor: constant velocity [x, y, z] in the world frame (m/s)"
    )
    amplitude_m: Vec3 = Field((0.03, 0.03, 0.02), description="handheld: peak translation per world axis (m)")
    rotation_amplitude_deg: Vec3 = Field(
        (5.0, 5.0, 8.0), description="handheld: peak rotation about the object axes (deg)"
    )
    frequency_hz: float = Field(0.4, gt=0, description="handheld: highest frequency of the seeded sinusoids")
    n_harmonics: int = Field(3, ge=1, le=16, description="handheld: sinusoids summed per axis")
    ramp_s: float = Field(1.0, ge=0, description="handheld: smooth fade-in after start_s (s)")

    def motion_config(self) -> ObjectMotionConfig:
        """The same motion as the scene's :class:`ObjectMotionConfig`."""
        data = self.model_dump()
        data["kind"] = data.pop("motion")
        return ObjectMotionConfig(**data)


class FeaturesConfig(ConfigModel):
    """Where the 3D features come from."""

    source: Literal["ideal", "tracker"] = Field(
        "ideal",
        description="ideal: exact projection of the target features (plus noise_m); tracker: the ZNCC "
        "tracker and depth lifting on RGB-D frames rendered from the true poses",
    )
    noise_m: float = Field(0.0, ge=0, description="ideal: Gaussian noise std added per axis (m)")
    tracking: TrackConfig = Field(
        default_factory=lambda: TrackConfig.model_validate({}),
        description="tracker: config of the tracker (kind track)",
    )
    defects: DefectsConfig = Field(
        default_factory=DefectsConfig.off, description="tracker: sensor defects of the rendered frames"
    )
    max_lost_frames: int = Field(
        10, ge=1, description="tracker: stop the run when this many consecutive frames are lost"
    )
    render_roi_margin_px: int | None = Field(
        32,
        ge=0,
        description="tracker: render only the target's bounding box grown by this many pixels (the rest "
        "of the frame black, no depth): about 1.5x faster frames, summaries within 2e-5 of the whole "
        "frame's (docs/performance.md); null = the whole frame",
    )
    render_target_only: bool = Field(
        True,
        description="tracker: while it is locked on the target and its aligner cannot read the "
        "target's border, render the target alone (no wall, no margin); a frame on which it "
        "searches keypoints is tracked again on the full rendering. The same timeseries.csv on "
        "paper_exp2 (docs/scene.md); false = the full rendering on every frame",
    )
    compiled_plane_fit: AutoChoice = Field(
        "auto",
        description="tracker: fit the 3D features' plane with the compiled kernel (numba; the same fit "
        "to round-off, ~3x faster per frame); false = NumPy; auto = compiled when the run's compiled "
        "kernels save more than their load (robot.compiled_joint_loop): on the free camera from "
        f"{_FIT_MIN_PERIODS} vision periods (docs/simulation.md)",
    )


class GainConfig(ConfigModel):
    """Landing function (30) and α of the gain law (31)."""

    beta: float = Field(0.1, gt=0, le=1, description="landing gain scale β once the RMSE is below e_L")
    e_L: float = Field(0.005, ge=0, description="RMSE below which l = β (m)")  # noqa: N815
    e_H: float = Field(0.05, gt=0, description="RMSE above which l = 1 (m)")  # noqa: N815
    noise_level: float = Field(
        0.002, ge=0, description="RMSE below which α = 1 (m), with alpha_one_below_noise"
    )
    alpha_one_below_noise: bool = Field(
        True,
        description="extension (not in the paper, from the authors' lab library): α = 1 when the RMSE "
        "is below noise_level; false = the paper's α = ‖e‖/‖e_I‖ at every step",
    )

    @model_validator(mode="after")
    def _check_order(self) -> GainConfig:
        if not self.e_L < self.e_H:
            raise ValueError("e_L < e_H")
        return self


class EkfConfig(ConfigModel):
    """Covariances of the velocity EKF (19)-(22): Γ and Σ per ``reference_period_s`` (scaled
    linearly with the vision period, so the same values serve every frame rate), X per measurement."""

    gamma: Covariance = Field(
        list(PAPER_GAMMA), description="Γ: v_d random walk per reference period, 6 variances (paper)"
    )
    sigma: Covariance = Field(
        PAPER_SIGMA, description="Σ: feature process noise per reference period (m²) (paper: 1e-9)"
    )
    chi: Covariance = Field(PAPER_CHI, description="X: feature measurement noise (m²) (paper: 1e-7)")
    model: Literal["exact", "euler"] = Field("exact", description="process model: exact (20) or euler")
    initial_velocity_std: tuple[float, float] = Field(
        (0.01, 0.03), description="initial std of the v_d estimate: linear (m/s), angular (rad/s)"
    )
    reference_period_s: float = Field(
        PAPER_PERIOD_S,
        gt=0,
        description="period (s) Γ and Σ are given for; default 1/30 s (the paper's 30 Hz)",
    )
    tuned_from: Path | None = Field(
        None,
        description="tuning.json of a `vscli estimate --tune` run: its chosen gamma, sigma, chi and "
        "reference period replace the values above; null: use them",
    )

    @field_validator("tuned_from")
    @classmethod
    def _check_tuned_from(cls, value: Path | None) -> Path | None:
        if value is not None:
            read_tuned_covariances(value)
        return value

    def estimate_config(self, period_s: float | None = None) -> EstimateConfig:
        """This EKF as the estimation package's :class:`EstimateConfig`. ``period_s`` (the vision
        period) is not needed: Γ and Σ are per ``reference_period_s`` and scaled per step."""
        values: dict[str, Any] = {
            "gamma": self.gamma,
            "sigma": self.sigma,
            "chi": self.chi,
            "reference_period_s": self.reference_period_s,
        }
        if self.tuned_from is not None:
            values.update(read_tuned_covariances(self.tuned_from))
        return EstimateConfig(model=self.model, initial_velocity_std=self.initial_velocity_std, **values)


def read_tuned_covariances(path: Path) -> dict[str, Any]:
    """``gamma``, ``sigma``, ``chi`` and ``reference_period_s`` chosen by ``vscli estimate --tune``
    (its ``tuning.json``); ``ValueError`` naming the file and the key when it is not one."""
    path = Path(path)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(
            f"{path}: expected the tuning.json of `vscli estimate --tune` ({type(err).__name__})"
        ) from None
    chosen = record.get("chosen") if isinstance(record, dict) else None
    if not isinstance(chosen, dict) or not all(k in chosen for k in ("gamma", "sigma", "chi")):
        raise ValueError(
            f"{path}: chosen: expected gamma, sigma and chi (a tuning.json of `vscli estimate --tune`)"
        )
    period = record.get("reference_period_s")
    if not isinstance(period, int | float) or not period > 0:
        raise ValueError(f"{path}: reference_period_s: expected a positive period in seconds")
    try:
        covariance_block(chosen["gamma"], 6, "gamma")
        covariance_block(chosen["sigma"], 3, "sigma")
        covariance_block(chosen["chi"], 3, "chi")
    except ValueError as err:
        raise ValueError(f"{path}: chosen: {err}") from None
    return {
        "gamma": chosen["gamma"],
        "sigma": chosen["sigma"],
        "chi": chosen["chi"],
        "reference_period_s": float(period),
    }


class ControllerConfig(ConfigModel):
    """The visual controller (24)-(31) or the classic baseline."""

    kind: Literal["proposed", "classic"] = Field(
        "proposed",
        description="proposed: reference over t_f, feed-forward (26), gain law (31), EKF compensation; "
        "classic: v = -λ L^† (s - s*_f) with a constant gain, no reference",
    )
    use_ekf: bool = Field(True, description="add -v̂_d of the EKF to the command (24)")
    t_f: float = Field(6.0, gt=0, description="duration of the reference trajectory (s)")
    gain: GainConfig = Field(
        default_factory=lambda: GainConfig.model_validate({}), description="gain law parameters"
    )
    classic_gain: float = Field(1.0, gt=0, description="classic: constant gain λ (1/s)")
    ekf: EkfConfig = Field(default_factory=lambda: EkfConfig.model_validate({}), description="velocity EKF")
    compiled: AutoChoice = Field(
        "auto",
        description="run the EKF's usual step (the exact model, every feature measured) and the proposed "
        "controller's solvers (L^† e, the feed-forward's rigid fit) through compiled kernels (numba; the "
        "same equations to round-off, ~3x faster per period); false = NumPy; auto = compiled when the "
        "run's compiled kernels save more than their load (robot.compiled_joint_loop): on the free camera "
        f"with ideal features from {COMPILED_CONTROL_MIN_PERIODS} vision periods (docs/simulation.md)",
    )


class OutcomeConfig(ConfigModel):
    """How a run's outcome (summary.json ``outcome``) and its cause are decided."""

    tolerance_m: float = Field(
        0.001, gt=0, description="converged: the true feature RMSE ends and stays below this (m)"
    )
    tolerance_fraction: float | None = Field(
        0.015,
        gt=0,
        description="converged: also below this fraction of the goal features' RMS distance from their "
        "centroid (the target's size in feature space: 69 mm for the default target, so 1.5% = 1.04 mm "
        "leaves tolerance_m binding; a 1 cm target gets 0.05 mm); null = tolerance_m alone",
    )
    settle_s: float = Field(
        1.0,
        gt=0,
        description="converged: for at least this long at the end, after t_f for the proposed controller (s)",
    )
    envelope_m: float = Field(
        0.05, gt=0, description="diverged: the true RMSE after the approach leaves this envelope (m)"
    )
    growth_factor: float = Field(
        3.0,
        gt=1,
        description="diverged: the true RMSE in the last fifth of the run after the approach exceeds this "
        "multiple of its maximum before (and the tolerance)",
    )
    singularity_shortfall_mps: float = Field(
        0.02,
        gt=0,
        description="singularity: the executed linear twist misses the commanded one by more than this "
        "(m/s) while the damped least squares are active (σ_min(J) < robot.dls_threshold)",
    )
    singularity_shortfall_radps: float = Field(
        0.1, gt=0, description="singularity: the same for the angular twist (rad/s)"
    )
    singularity_sigma_min: float = Field(
        0.01,
        ge=0,
        description="singularity: or the manipulability, the smallest singular value of the camera "
        "Jacobian, falls below this (whatever the shortfall)",
    )
    twist_limit_tolerance: float = Field(
        0.02,
        ge=0,
        description="check executed_twist_within_limits: relative slack on v_M, ω_M for the executed "
        "twist (the joint velocity lag blends two commands, each within its own limits)",
    )
    dv_noise_floor_m: float | None = Field(
        None,
        ge=0,
        description="check dV_within_bound: per-feature noise ε (m) behind the floor 2√n ε (‖e_k‖ + "
        "‖e_k+1‖) + n ε² on ΔV; null = max(features.noise_m·√3, hidden_oscillation_tol_m) (ideal) or "
        "controller.gain.noise_level (tracker)",
    )

    @model_validator(mode="after")
    def _check_tolerance_inside_envelope(self) -> OutcomeConfig:
        # converged (below tolerance_m) and diverged (beyond envelope_m) must not overlap
        if not self.tolerance_m < self.envelope_m:
            raise ValueError(
                f"tolerance_m < envelope_m (converged below {self.tolerance_m:g} m, diverged beyond "
                f"{self.envelope_m:g} m)"
            )
        return self


class SimulationConfig(ConfigModel):
    """A closed-loop visual tracking task on a simulated robot with an eye-in-hand RGB-D camera."""

    duration_s: float = Field(10.0, gt=0, description="simulated time (s)")
    seed: int = Field(0, ge=0, description="seed of every random choice (object motion, noise)")
    fps: float = Field(30.0, gt=0, description="vision rate (Hz); the sampling period T = 1/fps")
    camera: CameraConfig = Field(
        default_factory=lambda: CameraConfig.model_validate({}), description="camera intrinsics"
    )
    target: TargetConfig = Field(
        default_factory=lambda: TargetConfig.model_validate({}), description="the planar target"
    )
    robot: RobotConfig = Field(
        default_factory=lambda: RobotConfig.model_validate({}), description="robot and low-level loop"
    )
    task: TaskConfig = Field(
        default_factory=lambda: TaskConfig.model_validate({}), description="start and goal"
    )
    object: ObjectConfig = Field(
        default_factory=lambda: ObjectConfig.model_validate({}), description="object motion"
    )
    features: FeaturesConfig = Field(
        default_factory=lambda: FeaturesConfig.model_validate({}), description="feature source"
    )
    controller: ControllerConfig = Field(
        default_factory=lambda: ControllerConfig.model_validate({}), description="controller"
    )
    outcome: OutcomeConfig = Field(
        default_factory=lambda: OutcomeConfig.model_validate({}),
        description="how the outcome and its cause are decided",
    )
    hidden_oscillation_tol_m: float = Field(
        1e-5,
        ge=0,
        description="a period counts as a hidden oscillation when the continuous error RMSE, against "
        "the reference as the sampled-data model predicts it inside the period, rises by more than "
        "this above its running minimum inside the period (m)",
    )

    @model_validator(mode="after")
    def _check_rates(self) -> SimulationConfig:
        # the low-level loop runs a whole number (>= 1) of steps per vision period: a vision rate
        # above the joint loop's would silently run that loop at the vision rate instead
        if self.fps > self.robot.control_rate_hz:
            raise ValueError(
                f"fps {self.fps:g} Hz at most robot.control_rate_hz ({self.robot.control_rate_hz:g} Hz, "
                "the joint loop runs whole steps per vision period)"
            )
        if self.duration_s < self.period_s - 1e-12:
            raise ValueError(
                f"duration_s {self.duration_s:g} s of at least one vision period "
                f"(1/fps = {self.period_s:g} s)"
            )
        return self

    @property
    def period_s(self) -> float:
        """The vision sampling period T (s)."""
        return 1.0 / self.fps

    @property
    def n_periods(self) -> int:
        """Number of vision periods simulated."""
        return max(1, math.floor(self.duration_s * self.fps + 1e-9))

    @property
    def substeps(self) -> int:
        """Low-level steps per vision period, ``round(T · control_rate_hz)`` (at least 1)."""
        return max(1, round(self.period_s * self.robot.control_rate_hz))
