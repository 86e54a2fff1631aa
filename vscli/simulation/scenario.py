"""The task geometry: target, robot, start and goal, object motion, and its pre-flight checks.

The world frame is the robot's base. The camera starts where the robot's forward kinematics at
``robot.q0`` puts it (also for the free camera, so both carriers see the same scene); the object is
placed so that the camera sees it as ``task.start`` (``camera_from_object``); the target features
``s*_f`` are the target points seen as ``task.goal``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from vscli.errors import SimulationError
from vscli.geometry import invert_pose
from vscli.recordings.sequence import CameraIntrinsics, Target
from vscli.reference import ReferenceTrajectory
from vscli.robot.feasibility import PathCheck, follow_camera_path
from vscli.robot.kinematics import DEFAULT_URDF, CameraLimits, RobotModel
from vscli.scene.motion import ObjectMotion, make_object_motion
from vscli.scene.target import build_target, target_points_object
from vscli.simulation.config import (
    COMPILED_CHECK_SAVES_S,
    COMPILED_CONTROL_SAVES_S,
    COMPILED_JOINT_LOOP_SAVES_S,
    COMPILED_PLANE_FIT_SAVES_S,
    SimulationConfig,
    break_even_periods,
)

__all__ = [
    "Scenario",
    "build_scenario",
    "check_reference_path",
    "in_view",
    "points_in_camera",
    "reference_camera_path",
    "reference_peak_twist",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything fixed about a task.

    ``points_object`` (n, 3) m: the target feature points in the object frame;
    ``corners_object`` (M, 3) m: the template polygon; ``world_from_camera0``,
    ``world_from_object0`` (4, 4); ``s0``, ``s_goal`` (n, 3) m: features at the start and at the
    goal (camera frame); ``robot``: the arm model (None for a free camera).
    """

    target: Target
    intrinsics: CameraIntrinsics
    points_object: FloatArray
    corners_object: FloatArray
    world_from_camera0: FloatArray
    world_from_object0: FloatArray
    motion: ObjectMotion
    s0: FloatArray
    s_goal: FloatArray
    robot: RobotModel | None


def points_in_camera(
    world_from_camera: FloatArray, world_from_object: FloatArray, pts: FloatArray
) -> FloatArray:
    """Object points (n, 3) m expressed in the camera frame (n, 3) m."""
    camera_from_object = invert_pose(world_from_camera) @ world_from_object
    return np.asarray(pts @ camera_from_object[:3, :3].T + camera_from_object[:3, 3])


