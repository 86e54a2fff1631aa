"""The public names other code and users' scripts rely on: this test fails when one disappears.

Adding a name is free; removing or renaming one listed here is an interface change that needs a
reason a user would accept (and this list updated in the same commit).
"""

from __future__ import annotations

import importlib

import pytest

PUBLIC = {
    "vscli.config": [
        "ConfigModel", "KINDS", "config_kind", "dump_defaults", "load_config", "parse_overrides",
    ],
    "vscli.errors": [
        "VscliError", "ConfigError", "RecordingError", "TargetError", "TrackingError",
        "EstimationError", "RobotError", "SimulationError", "ReportError", "BatchError",
    ],
    "vscli.geometry": [
        "se3_exp", "se3_log", "pose_from_tq", "tq_from_pose", "invert_pose", "body_twist_between",
    ],
    "vscli.runs": ["run_folder", "write_csv", "write_json", "atomic_write_text", "sha256_path"],
    "vscli.evaluation": ["stats_block"],
    "vscli.model": [
        "skew", "skew_bar", "interaction_matrix", "p3", "dp3_domega", "P_matrix", "exp_neg_skew",
        "step", "step_euler", "step_jacobian_twist",
    ],
    "vscli.reference": ["fit_rigid", "quintic", "ReferenceTrajectory"],
    "vscli.control": [
        "ClassicController", "ProposedController", "ControlStep", "GainParams", "GainStep",
        "VelocityLimits", "feedforward", "landing", "lyapunov_change", "select_gain",
    ],
    "vscli.recordings": [
        "CameraIntrinsics", "Frame", "PoseTrack", "Sequence", "Target", "TwistTrack", "RecordingConfig",
        "associate", "load_target", "open_sequence", "read_pose_file", "read_poses", "sequence_info",
        "write_sequence", "write_target",
    ],
    "vscli.scene": ["Renderer", "RenderedFrame", "SceneConfig", "make_object_motion", "synthesise"],
    "vscli.tracking": [
        "Tracker", "TrackConfig", "FrameTrack", "initial_homography", "lift_features", "run_tracking",
    ],
    "vscli.estimation": ["VelocityEKF", "EkfStep", "EstimateConfig", "process_model", "process_jacobian",
                         "run_estimation"],
    "vscli.robot": ["RobotModel", "JointLimits", "CameraLimits", "DEFAULT_URDF", "check_hand_eye"],
    "vscli.simulation": ["SimulationConfig", "run_simulation", "simulate_loop"],
    "vscli.report": ["make_report", "load_run"],
    "vscli.batch": ["SweepConfig", "load_sweep", "plan_sweep", "run_sweep"],
    "vscli.export": ["SCHEMAS", "ExportError", "ExportResult", "export_mcap", "fit_rigid", "load_run"],
    "vscli.export.tum": ["export_tum"],
}  # fmt: skip


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_public_names_exist(module: str) -> None:
    mod = importlib.import_module(module)
    missing = [name for name in PUBLIC[module] if not hasattr(mod, name)]
    assert missing == [], f"{module} lost public names {missing}"


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_all_lists_only_real_names(module: str) -> None:
    mod = importlib.import_module(module)
    names = getattr(mod, "__all__", [])
    assert [name for name in names if not hasattr(mod, name)] == []
