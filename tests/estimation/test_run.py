"""``run_estimation`` end to end: synthesised scenes, TUM sequences, tracking run folders."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from vscli.config import load_config
from vscli.errors import ConfigError, EstimationError
from vscli.estimation.config import EstimateConfig
from vscli.estimation.metrics import COMPONENTS
from vscli.estimation.run import ground_truth_rows, read_tracking_table, run_estimation
from vscli.recordings import open_sequence, write_sequence
from vscli.scene.config import SceneConfig
from vscli.scene.synth import synthesise

# one worker builds the module fixture (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("estimation_run")

# A small, fast scene: 320x240 camera, hand-held-like scripted camera motion, object fixed.
SMALL_CAMERA = {"fx": 307.5, "fy": 307.5, "cx": 160.0, "cy": 120.0, "width": 320, "height": 240}


def _scene(duration_s: float = 3.0, **extra: Any) -> dict[str, Any]:
    return {"duration_s": duration_s, "camera": SMALL_CAMERA, **extra}


@pytest.fixture(scope="module")
def tum_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 s synthesised sequence written by the TUM writer (with vd_groundtruth.txt)."""
    folder = tmp_path_factory.mktemp("seq") / "synth"
    write_sequence(synthesise(load_config(SceneConfig, data=_scene(2.0))), folder, "tum")
    return folder


def _truth_and_estimate(run: Path) -> tuple[np.ndarray, np.ndarray]:
    table = pd.read_csv(run / "estimate.csv")
    return (
        table[[f"vd_true_{c}" for c in COMPONENTS]].to_numpy(float),
        table[[f"vd_hat_{c}" for c in COMPONENTS]].to_numpy(float),
    )


def test_ideal_features_of_an_inline_scene_converge_to_the_camera_twist(tmp_path: Path) -> None:
    """Paper experiment 1 with ideal features: open loop, object fixed, camera moving."""
    cfg = EstimateConfig(scene=_scene(8.0), features="ideal")
    summary = run_estimation(cfg, tmp_path / "run")
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert summary["ground_truth"] and summary["resets"] == 0
    # settling is relative to the signal: the paper's slow filter lags this motion by more than
    # half its size on the angular axes (relative error about 0.86), so it never settles
    assert metrics["settling"]["relative"] == 0.5 and not metrics["settling"]["settled"]
    assert metrics["rmse"]["unshifted"]["relative_angular"] > 0.5
    truth, _ = _truth_and_estimate(tmp_path / "run")
    spread = float(np.sqrt(np.nanmean(np.sum(truth[:, :3] ** 2, axis=1))))
    # a filtered, lagging version of the truth: errors below the signal, positive lag
    assert summary["rmse_linear_mps"] < 0.6 * spread, (summary, spread)
    # shifted by its lag the estimate is closer to the truth than unshifted
    assert metrics["rmse"]["shifted"]["relative_linear"] < metrics["rmse"]["unshifted"]["relative_linear"]
    assert 0.0 < summary["lag_linear_ms"] < 400.0
    assert metrics["input"]["open_loop"] is True and metrics["features"] == 6
    for name in ("config.resolved.yaml", "meta.json", "summary.json", "estimate.csv", "metrics.json"):
        assert (tmp_path / "run" / name).is_file()


def test_tracked_features_of_an_inline_scene_give_a_filtered_lagging_estimate(tmp_path: Path) -> None:
    cfg = EstimateConfig(scene=_scene(3.0), features="tracked")
    summary = run_estimation(cfg, tmp_path / "run")
    assert (tmp_path / "run" / "tracking.csv").is_file()
    truth, hat = _truth_and_estimate(tmp_path / "run")
    late = slice(30, None)  # after 1 s
    # the linear estimate follows the truth: strongly correlated over the three axes, errors well
    # below the signal, a positive lag
    corr = np.corrcoef(truth[late, :3].ravel(), hat[late, :3].ravel())[0, 1]
    signal = float(np.sqrt(np.mean(np.sum(truth[late, :3] ** 2, axis=1))))
    error = float(np.sqrt(np.mean(np.sum((hat[late, :3] - truth[late, :3]) ** 2, axis=1))))
    assert corr > 0.7, corr
    assert error < 0.75 * signal, (error, signal)
    assert summary["resets"] == 0 and summary["lag_linear_ms"] > 0.0


@pytest.fixture(scope="module")
def tracking_run(tmp_path_factory: pytest.TempPathFactory, tum_sequence: Path) -> Path:
    """``vscli track``'s library call on the TUM sequence: a real tracking run folder."""
    from vscli.tracking.config import TrackConfig
    from vscli.tracking.run import run_tracking

    track_dir = tmp_path_factory.mktemp("track") / "run"
    run_tracking(TrackConfig(sequence=tum_sequence), track_dir)
    return track_dir


