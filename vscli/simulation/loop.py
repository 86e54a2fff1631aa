"""The closed loop: features → EKF → controller → robot, one vision period at a time.

:class:`ClosedLoop` holds the paper's algorithm as named stages, per period k (t = kT):
``measure`` → ``estimate`` → ``control`` → ``apply`` → ``log`` (a :class:`TimeseriesLog` that
records named fields); :func:`simulate_loop` runs them and stops cleanly when a stage says so.
In words: measure the features ``s_k`` (ideal projection or the tracker on a rendered
RGB-D frame), update the EKF with the twist commanded over the previous period, compute the command
(24) with the limits ``v_M``, ``ω_M`` of the current configuration, and hold it over the period
through the carrier (free camera or robot arm with its low-level loop). Between samples the true
error is evaluated at the low-level rate to detect hidden oscillations.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from vscli._heap import settled_heap
from vscli.control import (
    ClassicController,
    ControlStep,
    GainParams,
    ProposedController,
    VelocityLimits,
)
from vscli.control import dv_bound as bound_34
from vscli.estimation.ekf import EkfStep, VelocityEKF
from vscli.geometry import TWIST_COMPONENTS, rotvec_to_matrix, se3_log
from vscli.recordings.sequence import CameraIntrinsics
from vscli.reference import ReferenceTrajectory, quintic
from vscli.robot.kinematics import CameraLimits
from vscli.simulation.config import SimulationConfig
from vscli.simulation.motion_batch import object_poses_at
from vscli.simulation.plant import ArmPlant, FreeCameraPlant, PeriodMotion, Plant, exp_twist_batch
from vscli.simulation.scenario import (
    Scenario,
    build_scenario,
    check_feasible,
    check_reference_path,
    compiled_kernels,
    in_view,
)
from vscli.table import ColumnTable

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "Applied",
    "ClosedLoop",
    "Command",
    "Estimate",
    "FeatureSource",
    "IdealFeatures",
    "Measurement",
    "SimulationResult",
    "TimeseriesLog",
    "simulate_loop",
]

FloatArray = NDArray[np.float64]
TWIST = TWIST_COMPONENTS
Progress = Callable[[int, int], None]


class FeatureSource(Protocol):
    """Measures the features at one vision sample."""

    def measure(
        self,
        k: int,
        t: float,
        world_from_camera: FloatArray,
        world_from_object: FloatArray,
        twist: FloatArray,
    ) -> tuple[FloatArray, str]:
        """Features (n, 3) m in the camera frame (NaN rows: not measured) and a note ('' = fine,
        'lost' = nothing measured)."""
        ...


@dataclass
class IdealFeatures:
    """Exact projection of the target points, plus Gaussian noise ``noise_m`` (m) per axis."""

    points_object: FloatArray
    noise_m: float
    rng: np.random.Generator

    def measure(
        self,
        k: int,
        t: float,
        world_from_camera: FloatArray,
        world_from_object: FloatArray,
        twist: FloatArray,
    ) -> tuple[FloatArray, str]:
        rel = _relative(world_from_camera, world_from_object)
        return self.from_exact(self.points_object @ rel[:3, :3].T + rel[:3, 3])

    def from_exact(self, s: FloatArray) -> tuple[FloatArray, str]:
        """The measurement of the exact features ``s`` (n, 3) m (what :meth:`measure` returns for
        the poses that give ``s``; the loop has them already)."""
        if self.noise_m > 0:
            s = s + self.rng.normal(0.0, self.noise_m, size=s.shape)
        return s, ""


def _log_small(rel: FloatArray) -> FloatArray:
    """Body twist (6,) ``[v; ω]`` with ``exp(twist) = rel`` (4, 4), for rotations well below π.

    On Python floats (the per-period displacement is small; a 4x4 pose takes ~20 NumPy calls
    otherwise); larger angles go through :func:`vscli.geometry.se3_log`.
    """
    (r00, r01, r02, tx), (r10, r11, r12, ty), (r20, r21, r22, tz) = rel[:3].tolist()
    return _log_rt(r00, r01, r02, r10, r11, r12, r20, r21, r22, tx, ty, tz, rel)


def _log_rt(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float,
    r20: float, r21: float, r22: float, tx: float, ty: float, tz: float,
    rel: FloatArray | None = None,
) -> FloatArray:  # fmt: skip
    """:func:`_log_small` of the pose ``[R | t]`` given by its entries (``rel``: the same pose as an
    array, else built when the angle needs :func:`vscli.geometry.se3_log`)."""
    cos = min(1.0, max(-1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    theta = math.acos(cos)
    if theta > 3.0:
        if rel is None:
            rel = np.array([[r00, r01, r02, tx], [r10, r11, r12, ty], [r20, r21, r22, tz], [0, 0, 0, 1.0]])
        return se3_log(rel)
    if theta < 1e-5:
        f = 0.5 * (1.0 + theta * theta / 6.0)
        coef = 1.0 / 12.0 + theta * theta / 720.0
    else:
        f = 0.5 * theta / math.sin(theta)
        half = 0.5 * theta
        coef = (1.0 - half * math.cos(half) / math.sin(half)) / (theta * theta)
    wx, wy, wz = (r21 - r12) * f, (r02 - r20) * f, (r10 - r01) * f
    # v = t - ½ ω×t + coef ω×(ω×t), the inverse of the left Jacobian of SO(3) applied to t
    cx, cy, cz = wy * tz - wz * ty, wz * tx - wx * tz, wx * ty - wy * tx
    ccx, ccy, ccz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    return np.array(
        [tx - 0.5 * cx + coef * ccx, ty - 0.5 * cy + coef * ccy, tz - 0.5 * cz + coef * ccz, wx, wy, wz]
    )


def _twist_between(a_from_b0: FloatArray, a_from_b1: FloatArray, T: float) -> FloatArray:
    """Constant body twist (6,) moving pose ``a_from_b0`` to ``a_from_b1`` (4, 4) in ``T`` s: the
    log of ``b0_from_b1 = R0ᵀ [R1 | t1 - t0]``, on Python floats."""
    (a00, a01, a02, ax), (a10, a11, a12, ay), (a20, a21, a22, az) = a_from_b0[:3].tolist()
    (b00, b01, b02, bx), (b10, b11, b12, by), (b20, b21, b22, bz) = a_from_b1[:3].tolist()
    dx, dy, dz = bx - ax, by - ay, bz - az
    twist = _log_rt(
        a00 * b00 + a10 * b10 + a20 * b20,
        a00 * b01 + a10 * b11 + a20 * b21,
        a00 * b02 + a10 * b12 + a20 * b22,
        a01 * b00 + a11 * b10 + a21 * b20,
        a01 * b01 + a11 * b11 + a21 * b21,
        a01 * b02 + a11 * b12 + a21 * b22,
        a02 * b00 + a12 * b10 + a22 * b20,
        a02 * b01 + a12 * b11 + a22 * b21,
        a02 * b02 + a12 * b12 + a22 * b22,
        a00 * dx + a10 * dy + a20 * dz,
        a01 * dx + a11 * dy + a21 * dz,
        a02 * dx + a12 * dy + a22 * dz,
    )
    twist /= T
    return twist


def _reference_batch(reference: ReferenceTrajectory, times: FloatArray) -> FloatArray:
    """s*(t) (m, n, 3) of (13) at times (m,) s, vectorised."""
    tau = np.clip(times / reference.t_f, 0.0, 1.0)
    sigma = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    phi = sigma * reference.theta_f
    a = reference.axis
    kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    # Rodrigues about the fixed axis
    rot = np.eye(3) + np.sin(phi)[:, None, None] * kx + (1.0 - np.cos(phi))[:, None, None] * (kx @ kx)
    return np.asarray(
        np.einsum("mij,nj->mni", rot, reference.s0) + sigma[:, None, None] * reference.p_f[None, None, :]
    )


class _MemoReference(ReferenceTrajectory):
    """The reference (13) with ``at(t)`` memoised: the controller asks for s*(kT) and s*((k+1)T)
    every period, so each vision instant is evaluated once instead of twice, and s*(t) for
    t >= t_f (σ = 1: the same value at every t) once for the whole run. Values are those of
    :meth:`ReferenceTrajectory.at` bit for bit (copies of the same computation)."""

    _memo: dict[float, FloatArray]
    _pre: dict[float, FloatArray]
    _final: FloatArray | None
    _k_s0: FloatArray
    _k2_s0: FloatArray

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "_memo", {})
        object.__setattr__(self, "_pre", {})
        object.__setattr__(self, "_final", None)
        a = self.axis
        kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        object.__setattr__(self, "_k_s0", self.s0 @ kx.T)
        object.__setattr__(self, "_k2_s0", self.s0 @ (kx @ kx).T)

    def batch(self, times: FloatArray) -> FloatArray:
        """s*(t) (m, n, 3) of (13) at times (m,) s: Rodrigues about the fixed axis applied to the
        precomputed ``K s0`` and ``K² s0`` (as :func:`_reference_batch`, to round-off)."""
        tau = np.clip(times / self.t_f, 0.0, 1.0)
        sigma = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
        phi = sigma * self.theta_f
        return np.asarray(
            self.s0
            + np.sin(phi)[:, None, None] * self._k_s0
            + (1.0 - np.cos(phi))[:, None, None] * self._k2_s0
            + sigma[:, None, None] * self.p_f
        )

    def precompute(self, T: float, n_periods: int) -> None:
        """Evaluate s*(kT) for the vision instants k = 0 … n_periods before ``t_f`` at once: one
        :func:`~vscli.geometry.rotvec_to_matrix` on the stacked rotation vectors instead of one call per
        instant, the same element-wise arithmetic as :meth:`ReferenceTrajectory.at` (equal bits,
        tests/simulation/test_fast_paths.py); later ``at(kT)`` calls are look-ups."""
        times = [k * T for k in range(n_periods + 1) if k * T < self.t_f]
        if not times:
            return
        sigma = np.array([quintic(t, self.t_f)[0] for t in times])
        rotvec = np.asarray(self.axis, dtype=float)[None, :] * (self.theta_f * sigma)[:, None]
        rot = rotvec_to_matrix(rotvec)
        values = self.s0[None] @ rot.transpose(0, 2, 1) + self.p_f[None, None, :] * sigma[:, None, None]
        self._pre.update(zip(times, values, strict=True))

    def at(self, t: float) -> FloatArray:
        if t >= self.t_f:
            final = self._final
            if final is None:
                final = super().at(t)
                object.__setattr__(self, "_final", final)
            return final.copy()
        pre = self._pre.get(t)
        if pre is not None:
            return pre.copy()
        memo = self._memo
        value = memo.get(t)
        if value is None:
            value = super().at(t)
            if len(memo) >= 4:
                memo.clear()
            memo[t] = value
        return value.copy()


def _memo_reference(s0: FloatArray, s_goal: FloatArray, t_f: float) -> _MemoReference:
    """:meth:`ReferenceTrajectory.from_features` as a :class:`_MemoReference` (same fields)."""
    ref = ReferenceTrajectory.from_features(s0, s_goal, t_f)
    return _MemoReference(s0=ref.s0, axis=ref.axis, theta_f=ref.theta_f, p_f=ref.p_f, t_f=ref.t_f)


@dataclass
class SimulationResult:
    """The time series (one row per vision period, CONTRACTS.md ``timeseries.csv``) and the run's
    bookkeeping: ``status`` ('completed' or 'stopped'), ``reason``, wall time (s)."""

    timeseries: ColumnTable
    status: str
    reason: str
    wall_s: float
    simulated_s: float
    n_features: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def table(self) -> pd.DataFrame:
        """The time series as a pandas DataFrame (a new copy each time; imports pandas, which the
        simulate command itself does not: docs/performance.md, Round 6)."""
        return self.timeseries.to_pandas()


def _make_plant(cfg: SimulationConfig, scenario: Scenario) -> Plant:
    caps = CameraLimits(cfg.robot.v_max, cfg.robot.w_max)
    if scenario.robot is None:
        return FreeCameraPlant(scenario.world_from_camera0, caps)
    return ArmPlant(
        scenario.robot,
        cfg.robot.q0,
        lag_s=cfg.robot.velocity_lag_s,
        caps=caps,
        speed_fraction=cfg.robot.speed_fraction,
        linear_share=cfg.robot.linear_share,
    )


def _make_features(cfg: SimulationConfig, scenario: Scenario, rng: np.random.Generator) -> FeatureSource:
    if cfg.features.source == "ideal":
        return IdealFeatures(scenario.points_object, cfg.features.noise_m, rng)
    from vscli.simulation.tracked import TrackedFeatures

    return TrackedFeatures.create(cfg, scenario, rng)


class _Stop(Exception):  # noqa: N818 (control flow of the loop, not an error)
    """A stage ends the run: ``kind`` names the cause (``target out of view``, ``tracker lost``,
    ``non-finite command``), ``reason`` is the line for summary.json."""

    def __init__(self, kind: str, reason: str) -> None:
        super().__init__(reason)
        self.kind = kind
        self.reason = reason


@dataclass(eq=False)
class Measurement:
    """Stage *measure* of period k (t = kT): the true poses ``world_from_camera``,
    ``world_from_object`` (4, 4) and ``camera_from_object`` ``rel``; the object at the knots of the
    check between samples ``knot_poses`` (k, 4, 4) (None for a static object); the true features
    ``s_true`` (n, 3) m and the measured ``y`` (n, 3) m (NaN rows: not measured), ``note``."""

    t: float
    world_from_camera: FloatArray
    world_from_object: FloatArray
    knot_poses: FloatArray | None
    rel: FloatArray
    s_true: FloatArray
    y: FloatArray
    note: str


@dataclass(eq=False)
class Estimate:
    """Stage *estimate*: the EKF step (19)-(22) and what the controller uses from it, ``vd_hat`` (6,)
    (0 before the filter has one) and ``s_meas`` (n, 3) m (missing rows from the filter)."""

    ekf: EkfStep
    vd_hat: FloatArray
    s_meas: FloatArray


@dataclass(eq=False)
class Command:
    """Stage *control*: the controller's step (24)-(31) with the limits ``v_M``, ``ω_M`` it used and
    the smallest singular value ``sigma_min`` of the camera Jacobian (NaN for a free camera)."""

    step: ControlStep
    limits: CameraLimits
    sigma_min: float


@dataclass(eq=False)
class Applied:
    """Stage *apply*: the carrier's period ``motion``, the executed camera twist ``vcam`` (6,), the
    camera's twist relative to the object ``rel_twist`` (6,), and the rise of the continuous error
    above its running minimum inside the period ``hidden_rise`` (m)."""

    motion: PeriodMotion
    vcam: FloatArray
    rel_twist: FloatArray
    hidden_rise: float


class TimeseriesLog:
    """The rows of ``timeseries.csv``, recorded by field name (columns: :func:`_columns`)."""

    def __init__(self, n_periods: int, n: int, n_joints: int) -> None:
        self.columns = _columns(n, n_joints)
        self.index = {name: i for i, name in enumerate(self.columns)}
        self.data = np.full((n_periods, len(self.columns)), np.nan)
        self.n, self.n_joints = n, n_joints
        self.rows = 0

    def scalars(self, k: int, fields: dict[str, float]) -> None:
        """Named scalar fields of row k."""
        row, index = self.data[k], self.index
        for name, value in fields.items():
            row[index[name]] = value
        self.rows = max(self.rows, k + 1)

    def twist(self, k: int, name: str, twist: FloatArray) -> None:
        """``{name}_vx … {name}_wz`` of row k from a twist (6,)."""
        first = self.index[f"{name}_vx"]
        self.data[k, first : first + 6] = twist

    def points(self, k: int, name: str, points: FloatArray) -> None:
        """``{name}{i}_x, _y, _z`` of row k from points (n, 3)."""
        first = self.index[f"{name}1_x"]
        self.data[k, first : first + 3 * self.n] = points.ravel()

    def joints(self, k: int, q: FloatArray, qd: FloatArray) -> None:
        """``q{j}``, ``qd{j}`` of row k (left empty for a free camera)."""
        if q.size:
            first = self.index["q1"]
            self.data[k, first : first + self.n_joints] = q
            first = self.index["qd1"]
            self.data[k, first : first + self.n_joints] = qd

    def table(self) -> ColumnTable:
        """The rows written, with ``dV`` (‖e_{k+1}‖² − ‖e_k‖², from ``rmse``) filled in, in the
        order of ``timeseries.csv`` (:func:`_ordered`)."""
        data = self.data[: self.rows]
        if self.rows > 1:
            e2 = data[:, self.index["rmse"]] ** 2 * self.n
            data[:-1, self.index["dV"]] = e2[1:] - e2[:-1]
        return ColumnTable(self.columns, data).select(_ordered(self.columns))


class ClosedLoop:
    """The paper's closed loop, one vision period at a time: :meth:`measure` the features,
    :meth:`estimate` ``v_d`` with the EKF, :meth:`control` (24)-(31) within the limits of the
    current configuration, :meth:`apply` the command over the period (checking the error between
    samples), :meth:`log` the period. Built once per run, with the pre-flight checks."""

    def __init__(self, cfg: SimulationConfig, scenario: Scenario) -> None:
        self.cfg, self.scenario = cfg, scenario
        self.T = T = cfg.period_s
        self.m = cfg.substeps
        self.n = n = scenario.s0.shape[0]
        rng = np.random.default_rng(cfg.seed + 1)
        self.plant = plant = _make_plant(cfg, scenario)
        self.features = _make_features(cfg, scenario, rng)
        gain_cfg = cfg.controller.gain
        # α = 1 below noise_level is an extension (docs/model.md); noise_level = 0 is the paper's α
        noise_level = gain_cfg.noise_level if gain_cfg.alpha_one_below_noise else 0.0
        self.params = GainParams(gain_cfg.beta, gain_cfg.e_L, gain_cfg.e_H, noise_level)
        lim0 = plant.limits()
        limits0 = VelocityLimits(lim0.v_max, lim0.w_max)
        self.reference: _MemoReference | None = None
        self.path_info: dict[str, float] = {}
        self.controller: ProposedController | ClassicController
        if cfg.controller.kind == "proposed":
            self.reference = _memo_reference(scenario.s0, scenario.s_goal, cfg.controller.t_f)
            origin = (
                "the joint speed limits at robot.q0"
                if scenario.robot is not None
                else "robot.v_max, robot.w_max"
            )
            check_feasible(self.reference, lim0, origin)
            if scenario.robot is not None and cfg.robot.check_path:
                path = check_reference_path(scenario, self.reference, np.asarray(cfg.robot.q0, dtype=float))
                self.path_info = {
                    "sigma_min": path.sigma_min,
                    "t_sigma_min_s": path.t_sigma_min_s,
                    "joint_margin_min_deg": math.degrees(path.joint_margin_min_rad),
                }
            self.controller = ProposedController(
                self.reference, T, limits0, self.params, use_ekf=cfg.controller.use_ekf
            )
        else:
            self.controller = ClassicController(scenario.s_goal, cfg.controller.classic_gain, limits0, T)
        self.ekf = VelocityEKF(n, cfg.controller.ekf.estimate_config(T))
        n_joints = scenario.robot.n_joints if scenario.robot is not None else 7
        self.log_table = TimeseriesLog(cfg.n_periods, n, n_joints)
        self.vc_prev = np.zeros(6)
        self.lost_run = 0
        self.sub_t = np.linspace(0.0, T, self.m + 1)
        self.static_object = cfg.object.motion == "static"
        self.knots, self.seg, self.blend_w = _blend_plan(self.m + 1)
        self.sub_knots = self.sub_t[self.knots]
        self._object_block: tuple[int, FloatArray] = (0, np.zeros((0, len(self.knots), 4, 4)))
        w0 = scenario.world_from_object0
        self.pts = scenario.points_object
        self.pts_world = self.pts @ w0[:3, :3].T + w0[:3, 3]  # static object only
        self.sqrt_n = math.sqrt(n)
        # the check between samples (and the free camera's motion) in compiled code where the run
        # loads numba anyway (the compiled joint loop, the tracker's compiled plane fit, the EKF's
        # compiled step): docs/simulation.md, "The compiled kernels"
        kernels = compiled_kernels(cfg)
        self.rise_kernel, self.rise_kernel_note = load_rise_kernel() if any(kernels) else (None, None)
        if self.rise_kernel is not None and isinstance(plant, FreeCameraPlant):
            from vscli.simulation._check_kernel import camera_poses  # loaded by load_rise_kernel

            plant.kernel = camera_poses
        self.ekf_kernel_note = self.ekf.use_kernel() if kernels.control else None
        self.control_kernel_note = (
            self.controller.use_kernel()
            if kernels.control and isinstance(self.controller, ProposedController)
            else None
        )
        # the kernel's arguments C-ordered, as in its warm-up (load_rise_kernel), so that the loop
        # calls the machine code loaded from the cache instead of compiling another layout
        self.blend_w_flat = np.ascontiguousarray(self.blend_w.reshape(-1))
        self._pts_c = np.ascontiguousarray(self.pts)
        self._no_knots = np.zeros((0, 4, 4))
        self.ideal = self.features if isinstance(self.features, IdealFeatures) else None
        self.arm = plant if isinstance(plant, ArmPlant) else None
        self.lim_prev = lim0
        self.spent = dict.fromkeys(("features", "ekf", "limits", "control", "robot"), 0.0)

    def measure(self, k: int) -> Measurement:
        """Stage 1: the true poses and features at t = kT, then the measured features (ideal
        projection or the tracker); stops when the target leaves the view."""
        t = k * self.T
        world_from_camera = self.plant.camera_pose()
        knot_poses: FloatArray | None = None
        if self.static_object:
            world_from_object = self.scenario.world_from_object0
        else:
            # the object at the period's start and at the knots of the check between samples
            knot_poses = self._object_poses(k)
            world_from_object = knot_poses[0]
        rel = _relative(world_from_camera, world_from_object)
        s_true = self.pts @ rel[:3, :3].T + rel[:3, 3]
        intrinsics = self.scenario.intrinsics
        if not _all_in_view(s_true, intrinsics):
            visible = in_view(s_true, intrinsics)
            raise _Stop(
                "target out of view",
                f"target out of view at t = {t:.3f} s ({int((~visible).sum())} of {self.n} features)",
            )
        t0 = time.perf_counter()
        if self.ideal is not None:  # the exact projection is s_true, computed just above
            y, note = self.ideal.from_exact(s_true.copy())
        else:
            y, note = self.features.measure(k, t, world_from_camera, world_from_object, self.vc_prev)
        self.spent["features"] += time.perf_counter() - t0
        return Measurement(t, world_from_camera, world_from_object, knot_poses, rel, s_true, y, note)

    def _object_poses(self, k: int) -> FloatArray:
        """The object at period k's knots, ``t = kT + sub_knots`` (the same times, hence the same
        poses, as one call per period): evaluated for a block of periods at once, since the
        object's motion does not depend on the loop."""
        first, block = self._object_block
        if not first <= k < first + len(block):
            periods = np.arange(k, min(k + _OBJECT_BLOCK, self.cfg.n_periods))
            times = (periods[:, None] * self.T + self.sub_knots[None, :]).ravel()
            block = object_poses_at(self.scenario.motion, times).reshape(len(periods), -1, 4, 4)
            first = k
            self._object_block = (first, block)
        return block[k - first]

    def estimate(self, meas: Measurement) -> Estimate:
        """Stage 2: the EKF update with the twist commanded over the previous period; stops when the
        tracker has lost the target for ``features.max_lost_frames`` frames or never found it."""
        t0 = time.perf_counter()
        lost = meas.note == "lost"
        est = self.ekf.step(None if lost else meas.y, self.vc_prev, self.T)
        self.spent["ekf"] += time.perf_counter() - t0
        self.lost_run = self.lost_run + 1 if lost else 0
        t = meas.t
        if self.lost_run >= self.cfg.features.max_lost_frames:
            raise _Stop(
                "tracker lost", f"tracker lost the target for {self.lost_run} frames at t = {t:.3f} s"
            )
        y = meas.y
        vd_hat = est.vd_hat if _all_finite(est.vd_hat) else np.zeros(6)
        s_meas = y if _all_finite(y) else np.where(np.isfinite(y), y, est.s_hat)
        if s_meas is not y and not _all_finite(s_meas):
            # nothing measured and no estimate yet: the tracker did not find the target at the start
            raise _Stop(
                "tracker lost",
                f"no features measured at t = {t:.3f} s (the tracker did not initialise on the target)",
            )
        return Estimate(est, vd_hat, s_meas)

    def control(self, k: int, est: Estimate) -> Command:
        """Stage 3: the limits ``v_M``, ``ω_M`` at the current configuration, then the command (24)
        with the gain law (31) (the reference (13) starts at the first measured features)."""
        t0 = time.perf_counter()
        lim = self.plant.limits()
        # manipulability: the smallest singular value of the camera Jacobian at the period's start
        sigma_min = self.arm.sigma_min() if self.arm is not None else math.nan
        t1 = time.perf_counter()
        self.spent["limits"] += t1 - t0
        if lim is not self.lim_prev:  # the free camera returns the same caps every period
            self.controller.limits = VelocityLimits(lim.v_max, lim.w_max)
            self.lim_prev = lim
        if k == 0 and self.reference is not None:
            # the reference starts at the first measured features: s*(0) = s(0) (13)
            cfg = self.cfg
            self.reference = _memo_reference(est.s_meas, self.scenario.s_goal, cfg.controller.t_f)
            self.reference.precompute(self.T, cfg.n_periods)
            kernels = getattr(self.controller, "kernels", None)  # the compiled solvers, if loaded
            self.controller = ProposedController(
                self.reference, self.T, self.controller.limits, self.params, use_ekf=cfg.controller.use_ekf
            )
            self.controller.kernels = kernels
        step: ControlStep = self.controller.step(k, est.s_meas, est.vd_hat)
        self.spent["control"] += time.perf_counter() - t1
        if not _all_finite(step.command):
            raise _Stop("non-finite command", f"non-finite command at t = {k * self.T:.3f} s")
        return Command(step, lim, sigma_min)

    def apply(self, meas: Measurement, cmd: Command) -> Applied:
        """Stage 4: the carrier holds the command over the period; the true continuous error inside
        the period, at the low-level rate, against the model's in-period reference."""
        step, T = cmd.step, self.T
        t0 = time.perf_counter()
        motion = self.plant.apply(step.command, T, self.m)
        self.spent["robot"] += time.perf_counter() - t0
        # the true continuous error against the in-period reference at the low-level times (the
        # compiled kernel where the run loads numba anyway, the same arithmetic to round-off)
        knots = meas.knot_poses
        if self.rise_kernel is not None:
            out = np.empty((4, 4))  # a moving object's camera_from_object at the period's end
            c_order = np.ascontiguousarray
            rise = self.rise_kernel(
                c_order(motion.poses),
                self._no_knots if knots is None else c_order(knots),
                self.seg,
                self.blend_w_flat,
                self._pts_c,
                self.pts_world,
                c_order(step.s_ref),
                c_order(step.v_f),
                self.sub_t,
                out,
            )
            rel_last = None if knots is None else out
        else:
            rise, rel_last = _period_rise(
                motion.poses,
                knots,
                self.seg,
                self.blend_w,
                self.pts,
                self.pts_world,
                step.s_ref,
                step.v_f,
                self.sub_t,
            )
        vcam = (
            motion.twist
            if motion.twist is not None
            else _twist_between(meas.world_from_camera, motion.poses[-1], T)
        )
        # the camera's twist relative to the object; a static object leaves the body twist unchanged
        rel_twist = vcam if rel_last is None else _twist_between(_inverse(meas.rel), _inverse(rel_last), T)
        self.vc_prev = step.command
        return Applied(motion, vcam, rel_twist, rise)

    def log(self, k: int, meas: Measurement, est: Estimate, cmd: Command, applied: Applied) -> None:
        """Stage 5: row k of ``timeseries.csv`` (columns in docs/simulation.md)."""
        step, lim, motion = cmd.step, cmd.limits, applied.motion
        gain, command, vcam = step.gain, step.command, applied.vcam
        sqrt_n = self.sqrt_n
        err_true = meas.s_true - step.s_ref
        # the norms on Python floats (indexing arrays makes a NumPy scalar per element); the same
        # sums of squares in the same order as before
        c0, c1, c2, c3, c4, c5 = command.tolist()
        x0, x1, x2, x3, x4, x5 = vcam.tolist()
        d0, d1, d2, d3, d4, d5 = x0 - c0, x1 - c1, x2 - c2, x3 - c3, x4 - c4, x5 - c5
        x_applied = gain.x * gain.scale  # a saturated step scales the whole twist by gain.scale
        dv_bound = bound_34(x_applied, gain.alpha, gain.omega1_norm, gain.e_I_norm)  # at the applied gain
        log = self.log_table
        log.scalars(
            k,
            {
                "t": meas.t,
                "rmse": math.sqrt(float(np.vdot(step.e, step.e))) / sqrt_n,
                "rmse_true": math.sqrt(float(np.vdot(err_true, err_true))) / sqrt_n,
                "lambda_T": gain.x,
                "lambda_T_star": gain.x_star,
                "lambda_T_max": gain.x_max,
                "alpha": gain.alpha,
                "landing": gain.landing,
                "saturated": gain.saturated,
                "margin": gain.x_max - gain.x,
                "pi": gain.pi,
                "dV_bound": dv_bound,  # (34) at the gain actually applied
                "hidden_rise": applied.hidden_rise,
                "hidden_osc": applied.hidden_rise > self.cfg.hidden_oscillation_tol_m,
                "v_norm": math.sqrt(c0**2 + c1**2 + c2**2),
                "w_norm": math.sqrt(c3**2 + c4**2 + c5**2),
                "v_max": lim.v_max,
                "w_max": lim.w_max,
                "joint_contact": motion.joint_contact,
                "speed_clipped": motion.speed_clipped,
                "dls_damped": motion.damped,
                "n_measured": est.ekf.n_measured,
                "ekf_reset": est.ekf.reset,
                "lambda_T_applied": x_applied,
                "sigma_min": cmd.sigma_min,
                "exec_v_norm": math.sqrt(x0**2 + x1**2 + x2**2),
                "exec_w_norm": math.sqrt(x3**2 + x4**2 + x5**2),
                "shortfall_v": math.sqrt(d0**2 + d1**2 + d2**2),
                "shortfall_w": math.sqrt(d3**2 + d4**2 + d5**2),
            },
        )
        log.twist(k, "vc", command)
        log.twist(k, "vcam", vcam)
        log.twist(k, "vd_true", applied.rel_twist - command)
        log.twist(k, "vd_hat", est.vd_hat)
        log.points(k, "s", est.s_meas)
        log.points(k, "sref", step.s_ref)
        log.points(k, "strue", meas.s_true)
        log.joints(k, motion.q, motion.qd)


