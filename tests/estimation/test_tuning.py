"""``--tune``: covariances from the innovation likelihood, without ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vscli.config import load_config
from vscli.errors import ConfigError
from vscli.estimation.config import EstimateConfig
from vscli.estimation.ekf import process_model
from vscli.estimation.run import run_estimation
from vscli.estimation.synthetic import square_target
from vscli.estimation.tuning import innovation_nll, linearised_nll_batch, scaled_covariances, tune_covariances
from vscli.simulation.config import EkfConfig, SimulationConfig

SMALL_CAMERA = {"fx": 307.5, "fy": 307.5, "cx": 160.0, "cy": 120.0, "width": 320, "height": 240}


def _model_features(
    n: int, k_max: int, gamma: np.ndarray, chi: float, sigma: float = 1e-9, seed: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Features drawn from the filter's own model (19)-(21) with known Γ, Σ, X (open loop)."""
    rng = np.random.default_rng(seed)
    T = 1 / 30
    vd = np.array([0.02, -0.01, 0.0, 0.05, 0.0, -0.03])
    s = square_target(n) + np.array([0.0, 0.0, 0.6])
    ys = []
    for k in range(k_max):
        if k:
            x = process_model(np.concatenate([vd, s.ravel()]), np.zeros(6), T)
            s = x[6:].reshape(n, 3) + rng.normal(0.0, np.sqrt(sigma), (n, 3))
            vd = vd + rng.normal(0.0, np.sqrt(gamma))
        ys.append(s + rng.normal(0.0, np.sqrt(chi), (n, 3)))
    stamps = np.round(np.arange(k_max) * T * 1e9).astype(np.int64)
    return np.array(ys), stamps


def test_linearised_batch_pass_equals_the_exact_pass_at_its_linearisation_point() -> None:
    y, stamps = _model_features(4, 120, np.array([2e-5] * 3 + [5e-5] * 3), 1e-8)
    cfg = EstimateConfig()
    periods = np.zeros(len(y))
    periods[1:] = np.diff(stamps) / 1e9
    ok, v_c = np.ones(len(y), bool), np.zeros((len(y), 6))
    y[40, 2] = np.nan  # a feature left out, a lost frame
    ok[70] = False
    sets = [scaled_covariances(cfg, sc) for sc in ((1.0, 1.0, 1.0), (30.0, 5.0, 0.2), (1e3, 1e2, 0.05))]
    exact = [
        innovation_nll(y, ok, v_c, periods, cfg, g, c, reference_period_s=1 / 30, record=True)
        for g, c in sets
    ]
    lin = exact[0][2]
    assert lin is not None
    batch, count = linearised_nll_batch(
        y, ok, periods, cfg, np.stack([g for g, _ in sets]), np.stack([c for _, c in sets]), lin,
        reference_period_s=1 / 30,
    )  # fmt: skip
    assert count == exact[0][1]
    # at the linearisation point the linearised filter is the exact one
    assert batch[0] == pytest.approx(exact[0][0], rel=1e-9)
    # elsewhere each batch member is its own single linearised pass
    for b, (g, c) in enumerate(sets):
        single, _, _ = innovation_nll(
            y, ok, v_c, periods, cfg, g, c, reference_period_s=1 / 30, linearisation=lin
        )
        assert batch[b] == pytest.approx(single, rel=1e-9)


@pytest.mark.slow
def test_tuner_recovers_the_covariances_it_was_given() -> None:
    """600 frames, 6 features drawn from the model with Γ = paper x (40, 25) and X = paper x 0.1:
    the chosen values are within a factor of 2 (measured: within 5%)."""
    gamma = np.array([2e-5] * 3 + [5e-5] * 3)
    y, stamps = _model_features(6, 600, gamma, 1e-8)
    result = tune_covariances(y, np.ones(len(y), bool), np.zeros((len(y), 6)), stamps, EstimateConfig())
    ratio = np.diagonal(result.gamma) / gamma
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    assert 0.5 < result.chi[0, 0] / 1e-8 < 2.0, result.chi
    assert result.record["search"]["success"] and not result.record["search"]["at_bound"]


@pytest.mark.slow
def test_tune_writes_tuning_json_and_runs_with_the_chosen_values(tmp_path: Path) -> None:
    scene = {"duration_s": 2.0, "camera": SMALL_CAMERA}
    cfg = EstimateConfig(scene=scene, features="ideal", tune={"enabled": True})
    summary = run_estimation(cfg, tmp_path / "run")
    record = json.loads((tmp_path / "run" / "tuning.json").read_text())
    assert summary["tuned"] and record["ground_truth_used"] is False
    for key in ("criterion", "search", "chosen", "paper", "start", "scales", "nll_per_coordinate"):
        assert key in record, key
    assert record["nll_per_coordinate"]["chosen"] <= record["nll_per_coordinate"]["start"]
    assert record["paper"]["gamma"] == [5e-7] * 3 + [2e-6] * 3
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["covariances"]["tuned"]
    assert metrics["covariances"]["gamma"] == pytest.approx(record["chosen"]["gamma"])


def test_the_simulator_takes_tuned_values_from_a_file(tmp_path: Path) -> None:
    y, stamps = _model_features(4, 90, np.array([2e-5] * 3 + [5e-5] * 3), 1e-8)
    result = tune_covariances(y, np.ones(len(y), bool), np.zeros((len(y), 6)), stamps, EstimateConfig())
    path = tmp_path / "tuning.json"
    path.write_text(json.dumps(result.record), encoding="utf-8")
    ekf = EkfConfig(tuned_from=path).estimate_config(0.1)
    assert np.diagonal(ekf.gamma_matrix()) == pytest.approx(np.diagonal(result.gamma))
    assert ekf.chi_block() == pytest.approx(result.chi)
    assert ekf.reference_period_s == pytest.approx(1 / 30)
    sim = load_config(SimulationConfig, data={"controller": {"ekf": {"tuned_from": str(path)}}})
    assert sim.controller.ekf.tuned_from == path
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"chosen": {"gamma": [1.0]}}), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.json: chosen: expected gamma, sigma and chi"):
        load_config(SimulationConfig, data={"controller": {"ekf": {"tuned_from": str(bad)}}})
    with pytest.raises(ConfigError, match=r"missing\.json: expected the tuning\.json"):
        load_config(
            SimulationConfig, data={"controller": {"ekf": {"tuned_from": str(tmp_path / "missing.json")}}}
        )