def test_tracking_run_folder_input_reads_the_sequence_it_names(
    tmp_path: Path, tum_sequence: Path, tracking_run: Path
) -> None:
    summary = run_estimation(EstimateConfig(input=tracking_run), tmp_path / "est")
    assert summary["frames"] == len(open_sequence(tum_sequence)) and summary["ground_truth"]
    table = pd.read_csv(tmp_path / "est" / "estimate.csv")
    expected = ["stamp_ns", *(f"vd_hat_{c}" for c in COMPONENTS), *(f"vd_true_{c}" for c in COMPONENTS)]
    expected += [f"var_{c}" for c in COMPONENTS] + ["innovation_norm", "nis", "nees", "reset", "n_measured"]
    assert list(table.columns) == expected
    assert table["stamp_ns"].dtype == np.int64 and table["reset"].iloc[0]
    meta = json.loads((tmp_path / "est" / "meta.json").read_text())
    assert str(tum_sequence) in meta["sources"]


def test_sequence_input_with_ideal_features_and_euler_model(tmp_path: Path, tum_sequence: Path) -> None:
    cfg = load_config(
        EstimateConfig, data={"input": str(tum_sequence)}, overrides=["features=ideal", "model=euler"]
    )
    summary = run_estimation(cfg, tmp_path / "run")
    assert summary["model"] == "euler" and summary["frames"] == 60
    assert np.isfinite(summary["rmse_linear_mps"])


def test_ground_truth_from_poses_equals_the_synthesised_vd() -> None:
    seq = synthesise(
        load_config(SceneConfig, data=_scene(1.0, object_motion={"kind": "handheld", "ramp_s": 0.0}))
    )
    stamps = seq.stamps_ns
    v_c = np.zeros((len(stamps), 6))
    from_vd = ground_truth_rows(seq, stamps, v_c)
    from_poses = ground_truth_rows(dataclasses.replace(seq, vd_true=None), stamps, v_c)
    assert from_vd is not None and from_poses is not None
    assert np.all(np.isnan(from_vd[0])) and np.all(np.isnan(from_poses[0]))
    np.testing.assert_allclose(from_poses[1:], from_vd[1:], atol=1e-9)
    none = ground_truth_rows(dataclasses.replace(seq, vd_true=None, camera_poses=None), stamps, v_c)
    assert none is None


def test_tracking_table_rows_and_validity(tmp_path: Path) -> None:
    rows = {
        "stamp_ns": [0, 33_333_333, 66_666_667],
        "ok": [1, 0, 1],
        "x0": [0.0, np.nan, 0.01],
        "y0": [0.0, np.nan, 0.0],
        "z0": [0.5, np.nan, 0.5],
        "x1": [0.1, 0.1, 0.1],
        "y1": [0.0, 0.0, 0.0],
        "z1": [0.5, 0.5, 0.5],
        "valid1": [1, 1, 0],
    }
    path = tmp_path / "tracking.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    stamps, xyz, ok = read_tracking_table(path)
    assert stamps.tolist() == rows["stamp_ns"] and ok.tolist() == [True, False, True]
    assert xyz.shape == (3, 2, 3) and np.isnan(xyz[2, 1]).all() and np.isfinite(xyz[2, 0]).all()
    pd.DataFrame({k: v for k, v in rows.items() if k != "z1"}).to_csv(path, index=False)
    with pytest.raises(EstimationError, match="missing z1"):
        read_tracking_table(path)
    pd.DataFrame({"stamp_ns": [1, 2], "ok": [1, 1]}).to_csv(path, index=False)
    with pytest.raises(EstimationError, match="missing x0"):
        read_tracking_table(path)


def test_config_rejects_covariances_that_are_not_positive_definite() -> None:
    with pytest.raises(ConfigError, match=r"gamma: expected .*positive"):
        load_config(EstimateConfig, overrides=["gamma=[1e-7, 1e-7, 1e-7, 1e-7, 1e-7, -1e-7]"])
    with pytest.raises(ConfigError, match=r"chi: expected .*positive-definite"):
        load_config(EstimateConfig, overrides=["chi=[[1, 2, 0], [2, 1, 0], [0, 0, 1]]"])
    with pytest.raises(ConfigError, match="sigma"):
        load_config(EstimateConfig, overrides=["sigma=0"])
    cfg = load_config(EstimateConfig, overrides=["chi=[1e-7, 1e-7, 4e-7]"])
    np.testing.assert_allclose(np.diag(cfg.chi_block()), [1e-7, 1e-7, 4e-7])