_OBJECT_BLOCK = 256  # vision periods of object poses evaluated at once (ClosedLoop._object_poses)


def simulate_loop(
    cfg: SimulationConfig, *, progress: Progress | None = None, scenario: Scenario | None = None
) -> SimulationResult:
    """Run the closed loop of ``cfg`` (:class:`ClosedLoop`: measure, estimate, control, apply, log
    per vision period) and return its time series (see the module docstring)."""
    with settled_heap():  # the objects alive now stay out of the collector's walks (vscli._heap)
        return _simulate(cfg, progress, scenario)


def load_rise_kernel() -> tuple[Callable[..., float] | None, str | None]:
    """The compiled check between samples (:func:`vscli.simulation._check_kernel.period_rise`, with
    the free camera's motion, :func:`~vscli.simulation._check_kernel.camera_poses`),
    loaded and run once, and None; or None (the NumPy path runs) and why (numba missing, a compile
    that fails)."""
    try:
        from vscli.simulation._check_kernel import camera_poses, period_rise

        camera_poses(np.eye(4), np.zeros(6), np.array([0.0, 1.0]))
        period_rise(
            np.tile(np.eye(4), (2, 1, 1)),
            np.zeros((0, 4, 4)),
            np.zeros(2, np.int64),
            np.zeros(2),
            np.zeros((1, 3)),
            np.ones((1, 3)),
            np.zeros((1, 3)),
            np.zeros(6),
            np.array([0.0, 1.0]),
            np.zeros((4, 4)),
        )
    except Exception as err:  # ImportError, numba's errors: keep the NumPy path
        return None, f"{type(err).__name__}: {err}".splitlines()[0]
    return period_rise, None


