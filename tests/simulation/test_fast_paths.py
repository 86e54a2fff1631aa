"""The loop's fast paths give the straightforward computation's results (bit for bit or to 1e-12)."""

from __future__ import annotations

import numpy as np
import pytest

from vscli.reference import ReferenceTrajectory
from vscli.robot import RobotModel
from vscli.robot.kinematics import CameraLimits
from vscli.simulation.config import SimulationConfig
from vscli.simulation.loop import _memo_reference, _reference_batch
from vscli.simulation.plant import ArmPlant

T = 1.0 / 30.0


def _step_by_step(
    robot: RobotModel, q: np.ndarray, qd: np.ndarray, twist: np.ndarray, m: int, lag_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool, bool]:
    """Oracle: the joint loop written plainly with the public per-step calls."""
    dt = T / m
    blend = 1.0 if lag_s <= 0 else 1.0 - np.exp(-dt / lag_s)
    lim = robot.limits
    mu2 = robot.damping_factor(robot.camera_jacobian(q))
    poses = np.zeros((m + 1, 4, 4))
    q, qd = q.copy(), qd.copy()
    contact = clipped = False
    for j in range(m):
        pose, jac = robot.pose_and_jacobian(q)
        poses[j] = pose
        cmd = robot.dls(jac, twist, mu2)
        ratio = (np.abs(cmd) / lim.velocity).max()
        if ratio > 1.0:
            cmd /= ratio
            clipped = True
        qd += blend * (cmd - qd)
        q = q + qd * dt
        out = (q < lim.lower) | (q > lim.upper)
        if out.any():
            contact = True
            qd[out] = 0.0
            q = np.clip(q, lim.lower, lim.upper)
    poses[m] = robot.base_from_camera(q)
    return poses, q, qd, contact, clipped


@pytest.mark.parametrize(
    ("start_offset", "twist_scale", "lag_s"),
    [(0.0, 1.0, 0.0), (0.0, 1.0, 0.01), (0.0, 40.0, 0.01), (-0.003, 8.0, 0.0)],
)
def test_arm_plant_equals_the_plain_joint_loop(start_offset: float, twist_scale: float, lag_s: float) -> None:
    """Same poses, joints, contacts and clipping as the plain loop over 20 periods, including runs
    that clip the joint speeds and that drive joint 4 into its limit."""
    cfg = SimulationConfig()
    robot = RobotModel(flange_from_camera=cfg.robot.hand_eye)
    q0 = np.array(cfg.robot.q0, dtype=float)
    if start_offset:
        q0[3] = robot.limits.lower[3] - start_offset  # 3 mrad inside the lower limit of joint 4
    plant = ArmPlant(robot, q0, lag_s=lag_s, caps=CameraLimits(1, 1))
    rng = np.random.default_rng(4)
    q, qd = q0.copy(), np.zeros(7)
    contacts = clips = 0
    for _ in range(20):
        twist = rng.normal(scale=0.02, size=6) * twist_scale
        if start_offset:
            # push joint 4 towards its lower limit: twist along the camera motion of -q̇4
            twist = robot.camera_jacobian(q)[:, 3] * -0.5
        plant.limits()  # as the loop does: the damping comes from here
        motion = plant.apply(twist, T, 33)
        poses, q, qd, contact, clipped = _step_by_step(robot, q, qd, twist, 33, lag_s)
        np.testing.assert_allclose(motion.poses, poses, rtol=0, atol=1e-13)
        np.testing.assert_allclose(motion.q, q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(motion.qd, qd, rtol=0, atol=1e-13)
        assert (motion.joint_contact, motion.speed_clipped) == (contact, clipped)
        np.testing.assert_array_equal(plant.camera_pose(), robot.base_from_camera(plant.q))
        contacts += contact
        clips += clipped
    if start_offset:
        assert contacts > 0
    if twist_scale > 10:
        assert clips > 0


def test_limits_from_one_svd_equal_the_pseudo_inverse_formula() -> None:
    """v_M, ω_M and μ² from the SVD agree with Jᵀ(JJᵀ + μ²I)⁻¹, also near a singularity (damped)."""
    cfg = SimulationConfig()
    robot = RobotModel(flange_from_camera=cfg.robot.hand_eye, damping_threshold=0.2)
    rng = np.random.default_rng(9)
    damped = 0
    for trial in range(30):
        q = np.array(cfg.robot.q0) + rng.normal(scale=0.5, size=7)
        if trial == 0:
            q[3] = 0.0  # elbow stretched: singular
        q = np.clip(q, robot.limits.lower, robot.limits.upper)
        lim, mu2 = robot.camera_limits_and_damping(q, speed_fraction=0.8, linear_share=0.4)
        jac = robot.camera_jacobian(q)
        assert mu2 == pytest.approx(robot.damping_factor(jac), rel=1e-12, abs=1e-18)
        inv = robot.pseudo_inverse(jac)
        budget = 0.8 * robot.limits.velocity
        v_max = np.min(0.4 * budget / np.linalg.norm(inv[:, :3], axis=1))
        w_max = np.min(0.6 * budget / np.linalg.norm(inv[:, 3:], axis=1))
        assert lim.v_max == pytest.approx(v_max, rel=1e-12)
        assert lim.w_max == pytest.approx(w_max, rel=1e-12)
        damped += mu2 > 0
    assert damped > 0


def test_memoised_reference_is_the_reference_bit_for_bit() -> None:
    rng = np.random.default_rng(2)
    s0 = rng.normal(scale=0.05, size=(5, 3)) + np.array([0.0, 0.0, 0.6])
    goal = s0 @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T + np.array([0.01, 0.0, 0.05])
    plain = ReferenceTrajectory.from_features(s0, goal, 2.0)
    memo = _memo_reference(s0, goal, 2.0)
    for k in range(90):  # past t_f = 2 s, asked twice per instant as the controller does
        for t in (k * T, (k + 1) * T, k * T):
            np.testing.assert_array_equal(memo.at(t), plain.at(t))
    first = memo.at(0.0)
    first += 1.0  # callers get copies
    np.testing.assert_array_equal(memo.at(0.0), plain.at(0.0))
    np.testing.assert_array_equal(memo.velocity(0.7), plain.velocity(0.7))
    times = np.linspace(0.0, 2.5, 101)
    np.testing.assert_allclose(memo.batch(times), _reference_batch(plain, times), rtol=0, atol=1e-15)
    np.testing.assert_allclose(memo.batch(times)[40], plain.at(float(times[40])), rtol=0, atol=1e-15)