def test_commanded_camera_twist_enters_the_filter(tmp_path: Path) -> None:
    """With the camera's own twist recorded as v_c, a fixed object has v_d = 0 and a moving one
    its own relative twist: the filter must not re-estimate what v_c already explains."""
    static = _scene(4.0, camera_motion={"commanded": True})
    summary = run_estimation(EstimateConfig(scene=static, features="ideal"), tmp_path / "static")
    truth, hat = _truth_and_estimate(tmp_path / "static")
    assert np.nanmax(np.abs(truth)) < 1e-9  # v_d = 0 exactly
    assert summary["rmse_linear_settled_mps"] < 0.01 and summary["rmse_angular_settled_radps"] < 0.03
    metrics = json.loads((tmp_path / "static" / "metrics.json").read_text())
    assert metrics["input"]["open_loop"] is False

    moving = _scene(6.0, camera_motion={"commanded": True}, object_motion={"kind": "conveyor"})
    summary = run_estimation(EstimateConfig(scene=moving, features="ideal"), tmp_path / "moving")
    truth, hat = _truth_and_estimate(tmp_path / "moving")
    late = slice(60, None)
    assert np.nanstd(truth[late, :3]) > 0.005  # the conveyor moves the target
    error = np.sqrt(np.mean(np.sum((hat[late, :3] - truth[late, :3]) ** 2, axis=1)))
    assert error < 0.5 * np.sqrt(np.mean(np.sum(truth[late, :3] ** 2, axis=1))), error


def test_sequence_input_is_tracked_first(tmp_path: Path, tum_sequence: Path) -> None:
    summary = run_estimation(EstimateConfig(input=tum_sequence), tmp_path / "run")
    assert (tmp_path / "run" / "tracking" / "tracking.csv").is_file()
    assert (tmp_path / "run" / "tracking" / "meta.json").is_file()
    assert summary["frames"] == 60 and summary["features"] == 6 and summary["ground_truth"]


def test_held_average_of_a_zero_order_hold_track() -> None:
    from vscli.estimation.run import held_average
    from vscli.recordings import TwistTrack

    T = 33_333_333
    frames = np.arange(6, dtype=np.int64) * T
    values = np.arange(6, dtype=float)[:, None] * np.ones(6)
    # one sample per frame, the third stamped 0.4 ms late (clock rounding): each period its own
    late = frames.copy()
    late[2] += 400_000
    out, covered = held_average(TwistTrack(late, values), frames)
    assert covered.all()
    np.testing.assert_allclose(out[:, 0], [0, 1, 2, 3, 4])
    # a dropped frame: the period spans two samples, their mean
    out, _ = held_average(TwistTrack(frames, values), frames[[0, 1, 3, 4]])
    np.testing.assert_allclose(out[:, 0], [0.0, 1.5, 3.0])
    # a track twice as fast as the frames: the duration-weighted mean within each period
    fast = np.arange(12, dtype=np.int64) * (T // 2)
    out, _ = held_average(TwistTrack(fast, np.arange(12, dtype=float)[:, None] * np.ones(6)), frames)
    np.testing.assert_allclose(out[:, 0], [0.5, 2.5, 4.5, 6.5, 8.5], atol=1e-7)
    # periods before the first sample are not covered
    _, covered = held_average(TwistTrack(frames[2:], values[2:]), frames)
    assert covered.tolist() == [False, False, True, True, True]


def test_dropped_rows_of_a_tracking_table_are_bridged(tmp_path: Path, tracking_run: Path) -> None:
    """Frames missing from tracking.csv: the filter predicts over the longer period and the truth
    of that period is the average of the twists held in it."""
    import shutil

    full = run_estimation(EstimateConfig(input=tracking_run), tmp_path / "full")
    gappy = tmp_path / "gappy"
    shutil.copytree(tracking_run, gappy)
    table = pd.read_csv(gappy / "tracking.csv")
    table.drop(index=[k for k in range(len(table)) if k % 6 == 5]).to_csv(gappy / "tracking.csv", index=False)
    summary = run_estimation(EstimateConfig(input=gappy), tmp_path / "est")
    assert summary["frames"] == len(table) - len(table) // 6 and summary["resets"] == 0
    est = pd.read_csv(tmp_path / "est" / "estimate.csv")
    truth = est[[f"vd_true_{c}" for c in COMPONENTS]].to_numpy(float)
    full_truth = pd.read_csv(tmp_path / "full" / "estimate.csv")[
        [f"vd_true_{c}" for c in COMPONENTS]
    ].to_numpy(float)
    # row 5 of the gappy table spans frames 4 -> 6: the mean of the twists of periods 4-5 and 5-6
    np.testing.assert_allclose(truth[5], 0.5 * (full_truth[5] + full_truth[6]), atol=1e-9)
    assert summary["rmse_linear_mps"] < 1.5 * full["rmse_linear_mps"] + 0.002