def _simulate(
    cfg: SimulationConfig, progress: Progress | None, scenario: Scenario | None
) -> SimulationResult:
    scenario = build_scenario(cfg) if scenario is None else scenario
    loop = ClosedLoop(cfg, scenario)
    n_periods = cfg.n_periods
    status, reason, stop_kind = "completed", "", ""
    started = time.perf_counter()
    for k in range(n_periods):
        try:
            meas = loop.measure(k)
            est = loop.estimate(meas)
            cmd = loop.control(k, est)
            applied = loop.apply(meas, cmd)
        except _Stop as stop:
            status, reason, stop_kind = "stopped", stop.reason, stop.kind
            break
        loop.log(k, meas, est, cmd, applied)
        if progress is not None and (k % 30 == 0 or k == n_periods - 1):
            progress(k + 1, n_periods)
    wall = time.perf_counter() - started
    rows = loop.log_table.rows
    table = loop.log_table.table()
    T = cfg.period_s
    timing = {name: round(1e3 * value / max(rows, 1), 4) for name, value in loop.spent.items()}
    timing["other"] = round(1e3 * wall / max(rows, 1) - sum(timing.values()), 4)
    split = getattr(loop.features, "timing_ms", None)
    if callable(split):
        timing.update({f"features_{k}": v for k, v in split().items()})
    extra: dict[str, Any] = {
        "time_ms_per_period": timing,
        "stop_kind": stop_kind,
        "stop_t": rows * T if status == "stopped" else math.nan,
        "reference_path": loop.path_info,
    }
    if scenario.robot is not None:
        extra["joint_limits"] = (scenario.robot.limits.lower, scenario.robot.limits.upper)
        if cfg.robot.kind != "free_camera":
            # which joint loop ran (robot.compiled_joint_loop), and why not the compiled one if asked
            extra["joint_loop"] = "compiled" if scenario.robot.prepare() else "pinocchio"
            extra["joint_loop_note"] = scenario.robot.kernel_error or None
    # which check between samples ran: compiled where the run loads numba anyway
    extra["hidden_check"] = "compiled" if loop.rise_kernel is not None else "numpy"
    extra["hidden_check_note"] = loop.rise_kernel_note
    # which EKF step ran (controller.ekf.compiled), and why not the compiled one if asked
    extra["ekf_step"] = "compiled" if loop.ekf.kernel is not None else "numpy"
    extra["ekf_step_note"] = loop.ekf_kernel_note
    # which solvers the proposed controller ran (controller.compiled), and why not the compiled ones
    compiled_solvers = getattr(loop.controller, "kernels", None) is not None
    extra["controller_solvers"] = "compiled" if compiled_solvers else "numpy"
    extra["controller_solvers_note"] = loop.control_kernel_note
    compiled_fit = getattr(loop.features, "compiled_fit", None)  # the tracker in the loop
    if compiled_fit is not None and cfg.features.tracking.lift.mode == "plane":
        # which plane fit ran (features.compiled_plane_fit), and why not the compiled one if asked
        extra["plane_fit"] = "compiled" if compiled_fit else "numpy"
        extra["plane_fit_note"] = getattr(loop.features, "compiled_fit_note", None)
    return SimulationResult(table, status, reason, wall, rows * T, loop.n, extra)


