"""The camera carriers and the loop's small-motion helpers against scipy's matrix exponential."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from vscli.robot import RobotModel
from vscli.robot.kinematics import CameraLimits
from vscli.simulation.config import SimulationConfig
from vscli.simulation.loop import _log_small
from vscli.simulation.plant import ArmPlant, FreeCameraPlant, exp_twist_batch

from .simhelpers import hat


@pytest.mark.parametrize("w_scale", [0.0, 1e-7, 1e-3, 0.5, 3.0])
def test_batched_exponential_and_small_log_match_expm(w_scale: float) -> None:
    rng = np.random.default_rng(5)
    twist = rng.normal(size=6)
    twist[3:] *= w_scale
    taus = np.linspace(0.0, 1.0 / 30.0, 34)
    batch = exp_twist_batch(twist, taus)
    for tau, pose in zip(taus, batch, strict=True):
        np.testing.assert_allclose(pose, expm(hat(twist) * tau), atol=1e-12)
    np.testing.assert_allclose(_log_small(expm(hat(twist) / 30.0)) * 30.0, twist, atol=1e-9)


def test_free_camera_moves_exactly_by_exp_of_the_twist() -> None:
    start = np.eye(4)
    start[:3, 3] = (0.1, -0.2, 0.3)
    plant = FreeCameraPlant(start, CameraLimits(0.3, 1.0))
    twist = np.array([0.05, 0.0, -0.02, 0.1, -0.2, 0.3])
    motion = plant.apply(twist, 1 / 30, 33)
    np.testing.assert_allclose(motion.poses[-1], start @ expm(hat(twist) / 30), atol=1e-14)
    np.testing.assert_allclose(plant.camera_pose(), motion.poses[-1])
    assert motion.q.size == 0


def test_arm_without_lag_realises_the_twist_and_with_lag_lags() -> None:
    cfg = SimulationConfig()
    robot = RobotModel(flange_from_camera=cfg.robot.hand_eye)
    twist = np.array([0.03, -0.02, 0.01, 0.05, 0.1, -0.1])
    exact = ArmPlant(robot, cfg.robot.q0, lag_s=0.0, caps=CameraLimits(1, 1))
    start = exact.camera_pose()
    motion = exact.apply(twist, 1 / 30, 33)
    expected = start @ expm(hat(twist) / 30)
    # the 1 kHz joint loop (Euler in joint space) follows exp(vT) to about a micrometre
    assert np.abs(motion.poses[-1] - expected).max() < 1e-5
    lagging = ArmPlant(robot, cfg.robot.q0, lag_s=0.02, caps=CameraLimits(1, 1))
    lagged = lagging.apply(twist, 1 / 30, 33)
    moved_exact = np.linalg.norm(motion.poses[-1][:3, 3] - start[:3, 3])
    moved_lagged = np.linalg.norm(lagged.poses[-1][:3, 3] - start[:3, 3])
    # first-order lag from rest, exactly discretised at dt = T/33: the joint speeds after step j are
    # 1 - e^{-j dt/τ} of the command, so the distance covered is the mean of those fractions
    dt, tau = 1 / 30 / 33, 0.02
    fraction = 1 - np.mean(np.exp(-np.arange(1, 34) * dt / tau))
    np.testing.assert_allclose(moved_lagged / moved_exact, fraction, rtol=0.01)
