"""The camera carriers of the simulation: a perfect velocity generator and a robot arm.

Both hold the commanded camera twist (6,) ``[v; ω]`` (m/s, rad/s, camera frame) over one vision
period ``T`` and report the camera pose ``world_from_camera`` (4, 4) at every low-level step of the
period, so that the error between samples can be checked (hidden oscillations).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vscli.robot.kinematics import CameraLimits, RobotModel

__all__ = ["ArmPlant", "FreeCameraPlant", "PeriodMotion", "Plant", "exp_twist_batch"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PeriodMotion:
    """What one vision period did: ``poses`` (m+1, 4, 4) ``world_from_camera`` at the low-level
    steps ``0, T/m, …, T`` (the first is the pose at the period's start); ``q``, ``qd`` (n,) joint
    positions (rad) and velocities (rad/s) at the end (empty for a free camera);
    ``joint_contact``: a joint hit a position limit; ``speed_clipped``: joint speeds were scaled
    down to their limits during the period; ``damped``: the least squares were damped (near a
    singularity: the camera twist is then only approximately realised); ``twist`` (6,): the
    constant camera twist that moved the camera over the period, when the carrier holds it
    exactly (free camera; None for an arm: the loop then fits it to the poses)."""

    poses: FloatArray
    q: FloatArray
    qd: FloatArray
    joint_contact: bool = False
    speed_clipped: bool = False
    damped: bool = False
    twist: FloatArray | None = None


class Plant(Protocol):
    """A camera carrier driven by a camera twist held over each vision period."""

    def camera_pose(self) -> FloatArray:
        """Current ``world_from_camera`` (4, 4)."""
        ...

    def limits(self) -> CameraLimits:
        """Camera velocity limits ``v_M``, ``ω_M`` at the current configuration."""
        ...

    def apply(self, twist: ArrayLike, T: float, substeps: int) -> PeriodMotion:
        """Hold ``twist`` (6,) for ``T`` s, with ``substeps`` low-level steps."""
        ...


def exp_twist_batch(twist: ArrayLike, taus: ArrayLike) -> FloatArray:
    """``exp(τ [v; ω]^)`` (m, 4, 4) of one constant body twist (6,) at durations ``taus`` (m,) s."""
    tw = np.asarray(twist, dtype=float).reshape(6)
    tau = np.asarray(taus, dtype=float).reshape(-1)
    v, w = tw[:3], tw[3:]
    theta_rate = float(np.linalg.norm(w))
    wx = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    wx2 = wx @ wx
    th = theta_rate * tau
    if theta_rate * float(tau.max(initial=0.0)) < 1e-4:
        # series of the coefficients below (all angles tiny)
        a = tau * (1 - th**2 / 6)
        b = tau**2 * (0.5 - th**2 / 24)
        c = tau**3 * (1 / 6 - th**2 / 120)
    else:
        # coefficients of exp and of its left Jacobian as functions of τ; τ = 0 gives 0 exactly
        sin, cos = np.sin(th), np.cos(th)
        a = sin / theta_rate
        b = (1 - cos) / theta_rate**2
        c = (th - sin) / theta_rate**3
    out = np.zeros((len(tau), 4, 4))
    out[:, :3, :3] = np.eye(3) + a[:, None, None] * wx + b[:, None, None] * wx2
    # translation: V(τ) v τ with V τ = τ I + b S + c S²
    out[:, :3, 3] = tau[:, None] * v + b[:, None] * (wx @ v) + c[:, None] * (wx2 @ v)
    out[:, 3, 3] = 1.0
    return out


class FreeCameraPlant:
    """A perfect velocity generator: ``world_from_camera ← world_from_camera · exp(T v)``, like
    ViSP's simulated camera; its limits are the task caps only."""

    def __init__(self, world_from_camera: ArrayLike, limits: CameraLimits) -> None:
        self._pose = np.array(world_from_camera, dtype=float, order="C")  # C: the kernel's layout
        self._limits = limits
        self._taus_key: tuple[float, int] | None = None
        self._taus = np.zeros(0)
        #: the compiled motion (:func:`vscli.simulation._check_kernel.camera_poses`), or None: NumPy
        self.kernel: Callable[[FloatArray, FloatArray, FloatArray], FloatArray] | None = None

    def camera_pose(self) -> FloatArray:
        return self._pose.copy()

    def limits(self) -> CameraLimits:
        return self._limits

    def apply(self, twist: ArrayLike, T: float, substeps: int) -> PeriodMotion:
        if self._taus_key != (T, substeps):  # the same T and substeps every period: one linspace
            self._taus = np.linspace(0.0, T, substeps + 1)
            self._taus_key = (T, substeps)
        taus = self._taus
        tw = np.array(twist, dtype=float).reshape(6)
        if self.kernel is not None:
            poses = self.kernel(self._pose, tw, taus)
        else:
            poses = self._pose @ exp_twist_batch(tw, taus)
            poses[0] = self._pose
        self._pose = poses[-1].copy()
        empty = np.zeros(0)
        return PeriodMotion(poses, empty, empty, twist=tw)


class ArmPlant:
    """A robot arm under a low-level joint-velocity loop.

    Every low-level step ``dt = T / substeps``: the camera twist maps to joint velocities by damped
    least squares at the current configuration, scaled down (whole vector, direction kept) to the
    joint speed limits; the actual joint velocities follow with a first-order lag of time constant
    ``lag_s`` (exact discretisation); the joints integrate and stop at their position limits.
    """

    def __init__(
        self,
        robot: RobotModel,
        q0: ArrayLike,
        *,
        lag_s: float,
        caps: CameraLimits,
        speed_fraction: float = 0.8,
        linear_share: float = 0.5,
        world_from_base: ArrayLike | None = None,
    ) -> None:
        self.robot = robot
        self.q = robot.check_configuration(q0)
        self.qd = np.zeros_like(self.q)
        self.lag_s = float(lag_s)
        self.caps = caps
        self.speed_fraction = float(speed_fraction)
        self.linear_share = float(linear_share)
        self.world_from_base = np.eye(4) if world_from_base is None else np.asarray(world_from_base, float)
        self._base_is_identity = bool(np.array_equal(self.world_from_base, np.eye(4)))
        self._pose: FloatArray | None = None  # world_from_camera at self.q, once computed
        self._damping: tuple[list[float], float, float] | None = None  # (q, μ², σ_min) of limits()
        robot.prepare()  # the compiled joint loop's load belongs to the set-up, not to period 0

    def camera_pose(self) -> FloatArray:
        if self._pose is None:
            self._pose = np.asarray(self.world_from_base @ self.robot.base_from_camera(self.q))
        return self._pose.copy()

    def limits(self) -> CameraLimits:
        joint, mu2, sigma_min = self.robot.camera_limits_damping_sigma_fast(
            self.q, speed_fraction=self.speed_fraction, linear_share=self.linear_share
        )
        self._damping = (self.q.tolist(), mu2, sigma_min)
        return CameraLimits(min(joint.v_max, self.caps.v_max), min(joint.w_max, self.caps.w_max))

    def _cached(self) -> tuple[list[float], float, float] | None:
        """(q, μ², σ_min) of :meth:`limits` if it ran at the current ``q`` (compared as Python
        floats: ~10x cheaper than ``np.array_equal`` on 7 joints, the same answer but for NaN)."""
        cached = self._damping
        if cached is not None and cached[0] == self.q.tolist():
            return cached
        return None

    def sigma_min(self) -> float:
        """Smallest singular value of the camera Jacobian at the current ``q`` (from the SVD of
        :meth:`limits` when it ran at this ``q``)."""
        cached = self._cached()
        if cached is not None:
            return cached[2]
        return float(np.linalg.svd(self.robot.camera_jacobian(self.q), compute_uv=False)[-1])

    def apply(self, twist: ArrayLike, T: float, substeps: int) -> PeriodMotion:
        tw = np.asarray(twist, dtype=float).reshape(6)
        dt = T / substeps
        # np.exp, not math.exp: the two may round differently in the last bit
        blend = 1.0 if self.lag_s <= 0.0 else float(1.0 - np.exp(-dt / self.lag_s))
        robot = self.robot
        # the damping follows the smallest singular value, evaluated once per vision period (an SVD
        # per low-level step would double the loop's cost; J changes little within 33 ms); limits()
        # at the same q has it already
        cached = self._cached()
        mu2 = cached[1] if cached is not None else robot.damping_factor(robot.camera_jacobian(self.q))
        poses, q, qd, contact, clipped = robot.joint_velocity_loop(
            self.q, self.qd, tw, dt, substeps, blend, mu2
        )
        if not self._base_is_identity:  # I @ poses is poses, bit for bit: skip the product
            poses = self.world_from_base @ poses
        self.q, self.qd = q, qd
        self._pose = poses[substeps].copy()
        self._damping = None
        return PeriodMotion(poses, q.copy(), qd.copy(), contact, clipped, mu2 > 0.0)