_SCALARS = (
    "t",
    "rmse",
    "rmse_true",
    "lambda_T",
    "lambda_T_star",
    "lambda_T_max",
    "alpha",
    "landing",
    "dV",
    "saturated",
    "margin",
    "pi",
    "dV_bound",
    "hidden_rise",
    "hidden_osc",
    "v_norm",
    "w_norm",
    "v_max",
    "w_max",
    "joint_contact",
    "speed_clipped",
    "dls_damped",
    "n_measured",
    "ekf_reset",
    "lambda_T_applied",
    "sigma_min",
    "exec_v_norm",
    "exec_w_norm",
    "shortfall_v",
    "shortfall_w",
)


def _columns(n: int, n_joints: int) -> list[str]:
    """timeseries.csv columns: CONTRACTS.md's, then the extras (``strue{i}_*`` true features)."""
    out = list(_SCALARS)
    for name in ("vc", "vcam", "vd_true", "vd_hat"):
        out += [f"{name}_{c}" for c in TWIST]
    for name in ("s", "sref", "strue"):
        out += [f"{name}{i + 1}_{axis}" for i in range(n) for axis in "xyz"]
    out += [f"q{j + 1}" for j in range(n_joints)]
    out += [f"qd{j + 1}" for j in range(n_joints)]
    return out


