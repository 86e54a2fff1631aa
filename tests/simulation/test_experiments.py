"""The paper's claims in simulation: experiment 2 (EKF on/off) and the classic baseline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vscli.config import load_config
from vscli.simulation import SimulationConfig, simulate_loop, summarise

from .simhelpers import features

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _summary(path: Path, overrides: list[str]) -> tuple[dict, object]:
    cfg = load_config(SimulationConfig, path, overrides)
    result = simulate_loop(cfg)
    return summarise(cfg, result), result


def test_paper_experiment_2_ekf_bounds_the_error_during_the_hand_held_perturbation() -> None:
    # the shipped experiment with ideal features (plus tracker-like noise) to keep the test short;
    # the tracker-in-the-loop numbers are in docs/simulation.md
    common = ["features.source=ideal", "features.noise_m=0.0003", "duration_s=12"]
    with_ekf, _ = _summary(CONFIGS / "paper_exp2.yaml", common)
    without, _ = _summary(CONFIGS / "paper_exp2.yaml", [*common, "controller.use_ekf=false"])
    for s in (with_ekf, without):
        assert s["status"] == "completed"
        assert s["rmse_max_after_approach"] < 0.03  # bounded: a few mm, not growing
        assert s["outcome"] == "bounded" and s["outcome_cause"] is None
        # the gain law within its bounds at every step, on the gain actually applied
        assert all(v for k, v in s["checks"].items() if k.startswith("applied_gain_"))
        assert s["checks"]["executed_twist_within_limits"]
    ratio = without["rmse_max_after_approach"] / with_ekf["rmse_max_after_approach"]
    assert ratio >= 2.0, f"EKF improvement only {ratio:.2f}x"
    # the chosen gain stays lower with the EKF
    assert with_ekf["lambda_T_mean_after_approach"] < without["lambda_T_mean_after_approach"]
    assert with_ekf["lambda_T_max_after_approach"] < without["lambda_T_max_after_approach"]


@pytest.mark.slow
def test_paper_experiment_2_approach_converges_onto_the_reference() -> None:
    s, result = _summary(CONFIGS / "paper_exp2.yaml", ["features.source=ideal", "duration_s=6.5"])
    tab = result.table
    assert s["status"] == "completed" and s["hidden_oscillations"] == 0
    # during the approach the error stays near the equilibrium (the reference) ...
    assert tab["rmse_true"].max() < 1e-3
    # ... and at t_f the features are at the goal s*_f
    final_ref = features(tab, "sref")[-1]
    np.testing.assert_allclose(features(tab, "strue")[-1], final_ref, atol=1e-3)


@pytest.mark.slow
def test_classic_baseline_is_stuck_in_a_local_minimum_where_the_proposed_converges() -> None:
    common = ["robot.kind=free_camera", "duration_s=9"]
    proposed, _ = _summary(CONFIGS / "classic_large_rotation.yaml", common)
    classic, run = _summary(CONFIGS / "classic_large_rotation.yaml", [*common, "controller.kind=classic"])
    # proposed: follows the reference, error to s*_f vanishes after t_f, no hidden oscillation
    assert proposed["rmse"] < 1e-6 and proposed["rmse_max"] < 1e-4
    assert proposed["hidden_oscillations"] == 0 and proposed["dV_positive_steps"] == 0
    # classic: by symmetry L^† e has no rotation part, the camera only translates and stops far off
    rmse = run.table["rmse"].to_numpy()
    assert classic["rmse"] > 0.1
    assert abs(rmse[-1] - rmse[-60]) < 1e-4  # stalled for the last 2 s
    assert np.abs(run.table[["vc_wx", "vc_wy", "vc_wz"]].to_numpy()).max() < 1e-6
