"""The shipped iiwa 7 URDF and its pinocchio kinematics against independent oracles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vscli.errors import RobotError
from vscli.geometry import invert_pose, se3_exp, se3_log
from vscli.robot import DEFAULT_URDF, RobotModel, check_hand_eye

D = [0.34, 0.0, 0.40, 0.0, 0.40, 0.0, 0.126]
ALPHA = [-np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, np.pi / 2, 0.0]
HAND_EYE = np.array(
    [[0.0, -1.0, 0.0, 0.03], [1.0, 0.0, 0.0, -0.07], [0.0, 0.0, 1.0, 0.05], [0.0, 0.0, 0.0, 1.0]]
)


def dh_flange(q: np.ndarray) -> np.ndarray:
    """Standard DH product Rz(q) Tz(d) Tx(a) Rx(α), written out with numpy only."""
    out = np.eye(4)
    for qi, di, ai in zip(q, D, ALPHA, strict=True):
        c, s, ca, sa = np.cos(qi), np.sin(qi), np.cos(ai), np.sin(ai)
        link = [[c, -s * ca, s * sa, 0.0], [s, c * ca, -c * sa, 0.0], [0, sa, ca, di], [0, 0, 0, 1]]
        out = out @ np.array(link)
    return out


def random_q(rng: np.random.Generator, robot: RobotModel) -> np.ndarray:
    return rng.uniform(0.9 * robot.limits.lower, 0.9 * robot.limits.upper)


def test_forward_kinematics_matches_the_dh_product() -> None:
    robot = RobotModel(DEFAULT_URDF, HAND_EYE)
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = random_q(rng, robot)
        np.testing.assert_allclose(robot.base_from_flange(q), dh_flange(q), atol=1e-12)
        np.testing.assert_allclose(robot.base_from_camera(q), dh_flange(q) @ HAND_EYE, atol=1e-12)
    # at q = 0 the arm stands upright: flange 1.266 m above the base
    np.testing.assert_allclose(robot.base_from_flange(np.zeros(7))[:3, 3], [0, 0, 1.266], atol=1e-12)


def test_camera_jacobian_matches_finite_differences_of_the_camera_pose() -> None:
    robot = RobotModel(DEFAULT_URDF, HAND_EYE)
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(10):
        q = random_q(rng, robot)
        pose, jac = robot.pose_and_jacobian(q)
        np.testing.assert_allclose(pose, robot.base_from_camera(q), atol=1e-14)
        fd = np.zeros((6, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            plus = invert_pose(pose) @ robot.base_from_camera(q + dq)
            minus = invert_pose(pose) @ robot.base_from_camera(q - dq)
            fd[:, j] = (se3_log(plus) - se3_log(minus)) / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-8)
        np.testing.assert_allclose(robot.camera_jacobian(q), jac, atol=1e-14)


def test_limits_are_read_from_the_urdf() -> None:
    robot = RobotModel()
    np.testing.assert_allclose(np.degrees(robot.limits.upper), [170, 120, 170, 120, 170, 120, 175])
    np.testing.assert_allclose(np.degrees(robot.limits.lower), [-170, -120, -170, -120, -170, -120, -175])
    np.testing.assert_allclose(np.degrees(robot.limits.velocity), [98, 98, 100, 130, 140, 180, 180])
    with pytest.raises(RobotError, match=r"robot.q0: joint 2"):
        robot.check_configuration([0, 2.2, 0, 0, 0, 0, 0])


def test_dls_realises_the_twist_away_from_singularities_and_stays_bounded_near_one() -> None:
    robot = RobotModel(DEFAULT_URDF, HAND_EYE)
    rng = np.random.default_rng(3)
    q = np.array([0.1, 0.6, -0.2, -1.3, 0.3, 0.9, 0.2])
    jac = robot.camera_jacobian(q)
    twist = rng.normal(size=6)
    np.testing.assert_allclose(jac @ robot.dls(jac, twist), twist, atol=1e-10)
    # the same twist held for 1 ms through the joints moves the camera as exp(v dt) to first order
    dt = 1e-3
    moved = robot.base_from_camera(q + robot.dls(jac, twist) * dt)
    expected = robot.base_from_camera(q) @ se3_exp(twist, dt)
    assert np.max(np.abs(moved - expected)) < 1e-4
    # fully stretched arm: singular, the damped solution stays finite
    stretched = robot.camera_jacobian(np.zeros(7))
    qd = robot.dls(stretched, np.array([0, 0, 1.0, 0, 0, 0]))
    assert np.all(np.isfinite(qd)) and np.linalg.norm(qd) < 100


def test_camera_limits_keep_every_joint_within_its_speed() -> None:
    robot = RobotModel(DEFAULT_URDF, HAND_EYE)
    rng = np.random.default_rng(4)
    q = np.array([0.0, 0.5, 0.0, -1.4, 0.0, 0.8, 0.0])
    lim = robot.camera_limits(q, speed_fraction=0.8)
    assert 0.05 < lim.v_max < 5 and 0.1 < lim.w_max < 10
    jac = robot.camera_jacobian(q)
    for _ in range(200):
        v = rng.normal(size=3)
        w = rng.normal(size=3)
        twist = np.concatenate([v / np.linalg.norm(v) * lim.v_max, w / np.linalg.norm(w) * lim.w_max])
        assert np.all(np.abs(robot.dls(jac, twist)) <= 0.8 * robot.limits.velocity + 1e-12)


def test_hand_eye_must_be_rigid() -> None:
    check_hand_eye(HAND_EYE)
    scaled = HAND_EYE.copy()
    scaled[:3, :3] *= 1.1
    with pytest.raises(RobotError, match=r"robot\.hand_eye: expected a rigid transform"):
        RobotModel(DEFAULT_URDF, scaled)
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(RobotError, match="rigid"):
        check_hand_eye(mirrored)
    with pytest.raises(RobotError, match="4x4"):
        check_hand_eye(np.eye(3))
    rot = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    good = np.eye(4)
    good[:3, :3] = rot
    check_hand_eye(good)


def test_urdf_that_does_not_load_is_a_robot_error(tmp_path: Path) -> None:
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'/><joint name='j' type='revolute'>")
    with pytest.raises(RobotError, match=r"broken.urdf: robot.urdf: expected a URDF"):
        RobotModel(broken)
    with pytest.raises(RobotError, match="file not found"):
        RobotModel(tmp_path / "missing.urdf")
    with pytest.raises(RobotError, match=r"robot\.flange_frame"):
        RobotModel(DEFAULT_URDF, flange_frame="tool0")