_CONTRACT_SCALARS = (
    "t",
    "rmse",
    "lambda_T",
    "lambda_T_star",
    "lambda_T_max",
    "alpha",
    "landing",
    "dV",
    "saturated",
)


def _ordered(columns: list[str]) -> list[str]:
    """CONTRACTS.md's columns first, in its order, then the extras."""
    prefixes = ("vc_", "vcam_", "vd_true_", "vd_hat_")
    head = list(_CONTRACT_SCALARS) + [c for p in prefixes for c in columns if c.startswith(p)]
    head += [c for c in columns if c[0] == "s" and c[1].isdigit()]
    head += [c for c in columns if c.startswith("sref")]
    head += [c for c in columns if c[0] == "q" and c[1].isdigit()]
    head += [c for c in columns if c.startswith("qd")]
    taken = set(head)
    return head + [c for c in columns if c not in taken]


def _period_rise(
    poses: FloatArray,
    knot_poses: FloatArray | None,
    seg: NDArray[np.int64],
    blend_w: FloatArray,
    pts: FloatArray,
    pts_world: FloatArray,
    s_ref: FloatArray,
    v_f: FloatArray,
    sub_t: FloatArray,
) -> tuple[float, FloatArray | None]:
    """The check between samples of :meth:`ClosedLoop.apply`: the rise of the true RMS error above
    its running minimum at the period's low-level times ``sub_t`` (m,), and a moving object's
    ``camera_from_object`` (4, 4) at the last of them (None for a static object).

    ``poses`` (m, 4, 4) the camera's; the object blended from ``knot_poses`` (k, 4, 4) by
    :func:`_blend_poses`, or (None) the target points fixed in the world ``pts_world`` (n, 3);
    ``pts`` (n, 3) in the object frame; the reference ``s_ref`` (n, 3) as the sampled-data model
    sees it inside the period: moved rigidly by the feed-forward twist ``v_f`` (6,) held over the
    period, (10) with v_f, which reaches s*_{k+1} at T (26); constant when v_f = 0 (classic
    controller, t > t_f). :mod:`vscli.simulation._check_kernel` is the same in compiled code."""
    rels: FloatArray | None = None
    if knot_poses is None:
        # s_i(τ) = R_c(τ)ᵀ (p_i,world - t_c(τ)) with the target points fixed in the world:
        # (offsets (m, n, 3) @ R_c (m, 3, 3))[m, n, i] = Σ_j offset_j R_c[j, i]
        s_sub = (pts_world[None] - poses[:, None, :3, 3]) @ poses[:, :3, :3]
    else:
        rels = _relative_batch(poses, _blend_poses(knot_poses, seg, blend_w))
        s_sub = np.einsum("mij,nj->mni", rels[:, :3, :3], pts) + rels[:, None, :3, 3]
    if v_f.any():
        ff = exp_twist_batch(v_f, sub_t)
        s_ref_sub = (s_ref[None] - ff[:, None, :3, 3]) @ ff[:, :3, :3]
    else:
        s_ref_sub = s_ref[None]
    diff = (s_sub - s_ref_sub).reshape(len(s_sub), -1)
    e_sub = np.sqrt(np.einsum("ij,ij->i", diff, diff)) / math.sqrt(len(pts))
    rise = float(np.max(e_sub - np.minimum.accumulate(e_sub)))
    return rise, None if rels is None else rels[-1]


