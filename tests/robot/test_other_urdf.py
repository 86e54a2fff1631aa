"""Any serial URDF can carry the camera: a Cartesian gantry with a spherical wrist."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vscli.config import load_config
from vscli.geometry import invert_pose, se3_log
from vscli.robot import RobotModel
from vscli.simulation import SimulationConfig, simulate_loop, summarise

GANTRY = """<?xml version="1.0"?>
<robot name="gantry">
  <link name="base"/>
  <joint name="x" type="prismatic"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="100" velocity="0.5"/></joint>
  <link name="l1"/>
  <joint name="y" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="100" velocity="0.5"/></joint>
  <link name="l2"/>
  <joint name="z" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="1.5" effort="100" velocity="0.5"/></joint>
  <link name="l3"/>
  <joint name="a" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="l4"/>
  <joint name="b" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
  <link name="l5"/>
  <joint name="c" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="l6"/>
  <joint name="tool" type="fixed"><parent link="l6"/><child link="tool0"/>
    <origin xyz="0 0 -0.1" rpy="3.141592653589793 0 0"/></joint>
  <link name="tool0"/>
</robot>
"""


def _gantry_fk(q: np.ndarray) -> np.ndarray:
    """Oracle: translation, then Rz Ry Rz, then the tool offset, composed by hand."""
    out = np.eye(4)
    out[:3, 3] = q[:3]
    out[:3, :3] = Rotation.from_euler("ZYZ", q[3:]).as_matrix()
    tool = np.eye(4)
    tool[:3, :3] = Rotation.from_euler("x", np.pi).as_matrix()
    tool[:3, 3] = (0.0, 0.0, -0.1)
    return out @ tool


def test_a_gantry_urdf_loads_with_its_kinematics_and_limits(tmp_path: Path) -> None:
    urdf = tmp_path / "gantry.urdf"
    urdf.write_text(GANTRY)
    robot = RobotModel(urdf, flange_frame="tool0")
    assert robot.n_joints == 6
    np.testing.assert_allclose(robot.limits.velocity, [0.5, 0.5, 0.5, 2, 2, 2])
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = np.r_[rng.uniform(-0.5, 0.5, 2), rng.uniform(0.2, 1.0), rng.uniform(-1, 1, 3)]
        np.testing.assert_allclose(robot.base_from_flange(q), _gantry_fk(q), atol=1e-12)
        jac = robot.camera_jacobian(q)
        h = 1e-6
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            base = invert_pose(_gantry_fk(q))
            fd = (se3_log(base @ _gantry_fk(q + dq)) - se3_log(base @ _gantry_fk(q - dq))) / (2 * h)
            np.testing.assert_allclose(jac[:, j], fd, atol=1e-7)


def test_the_loop_runs_on_another_urdf(tmp_path: Path) -> None:
    urdf = tmp_path / "gantry.urdf"
    urdf.write_text(GANTRY)
    cfg = load_config(
        SimulationConfig,
        None,
        [
            f"robot.urdf={urdf}",
            "robot.flange_frame=tool0",
            "robot.hand_eye=[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]",
            "robot.q0=[0.3,0,1.0,0,0.6,0]",  # away from the wrist singularity b = 0
            "controller.t_f=3",
            "duration_s=3.5",
        ],
    )
    summary = summarise(cfg, simulate_loop(cfg))
    assert summary["status"] == "completed"
    assert summary["rmse"] < 1e-4 and all(summary["checks"].values())
