"""Configuration of ``vscli estimate``: the sampled-data EKF of the object velocity (eqs. (19)-(22))."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, ValidationError, field_validator, model_validator

from vscli.config.base import ConfigModel

__all__ = [
    "PAPER_CHI",
    "PAPER_GAMMA",
    "PAPER_PERIOD_S",
    "PAPER_SIGMA",
    "EstimateConfig",
    "ResetConfig",
    "SettlingConfig",
    "SmootherConfig",
    "TuneConfig",
    "covariance_block",
]

FloatArray = NDArray[np.float64]

#: The paper's experiment values (MODEL.md section 4): Γ = diag(5 I3, 20 I3)·1e-7, Σ = 1e-9 I, X = 1e-7 I.
PAPER_GAMMA: tuple[float, ...] = (5e-7, 5e-7, 5e-7, 2e-6, 2e-6, 2e-6)
PAPER_SIGMA = 1e-9
PAPER_CHI = 1e-7
#: The period the paper's Γ and Σ are given for: its 30 Hz camera. Γ and Σ scale linearly with the
#: actual period (equivalent to a spectral density), so the same values serve 10, 30 and 60 fps.
PAPER_PERIOD_S = 1.0 / 30.0

Covariance = float | list[float] | list[list[float]]


def covariance_block(value: Covariance, size: int, name: str) -> FloatArray:
    """A covariance given as a scalar (``value·I``), a diagonal (``size`` values) or a full
    ``size x size`` matrix, as a (size, size) array; ``ValueError`` unless symmetric positive definite."""
    expected = (
        f"expected a positive variance, {size} positive variances or a symmetric positive-definite "
        f"{size}x{size} matrix"
    )
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        mat = float(arr) * np.eye(size)
    elif arr.shape == (size,):
        mat = np.diag(arr)
    elif arr.shape == (size, size):
        mat = arr
    else:
        raise ValueError(f"{expected}, got shape {arr.shape}")
    if not np.all(np.isfinite(mat)) or not np.allclose(mat, mat.T, rtol=1e-9, atol=0.0):
        raise ValueError(f"{expected} (not finite and symmetric)")
    try:
        np.linalg.cholesky(mat)
    except np.linalg.LinAlgError:
        raise ValueError(f"{expected} (not positive definite)") from None
    return mat


def _check_nested(model: type[ConfigModel], value: dict[str, Any], what: str) -> None:
    """Validate an inline section of another config kind; one line naming its inner key."""
    try:
        model.model_validate(value)
    except ValidationError as err:
        first = err.errors(include_url=False)[0]
        key = ".".join(str(p) for p in first["loc"]) or "(top level)"
        msg = (
            "unknown key"
            if first["type"] == "extra_forbidden"
            else first["msg"].removeprefix("Value error, ")
        )
        raise ValueError(f"a valid {what} config ({key}: {msg})") from None


class ResetConfig(ConfigModel):
    """When the filter is declared diverged and restarted from the current measurement.

    A frame is an outlier when its NIS exceeds ``nis_per_dof`` times its degrees of freedom (the
    measured coordinates): innovations about sqrt(nis_per_dof) standard deviations on average. A
    velocity that merely changes faster than Γ allows raises the NIS far less; that is lag, not
    divergence, and is left to the filter.
    """

    nis_per_dof: float = Field(
        default=1000.0, gt=1.0, description="outlier frame: NIS above this many times its degrees of freedom"
    )
    consecutive: int = Field(
        default=5,
        ge=0,
        description="restart after this many consecutive outlier frames; 0 never restarts on NIS "
        "(a non-finite state always restarts)",
    )


class SettlingConfig(ConfigModel):
    """Settling criterion of the metrics: the end of the initial transient, the first time from
    which the RMS of each error norm over every later window of ``window_s`` stays within its
    tolerance.

    The tolerances are relative to the signal's own size by default (``relative`` times the RMS of
    the true linear / angular norm): a fixed 0.05 m/s is larger than a slow hand-held motion.
    """

    relative: float = Field(
        default=0.5,
        gt=0.0,
        description="tolerance as a fraction of the RMS of the true linear / angular norm over the run",
    )
    linear_floor: float = Field(
        default=0.005,
        gt=0.0,
        description="smallest relative tolerance (m/s), for a truth that barely moves (e.g. v_d = 0)",
    )
    angular_floor: float = Field(
        default=0.01,
        gt=0.0,
        description="smallest relative tolerance (rad/s), for a truth that barely moves",
    )
    linear_tol: float | None = Field(
        default=None,
        gt=0.0,
        description="absolute tolerance on the RMS of the linear error norm |η̂ - η| (m/s); null: relative",
    )
    angular_tol: float | None = Field(
        default=None,
        gt=0.0,
        description="absolute tolerance on the RMS of the angular error norm |ζ̂ - ζ| (rad/s); null: relative",
    )
    window_s: float = Field(default=0.5, gt=0.0, description="length of the window (s) the RMS is taken over")


class TuneConfig(ConfigModel):
    """``--tune``: Γ (linear and angular scales) and X chosen by maximising the innovation likelihood."""

    enabled: bool = Field(default=False, description="tune Γ and X from the recording before the run")
    bounds: tuple[float, float] = Field(
        default=(1e-4, 1e6),
        description="range of each scale factor searched, relative to the starting (config) values",
    )
    skip_s: float = Field(
        default=0.5, ge=0.0, description="seconds at the start left out of the likelihood (initial transient)"
    )

    @field_validator("bounds")
    @classmethod
    def _check_bounds(cls, value: tuple[float, float]) -> tuple[float, float]:
        lo, hi = value
        if not (0.0 < lo <= 1.0 <= hi and np.isfinite(hi)):
            raise ValueError("expected [low, high] with 0 < low <= 1 <= high (scale factors)")
        return value


class SmootherConfig(ConfigModel):
    """The offline smoother (``--smooth``): the model of the velocity's increments it assumes.

    ``gaussian`` is the Rauch-Tung-Striebel smoother over the filter's stored passes, under the
    paper's random walk (19): Gaussian increments of covariance Γ. ``student_t`` lets the
    increments be heavy-tailed, Student-t with ``dof`` degrees of freedom and scale Γ (a Gaussian
    scale mixture ``ν_k ~ N(0, Γ / λ_k)``, ``λ_k ~ Gamma(dof/2, dof/2)``), so that a step in the
    velocity is one large increment and not a slow drift: each iteration runs the filter with
    ``Γ / λ_k`` and the RTS smoother, then sets ``λ_k = (dof + 6) / (dof + tr(Γ⁻¹ E[ν_k ν_kᵀ]))``
    from the smoothed increments (variational EM) and, unless ``dof`` is given, re-estimates
    ``dof`` (ECME), until the smoothed velocity stops moving. Smooth motion drives ``dof`` up
    (towards the Gaussian smoother), steps drive it down.
    """

    process_noise: Literal["gaussian", "student_t"] = Field(
        default="gaussian",
        description="increments of v_d: gaussian = the paper's random walk (19), one RTS pass; "
        "student_t = heavy-tailed (steps in the velocity), iterated filter + RTS passes",
    )
    dof: float | None = Field(
        default=None,
        ge=1.0,
        le=1000.0,
        description="student_t: degrees of freedom of the increments (small: heavier tails); null: "
        "estimated from the recording (ECME, between 1 and 1000, started at 4)",
    )
    max_iterations: int = Field(
        default=20, ge=1, le=1000, description="student_t: most filter + smoother passes"
    )
    tolerance: float = Field(
        default=1e-3,
        gt=0.0,
        description="student_t: stop when the smoothed v_d moves by less than this fraction of its RMS",
    )


class EstimateConfig(ConfigModel):
    """EKF of the object's relative velocity v_d on the exact sampled-data model (eqs. (19)-(23))."""

    input: Path | None = Field(
        default=None,
        description="a tracking run folder (tracking.csv + its config) or a sequence; set from the "
        "command line's INPUT; null: synthesise the inline scene",
    )
    sequence: Path | None = Field(
        default=None,
        description="the sequence a tracking run folder came from (camera twist, ground truth); "
        "null: the one named in the run folder's config.resolved.yaml",
    )
    scene: dict[str, Any] | None = Field(
        default=None,
        description="inline scene config (kind scene) synthesised in memory when input is null",
    )
    features: Literal["tracked", "ideal"] = Field(
        default="tracked",
        description="for a sequence or scene input: tracked = run the tracker first; ideal = the "
        "true target points from the ground-truth poses plus Gaussian noise",
    )
    ideal_noise_m: float | None = Field(
        default=None,
        ge=0.0,
        description="standard deviation (m) of the noise added to ideal features per axis; "
        "null: the square root of the mean of chi's diagonal",
    )
    model: Literal["exact", "euler"] = Field(
        default="exact",
        description="process model: exact = the zero-order-hold model (20) with P(ω) in closed form "
        "(23); euler = forward Euler s + T L(s) v (the baseline)",
    )
    motion_model: Literal["random_walk", "constant_acceleration"] = Field(
        default="random_walk",
        description="motion of v_d: random_walk = the paper's (19); constant_acceleration = state "
        "[v_d; a_d; s] with v_d,k+1 = v_d,k + T a_d,k and a white-noise rate of a_d (jerk_density)",
    )
    jerk_density: tuple[float, float] = Field(
        default=(5e-4, 5e-3),
        description="constant_acceleration: spectral density of the acceleration's rate, linear "
        "[(m/s²)²/s] and angular [(rad/s²)²/s]",
    )
    initial_acceleration_std: tuple[float, float] = Field(
        default=(0.2, 0.5),
        description="constant_acceleration: initial std of a_d, linear (m/s²) and angular (rad/s²)",
    )
    gamma: Covariance = Field(
        default=list(PAPER_GAMMA),
        description="Γ: covariance of the velocity random walk ν_k (19) per reference period, 6 "
        "variances [(m/s)², (rad/s)²] or a 6x6 matrix; paper: diag(5 I3, 20 I3)·1e-7",
    )
    sigma: Covariance = Field(
        default=PAPER_SIGMA,
        description="Σ: process noise σ_k of each feature (20) per reference period (m²), a "
        "scalar, 3 variances or a 3x3 block repeated per feature; paper: 1e-9",
    )
    chi: Covariance = Field(
        default=PAPER_CHI,
        description="X: measurement noise χ_k of each feature (21) (m²), a scalar, 3 variances or "
        "a 3x3 block repeated per feature; paper: 1e-7",
    )
    reference_period_s: float | None = Field(
        default=PAPER_PERIOD_S,
        gt=0.0,
        description="period (s) Γ and Σ are given for (X is per measurement); the actual period scales "
        "them linearly, like a spectral density; default 1/30 s (the paper's 30 Hz); null: the median "
        "frame period of the input",
    )
    initial_velocity: list[float] = Field(
        default=[0.0] * 6,
        description="initial v_d estimate [vx vy vz wx wy wz] (m/s, rad/s)",
    )
    initial_velocity_std: tuple[float, float] = Field(
        default=(0.1, 0.3),
        description="initial standard deviations of the linear (m/s) and angular (rad/s) v_d estimate",
    )
    min_features: int = Field(
        default=3, ge=1, description="fewer valid features than this: the frame is predicted only"
    )
    reset: ResetConfig = Field(default=ResetConfig(), description="divergence restarts")
    settling: SettlingConfig = Field(default=SettlingConfig(), description="settling criterion")
    score_from_s: float = Field(
        default=2.0,
        ge=0.0,
        description="the rmse block of metrics.json (unshifted and lag-shifted, absolute and relative) "
        "scores the rows from this time on (s)",
    )
    tune: TuneConfig = Field(default=TuneConfig(), description="choose Γ and X from the data (--tune)")
    smooth: bool = Field(
        default=False,
        description="also run the Rauch-Tung-Striebel smoother (--smooth): vd_smooth_*, var_smooth_* columns",
    )
    smoother: SmootherConfig = Field(
        default=SmootherConfig(), description="the smoother's model of the velocity increments (with smooth)"
    )
    max_lag_s: float = Field(
        default=1.0, gt=0.0, description="largest lag (s) searched by the cross-correlation metric"
    )
    tracking: dict[str, Any] = Field(
        default_factory=dict,
        description="tracker config keys (kind track) used when INPUT is a sequence and features is tracked",
    )
    seed: int = Field(default=0, description="seed of the noise added to ideal features")

    @field_validator("gamma")
    @classmethod
    def _check_gamma(cls, value: Covariance) -> Covariance:
        covariance_block(value, 6, "gamma")
        return value

    @field_validator("sigma", "chi")
    @classmethod
    def _check_feature_cov(cls, value: Covariance) -> Covariance:
        covariance_block(value, 3, "feature covariance")
        return value

    @field_validator("scene")
    @classmethod
    def _check_scene(cls, value: dict[str, Any] | None) -> dict[str, Any] | None:
        if value is not None:
            from vscli.scene.config import SceneConfig

            _check_nested(SceneConfig, value, "scene")
        return value

    @field_validator("tracking")
    @classmethod
    def _check_tracking(cls, value: dict[str, Any]) -> dict[str, Any]:
        from vscli.tracking.config import TrackConfig

        _check_nested(TrackConfig, value, "tracker")
        return value

    @field_validator("initial_velocity")
    @classmethod
    def _check_initial_velocity(cls, value: list[float]) -> list[float]:
        if len(value) != 6 or not all(np.isfinite(value)):
            raise ValueError("expected 6 finite numbers [vx, vy, vz, wx, wy, wz]")
        return value

    @field_validator("initial_velocity_std", "initial_acceleration_std", "jerk_density")
    @classmethod
    def _check_initial_std(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not all(v > 0 and np.isfinite(v) for v in value):
            raise ValueError("expected two positive numbers [linear, angular]")
        return value

    @model_validator(mode="after")
    def _check_source(self) -> EstimateConfig:
        if self.input is not None and self.scene is not None:
            raise ValueError("either input or an inline scene, not both")
        return self

    # Matrices used by the filter ----------------------------------------------------------------
    def gamma_matrix(self) -> FloatArray:
        """Γ (6, 6)."""
        return covariance_block(self.gamma, 6, "gamma")

    def sigma_block(self) -> FloatArray:
        """Per-feature block of Σ (3, 3); Σ = I_n ⊗ this."""
        return covariance_block(self.sigma, 3, "sigma")

    def chi_block(self) -> FloatArray:
        """Per-feature block of X (3, 3); X = I_n ⊗ this."""
        return covariance_block(self.chi, 3, "chi")

    def initial_velocity_cov(self) -> FloatArray:
        """Initial covariance of v_d (6, 6)."""
        lin, ang = self.initial_velocity_std
        return np.diag([lin**2] * 3 + [ang**2] * 3)