def _blend_plan(m: int, every: int = 4) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray]:
    """Knots and linear weights for object poses at ``m`` low-level times: exact every ``every``
    steps and at the end, linear in between (the object is a hand or a conveyor: over 4 ms the
    target points depart from the blend by < 3e-7 m, far below the hidden-oscillation tolerance),
    so the scene's motion is evaluated ~9 times per period instead of 34. Returns the knot indices
    (k,), each time's segment (m,) and its weight (m, 1, 1) towards the segment's right knot."""
    knots = np.unique(np.r_[np.arange(0, m, every), m - 1])
    idx = np.arange(m)
    seg = np.clip(np.searchsorted(knots, idx, side="right") - 1, 0, len(knots) - 2)
    w = ((idx - knots[seg]) / (knots[seg + 1] - knots[seg]))[:, None, None]
    return knots, seg, np.asarray(w, dtype=float)


def _blend_poses(knot_poses: FloatArray, seg: NDArray[np.int64], w: FloatArray) -> FloatArray:
    """``world_from_object`` (m, 4, 4) blended from the poses at the knots (k, 4, 4)."""
    return np.asarray((1.0 - w) * knot_poses[seg] + w * knot_poses[seg + 1])


def _all_finite(a: FloatArray) -> bool:
    """Whether every entry of ``a`` is finite: a finite sum proves it (a NaN or inf entry makes the
    sum non-finite); a non-finite sum (an overflow, or a NaN/inf entry) is checked entry by entry."""
    return math.isfinite(float(a.sum())) or bool(np.isfinite(a).all())


