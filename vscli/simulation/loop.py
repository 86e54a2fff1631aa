"""The closed loop: features → EKF → controller → robot, one vision period at a time.

Per period k (t = kT): measure the features ``s_k`` (ideal projection or the tracker on a rendered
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
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from vscli.control import (
    ClassicController,
    ControlStep,
    GainParams,
    ProposedController,
    VelocityLimits,
)
from vscli.estimation.ekf import VelocityEKF
from vscli.geometry import TWIST_COMPONENTS, se3_log
from vscli.recordings.sequence import CameraIntrinsics
from vscli.reference import ReferenceTrajectory
from vscli.robot.kinematics import CameraLimits
from vscli.scene.motion import ObjectMotion
from vscli.simulation.config import SimulationConfig
from vscli.simulation.motion_batch import object_poses_at
from vscli.simulation.plant import ArmPlant, FreeCameraPlant, Plant, exp_twist_batch
from vscli.simulation.scenario import (
    Scenario,
    build_scenario,
    check_feasible,
    check_reference_path,
    in_view,
)

__all__ = ["FeatureSource", "IdealFeatures", "SimulationResult", "simulate_loop"]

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

    Plain numpy (the per-period displacement is small); larger angles go through
    :func:`vscli.geometry.se3_log`.
    """
    rot = rel[:3, :3]
    cos = min(1.0, max(-1.0, 0.5 * (rot[0, 0] + rot[1, 1] + rot[2, 2] - 1.0)))
    theta = math.acos(cos)
    if theta > 3.0:
        return se3_log(rel)
    skew_part = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if theta < 1e-5:
        w = 0.5 * skew_part * (1.0 + theta * theta / 6.0)
    else:
        w = skew_part * (0.5 * theta / math.sin(theta))
    wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-5:
        coef = 1.0 / 12.0 + theta * theta / 720.0
    else:
        half = 0.5 * theta
        coef = (1.0 - half * math.cos(half) / math.sin(half)) / (theta * theta)
    v = rel[:3, 3] - 0.5 * (wx @ rel[:3, 3]) + coef * (wx @ (wx @ rel[:3, 3]))
    return np.concatenate([v, w])


def _twist_between(a_from_b0: FloatArray, a_from_b1: FloatArray, T: float) -> FloatArray:
    """Constant body twist (6,) moving pose ``a_from_b0`` to ``a_from_b1`` (4, 4) in ``T`` s."""
    return _log_small(_relative(a_from_b0, a_from_b1)) / T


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
    _final: FloatArray | None
    _k_s0: FloatArray
    _k2_s0: FloatArray

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "_memo", {})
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

    def at(self, t: float) -> FloatArray:
        if t >= self.t_f:
            final = self._final
            if final is None:
                final = super().at(t)
                object.__setattr__(self, "_final", final)
            return final.copy()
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
    """The table (one row per vision period, CONTRACTS.md ``timeseries.csv``) and the run's
    bookkeeping: ``status`` ('completed' or 'stopped'), ``reason``, wall time (s)."""

    table: pd.DataFrame
    status: str
    reason: str
    wall_s: float
    simulated_s: float
    n_features: int
    extra: dict[str, Any] = field(default_factory=dict)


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


