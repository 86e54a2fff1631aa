"""The compiled joint loop (numba) against pinocchio and the reference loop it replaces."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vscli.robot import RobotModel
from vscli.simulation.config import SimulationConfig

kernel = pytest.importorskip("vscli.robot._joint_kernel", reason="numba is not installed")

T = 1.0 / 30.0

GANTRY_TILTED = """<?xml version="1.0"?>
<robot name="tilted">
  <link name="base"/>
  <joint name="x" type="prismatic"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 0 0.2" rpy="0.1 0.2 0.3"/><axis xyz="0.6 0.8 0"/>
    <limit lower="-1" upper="1" effort="100" velocity="0.5"/></joint>
  <link name="l1"/>
  <joint name="a" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.1 0.3" rpy="0 0.5 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="l2"/>
  <joint name="b" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0 0" rpy="0.3 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <link name="l3"/>
  <joint name="c" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0 0.1" rpy="0 0 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="l4"/>
  <joint name="z" type="prismatic"><parent link="l4"/><child link="l5"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.5" effort="100" velocity="0.5"/></joint>
  <link name="l5"/>
  <joint name="d" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0 0.05" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="l6"/>
  <joint name="tool" type="fixed"><parent link="l6"/><child link="tool0"/>
    <origin xyz="0 0 -0.1" rpy="3.141592653589793 0 0"/></joint>
  <link name="tool0"/>