def _all_in_view(points: FloatArray, intrinsics: CameraIntrinsics, min_depth_m: float = 0.05) -> bool:
    """Whether every camera-frame point (n, 3) m is in view: :func:`vscli.simulation.scenario.in_view`
    on Python floats (the same operations, so the same answer), without its ~10 array calls."""
    fx, fy, cx, cy = intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy
    u_max, v_max = intrinsics.width - 1, intrinsics.height - 1
    for x, y, z in points.tolist():
        if not z > min_depth_m:
            return False
        u = fx * x / z + cx
        v = fy * y / z + cy
        if not (u >= 0 and u <= u_max and v >= 0 and v <= v_max):
            return False
    return True


def _inverse(a_from_b: FloatArray) -> FloatArray:
    """``b_from_a`` (4, 4) of a rigid pose (4, 4) (:func:`vscli.geometry.invert_pose` without the
    batch machinery)."""
    out = np.empty((4, 4))
    rt = a_from_b[:3, :3].T
    out[:3, :3] = rt
    out[:3, 3] = -(rt @ a_from_b[:3, 3])
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _relative(world_from_a: FloatArray, world_from_b: FloatArray) -> FloatArray:
    """``a_from_b`` (4, 4) of two rigid poses (4, 4)."""
    out = np.empty((4, 4))
    rt = world_from_a[:3, :3].T
    out[:3, :3] = rt @ world_from_b[:3, :3]
    out[:3, 3] = rt @ (world_from_b[:3, 3] - world_from_a[:3, 3])
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def _relative_batch(world_from_a: FloatArray, world_from_b: FloatArray) -> FloatArray:
    """``a_from_b`` (m, 4, 4) of pose stacks (m, 4, 4) (``world_from_b`` may be (1, 4, 4))."""
    rt = np.swapaxes(world_from_a[:, :3, :3], 1, 2)
    out = np.zeros((world_from_a.shape[0], 4, 4))
    out[:, :3, :3] = rt @ world_from_b[:, :3, :3]
    out[:, :3, 3] = np.einsum("mij,mj->mi", rt, world_from_b[:, :3, 3] - world_from_a[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out