def simulate_loop(
    cfg: SimulationConfig, *, progress: Progress | None = None, scenario: Scenario | None = None
) -> SimulationResult:
    """Run the closed loop of ``cfg`` and return its time series (see the module docstring)."""
    scenario = build_scenario(cfg) if scenario is None else scenario
    T = cfg.period_s
    m = cfg.substeps
    n = scenario.s0.shape[0]
    rng = np.random.default_rng(cfg.seed + 1)
    plant = _make_plant(cfg, scenario)
    features = _make_features(cfg, scenario, rng)
    gain_cfg = cfg.controller.gain
    # α = 1 below noise_level is an extension (docs/model.md); noise_level = 0 is the paper's α
    noise_level = gain_cfg.noise_level if gain_cfg.alpha_one_below_noise else 0.0
    params = GainParams(gain_cfg.beta, gain_cfg.e_L, gain_cfg.e_H, noise_level)
    lim0 = plant.limits()
    limits0 = VelocityLimits(lim0.v_max, lim0.w_max)

    reference: _MemoReference | None = None
    path_info: dict[str, float] = {}
    controller: ProposedController | ClassicController
    if cfg.controller.kind == "proposed":
        reference = _memo_reference(scenario.s0, scenario.s_goal, cfg.controller.t_f)
        origin = (
            "the joint speed limits at robot.q0" if scenario.robot is not None else "robot.v_max, robot.w_max"
        )
        check_feasible(reference, lim0, origin)
        if scenario.robot is not None and cfg.robot.check_path:
            path = check_reference_path(scenario, reference, np.asarray(cfg.robot.q0, dtype=float))
            path_info = {
                "sigma_min": path.sigma_min,
                "t_sigma_min_s": path.t_sigma_min_s,
                "joint_margin_min_deg": math.degrees(path.joint_margin_min_rad),
            }
        controller = ProposedController(reference, T, limits0, params, use_ekf=cfg.controller.use_ekf)
    else:
        controller = ClassicController(scenario.s_goal, cfg.controller.classic_gain, limits0, T)
    ekf = VelocityEKF(n, cfg.controller.ekf.estimate_config(T))

    n_periods = cfg.n_periods
    n_joints = scenario.robot.n_joints if scenario.robot is not None else 7
    columns = _columns(n, n_joints)
    col = {name: i for i, name in enumerate(columns)}
    log = np.full((n_periods, len(columns)), np.nan)
    c_vc, c_s, c_q = col["vc_vx"], col["s1_x"], col["q1"]
    status, reason = "completed", ""
    vc_prev = np.zeros(6)
    lost_run = 0
    sub_t = np.linspace(0.0, T, m + 1)
    static_object = cfg.object.motion == "static"
    knots, seg, blend_w = _blend_plan(m + 1)
    sub_knots = sub_t[knots]
    world_from_object0 = scenario.world_from_object0
    pts = scenario.points_object
    pts_world = pts @ world_from_object0[:3, :3].T + world_from_object0[:3, 3]  # static object only
    tol = cfg.hidden_oscillation_tol_m
    sqrt_n = math.sqrt(n)
    rows = 0
    intrinsics = scenario.intrinsics
    ideal = features if isinstance(features, IdealFeatures) else None
    arm = plant if isinstance(plant, ArmPlant) else None
    stop_kind = ""
    lim_prev = lim0
    clock = time.perf_counter
    spent = dict.fromkeys(("features", "ekf", "limits", "control", "robot"), 0.0)
    started = clock()
    for k in range(n_periods):
        t = k * T
        world_from_camera = plant.camera_pose()
        if static_object:
            world_from_object = world_from_object0
        else:
            # the object at the period's start and at the knots of the check between samples
            knot_poses = object_poses_at(scenario.motion, t + sub_knots)
            world_from_object = knot_poses[0]
        rel = _relative(world_from_camera, world_from_object)
        s_true = pts @ rel[:3, :3].T + rel[:3, 3]
        if not _all_in_view(s_true, intrinsics):
            visible = in_view(s_true, intrinsics)
            status, stop_kind = "stopped", "target out of view"
            reason = f"target out of view at t = {t:.3f} s ({int((~visible).sum())} of {n} features)"
            break
        t0 = clock()
        if ideal is not None:  # the exact projection is s_true, computed just above
            y, note = ideal.from_exact(s_true.copy())
        else:
            y, note = features.measure(k, t, world_from_camera, world_from_object, vc_prev)
        t1 = clock()
        est = ekf.step(None if note == "lost" else y, vc_prev, T)
        t2 = clock()
        spent["features"] += t1 - t0
        spent["ekf"] += t2 - t1
        lost_run = lost_run + 1 if note == "lost" else 0
        if lost_run >= cfg.features.max_lost_frames:
            status, stop_kind = "stopped", "tracker lost"
            reason = f"tracker lost the target for {lost_run} frames at t = {t:.3f} s"
            break
        vd_hat = est.vd_hat if _all_finite(est.vd_hat) else np.zeros(6)
        s_meas = y if _all_finite(y) else np.where(np.isfinite(y), y, est.s_hat)
        if s_meas is not y and not _all_finite(s_meas):
            # nothing measured and no estimate yet: the tracker did not find the target at the start
            status, stop_kind = "stopped", "tracker lost"
            reason = f"no features measured at t = {t:.3f} s (the tracker did not initialise on the target)"
            break
        t0 = clock()
        lim = plant.limits()
        # manipulability: the smallest singular value of the camera Jacobian at the period's start
        sigma_min = (
            float(np.linalg.svd(arm.robot.camera_jacobian(arm.q), compute_uv=False)[-1])
            if arm is not None
            else math.nan
        )
        t1 = clock()
        spent["limits"] += t1 - t0
        if lim is not lim_prev:  # the free camera returns the same caps every period
            controller.limits = VelocityLimits(lim.v_max, lim.w_max)
            lim_prev = lim
        if k == 0 and reference is not None:
            # the reference starts at the first measured features: s*(0) = s(0) (13)
            reference = _memo_reference(s_meas, scenario.s_goal, cfg.controller.t_f)
            controller = ProposedController(
                reference, T, controller.limits, params, use_ekf=cfg.controller.use_ekf
            )
        t0 = clock()
        step: ControlStep = controller.step(k, s_meas, vd_hat)
        t1 = clock()
        spent["control"] += t1 - t0
        command = step.command
        if not _all_finite(command):
            status, stop_kind = "stopped", "non-finite command"
            reason = f"non-finite command at t = {t:.3f} s"
            break
        t0 = clock()
        motion = plant.apply(command, T, m)
        spent["robot"] += clock() - t0

        # the true continuous error inside the period, at the low-level rate
        if static_object:
            # s_i(τ) = R_c(τ)ᵀ (p_i,world - t_c(τ)) with the target points fixed in the world:
            # (offsets (m, n, 3) @ R_c (m, 3, 3))[m, n, i] = Σ_j offset_j R_c[j, i]
            poses = motion.poses
            s_sub = (pts_world[None] - poses[:, None, :3, 3]) @ poses[:, :3, :3]
        else:
            rels = _relative_batch(motion.poses, _blend_poses(knot_poses, seg, blend_w))
            s_sub = np.einsum("mij,nj->mni", rels[:, :3, :3], pts) + rels[:, None, :3, 3]
        # the reference as the sampled-data model sees it inside the period: s*_k moved rigidly by
        # the feed-forward twist held over the period, (10) with v_f, which reaches s*_{k+1} at T
        # (26); constant when v_f = 0 (classic controller, t > t_f)
        v_f = step.v_f
        if v_f.any():
            ff = exp_twist_batch(v_f, sub_t)
            s_ref_sub = (step.s_ref[None] - ff[:, None, :3, 3]) @ ff[:, :3, :3]
        else:
            s_ref_sub = step.s_ref[None]
        diff = (s_sub - s_ref_sub).reshape(len(s_sub), 3 * n)
        e_sub = np.sqrt(np.einsum("ij,ij->i", diff, diff)) / sqrt_n
        rise = float(np.max(e_sub - np.minimum.accumulate(e_sub)))

        vcam = (
            motion.twist
            if motion.twist is not None
            else _twist_between(world_from_camera, motion.poses[-1], T)
        )
        # the camera's twist relative to the object; a static object leaves the body twist unchanged
        rel_twist = vcam if static_object else _twist_between(_inverse(rel), _inverse(rels[-1]), T)
        gain = step.gain
        err_true = s_true - step.s_ref
        short = vcam - command
        x_applied = gain.x * gain.scale  # a saturated step scales the whole twist by gain.scale
        dv_bound = (
            gain.dV_bound
            if gain.scale == 1.0
            else -x_applied * (2.0 - gain.alpha * gain.omega1_norm * x_applied - x_applied) * gain.e_I_norm**2
        )
        row = log[k]
        row[:30] = (
            t,
            math.sqrt(float(np.vdot(step.e, step.e))) / sqrt_n,
            math.sqrt(float(np.vdot(err_true, err_true))) / sqrt_n,
            gain.x,
            gain.x_star,
            gain.x_max,
            gain.alpha,
            gain.landing,
            math.nan,
            gain.saturated,
            gain.x_max - gain.x,
            gain.pi,
            dv_bound,  # (34) at the gain actually applied
            rise,
            rise > tol,
            math.sqrt(command[0] ** 2 + command[1] ** 2 + command[2] ** 2),
            math.sqrt(command[3] ** 2 + command[4] ** 2 + command[5] ** 2),
            lim.v_max,
            lim.w_max,
            motion.joint_contact,
            motion.speed_clipped,
            motion.damped,
            est.n_measured,
            est.reset,
            x_applied,
            sigma_min,
            math.sqrt(vcam[0] ** 2 + vcam[1] ** 2 + vcam[2] ** 2),
            math.sqrt(vcam[3] ** 2 + vcam[4] ** 2 + vcam[5] ** 2),
            math.sqrt(short[0] ** 2 + short[1] ** 2 + short[2] ** 2),
            math.sqrt(short[3] ** 2 + short[4] ** 2 + short[5] ** 2),
        )
        row[c_vc : c_vc + 6] = command
        row[c_vc + 6 : c_vc + 12] = vcam
        row[c_vc + 12 : c_vc + 18] = rel_twist - command
        row[c_vc + 18 : c_vc + 24] = vd_hat
        row[c_s : c_s + 3 * n] = s_meas.ravel()
        row[c_s + 3 * n : c_s + 6 * n] = step.s_ref.ravel()
        row[c_s + 6 * n : c_s + 9 * n] = s_true.ravel()
        if motion.q.size:
            row[c_q : c_q + n_joints] = motion.q
            row[c_q + n_joints : c_q + 2 * n_joints] = motion.qd
        rows = k + 1
        vc_prev = command
        if progress is not None and (k % 30 == 0 or k == n_periods - 1):
            progress(k + 1, n_periods)
    wall = time.perf_counter() - started
    data = log[:rows]
    if rows > 1:
        e2 = data[:, col["rmse"]] ** 2 * n
        data[:-1, col["dV"]] = e2[1:] - e2[:-1]
    table = pd.DataFrame(data, columns=columns)[_ordered(columns)]
    timing = {name: round(1e3 * value / max(rows, 1), 4) for name, value in spent.items()}
    timing["other"] = round(1e3 * wall / max(rows, 1) - sum(timing.values()), 4)
    split = getattr(features, "timing_ms", None)
    if callable(split):
        timing.update({f"features_{k}": v for k, v in split().items()})
    extra: dict[str, Any] = {
        "time_ms_per_period": timing,
        "stop_kind": stop_kind,
        "stop_t": rows * T if status == "stopped" else math.nan,
        "reference_path": path_info,
    }
    if scenario.robot is not None:
        extra["joint_limits"] = (scenario.robot.limits.lower, scenario.robot.limits.upper)
    return SimulationResult(table, status, reason, wall, rows * T, n, extra)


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


def _object_poses(motion: ObjectMotion, first: FloatArray, times: FloatArray, every: int = 4) -> FloatArray:
    """``world_from_object`` (m, 4, 4) at ``times`` (m,) s, blended as in :func:`_blend_plan`
    (``first`` is the pose at ``times[0]``)."""
    knots, seg, w = _blend_plan(len(times), every)
    poses = np.concatenate([first[None], object_poses_at(motion, times[knots[1:]])])
    return _blend_poses(poses, seg, w)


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