</robot>
"""


def _robots(tmp_path: Path) -> list[RobotModel]:
    cfg = SimulationConfig()
    urdf = tmp_path / "tilted.urdf"
    urdf.write_text(GANTRY_TILTED)
    return [
        RobotModel(flange_from_camera=cfg.robot.hand_eye),
        RobotModel(urdf, cfg.robot.hand_eye, flange_frame="tool0"),
    ]


def test_kernel_kinematics_equal_pinocchio_at_random_configurations(tmp_path: Path) -> None:
    """Pose and LOCAL camera Jacobian to 1e-12 on the iiwa 7 and on a chain with unaligned
    revolute and prismatic axes and rotated joint origins."""
    rng = np.random.default_rng(21)
    for robot in _robots(tmp_path):
        chain = kernel.chain_of(robot._model, robot._camera_id)
        assert chain is not None
        for _ in range(200):
            q = rng.uniform(robot.limits.lower, robot.limits.upper)
            pose, jac = kernel.fk_jacobian(chain, q, robot.n_joints)
            np.testing.assert_allclose(pose, robot.base_from_camera(q), rtol=0, atol=1e-12)
            np.testing.assert_allclose(jac, robot.camera_jacobian(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize("threshold", [0.05, 0.3])
def test_compiled_loop_equals_the_reference_loop(tmp_path: Path, threshold: float) -> None:
    """Whole periods: poses, q, q̇ to 1e-12 and the same contact and clipping flags, with the lag,
    clipped speeds and a joint driven into its limit, on both chains, with the damping the plant
    takes at the period's start (``threshold`` 0.3: damped on most draws). Configurations with
    σ_min(J) < 0.05 are left out undamped: there the normal equations (both loops) amplify
    round-off by cond(J)² beyond 1e-12."""
    rng = np.random.default_rng(22)
    seen = {"contact": 0, "clipped": 0, "damped": 0}
    for robot in _robots(tmp_path):
        robot.damping_threshold = threshold
        assert robot._kernel() is not None
        lim = robot.limits
        trial = 0
        while trial < 40:
            q = rng.uniform(0.9 * lim.lower, 0.9 * lim.upper)
            if trial % 4 == 0:
                q[1] = lim.upper[1] - 1e-3  # 1 mrad inside a limit
            jac = robot.camera_jacobian(q)
            if np.linalg.svd(jac, compute_uv=False)[-1] < 0.05 and threshold <= 0.05:
                continue
            mu2 = robot.damping_factor(jac)
            seen["damped"] += mu2 > 0
            trial += 1
            qd = rng.normal(scale=0.2, size=robot.n_joints)
            twist = rng.normal(scale=0.05 if trial % 3 else 2.0, size=6)
            blend = 1.0 if trial % 2 else 1.0 - np.exp(-T / 33 / 0.01)
            fast = robot.joint_velocity_loop(q, qd, twist, T / 33, 33, blend, mu2)
            ref = robot.joint_velocity_loop_reference(q, qd, twist, T / 33, 33, blend, mu2)
            for a, b in zip(fast[:3], ref[:3], strict=True):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
            assert fast[3:] == ref[3:]
            seen["contact"] += fast[3]
            seen["clipped"] += fast[4]
    assert seen["contact"] > 0 and seen["clipped"] > 0
    assert (seen["damped"] > 20) == (threshold > 0.05)


def test_a_singular_gram_falls_back_to_the_reference_loop() -> None:
    """At the stretched elbow with no damping J Jᵀ is singular: the kernel reports it and the
    reference loop (least squares) runs, so the results are the reference's bit for bit."""
    robot = RobotModel()
    q = np.zeros(7)  # upright: joints 1, 3, 5, 7 share the vertical axis, J is rank deficient
    twist = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.02])
    chain = kernel.chain_of(robot._model, robot._camera_id)
    lim = robot.limits
    bounds = kernel.bounds_of(lim.lower, lim.upper, lim.velocity)
    *_, done = kernel.joint_loop(chain, q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0, bounds)
    assert not done
    fast = robot.joint_velocity_loop(q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0)
    ref = robot.joint_velocity_loop_reference(q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0)
    for a, b in zip(fast[:3], ref[:3], strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_compiled_loop_can_be_switched_off() -> None:
    robot = RobotModel(compiled=False)
    assert robot._kernel() is None
    q = np.array(SimulationConfig().robot.q0)
    twist = np.array([0.01, 0.0, 0.02, 0.0, 0.03, 0.0])
    out = robot.joint_velocity_loop(q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0)
    ref = robot.joint_velocity_loop_reference(q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0)
    np.testing.assert_array_equal(out[0], ref[0])


def test_kernel_camera_limits_equal_the_svd_formula(tmp_path: Path) -> None:
    """v_M, ω_M, μ² and σ_min from the kernel (Jacobi eigenvalues, Cholesky) against the SVD of
    pinocchio's Jacobian, damped and undamped, on both chains."""
    rng = np.random.default_rng(23)
    damped = 0
    for robot in _robots(tmp_path):
        robot.damping_threshold = 0.15
        lim = robot.limits
        for _ in range(100):
            q = rng.uniform(0.95 * lim.lower, 0.95 * lim.upper)
            fast, mu2_fast, sig_fast = robot.camera_limits_damping_sigma_fast(
                q, speed_fraction=0.8, linear_share=0.4
            )
            ref, mu2, sig = robot.camera_limits_damping_sigma(q, speed_fraction=0.8, linear_share=0.4)
            assert sig_fast == pytest.approx(sig, rel=1e-10 if sig > 1e-3 else 1e-6)
            assert mu2_fast == pytest.approx(mu2, rel=1e-9, abs=1e-15)
            assert fast.v_max == pytest.approx(ref.v_max, rel=1e-10)
            assert fast.w_max == pytest.approx(ref.w_max, rel=1e-10)
            damped += mu2 > 0
    assert damped > 10


def test_a_kernel_that_fails_to_load_leaves_the_reference_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """A broken compile (here: the kernel's loop raising) is caught once; the reference loop runs."""
    robot = RobotModel()

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("no locator available for file")

    monkeypatch.setattr(kernel, "joint_loop", broken)
    assert not robot.prepare()
    assert "RuntimeError" in robot.kernel_error
    q = np.array(SimulationConfig().robot.q0)
    twist = np.array([0.01, 0.0, 0.02, 0.0, 0.03, 0.0])
    out = robot.joint_velocity_loop(q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0)
    ref = robot.joint_velocity_loop_reference(q, np.zeros(7), twist, T / 33, 33, 1.0, 0.0)
    np.testing.assert_array_equal(out[0], ref[0])