def in_view(points: FloatArray, intrinsics: CameraIntrinsics, min_depth_m: float = 0.05) -> NDArray[np.bool_]:
    """Which camera-frame points (n, 3) m are in front of the camera and project inside the image."""
    z = points[:, 2]
    if z.min() > 0.0:  # the usual case, once per vision period: no division by zero to silence
        u = intrinsics.fx * points[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * points[:, 1] / z + intrinsics.cy
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            u = intrinsics.fx * points[:, 0] / z + intrinsics.cx
            v = intrinsics.fy * points[:, 1] / z + intrinsics.cy
    return np.asarray(
        (z > min_depth_m) & (u >= 0) & (u <= intrinsics.width - 1) & (v >= 0) & (v <= intrinsics.height - 1)
    )


def reference_peak_twist(reference: ReferenceTrajectory, samples: int = 61) -> tuple[float, float]:
    """Peak ``‖v‖`` (m/s) and ``‖ω‖`` (rad/s) of the camera twist that realises the reference (13)
    exactly, ``L(s*)^† ṡ*`` sampled over ``[0, t_f]`` (a rigid motion, so the fit is exact)."""
    from vscli.model import interaction_matrix

    v_peak = w_peak = 0.0
    for t in np.linspace(0.0, reference.t_f, samples):
        s = reference.at(float(t))
        twist = np.linalg.lstsq(interaction_matrix(s), reference.velocity(float(t)).reshape(-1), rcond=None)[
            0
        ]
        v_peak = max(v_peak, float(np.linalg.norm(twist[:3])))
        w_peak = max(w_peak, float(np.linalg.norm(twist[3:])))
    return v_peak, w_peak


def _check_view(points: FloatArray, intrinsics: CameraIntrinsics, what: str, key: str) -> None:
    inside = in_view(points, intrinsics)
    if not inside.all():
        i = int(np.flatnonzero(~inside)[0])
        x, y, z = points[i]
        if z <= 0.05:
            where = f"at depth {z:.3f} m"
        else:
            u, v = intrinsics.fx * x / z + intrinsics.cx, intrinsics.fy * y / z + intrinsics.cy
            where = f"at pixel ({u:.0f}, {v:.0f})"
        raise SimulationError(
            f"{key}: the target is out of view {what} (feature point {i + 1} {where}, image "
            f"{intrinsics.width}x{intrinsics.height}); expected the whole template in view"
        )


class CompiledKernels(NamedTuple):
    """Which compiled kernels a run loads (:func:`compiled_kernels`)."""

    joint_loop: bool  # robot.compiled_joint_loop
    plane_fit: bool  # features.compiled_plane_fit
    control: bool  # controller.compiled: the EKF's step and the controller's solvers


def compiled_kernels(cfg: SimulationConfig) -> CompiledKernels:
    """Whether the run asks for the compiled joint loop (``robot.compiled_joint_loop``), for the
    tracker's compiled plane fit (``features.compiled_plane_fit``) and for the compiled EKF step
    and controller solvers (``controller.compiled``). ``true`` and ``false`` are taken as they
    are; a kernel that does not apply is off: the free camera has no joint loop; ideal features,
    the pixel lift and a distorted lens (whose whole frames the tracker lifts itself) no compiled
    plane fit; the classic controller with the Euler model nothing for the controller's kernels.
    The ``auto`` ones are on when numba is loaded anyway (another kernel set to true), or when
    what all the kernels not set to false save over the run's vision periods, with the compiled
    check between samples (and the free camera's motion) that any of them brings, pays for their
    load (:func:`~vscli.simulation.config.break_even_periods`).
    Deterministic in the config, so a rerun of a resolved config takes the same path. A kernel
    that cannot run (numba missing) falls back to the NumPy or pinocchio code."""
    features = cfg.features
    applies = {
        "joint": cfg.robot.kind != "free_camera",
        # with a distorted lens the tracker undistorts whole frames and lifts them itself (NumPy)
        "plane": features.source == "tracker"
        and features.tracking.lift.mode == "plane"
        and not cfg.camera.intrinsics().distorted,
        "control": cfg.controller.ekf.model == "exact" or cfg.controller.kind == "proposed",
    }
    choices = {
        "joint": cfg.robot.compiled_joint_loop,
        "plane": features.compiled_plane_fit,
        "control": cfg.controller.compiled,
    }
    saves = {
        "joint": COMPILED_JOINT_LOOP_SAVES_S,
        "plane": COMPILED_PLANE_FIT_SAVES_S,
        "control": COMPILED_CONTROL_SAVES_S,
    }
    on = {name: applies[name] and choices[name] is True for name in applies}
    auto = [name for name in applies if applies[name] and choices[name] == "auto"]
    if auto:
        saving = COMPILED_CHECK_SAVES_S + sum(
            saves[name] for name in applies if applies[name] and choices[name] is not False
        )
        if any(on.values()) or cfg.n_periods >= break_even_periods(saving):
            on.update(dict.fromkeys(auto, True))
    return CompiledKernels(on["joint"], on["plane"], on["control"])


def uses_compiled_loop(cfg: SimulationConfig) -> bool:
    """Whether the run asks for the compiled joint loop (:func:`compiled_kernels`)."""
    return compiled_kernels(cfg)[0]


def build_scenario(cfg: SimulationConfig) -> Scenario:
    """Build the task of ``cfg`` and check it can start: target in view at the start and at the goal,
    a loadable robot with ``q0`` inside its limits, and limits that let the reference be followed."""
    intrinsics = cfg.camera.intrinsics()
    target = build_target(cfg.target)
    pts = target_points_object(target, target.features_px)
    corners = target_points_object(target, target.template_px)
    robot = RobotModel(
        cfg.robot.urdf if cfg.robot.urdf is not None else DEFAULT_URDF,
        cfg.robot.hand_eye,
        flange_frame=cfg.robot.flange_frame,
        damping=cfg.robot.dls_damping,
        damping_threshold=cfg.robot.dls_threshold,
        compiled=uses_compiled_loop(cfg),
    )
    q0 = robot.check_configuration(cfg.robot.q0)
    sigma_min = float(np.linalg.svd(robot.camera_jacobian(q0), compute_uv=False)[-1])
    if cfg.robot.kind != "free_camera" and sigma_min < cfg.robot.dls_threshold:
        raise SimulationError(
            f"robot.q0: singular configuration (smallest singular value of the camera Jacobian "
            f"{sigma_min:.3g} < robot.dls_threshold {cfg.robot.dls_threshold:g}); expected a regular start"
        )
    world_from_camera0 = robot.base_from_camera(q0)
    start = cfg.task.start.matrix()
    goal = cfg.task.goal.matrix()
    world_from_object0 = world_from_camera0 @ start
    _check_view(
        np.vstack([pts, corners]) @ start[:3, :3].T + start[:3, 3], intrinsics, "at the start", "task.start"
    )
    _check_view(
        np.vstack([pts, corners]) @ goal[:3, :3].T + goal[:3, 3], intrinsics, "at the goal", "task.goal"
    )
    rng = np.random.default_rng(cfg.seed)
    motion = make_object_motion(cfg.object.motion_config(), rng, world_from_object0)
    s0 = points_in_camera(world_from_camera0, world_from_object0, pts)
    s_goal = np.asarray(pts @ goal[:3, :3].T + goal[:3, 3])
    return Scenario(
        target=target,
        intrinsics=intrinsics,
        points_object=pts,
        corners_object=corners,
        world_from_camera0=world_from_camera0,
        world_from_object0=world_from_object0,
        motion=motion,
        s0=s0,
        s_goal=s_goal,
        robot=robot if cfg.robot.kind == "iiwa7" else None,
    )


def check_feasible(reference: ReferenceTrajectory, limits: CameraLimits, origin: str) -> None:
    """Raise :class:`SimulationError` when the reference needs more than the camera limits allow."""
    v_peak, w_peak = reference_peak_twist(reference)
    if v_peak > limits.v_max or w_peak > limits.w_max:
        raise SimulationError(
            f"controller.t_f: the reference needs ‖v‖ up to {v_peak:.3g} m/s and ‖ω‖ up to "
            f"{w_peak:.3g} rad/s but {origin} allow {limits.v_max:.3g} m/s and {limits.w_max:.3g} rad/s; "
            "expected a longer controller.t_f or higher limits"
        )


def reference_camera_path(
    scenario: Scenario, reference: ReferenceTrajectory, times: FloatArray
) -> FloatArray:
    """``world_from_camera`` (m, 4, 4) that realises the reference (13) exactly at ``times`` (m,) s.

    (13) moves the features rigidly, ``s*(t) = R(t) s0 + p(t)``, so the camera must see the object
    as ``camera_from_object*(t) = [R(t) R_0, R(t) t_0 + p(t)]`` (``R_0, t_0``: ``task.start``).
    The object stays where it is at t = 0: its motion is the disturbance the EKF compensates, not
    part of the reference (the paper's experiment 2 moves the object after the approach).
    """
    start = invert_pose(scenario.world_from_camera0) @ scenario.world_from_object0
    objects = scenario.world_from_object0[None]
    tau = np.clip(np.asarray(times, dtype=float) / reference.t_f, 0.0, 1.0)
    sigma = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)  # the quintic of (13)
    phi = sigma * reference.theta_f
    a = reference.axis
    kx = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    rot = np.eye(3) + np.sin(phi)[:, None, None] * kx + (1.0 - np.cos(phi))[:, None, None] * (kx @ kx)
    camera_from_object = np.zeros((len(tau), 4, 4))
    camera_from_object[:, :3, :3] = rot @ start[:3, :3]
    camera_from_object[:, :3, 3] = rot @ start[:3, 3] + sigma[:, None] * reference.p_f
    camera_from_object[:, 3, 3] = 1.0
    return np.asarray(objects @ invert_pose(camera_from_object))


def check_reference_path(
    scenario: Scenario, reference: ReferenceTrajectory, q0: FloatArray, step_s: float = 0.1
) -> PathCheck:
    """Follow the reference's camera path (:func:`reference_camera_path`, every ``step_s`` over
    ``[0, t_f]``) with the arm from ``q0`` (:func:`vscli.robot.feasibility.follow_camera_path`);
    raise :class:`SimulationError` at the first sample beyond a joint limit or out of reach."""
    if scenario.robot is None:
        raise ValueError("check_reference_path needs an arm (robot.kind: iiwa7)")
    n = max(2, math.ceil(reference.t_f / step_s) + 1)
    times = np.linspace(0.0, reference.t_f, n)
    check = follow_camera_path(scenario.robot, q0, times, reference_camera_path(scenario, reference, times))
    if not check.ok:
        raise SimulationError(
            f"task: infeasible reference: {check.describe()} along the reference (t_f = "
            f"{reference.t_f:g} s, resolved-rate IK from robot.q0); expected a task.start, task.goal "
            "and robot.q0 whose path stays inside the joint limits and the workspace "
            "(robot.check_path: false runs it anyway)"
        )
    return check
