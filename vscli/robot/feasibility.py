"""Feasibility of a camera path for the arm: joint limits and reach along it, before a run.

The closed loop resolves the camera twist into joint velocities by damped least squares (the
minimum-norm solution, no null-space motion), so the joint path it follows when it tracks a camera
path well is the one obtained by resolved-rate inverse kinematics along that path from ``q0``: at
each sample a few damped Gauss-Newton steps ``q ← q + J^†_μ log(T(q)⁻¹ T*)`` (the same DLS as the
arm). The first sample at which a joint leaves its limits, or at which the camera pose cannot be
reached, is the first point where the task fails.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from vscli.robot.kinematics import RobotModel

__all__ = ["PathCheck", "follow_camera_path"]

FloatArray = NDArray[np.float64]


def _pose_error(pose: FloatArray, target: FloatArray) -> FloatArray:
    """Body twist (6,) ``[v; ω]`` with ``pose · exp(twist) = target`` (pinocchio's ``log6``; SciPy's
    ``Rotation`` costs ~2 ms a call here, 100x more)."""
    rt = pose[:3, :3].T
    rel = pin.SE3(rt @ target[:3, :3], rt @ (target[:3, 3] - pose[:3, 3]))
    return np.asarray(pin.log6(rel).vector, dtype=float)


@dataclass(frozen=True)
class PathCheck:
    """Result of :func:`follow_camera_path`.

    ``ok``: every sample reached within limits; ``kind``: ``""`` (ok), ``"joint limit"`` or
    ``"workspace reach"``; ``t_s``: time of the first failing sample (s, NaN when ok); ``joint``:
    the joint (1-based) beyond its limit (0 otherwise); ``value_rad``, ``limit_rad``: its angle
    and the limit it crossed; ``miss_m``, ``miss_rad``: the pose left unreached at the failure
    (reach); ``sigma_min``: the smallest singular value of the camera Jacobian met along the
    path, at ``t_sigma_min_s``; ``joint_margin_min_rad``: the closest approach to a joint limit.
    """

    ok: bool
    kind: str
    t_s: float
    joint: int
    value_rad: float
    limit_rad: float
    miss_m: float
    miss_rad: float
    sigma_min: float
    t_sigma_min_s: float
    joint_margin_min_rad: float

    def describe(self) -> str:
        """One line naming the failure and where it happens (``""`` when ok)."""
        if self.ok:
            return ""
        if self.kind == "joint limit":
            return (
                f"joint limit: joint {self.joint} reaches {math.degrees(self.value_rad):.1f} deg "
                f"(limit {math.degrees(self.limit_rad):.1f} deg) at t = {self.t_s:.2f} s"
            )
        return (
            f"workspace reach: the camera pose at t = {self.t_s:.2f} s is out of reach "
            f"({1e3 * self.miss_m:.1f} mm, {math.degrees(self.miss_rad):.2f} deg left)"
        )


def follow_camera_path(
    robot: RobotModel,
    q0: ArrayLike,
    times: ArrayLike,
    world_from_camera: FloatArray,
    world_from_base: FloatArray | None = None,
    *,
    iterations: int = 3,
    reach_tol_m: float = 2e-3,
    reach_tol_rad: float = 0.01,
) -> PathCheck:
    """Follow the camera poses ``world_from_camera`` (m, 4, 4) at ``times`` (m,) s from ``q0`` (n,)
    rad by resolved-rate inverse kinematics (module docstring) and report the first failure.

    A sample fails by *joint limit* when a joint leaves ``[lower, upper]``, by *workspace reach*
    when ``iterations`` DLS steps leave more than ``reach_tol_m`` / ``reach_tol_rad`` of the pose.
    """
    q = np.asarray(q0, dtype=float).copy()
    ts = np.asarray(times, dtype=float).reshape(-1)
    targets = np.asarray(world_from_camera, dtype=float)
    if world_from_base is not None:
        targets = np.linalg.inv(world_from_base)[None] @ targets
    lower, upper = robot.limits.lower, robot.limits.upper
    sigma_min, t_sigma = math.inf, math.nan
    margin = float(np.min(np.minimum(q - lower, upper - q)))
    pose, jac = robot.pose_and_jacobian(q)
    for t, target in zip(ts, targets, strict=True):
        sig = float(np.linalg.svd(jac, compute_uv=False)[-1])
        if sig < sigma_min:
            sigma_min, t_sigma = sig, float(t)
        # RobotModel.damping_factor from the singular value at hand (no second SVD)
        th = robot.damping_threshold
        mu2 = 0.0 if sig >= th else (1.0 - (sig / th) ** 2) * robot.damping**2
        for _ in range(iterations):
            miss = _pose_error(pose, target)
            if float(miss @ miss) < 1e-14:
                break
            q = q + robot.dls(jac, miss, mu2)
            pose, jac = robot.pose_and_jacobian(q)
        below, above = q < lower, q > upper
        if below.any() or above.any():
            j = int(np.flatnonzero(below | above)[0])
            limit = float(lower[j] if below[j] else upper[j])
            return PathCheck(
                False, "joint limit", float(t), j + 1, float(q[j]), limit, 0.0, 0.0, sigma_min, t_sigma, 0.0
            )
        margin = min(margin, float(np.min(np.minimum(q - lower, upper - q))))
        miss = _pose_error(pose, target)
        miss_m, miss_rad = float(np.linalg.norm(miss[:3])), float(np.linalg.norm(miss[3:]))
        if miss_m > reach_tol_m or miss_rad > reach_tol_rad:
            return PathCheck(
                False,
                "workspace reach",
                float(t),
                0,
                math.nan,
                math.nan,
                miss_m,
                miss_rad,
                sigma_min,
                t_sigma,
                margin,
            )
    return PathCheck(True, "", math.nan, 0, math.nan, math.nan, 0.0, 0.0, sigma_min, t_sigma, margin)
