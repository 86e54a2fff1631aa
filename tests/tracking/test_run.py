"""``vscli track`` end to end on a TUM sequence written by the real writer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

pytest.importorskip("vscli.scene.synth", reason="the scene renderer is not available")

from vscli.cli.main import app
from vscli.config import dump_defaults, load_config
from vscli.scene.config import DefectsConfig, SceneConfig
from vscli.scene.synth import synthesise_to
from vscli.tracking.config import TrackConfig
from vscli.tracking.run import run_tracking

runner = CliRunner()


@pytest.fixture(scope="module")
def sequence_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("track") / "seq"
    synthesise_to(SceneConfig(duration_s=0.4, defects=DefectsConfig()), out, "tum")
    return out


def test_track_command_writes_the_run_folder(sequence_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = runner.invoke(app, ["track", str(sequence_dir), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "tracked 100.0% of 12 frames" in result.output
    for name in (
        "tracking.csv",
        "metrics.json",
        "strip.png",
        "summary.json",
        "config.resolved.yaml",
        "meta.json",
    ):
        assert (out / name).is_file(), name
    table = pd.read_csv(out / "tracking.csv")
    fixed = [
        "stamp_ns",
        *[f"h{i}{j}" for i in range(3) for j in range(3)],
        "ok",
        "zncc",
        "iterations",
        "time_ms",
    ]
    assert list(table.columns[: len(fixed)]) == fixed
    n_feat = 6
    per_feature = [f"{c}{i}" for i in range(n_feat) for c in ("u", "v", "x", "y", "z")]
    assert list(table.columns[len(fixed) : len(fixed) + len(per_feature)]) == per_feature
    assert {"reinit", "valid0", "e_al_px"} <= set(table.columns)
    assert len(table) == 12 and (table["ok"] == 1).all() and np.allclose(table["h22"], 1.0)
    assert table["stamp_ns"].dtype == np.int64
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ground_truth"] is True
    assert set(metrics["e_al_px"]) >= {"rmse", "mean", "median", "max"}
    assert set(metrics["precision"]) == {"2px", "5px", "10px"}
    assert metrics["e_al_px"]["rmse"] < 0.5 and metrics["feature_error_mm"]["max"] < 5.0
    assert metrics["losses"] == 0 and metrics["fps"] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "zncc-ic" and summary["frames"] == 12


def test_track_method_option_and_set_overrides(sequence_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "ecc"
    result = runner.invoke(
        app, ["track", str(sequence_dir), "--out", str(out), "--method", "ecc", "--set", "strip_frames=0"]
    )
    assert result.exit_code == 0, result.output
    assert not (out / "strip.png").exists()
    assert json.loads((out / "summary.json").read_text())["method"] == "ecc"


def test_explicit_target_file_is_used(sequence_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "explicit"
    config = load_config(
        TrackConfig,
        None,
        [],
        data={"sequence": str(sequence_dir), "target": str(sequence_dir / "target.yaml")},
    )
    summary = run_tracking(config, out)
    assert summary["tracked_fraction"] == 1.0
    meta = json.loads((out / "meta.json").read_text())
    assert any(key.endswith("target.yaml") for key in meta["inputs"])


def test_user_errors_are_one_line_and_leave_nothing(sequence_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "bad"
    cases = [
        ["track", str(tmp_path / "nowhere"), "--out", str(out)],
        ["track", str(sequence_dir), "--out", str(out), "--method", "sift"],
        ["track", str(sequence_dir), "--out", str(out), "--set", "zncc_min=3"],
        ["track", str(sequence_dir), "--out", str(out), "--target", str(tmp_path / "none.yaml")],
    ]
    for argv in cases:
        result = runner.invoke(app, argv)
        assert result.exit_code == 1, (argv, result.output)
        lines = [line for line in result.output.strip().splitlines() if line]
        assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    assert not out.exists()


def test_sequence_without_any_target_is_refused(sequence_dir: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare"
    bare.mkdir()
    for item in sequence_dir.iterdir():
        if item.name not in ("target.yaml", "target.png"):
            (bare / item.name).symlink_to(item)
    result = runner.invoke(app, ["track", str(bare), "--out", str(tmp_path / "o")])
    assert result.exit_code == 1
    assert "--target" in result.output


def test_track_config_dumps_and_loads_back() -> None:
    text = dump_defaults(TrackConfig, "track")
    assert "# zncc-ic (the paper's tracker)" in text or "zncc-ic" in text
    import yaml

    assert TrackConfig.model_validate(yaml.safe_load(text)) == TrackConfig()
