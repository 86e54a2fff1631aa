"""Robot models: the shipped KUKA LBR iiwa 7 URDF, kinematics through pinocchio, limits."""

from vscli.robot.kinematics import DEFAULT_URDF, CameraLimits, JointLimits, RobotModel, check_hand_eye

__all__ = ["DEFAULT_URDF", "CameraLimits", "JointLimits", "RobotModel", "check_hand_eye"]
