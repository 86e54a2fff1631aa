"""Outcomes named by their cause, and checks that fail when what they check does not hold."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from vscli.cli.main import app
from vscli.config import load_config
from vscli.errors import SimulationError
from vscli.simulation import SimulationConfig, simulate_loop, summarise
from vscli.simulation.loop import SimulationResult

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
FREE = ["robot.kind=free_camera"]
TILT = [CONFIGS / "classic_large_rotation.yaml", "task.start.rotation_deg=[60,0,0]"]
runner = CliRunner()


def _run(path: Path | None, overrides: list[str]) -> tuple[SimulationConfig, SimulationResult, dict]:
    cfg = load_config(SimulationConfig, path, overrides)
    result = simulate_loop(cfg)
    return cfg, result, summarise(cfg, result)


def test_a_nominal_static_task_converges_with_every_check_true() -> None:
    _, _, s = _run(None, [*FREE, "controller.t_f=2", "duration_s=3.5"])
    assert s["outcome"] == "converged" and s["outcome_cause"] is None
    assert all(s["checks"].values()), s["checks"]
    assert s["dV_above_bound_steps"] == 0 and s["hidden_oscillations"] == 0


SMALL = [
    *FREE,
    "duration_s=4",
    "controller.t_f=2.5",
    "target.width_m=0.01",  # a 1 cm target: its features spread 3.5 mm RMS about their centroid
    "task.goal.position_m=[0,0,0.1]",
    "task.start.position_m=[0.003,-0.002,0.12]",
]


def test_converged_is_relative_to_the_target_size() -> None:
    # 0.5 mm of feature noise keeps the true error near 0.45 mm: 13% of this target, not converged
    _, _, noisy = _run(None, [*SMALL, "features.noise_m=0.0005"])
    assert noisy["outcome_tolerance_m"] == pytest.approx(0.015 * 0.003524, rel=1e-3)
    assert 2e-4 < noisy["rmse_true_final"] < 1e-3 and noisy["outcome"] == "bounded"
    assert noisy["outcome_note"].startswith("static object, not converged: true RMSE up to 0.")
    assert noisy["outcome_note"].endswith("over the last 1 s, tolerance 0.0529 mm")
    _, _, absolute = _run(None, [*SMALL, "features.noise_m=0.0005", "outcome.tolerance_fraction=null"])
    assert absolute["outcome"] == "converged"  # the 1 mm alone called it converged
    _, _, clean = _run(None, SMALL)
    assert clean["outcome"] == "converged"
    # the default target (69 mm spread): 1.5% is 1.04 mm, so tolerance_m binds
    _, _, nominal = _run(None, [*FREE, "controller.t_f=2", "duration_s=3.5"])
    assert nominal["outcome_tolerance_m"] == 0.001


def test_converged_needs_the_whole_settle_window_at_the_goal() -> None:
    # 0.5 s after t_f: the error before t_f is against the moving reference, which proves no settling
    _, _, short = _run(None, [*FREE, "controller.t_f=2.5", "duration_s=3"])
    assert short["rmse_true_final"] < 1e-6 and short["outcome"] == "bounded"
    assert short["outcome_note"] == (
        "static object, too short to judge convergence: its last period starts at 2.97 s, before "
        "controller.t_f + outcome.settle_s = 3.5 s"
    )
    _, _, longer = _run(None, [*FREE, "controller.t_f=2.5", "duration_s=3.6"])
    assert longer["outcome"] == "converged" and longer["outcome_note"] is None


def test_the_tilted_start_is_refused_before_the_run_naming_joint_4_and_the_time() -> None:
    cfg = load_config(SimulationConfig, TILT[0], TILT[1:])
    with pytest.raises(SimulationError, match=r"joint limit: joint 4 .* at t = 3\.\d0 s along the reference"):
        simulate_loop(cfg)


def test_the_tilted_start_run_anyway_stops_naming_the_joint_limit_before_the_view(tmp_path: Path) -> None:
    out = tmp_path / "run"
    args = ["simulate", str(TILT[0]), "--out", str(out), "--set", TILT[1], "--set", "robot.check_path=false"]
    result = runner.invoke(app, [*args, "--set", "controller.t_f=4"])
    assert result.exit_code == 2, result.output
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "stopped" and s["outcome_cause"].startswith("joint limit: joint 4 at 1.")
    assert "then target out of view" in s["outcome_cause"]
    assert "outcome: stopped (joint limit: joint 4" in result.output
    # the arm pinned at a limit moves the camera off the commanded twist: the executed twist check fails
    assert not s["checks"]["executed_twist_within_limits"]
    assert s["executed_twist_over_limits_steps"] > 0


def test_an_object_running_away_faster_than_the_camera_may_follow_diverges(tmp_path: Path) -> None:
    sets = [
        *FREE,
        "object.motion=conveyor",
        "object.velocity_mps=[0,0,-0.1]",  # straight away from the camera: stays in view
        "object.start_s=1.2",
        "controller.t_f=2",
        "duration_s=3",
        "robot.v_max=0.03",
        "task.start.position_m=[0,0,0.4]",
        "task.goal.position_m=[0,0,0.38]",
    ]
    out = tmp_path / "run"
    args = ["simulate", "--out", str(out)]
    for item in sets:
        args += ["--set", item]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["outcome"] == "diverged"
    assert s["outcome_cause"].startswith("error left the envelope")
    assert not s["checks"]["dV_within_bound"] and s["dV_above_bound_steps"] > 0


AWAY = [
    *FREE,
    "object.motion=conveyor",
    "object.velocity_mps=[0,0,-0.1]",
    "object.start_s=1.2",
    "duration_s=3",
    "robot.v_max=0.03",
    "task.start.position_m=[0,0,0.4]",
    "task.goal.position_m=[0,0,0.38]",
]


def test_a_classic_run_shorter_than_t_f_is_judged_not_called_bounded() -> None:
    # the same runaway object under the classic servo, ending before t_f = 6 s: 20 mm grows to 133 mm
    _, _, s = _run(None, [*AWAY, "controller.kind=classic"])
    assert s["rmse_true_final"] > 0.1
    assert s["outcome"] == "diverged", s["outcome_cause"]
    assert s["outcome_cause"].startswith("error left the envelope: true RMSE 51.")
    # an approach from 215 mm (beyond the 5 cm envelope) that only shrinks stays bounded
    _, _, approach = _run(None, [*FREE, "duration_s=3", "controller.kind=classic"])
    assert approach["rmse_max"] > 0.2 and approach["outcome"] == "bounded"
    # and leaving the envelope after having come inside it diverges even below the start error
    classic = ["controller.kind=classic", "controller.classic_gain=3", "fps=10", "duration_s=3"]
    runaway = ["object.motion=conveyor", "object.start_s=1.5", "object.velocity_mps=[0,0,-0.3]"]
    _, _, back = _run(None, [*FREE, *classic, *runaway])
    assert back["outcome"] == "diverged" and back["rmse_true_final"] < back["rmse_max"], back
    assert "> 52.8 mm" in back["outcome_cause"]  # the lowest error so far (2.8 mm) + 50 mm


@pytest.mark.slow
def test_the_conveyor_into_the_stretched_arm_diverges_with_the_singularity_named(tmp_path: Path) -> None:
    # the case: the EKF reads the arm's shortfall as object motion, the error grows
    out = tmp_path / "run"
    sets = ["features.source=ideal", "object.motion=conveyor", "object.velocity_mps=[0.04,0,0]"]
    args = ["simulate", str(CONFIGS / "paper_exp2.yaml"), "--out", str(out)]
    for item in sets:
        args += ["--set", item]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "diverged" and s["outcome_cause"].startswith("singularity: σ_min(J)")
    assert "outcome: diverged (singularity" in result.output
    assert s["shortfall_v_max"] > 0.2 and not s["checks"]["dV_within_bound"]


def test_the_manipulability_level_alone_names_a_singularity() -> None:
    # σ_min(J) is about 0.21 at the default q0: a level above it flags the first period
    _, result, s = _run(None, ["duration_s=0.3", "outcome.singularity_sigma_min=0.3"])
    assert result.table["sigma_min"].iloc[0] == pytest.approx(0.209, abs=0.01)
    assert s["events"][0]["kind"] == "singularity" and s["events"][0]["t_s"] == 0.0
    assert "outcome.singularity_sigma_min 0.3" in s["events"][0]["text"]
    _, _, nominal = _run(None, ["duration_s=0.3"])
    assert nominal["events"] == []


def test_hidden_oscillations_zero_at_5_fps_nominal_and_counted_for_an_overshooting_gain() -> None:
    common = [*FREE, "fps=5", "duration_s=8"]
    _, _, nominal = _run(None, common)
    assert nominal["hidden_oscillations"] == 0 and nominal["hidden_rise_max"] < 1e-9
    # classic λ = 8/s at 5 fps: λT = 1.6 > 1, the error passes zero inside the period and grows back
    _, _, high = _run(None, [*common, "controller.kind=classic", "controller.classic_gain=8"])
    assert high["hidden_oscillations"] > 0
    assert not high["checks"]["applied_gain_at_most_star"]
    # and a moderate classic gain (λT = 0.2) does not overshoot
    _, _, low = _run(None, [*common, "controller.kind=classic", "controller.classic_gain=1"])
    assert low["hidden_oscillations"] == 0


def test_applied_gain_checks_fail_for_a_classic_gain_beyond_x_max() -> None:
    _, result, s = _run(
        None, [*FREE, "fps=5", "duration_s=4", "controller.kind=classic", "controller.classic_gain=12"]
    )
    tab = result.table
    assert (tab["lambda_T_applied"] > tab["lambda_T_max"]).any()
    assert not s["checks"]["applied_gain_below_max"] and not s["checks"]["applied_gain_at_most_star"]


def test_the_cli_prints_the_false_checks_beside_an_outcome_that_reads_well(tmp_path: Path) -> None:
    # λT = 2.4 > x_max: the saturated classic servo stays bounded, Proposition 1 does not hold
    sets = [*FREE, "fps=5", "duration_s=4", "controller.kind=classic", "controller.classic_gain=12"]
    args = ["simulate", "--out", str(tmp_path / "run")]
    for item in sets:
        args += ["--set", item]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == (
        "outcome: bounded (static object, too short to judge convergence: its last period starts at "
        "3.80 s, before controller.t_f = 6 s)"
    )
    assert lines[1] == "checks: 3 of 5 hold; false: applied_gain_at_most_star, applied_gain_below_max"
    args = ["simulate", "--out", str(tmp_path / "ok"), "--set", FREE[0], "--set", "duration_s=3.5"]
    nominal = runner.invoke(app, [*args, "--set", "controller.t_f=2"])
    assert nominal.stdout.splitlines()[:2] == ["outcome: converged", "checks: 5 of 5 hold"]


def test_saturated_steps_log_the_gain_actually_applied() -> None:
    _, result, s = _run(None, ["controller.kind=classic", "robot.v_max=0.03", "duration_s=1"])
    tab = result.table
    sat = tab["saturated"].to_numpy() > 0
    assert sat.any() and s["saturated_steps"] == int(sat.sum())
    applied, nominal = tab["lambda_T_applied"].to_numpy(), tab["lambda_T"].to_numpy()
    assert np.all(applied[sat] < nominal[sat]) and np.all(applied[~sat] == nominal[~sat])
    # the command's speed equals the applied gain times ‖L^† e‖ / T (the classic law, scaled)
    v = np.linalg.norm(tab[["vc_vx", "vc_vy", "vc_vz"]].to_numpy(), axis=1)
    assert np.allclose(v[sat], tab["v_max"].to_numpy()[sat], rtol=1e-9) or np.all(
        tab["w_norm"].to_numpy()[sat] <= tab["w_max"].to_numpy()[sat] * (1 + 1e-9)
    )


def test_the_arm_lag_from_rest_breaks_the_dv_bound_on_the_first_step_only() -> None:
    _, _, s = _run(None, ["controller.kind=classic", "robot.v_max=0.03", "duration_s=1.5"])
    assert s["dV_above_bound_steps"] == 1 and not s["checks"]["dV_within_bound"]
    # with a perfect velocity generator the same task meets (34) at every step
    _, _, free = _run(None, [*FREE, "controller.kind=classic", "robot.v_max=0.03", "duration_s=1.5"])
    assert free["dV_above_bound_steps"] == 0 and free["checks"]["dV_within_bound"]


def test_the_dv_note_says_the_bound_is_broken_only_while_the_object_moves() -> None:
    # the demo's setting on the free camera: the bound (34) holds at rest and breaks once the
    # hand-held object moves (v̂_d lags v_d: Remark 1); the note says where, the check stays false
    moving = [*FREE, "controller.t_f=2", "object.motion=handheld", "object.start_s=2.5", "duration_s=4"]
    _, _, s = _run(None, moving)
    assert not s["checks"]["dV_within_bound"] and s["dV_above_bound_steps_object_at_rest"] == 0
    note = s["check_notes"]["dV_within_bound"]
    assert note.startswith(f"{s['dV_above_bound_steps']} of ") and "all while the object moves" in note
    assert "Remark 1" in note
    # the same task with the object at rest throughout: the check holds, no note
    _, _, rest = _run(None, [*FREE, "controller.t_f=2", "duration_s=4"])
    assert rest["checks"]["dV_within_bound"] and rest["check_notes"] == {}


def test_an_object_that_cannot_move_is_at_rest_for_the_dv_note() -> None:
    from vscli.simulation.summary import object_moving_steps

    t = np.arange(10) / 30.0

    def moving(*sets: str) -> np.ndarray:
        return object_moving_steps(
            load_config(SimulationConfig, None, ["fps=30", "object.start_s=0.11", *sets]), t
        )

    # a step counts from the one that ends past start_s (4/30 s > 0.11 s)
    assert moving("object.motion=conveyor").tolist() == [False] * 3 + [True] * 7
    assert not moving("object.motion=conveyor", "object.velocity_mps=[0,0,0]").any()
    still_hand = ["object.amplitude_m=[0,0,0]", "object.rotation_amplitude_deg=[0,0,0]"]
    assert not moving("object.motion=handheld", *still_hand).any()
    assert moving("object.motion=handheld", "object.amplitude_m=[0,0,0]").any()  # it still turns
    assert not moving().any()  # static


def test_the_dv_note_names_the_arm_lag_when_the_bound_breaks_at_rest(tmp_path: Path) -> None:
    # the iiwa without the EKF: its executed twist lags v_c, which (34) does not know; with the
    # object at rest the note gives the lag instead of blaming the object's motion, and the CLI
    # prints it beside the false check
    out = tmp_path / "run"
    args = ["simulate", "--out", str(out)]
    for item in ["controller.use_ekf=false", "controller.t_f=2", "duration_s=2"]:
        args += ["--set", item]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    assert not s["checks"]["dV_within_bound"]
    assert s["dV_above_bound_steps_object_at_rest"] == s["dV_above_bound_steps"] > 1
    note = s["check_notes"]["dV_within_bound"]
    assert "with the object at rest, where the executed twist departs from v_c by up to" in note
    assert "moves" not in note
    assert f"false: dV_within_bound ({note})" in result.output


def test_applied_gain_positive_fails_when_a_step_applies_no_gain() -> None:
    # λT = 0 comes from a limit that leaves no room for the closed loop; take a real run and zero
    # one step's applied gain as that step would log it
    cfg, result, s = _run(None, [*FREE, "duration_s=0.5"])
    assert s["checks"]["applied_gain_positive"]
    timeseries = result.timeseries.copy()
    timeseries["lambda_T_applied"][5] = 0.0
    changed = dataclasses.replace(result, timeseries=timeseries)
    assert not summarise(cfg, changed)["checks"]["applied_gain_positive"]


def test_the_paper_alpha_is_available_without_the_noise_rule() -> None:
    common = [*FREE, "features.noise_m=0.0005", "controller.t_f=2", "duration_s=2.5"]
    _, with_rule, _ = _run(None, common)
    _, paper, _ = _run(None, [*common, "controller.gain.alpha_one_below_noise=false"])
    small = with_rule.table["rmse"].to_numpy() < 0.002
    assert small.any() and np.all(with_rule.table["alpha"].to_numpy()[small] == 1.0)
    assert np.any(paper.table["alpha"].to_numpy() > 1.0 + 1e-6)


def test_reference_path_check_follows_the_camera_poses_exactly() -> None:
    from vscli.reference import ReferenceTrajectory
    from vscli.simulation.scenario import build_scenario, check_reference_path, reference_camera_path

    cfg = load_config(SimulationConfig, CONFIGS / "paper_exp2.yaml", [])
    scenario = build_scenario(cfg)
    reference = ReferenceTrajectory.from_features(scenario.s0, scenario.s_goal, cfg.controller.t_f)
    times = np.linspace(0.0, reference.t_f, 5)
    poses = reference_camera_path(scenario, reference, times)
    # the reference's features are the target points seen from these poses (exact rigid motion)
    for pose, t in zip(poses, times, strict=True):
        rel = np.linalg.inv(pose) @ scenario.world_from_object0
        seen = scenario.points_object @ rel[:3, :3].T + rel[:3, 3]
        np.testing.assert_allclose(seen, reference.at(float(t)), atol=1e-12)
    check = check_reference_path(scenario, reference, np.asarray(cfg.robot.q0))
    assert check.ok and check.sigma_min > cfg.robot.dls_threshold
    assert math.degrees(check.joint_margin_min_rad) > 5.0


def test_an_unreachable_camera_path_is_refused_by_reach() -> None:
    from vscli.robot.feasibility import follow_camera_path
    from vscli.simulation.scenario import build_scenario

    cfg = load_config(SimulationConfig, None, [])
    scenario = build_scenario(cfg)
    assert scenario.robot is not None
    start = scenario.world_from_camera0
    # the camera asked to go 2 m sideways in 2 s: beyond the iiwa's 0.8 m reach
    times = np.linspace(0.0, 2.0, 41)
    poses = np.repeat(start[None], len(times), axis=0)
    poses[:, 0, 3] += times
    check = follow_camera_path(scenario.robot, cfg.robot.q0, times, poses)
    assert not check.ok and check.kind in ("workspace reach", "joint limit")
    assert 0.0 < check.t_s < 2.0 and check.describe()


def test_use_ekf_in_the_summary_says_what_the_command_did() -> None:
    # the classic law has no -v̂_d term: controller.use_ekf=true (the default) changes nothing there
    _, with_flag, classic = _run(None, [*FREE, "duration_s=0.5", "controller.kind=classic"])
    _, without_flag, _ = _run(
        None, [*FREE, "duration_s=0.5", "controller.kind=classic", "controller.use_ekf=false"]
    )
    assert classic["use_ekf"] is False
    cols = [f"vc_{c}" for c in ("vx", "vy", "vz", "wx", "wy", "wz")]
    assert with_flag.table[cols].equals(without_flag.table[cols])
    _, _, proposed = _run(None, [*FREE, "duration_s=0.5"])
    assert proposed["use_ekf"] is True
